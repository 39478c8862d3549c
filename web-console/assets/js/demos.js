// The Teach tab's list of demonstrations: load, tick (drawn in the 3D view and learned from), leave
// out of learning (marked as outliers by the last learn), replay, download, delete, select all, upload
// a JSON or MCAP file.

import { notify } from "./api.js";
import { fmt } from "./geom.js";
import { renderLearnSelection } from "./skills.js";
import { api, demoTrajectory, needToken, state } from "./state.js";
import { showView } from "./tabs.js";
import { $, $$, action } from "./ui.js";
import { view } from "./view.js";

export function initDemos() {
  action($("#demo-refresh"), loadDemos);
  action($("#demo-select-all"), async () => {
    const all = state.demos.every((d) => state.checkedDemos.has(d.id));
    state.checkedDemos = all ? new Set() : new Set(state.demos.map((d) => d.id));
    renderDemos();
    await drawCheckedDemos();
  });

  $("#demo-upload").onchange = async (e) => {
    const file = e.target.files[0];
    e.target.value = "";
    if (!file || !needToken()) return;
    notify("info", `uploading ${file.name} (${(file.size / 1024).toFixed(0)} KiB)…`);
    try {
      const isJson = file.name.endsWith(".json") || file.type === "application/json";
      const res = isJson ? await api.post("/demonstrations", JSON.parse(await file.text())) : await api.request("POST", "/demonstrations", await file.arrayBuffer(), { contentType: "application/x-mcap" });
      notify("ok", `uploaded ${file.name}: ${res.ids.length} demonstration(s)`);
      await loadDemos();
    } catch (err) {
      if (err instanceof SyntaxError) notify("error", `${file.name} is not valid JSON: ${err.message}`);
    }
  };
}

export async function loadDemos() {
  const list = await api.get("/demonstrations");
  const first = !state.demosLoaded;
  state.demosLoaded = true;
  state.demos = Array.isArray(list) ? list : [];
  // On first load every demonstration is ticked, so the 3D view and Learn start from the whole set.
  if (first && state.checkedDemos.size === 0) state.demos.forEach((d) => state.checkedDemos.add(d.id));
  const ids = new Set(state.demos.map((d) => d.id));
  for (const id of [...state.checkedDemos]) if (!ids.has(id)) state.checkedDemos.delete(id);
  renderDemos();
  await drawCheckedDemos();
}

async function drawCheckedDemos() {
  const ids = [...state.checkedDemos];
  const demos = [];
  for (const id of ids) demos.push({ id, trajectory: await demoTrajectory(id) });
  view.setDemos(demos);
}

/** A demonstration's marks from the last learn: flagged as an outlier (why, on hover), left out. */
function marks(id) {
  const o = state.outliers.get(id);
  const flag = o ? ` <span class="pill warn outlier-mark" title="${escapeAttr(o.reason)}">outlier ${(o.distance * 1000).toFixed(0)} mm</span>` : "";
  const out = state.leftOut.has(id) ? ` <span class="pill left-out-mark">left out</span>` : "";
  return flag + out;
}

function escapeAttr(text) {
  return String(text).replace(/&/g, "&amp;").replace(/"/g, "&quot;").replace(/</g, "&lt;");
}

export function renderDemos() {
  const rows = state.demos.map((d) => `<tr data-id="${d.id}"${state.outliers.has(d.id) ? ' class="outlier"' : ""}>
      <td><input type="checkbox" class="demo-check" ${state.checkedDemos.has(d.id) ? "checked" : ""}></td>
      <td>${d.name ?? d.id}${marks(d.id)}</td><td class="num">${d.samples ?? "—"}</td><td class="num">${fmt(d.duration_s, 1)} s</td><td>${d.source ?? ""}</td>
      <td><button class="demo-leave-out" title="${state.leftOut.has(d.id) ? "Learn from it again" : "Keep it ticked but leave it out of learning"}">${state.leftOut.has(d.id) ? "include" : "leave out"}</button>
          <button class="demo-replay" title="Replay in the 3D view">▶</button>
          <a href="/api/v1/demonstrations/${encodeURIComponent(d.id)}/export?format=json" download title="Download as JSON">⬇</a>
          <button class="demo-delete danger" title="Delete">✕</button></td></tr>`);
  $("#demo-table").innerHTML = `<tr><th></th><th>name</th><th class="num">samples</th><th class="num">duration</th><th>source</th><th></th></tr>${rows.join("") || "<tr><td colspan='6' class='muted'>no demonstrations yet</td></tr>"}`;
  for (const tr of $$("#demo-table tr[data-id]")) {
    const id = tr.dataset.id;
    tr.querySelector(".demo-check").onchange = async (e) => {
      if (e.target.checked) state.checkedDemos.add(id);
      else state.checkedDemos.delete(id);
      renderLearnSelection();
      await drawCheckedDemos().catch(() => {});
    };
    action(tr.querySelector(".demo-leave-out"), () => {
      if (state.leftOut.has(id)) state.leftOut.delete(id);
      else state.leftOut.add(id);
      renderDemos();
    });
    action(tr.querySelector(".demo-replay"), async () => {
      const traj = await demoTrajectory(id);
      showView("view3d");
      notify("info", `replaying ${id} in the 3D view (${fmt(traj.t[traj.t.length - 1] - traj.t[0], 1)} s)`);
      await view.replay(traj);
    });
    action(tr.querySelector(".demo-delete"), async () => {
      if (!needToken()) return;
      if (!window.confirm(`Delete demonstration ${id}? This cannot be undone.`)) return;
      await api.del(`/demonstrations/${encodeURIComponent(id)}`);
      state.checkedDemos.delete(id);
      state.leftOut.delete(id);
      state.outliers.delete(id);
      state.demoCache.delete(id);
      notify("info", `demonstration ${id} deleted`);
      await loadDemos();
    });
  }
  renderLearnSelection();
}
