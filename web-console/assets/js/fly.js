// The Fly tab's teleoperation controls: connects teleop.js (keyboard, gamepad, master) to the
// on-screen dead-man, pad, z slider and gripper buttons, and shows what it is doing.

import { fmt } from "./geom.js";
import { holdsLease } from "./control.js";
import { leaseFor } from "./state.js";
import { Teleop, WORKSPACE } from "./teleop.js";
import { $, $$ } from "./ui.js";

let teleop = null;

/** Starts teleoperation; its messages go out on `live` with our lease. Returns the `Teleop`. */
export function initFly(live) {
  teleop = new Teleop({
    send: (msg) => live.send({ ...msg, ...leaseFor(msg.vehicle) }),
    onChange: () => renderFly(),
    canFly: holdsLease,
  });
  for (const r of $$("input[name=teleop-target]")) r.onchange = () => teleop.setTarget(r.value);

  const dm = $("#deadman");
  dm.addEventListener("pointerdown", (e) => {
    dm.setPointerCapture(e.pointerId);
    teleop.setPointerDeadman(true);
  });
  for (const ev of ["pointerup", "pointercancel", "lostpointercapture"]) dm.addEventListener(ev, () => teleop.setPointerDeadman(false));

  const pad = $("#master-pad");
  const padMove = (e) => {
    const r = pad.getBoundingClientRect();
    const fx = (e.clientX - r.left) / r.width - 0.5; // right = +y (starboard)
    const fy = 0.5 - (e.clientY - r.top) / r.height; // up = +x (forward)
    teleop.setMaster(fy * WORKSPACE[0], fx * WORKSPACE[1], teleop.master[2]);
  };
  pad.addEventListener("pointerdown", (e) => {
    pad.setPointerCapture(e.pointerId);
    padMove(e);
  });
  pad.addEventListener("pointermove", (e) => {
    if (e.buttons) padMove(e);
  });
  $("#master-z").oninput = (e) => teleop.setMaster(teleop.master[0], teleop.master[1], Number(e.target.value));
  $("#master-centre").onclick = () => teleop.centre();
  $("#gripper-open").onclick = () => teleop.setGripper("open");
  $("#gripper-close").onclick = () => teleop.setGripper("close");
  renderFly();
  return teleop;
}

function renderFly() {
  const dm = $("#deadman");
  const on = teleop.engaged;
  const flying = on && teleop.canFly();
  dm.className = `deadman ${flying ? "on" : "off"}`;
  dm.textContent = flying
    ? `DEAD-MAN HELD · flying the ${teleop.target}`
    : on
      ? "DEAD-MAN HELD but you do not hold the control lease: take control first"
      : "DEAD-MAN RELEASED · vehicle holds (hold Space, this button, or RB)";
  const [x, y, z] = teleop.master;
  $("#master-dot").style.left = `${50 + (y / WORKSPACE[1]) * 100}%`;
  $("#master-dot").style.top = `${50 - (x / WORKSPACE[0]) * 100}%`;
  $("#master-z").value = z;
  $("#master-readout").innerHTML = `master x ${fmt(x * 100, 1)} cm<br>master y ${fmt(y * 100, 1)} cm<br>master z ${fmt(z * 100, 1)} cm<br>gripper ${teleop.gripper ?? "unchanged"}<br>target ${teleop.target}`;
  $(`input[name=teleop-target][value=${teleop.target}]`).checked = true;
  $("#gamepad-state").textContent = teleop.gamepadName ? `gamepad: ${teleop.gamepadName.slice(0, 28)}` : "no gamepad";
  $("#teleop-sent").textContent = `${teleop.sent} teleop messages sent`;
}
