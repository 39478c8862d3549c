// The vehicles: which ones exist and are alive (polled every 2 s and pushed), which one the panels
// show (the top bar's select, the Vehicles table in Status, a click in the 3D view).

import { notify } from "./api.js";
import { renderRecording } from "./recording.js";
import { api, state } from "./state.js";
import { $, $$ } from "./ui.js";
import { view } from "./view.js";

const selectListeners = [];
/** Runs `fn(id)` whenever another vehicle is selected, after the view and the select show it. */
export function onSelect(fn) {
  selectListeners.push(fn);
}

export function initVehicles() {
  $("#vehicle-select").onchange = (e) => selectVehicle(e.target.value);
  setInterval(refreshVehicles, 2000);
}

/** The entry for vehicle `id`, made (and listed) on first sight. */
function vehicle(id) {
  let v = state.vehicles.get(id);
  if (!v) {
    v = { id, alive: true, controller: null, status: null };
    state.vehicles.set(id, v);
    renderVehicleSelect();
  }
  return v;
}

export function selectVehicle(id) {
  state.selected = id;
  if (!state.replay) view.select(id);
  $("#vehicle-select").value = id;
  for (const fn of selectListeners) fn(id);
}

function renderVehicleSelect() {
  const sel = $("#vehicle-select");
  const ids = [...state.vehicles.keys()].sort();
  sel.innerHTML = ids.map((id) => `<option value="${id}">${id}</option>`).join("") || "<option value=''>no vehicle</option>";
  if (state.selected) sel.value = state.selected;
}

/** A pushed status: the latest state of one vehicle. */
export function onStatusMessage(msg) {
  const v = vehicle(msg.vehicle);
  v.status = msg.status;
  v.alive = true;
  v.receivedAt = Date.now() / 1000;
  v.received_s = msg.received_s;
  // A ROS 2 vehicle (watch only) is not chosen for the operator by itself; one of ours is.
  if (!state.selected && msg.status?.kind !== "ros2") selectVehicle(msg.vehicle);
  // While a recording is replayed the view shows it; live is drawn again when the replay ends.
  if (!state.replay) view.updateVehicle(msg.vehicle, msg.status);
}

/**
 * A pushed prediction (the predictive display, docs/console.md): the vehicle's ghost in the view,
 * and for the selected vehicle how far ahead it reaches and how far the last status was from what
 * it predicted for that moment.
 */
export function onPrediction(msg) {
  // A replay shows the recorded vehicle: no live ghost over it.
  if (state.replay) return;
  view.updatePrediction(msg.vehicle, msg);
  if (msg.vehicle !== state.selected) return;
  const ghost = view.ghostState(msg.vehicle);
  const readout = $("#prediction-readout");
  readout.hidden = !ghost || !ghost.visible;
  if (readout.hidden) return;
  const off = ghost.disagreement_m === null ? "–" : (ghost.disagreement_m * 1000).toFixed(0);
  readout.textContent = ghost.flying
    ? `ghost: ${ghost.horizon_s.toFixed(1)} s ahead · last disagreement ${off} mm${ghost.reachable ? "" : " · out of reach"}`
    : `ghost meets the live arm · last disagreement ${off} mm`;
}

/** A pushed liveliness change. */
export function onVehicleMessage(msg) {
  const v = vehicle(msg.vehicle);
  v.alive = !!msg.alive;
  if (!msg.alive) notify("error", `${msg.vehicle}: liveliness lost`);
  renderVehicleTable();
}

export async function refreshVehicles() {
  const list = await api.get("/vehicles", { quiet: true }).catch(() => null);
  if (!Array.isArray(list)) return;
  const seen = new Set();
  for (const item of list) {
    seen.add(item.id);
    const v = vehicle(item.id);
    v.alive = item.alive;
    v.controller = item.controller;
    v.last_seen_s = item.last_seen_s;
    // A recording started earlier (another tab, before a reload) can still be stopped here.
    if (item.recording && !state.recording) {
      state.recording = { vehicle: item.id, name: "recording in progress", started: Date.now() };
      renderRecording();
    } else if (item.recording === false && state.recording && state.recording.vehicle === item.id && Date.now() - state.recording.started > 5000) {
      state.recording = null;
      renderRecording();
    }
    if (item.status && !v.status) {
      v.status = item.status;
      if (!state.replay) view.updateVehicle(item.id, item.status);
    }
  }
  for (const id of [...state.vehicles.keys()]) {
    if (!seen.has(id)) {
      state.vehicles.delete(id);
      view.removeVehicle(id);
    }
  }
  renderVehicleSelect();
  if (!state.selected && list.length) selectVehicle((list.find((v) => v.kind !== "ros2") || list[0]).id);
  renderVehicleTable();
}

function renderVehicleTable() {
  const rows = [...state.vehicles.values()].map((v) => `<tr><td><a href="#" data-vid="${v.id}">${v.id}</a></td><td>${v.alive ? "alive" : "<span style='color:var(--err)'>lost</span>"}</td><td>${v.status ? (v.status.kind === "ros2" ? "ROS 2 (watch only)" : v.status.mode) : "—"}</td><td>${v.controller ?? "nobody"}</td></tr>`);
  $("#vehicle-table").innerHTML = `<tr><th>vehicle</th><th>liveliness</th><th>mode</th><th>controlled by</th></tr>${rows.join("")}`;
  for (const a of $$("#vehicle-table a[data-vid]")) {
    a.onclick = (e) => {
      e.preventDefault();
      selectVehicle(a.dataset.vid);
    };
  }
}
