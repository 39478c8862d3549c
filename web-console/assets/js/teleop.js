// Teleoperation input: keyboard, gamepad (Gamepad API) and on-screen controls all move one master
// position inside the master device's workspace (0.2 x 0.2 x 0.13 m, centred), and all drive one
// dead-man. While the dead-man is held, a teleop message goes out at 25 Hz; releasing it sends one
// message with deadman false at once (the server also makes the vehicle hold when messages stop).
// The heteromorphic mapping from master to vehicle/arm happens on the server and the vehicle.

export const WORKSPACE = [0.2, 0.2, 0.13];
const HALF = WORKSPACE.map((w) => w / 2);
const RATE_HZ = 25;
/** Keyboard moves the master at this speed (m/s) per axis. */
const KEY_SPEED = 0.08;

const clamp = (v, lo, hi) => Math.min(hi, Math.max(lo, v));

export class Teleop {
  /** send(msg) -> bool (false when the socket is down); onChange(state) after every change. */
  constructor({ send, onChange, canFly }) {
    this.send = send;
    this.onChange = onChange;
    this.canFly = canFly;
    this.master = [0, 0, 0];
    this.target = "arm";
    this.gripper = null;
    this.deadman = { key: false, pointer: false, pad: false };
    this.keys = new Set();
    this.vehicle = null;
    this.sent = 0;
    this.lastTick = performance.now();
    this.wasEngaged = false;
    this.gamepadButtons = [];
    this.gamepadName = null;

    window.addEventListener("keydown", (e) => this.keydown(e));
    window.addEventListener("keyup", (e) => this.keyup(e));
    window.addEventListener("blur", () => {
      // Losing focus must never leave the dead-man stuck on.
      this.keys.clear();
      this.deadman.key = false;
      this.deadman.pointer = false;
    });
    setInterval(() => this.tick(), 1000 / RATE_HZ);
  }

  get engaged() {
    return this.deadman.key || this.deadman.pointer || this.deadman.pad;
  }

  typing(e) {
    const t = e.target;
    return t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA");
  }

  keydown(e) {
    if (this.typing(e) || e.ctrlKey || e.metaKey || e.altKey) return;
    const k = e.key.toLowerCase();
    if (k === " ") {
      this.deadman.key = true;
      e.preventDefault();
    } else if ("wasdrf".includes(k) && k.length === 1) {
      this.keys.add(k);
    } else if (k === "g" && !e.repeat) {
      this.gripper = this.gripper === "close" ? "open" : "close";
    } else if (k === "c") {
      this.centre();
    } else if (k === "t" && !e.repeat) {
      this.setTarget(this.target === "arm" ? "vehicle" : "arm");
    } else {
      return;
    }
    this.onChange(this);
  }

  keyup(e) {
    const k = e.key.toLowerCase();
    if (k === " ") {
      this.deadman.key = false;
      // Releasing the dead-man must not also press whatever button has the focus.
      if (!this.typing(e)) e.preventDefault();
    }
    this.keys.delete(k);
    this.onChange(this);
  }

  setMaster(x, y, z) {
    this.master = [clamp(x, -HALF[0], HALF[0]), clamp(y, -HALF[1], HALF[1]), clamp(z, -HALF[2], HALF[2])];
    this.onChange(this);
  }

  centre() {
    this.setMaster(0, 0, 0);
  }

  setTarget(target) {
    this.target = target;
    this.onChange(this);
  }

  setGripper(g) {
    this.gripper = g;
    this.onChange(this);
  }

  setPointerDeadman(on) {
    this.deadman.pointer = on;
    this.onChange(this);
  }

  pollGamepad() {
    let pads = [];
    try {
      pads = navigator.getGamepads ? [...navigator.getGamepads()].filter(Boolean) : [];
    } catch {
      // Gamepads are refused outside a secure context (plain http from another host): keyboard and
      // on-screen controls still work.
    }
    const pad = pads[0];
    if (!pad) {
      if (this.gamepadName) {
        this.gamepadName = null;
        this.deadman.pad = false;
      }
      return;
    }
    this.gamepadName = pad.id;
    const b = (i) => !!(pad.buttons[i] && (pad.buttons[i].pressed || pad.buttons[i].value > 0.5));
    const pressed = (i) => b(i) && !this.gamepadButtons[i];
    this.deadman.pad = b(5) || b(7);
    const dz = (v) => (Math.abs(v) < 0.08 ? 0 : v);
    const [lx, ly, , ry] = [dz(pad.axes[0] || 0), dz(pad.axes[1] || 0), 0, dz(pad.axes[3] || 0)];
    // The sticks are a position input, like the master device's handle: deflection = offset from centre.
    if (lx || ly || ry) this.setMaster(-ly * HALF[0], lx * HALF[1], ry * HALF[2]);
    if (pressed(0)) this.setGripper("close");
    if (pressed(1)) this.setGripper("open");
    if (pressed(3)) this.centre();
    if (pressed(2)) this.setTarget(this.target === "arm" ? "vehicle" : "arm");
    this.gamepadButtons = pad.buttons.map((_, i) => b(i));
  }

  tick() {
    const now = performance.now();
    const dt = Math.min(0.1, (now - this.lastTick) / 1000);
    this.lastTick = now;
    this.pollGamepad();
    if (this.keys.size) {
      const d = KEY_SPEED * dt;
      const [x, y, z] = this.master;
      this.setMaster(
        x + (this.keys.has("w") ? d : 0) - (this.keys.has("s") ? d : 0),
        y + (this.keys.has("d") ? d : 0) - (this.keys.has("a") ? d : 0),
        z + (this.keys.has("f") ? d : 0) - (this.keys.has("r") ? d : 0),
      );
    }
    const engaged = this.engaged && this.canFly();
    if (this.vehicle && (engaged || this.wasEngaged)) {
      const ok = this.send({
        type: "teleop",
        vehicle: this.vehicle,
        master: this.master,
        master_orientation: [1, 0, 0, 0],
        target: this.target,
        deadman: engaged,
        gripper: this.gripper,
      });
      if (ok) this.sent++;
    }
    if (engaged !== this.wasEngaged) {
      this.wasEngaged = engaged;
      this.onChange(this);
    }
  }
}
