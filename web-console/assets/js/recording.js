// Recording a demonstration (Teach tab's first row): start and stop on the selected vehicle, and the
// REC indicator with its running time.

import { notify } from "./api.js";
import { loadDemos } from "./demos.js";
import { fmt } from "./geom.js";
import { api, needToken, state } from "./state.js";
import { $, action } from "./ui.js";

let recordTimer = null;

export function initRecording() {
  action($("#record-start"), async () => {
    if (!needToken() || !state.selected) return;
    const name = $("#record-name").value.trim() || `demo-${new Date().toISOString().slice(11, 19)}`;
    const res = await api.post(`/vehicles/${state.selected}/recording/start`, { name });
    state.recording = { vehicle: state.selected, id: res.recording_id, name, started: Date.now() };
    recordTimer = setInterval(renderRecording, 200);
    renderRecording();
    notify("info", `recording ${name} from ${state.selected}: fly the demonstration, then press Stop`);
  });
  action($("#record-stop"), async () => {
    if (!state.recording) return;
    const res = await api.post(`/vehicles/${state.recording.vehicle}/recording/stop`);
    const ids = res && res.ids ? res.ids : [];
    notify("ok", `recording stopped: demonstration ${ids.join(", ")} stored`);
    state.recording = null;
    clearInterval(recordTimer);
    renderRecording();
    for (const id of ids) state.checkedDemos.add(id);
    await loadDemos();
  });
}

/** The Start/Stop buttons follow whether a recording runs, and the indicator shows it. */
export function renderRecording() {
  const r = state.recording;
  $("#record-start").disabled = !!r;
  $("#record-stop").disabled = !r;
  $("#record-state").innerHTML = r ? `<span style="color:var(--err)">● REC</span> ${r.name} ${fmt((Date.now() - r.started) / 1000, 1)} s` : "";
}
