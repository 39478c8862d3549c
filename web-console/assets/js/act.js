// The Act tab: the skill and the target pose (typed, the valve, or a click on the valve in the 3D
// view), previewing the generalised path, executing on the selected vehicle, supervising the
// running skill (nudge its target, pause, resume), aborting.

import { notify } from "./api.js";
import { onCommand, pollCommand } from "./commands.js";
import { baseInWorld, compose, fmt, fmtVec, inverse, qnormalize } from "./geom.js";
import { api, leaseFor, needToken, state } from "./state.js";
import { currentStatus } from "./status.js";
import { showView } from "./tabs.js";
import { $, action } from "./ui.js";
import { view } from "./view.js";

export function initAct() {
  $("#target-valve").onclick = () => {
    if (!state.scene) return notify("error", "the site (GET /scene) is not loaded yet");
    const valve = siteValves(state.scene).find((v) => v.id === $("#target-valve-id").value);
    onValvePicked(valve || { id: "valve-1", ...state.scene.valve });
  };

  action($("#act-preview"), async () => {
    const skill = $("#act-skill").value;
    if (!skill) throw new Error("learn a skill first (Learn tab)");
    if (!state.selected) throw new Error("select a vehicle: the preview is planned from where it is");
    const target = readTarget();
    // The ground plans it as the vehicle will run it: from here or from a standoff, the path the
    // skill generalises to, and how close that path comes to the site's panels.
    const plan = await api.post(`/vehicles/${encodeURIComponent(state.selected)}/plan`, { skill, target });
    view.setPlan(plan);
    showView("view3d");
    const path = plan.path;
    const from = plan.station
      ? `from a standoff ${fmt(Math.hypot(...plan.station.position.map((c, i) => c - (currentStatus()?.pose.position[i] ?? c))), 2)} m away (the vehicle flies there first, drawn as a box)`
      : "from where the vehicle is";
    // Bent: the skill's own path would have broken the clearance (`avoided`); the drawn path is
    // the bent one the execute will fly. Unbendable: why bending did not help either.
    const clear = plan.conflict
      ? `; CONFLICT: ${plan.conflict.message}${plan.unbendable ? `; ${plan.unbendable}` : ""}`
      : `; the path keeps ${fmt(Math.max(0, 1000 * plan.clearance_m), 0)} mm off the panels${plan.avoided ? ` bent off them (unbent, ${plan.avoided.message})` : ""}`;
    notify(plan.conflict ? "error" : "info", `preview: ${path.t.length} samples over ${fmt(path.t[path.t.length - 1] - path.t[0], 1)} s, drawn in orange, ${from}${clear}`);
  });

  action($("#act-execute"), async () => {
    if (!needToken() || !state.selected) return;
    const skill = $("#act-skill").value;
    if (!skill) throw new Error("learn a skill first (Learn tab)");
    const target = readTarget();
    view.clearFlown();
    const res = await api.post(`/vehicles/${state.selected}/execute`, { skill, target, ...leaseFor(state.selected) });
    state.command = res.command_id;
    onCommand({ command_id: res.command_id, vehicle: state.selected, skill, state: "sent", progress: 0, sent_at_s: null });
    notify("info", `command ${res.command_id} sent to ${state.selected}: one short message across the link`);
    pollCommand(res.command_id);
  });

  // Supervised autonomy: the running skill's target nudged, or the skill paused and resumed.
  action($("#act-pause"), () => supervise("pause"));
  action($("#act-resume"), () => supervise("resume"));
  for (const b of document.querySelectorAll("#supervise-row .nudge")) {
    action(b, () => {
      const step = Number($("#nudge-step").value) / 100;
      if (!(step > 0 && step <= 0.1)) throw new Error("the nudge step must be in (0, 10] cm");
      const offset = [0, 0, 0];
      offset[Number(b.dataset.axis)] = Number(b.dataset.sign) * step;
      return supervise("nudge", offset);
    });
  }

  action($("#act-abort"), async () => {
    if (!needToken() || !state.selected) return;
    const res = await api.post(`/vehicles/${state.selected}/abort`);
    notify("warning", `abort sent to ${state.selected}${res && res.command_id ? ` (command ${res.command_id})` : ""}`);
  });
}

