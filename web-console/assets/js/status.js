// The selected vehicle's latest status: the Status table, the mode pill, and the instruments over the
// 3D view (attitude indicator, text HUD, thrust bars). Redrawn at 10 Hz by main.js.

import { deg, fmt, fmtVec, rpy } from "./geom.js";
import { drawAttitude, ThrustBars } from "./hud.js";
import { state } from "./state.js";
import { $ } from "./ui.js";

const thrust = new ThrustBars($("#thrust-bars"));

/** The gripper row: opening, and while the jaws hold the bar, their clamping force, the pull of
 * the bar on them and how far they slid along it. */
function gripText(g) {
  const open = `${fmt(100 * g.opening, 0)}% open`;
  if (!g.grasped) return `${open}, not holding a valve`;
  const w = Array.isArray(g.hold_wrench) ? g.hold_wrench : null;
  const pull = w ? `, the bar pulls ${fmt(Math.hypot(w[0], w[1], w[2]), 0)} N (${fmtVec(w.slice(0, 3), 0)} N) and twists ${fmt(Math.hypot(w[3], w[4], w[5]), 0)} N m` : "";
  const slid = Number.isFinite(g.slid_m) ? `, slid ${fmt(1000 * g.slid_m, 1)} mm along it` : "";
  return `${open}, holding ${g.valve || "the valve"}: ${fmt(g.grip_force_n, 0)} N clamp${pull}${slid}`;
}

/** The selected vehicle's latest status (the recorded one while replaying), or null. */
export function currentStatus() {
  if (state.replay) return state.replay.status;
  const v = state.vehicles.get(state.selected);
  return v && v.status ? v.status : null;
}

/** How old the status of vehicle entry `v` is: `{ atOcc, total, down }` in seconds, or null. */
export function statusAge(v) {
  if (!v || !v.receivedAt) return null;
  const now = Date.now() / 1000;
  // Time since the status reached the OCC, on the server's clock, plus the measured downlink delay it
  // spent on its way there.
  const atOcc = Number.isFinite(v.received_s) ? now + state.serverOffset - v.received_s : now - v.receivedAt;
  const down = state.linkStats && state.linkStats.downlink && state.linkStats.downlink.delay_ms ? state.linkStats.downlink.delay_ms.p50 / 1000 : 0;
  return { atOcc: Math.max(0, atOcc), total: Math.max(0, atOcc) + (down || 0), down };
}

export function renderStatus() {
  const s = currentStatus();
  const replay = state.replay;
  // While replaying, the readouts are the recording's: its vehicle, no live age.
  const shown = replay ? replay.vehicle : state.selected;
  const v = replay ? null : state.vehicles.get(state.selected);
  const angles = s ? (s.rpy && s.rpy.length === 3 ? s.rpy : rpy(s.pose.orientation)) : [NaN, NaN, NaN];
  drawAttitude($("#attitude"), angles[0], angles[1], angles[2]);
  const age = statusAge(v);
  const modePill = $("#mode-pill");
  // A ROS 2 vehicle (through rmw_zenoh) tells its pose only: no mode, arm or thrusters to show.
  const mode = s ? (s.kind === "ros2" ? "ROS 2, watch only" : s.mode) : "—";
  modePill.textContent = replay ? `REPLAY: mode ${mode}` : `mode ${mode}`;
  modePill.className = `pill ${s ? (s.mode === "hold" ? "warn" : "ok") : ""}`;
  const depth = s ? (Number.isFinite(s.depth_m) ? s.depth_m : s.pose.position[2]) : NaN;
  const speed = s && s.current ? Math.hypot(...s.current) : NaN;
  $("#hud-text").innerHTML = s
    ? [
        replay ? `<b class="replay-mark">REPLAY</b> <b>${shown}</b> · ${mode}` : `<b>${shown}</b> · ${mode}`,
        `depth   ${fmt(depth, 2)} m`,
        `heading ${fmt((deg(angles[2]) + 360) % 360, 1)}°`,
        `roll ${fmt(deg(angles[0]), 1)}° pitch ${fmt(deg(angles[1]), 1)}°`,
        `gripper ${s.gripper ? `${fmt(100 * s.gripper.opening, 0)}% open${s.gripper.grasped ? " · GRASPED" : ""}` : "—"}`,
        `current ${fmt(speed, 2)} m/s`,
        replay ? `recorded at ${fmt(replay.statusT, 2)} s` : `status age ${age ? fmt(age.total, 2) : "—"} s`,
      ].join("<br>")
    : "no status yet";
  if (s && s.thrust_n) thrust.update(s.thrust_n);

  const rows = s
    ? [
        ["vehicle", replay ? `<b class="replay-mark">REPLAY</b> ${shown}, recording ${replay.id}` : `${shown} (${v.alive ? "alive" : "LOST"})`],
        ["mode", mode],
        ["vehicle time", `${fmt(s.t, 2)} s · seq ${s.seq ?? "—"}`],
        replay
          ? ["recorded at", `${fmt(replay.statusT, 2)} s into the recording`]
          : ["status age", age ? `${fmt(age.total, 2)} s (${fmt(age.down, 2)} s downlink + ${fmt(age.atOcc, 2)} s since it reached the OCC)` : "—"],
        ["position (world)", `${fmtVec(s.pose.position, 2)} m`],
        ["holding station", Array.isArray(s.hold_position) ? `at ${fmtVec(s.hold_position, 2)} m, ${fmt(1000 * Math.hypot(...s.pose.position.map((x, i) => x - s.hold_position[i])), 0)} mm off` : "no (flying)"],
        ["depth", `${fmt(depth, 2)} m`],
        ["roll / pitch / yaw", `${fmt(deg(angles[0]), 1)}° / ${fmt(deg(angles[1]), 1)}° / ${fmt(deg(angles[2]), 1)}°`],
        ["velocity u v w", s.velocity ? `${fmtVec(s.velocity.slice(0, 3), 3)} m/s` : "—"],
        ["ee (world)", s.ee ? `${fmtVec(s.ee.position, 3)} m · q ${fmtVec(s.ee.orientation, 3)}` : "—"],
        ["ee (arm base)", s.ee_base ? `${fmtVec(s.ee_base.position, 3)} m · q ${fmtVec(s.ee_base.orientation, 3)}` : "—"],
        ["joints", s.joints && s.joints.length ? `${fmtVec(s.joints.map(deg), 1)}°` : "—"],
        ["gripper", s.gripper ? gripText(s.gripper) : "—"],
        ["thrust", s.thrust_n && s.thrust_n.length ? `${fmtVec(s.thrust_n, 0)} N` : "—"],
        ["current", s.current ? `${fmtVec(s.current, 3)} m/s` : "—"],
      ]
    : [["vehicle", shown ? `${shown}: no status yet${replay ? " (REPLAY)" : ""}` : "no vehicle seen yet"]];
  $("#status-table").innerHTML = rows.map(([k, val]) => `<tr><td>${k}</td><td>${val}</td></tr>`).join("");
}
