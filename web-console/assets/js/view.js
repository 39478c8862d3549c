// The 3D view (scene3d.js) as the panels use it, with its layer switches and the follow button.
// Without WebGL the rest of the console still works and the view says why it is empty.

import { notify } from "./api.js";
import { SceneView } from "./scene3d.js";
import { $, $$ } from "./ui.js";

/** The one 3D view (a live binding, set by `initView`). */
export let view = null;

/** Creates the view; `handlers` are `{ onValvePicked(valve), onVehiclePicked(id) }`. */
export function initView(handlers) {
  view = createView(handlers);
  for (const box of $$("#layers input[data-layer]")) box.onchange = () => view.setLayer(box.dataset.layer, box.checked);
  $("#camera-follow").onclick = () => view.followVehicle();
  // Without a GPU the view draws less often and at a lower resolution so that teleoperation keeps
  // its rate (framebudget.js); the operator is told, since a 3 fps view is otherwise a mystery.
  setInterval(showRenderRate, 1000);
  return view;
}

function showRenderRate() {
  const rate = view.renderRate ? view.renderRate() : null;
  const note = $("#view-rate");
  note.hidden = !(rate && rate.throttled) || $("#view-hint").hidden;
  if (rate && rate.throttled) {
    note.textContent = `· 3D ${rate.fps} fps, ${Math.round(rate.scale * 100)}% res.`;
    note.title = "No fast graphics here: the 3D view draws less often and at a lower resolution so that teleoperation keeps its 25 Hz";
  }
}

function createView(handlers) {
  try {
    return new SceneView($("#three-host"), handlers);
  } catch (e) {
    $("#three-host").innerHTML = `<p class="hint" style="padding:300px 20px 0;text-align:center">The 3D view needs WebGL, which this browser refused (${e.message}). Everything else works; use "Use this valve" in Act to target.</p>`;
    notify("warning", "3D view unavailable: WebGL is off in this browser");
    const nothing = () => {};
    return new Proxy({}, { get: (_, name) => (name === "screenOf" || name === "ghostState" ? () => null : nothing) });
  }
}