/**
 * Sends a nudge (with `offset`, world frame, m), pause or resume for the skill this page started;
 * a nudge also moves the target in the form and redraws the path to it from where the arm is.
 * The vehicle's verdict comes back as that command's result (Messages).
 */
async function supervise(what, offset) {
  if (!needToken() || !state.selected) return;
  const running = state.command && state.commands.get(state.command);
  if (!running || running.state !== "running") throw new Error(`no skill of this console is running to ${what}`);
  const body = { command_id: running.command_id, ...leaseFor(state.selected), ...(offset ? { offset } : {}) };
  const res = await api.post(`/vehicles/${state.selected}/${what}`, body);
  pollVerdict(res.command_id, what);
  if (!offset) return;
  const target = readTarget();
  setTarget({ position: target.position.map((v, i) => v + offset[i]), orientation: target.orientation });
  notify("info", `nudge ${fmtVec(offset.map((v) => v * 100))} cm sent: the skill's goal moves without a restart`);
  const base = baseInWorld(currentStatus());
  if (base) {
    const traj = await api.post(`/skills/${encodeURIComponent(running.skill)}/generalize`, { goal: compose(inverse(base), state.target), start: currentStatus().ee_base });
    view.setPreview(traj);
  }
}

/** Says what the vehicle answered to a supervision command, when it arrives (a round trip later). */
async function pollVerdict(id, what) {
  for (let i = 0; i < 120; i++) {
    await new Promise((r) => setTimeout(r, 500));
    const c = await api.get(`/commands/${encodeURIComponent(id)}`, { quiet: true }).catch(() => null);
    if (c && c.state === "succeeded") return notify("ok", `${what}: done by the vehicle`);
    if (c && (c.state === "failed" || c.state === "aborted")) return notify("error", `${what} refused by the vehicle: ${c.reason ?? c.state}`);
  }
}

/** Makes `pose` the target: in the form and in the 3D view. */
export function setTarget(pose) {
  state.target = pose;
  const [x, y, z] = pose.position;
  const [w, qx, qy, qz] = pose.orientation;
  Object.entries({ tx: x, ty: y, tz: z, tqw: w, tqx: qx, tqy: qy, tqz: qz }).forEach(([k, v]) => {
    $(`#${k}`).value = Number(v).toFixed(4);
  });
  view.setTarget(pose);
}

/** A valve picked (a click in the 3D view, or the list): its grasp pose becomes the target. */
export function onValvePicked(valve) {
  setTarget({ position: valve.position, orientation: valve.orientation });
  const select = $("#target-valve-id");
  if (valve.id && [...select.options].some((o) => o.value === valve.id)) select.value = valve.id;
  notify("info", `target set to ${valve.id || "the valve"} at ${fmtVec(valve.position)}${valve.panel ? ` on ${valve.panel}` : ""}`);
}

/** The site's valves: `valves`, or the one `valve` of a first-format site. */
function siteValves(scene) {
  return scene.valves || [{ id: "valve-1", ...scene.valve }];
}

/** The site arrived or changed (a valve moved): the list of valves follows it. */
export function onScene(scene) {
  state.scene = scene;
  view.setScene(scene);
  const select = $("#target-valve-id");
  const keep = select.value;
  select.replaceChildren(
    ...siteValves(scene).map((v) => {
      const o = document.createElement("option");
      o.value = v.id;
      o.textContent = v.panel ? `${v.id} (${v.panel})` : v.id;
      return o;
    }),
  );
  if ([...select.options].some((o) => o.value === keep)) select.value = keep;
}

/** The typed target, checked: finite numbers and a non-zero quaternion (normalised here). */
function readTarget() {
  const vals = ["tx", "ty", "tz", "tqw", "tqx", "tqy", "tqz"].map((k) => Number($(`#${k}`).value));
  const raw = ["tx", "ty", "tz", "tqw", "tqx", "tqy", "tqz"].map((k) => $(`#${k}`).value);
  if (raw.some((r) => r.trim() === "") || vals.some((v) => !Number.isFinite(v))) throw new Error("the target pose needs seven numbers: position x y z and orientation w x y z");
  let q;
  try {
    q = qnormalize(vals.slice(3));
  } catch {
    throw new Error("the target orientation is a zero quaternion");
  }
  const pose = { position: vals.slice(0, 3), orientation: q };
  view.setTarget(pose);
  return pose;
}
