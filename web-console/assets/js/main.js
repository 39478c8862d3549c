// The console page: wires the panels together and starts them. Every panel is its own module (see
// ARCHITECTURE.md); state lives in state.js and views are redrawn from it. Every API failure reaches
// the operator in words (api.js notifies; messages.js lists them).

import { initAct, onScene, onValvePicked, setTarget } from "./act.js";
import { renderAlerts } from "./alerts.js";
import { loadCommands } from "./commands.js";
import { initControl, renderLease } from "./control.js";
import { initDemos, loadDemos } from "./demos.js";
import { initExperiment, loadExperiment } from "./experiment.js";
import { initFly } from "./fly.js";
import { initLink, loadLink, renderStatusAge } from "./link.js";
import { initMessages } from "./messages.js";
import { initOcc } from "./occ.js";
import { initRecording, renderRecording } from "./recording.js";
import { initReplay } from "./replay.js";
import { initSkills, loadSkills, showSkills } from "./skills.js";
import { connectLive } from "./socket.js";
import { api, state } from "./state.js";
import { renderStatus } from "./status.js";
import { initTabs } from "./tabs.js";
import { initToken } from "./token.js";
import { afterEachAction } from "./ui.js";
import { renderVideo } from "./video.js";
import { initVehicles, onSelect, refreshVehicles, selectVehicle } from "./vehicles.js";
import { initView } from "./view.js";

// Messages first, so that whatever goes wrong while the rest starts is shown.
initMessages();
initTabs();
const view = initView({ onValvePicked, onVehiclePicked: (id) => selectVehicle(id) });
const live = connectLive();
initToken((token) => live.reconnect(token));
initVehicles();

/** Everything drawn from the selected vehicle's latest status, at 10 Hz and on selection. */
function redraw() {
  renderStatus();
  renderAlerts();
  renderLease();
  renderVideo();
  renderStatusAge();
}
setInterval(redraw, 100);

initLink();
initOcc();
const teleop = initFly(live);
initControl();
onSelect((id) => {
  teleop.vehicle = id;
  redraw();
});
initDemos();
initRecording();
initSkills();
initAct();
initExperiment();
initReplay();
// action() re-enables its button when done; the recording buttons follow the recording instead.
afterEachAction(renderRecording);

async function start() {
  const results = await Promise.allSettled([
    api.get("/scene").then((s) => {
      onScene(s);
      if (!state.target) setTarget(s.valve);
    }),
    loadLink(),
    loadDemos(),
    loadSkills(),
    refreshVehicles(),
    loadCommands(),
    loadExperiment(),
  ]);
  // Failures were shown by the API layer; the page stays usable for what did load.
  if (results.every((r) => r.status === "fulfilled")) document.body.dataset.ready = "true";
  else document.body.dataset.ready = "partial";
}
renderRecording();
start();

// For the end-to-end test and for operators' own scripts: where a valve (the default one without
// an id) is on screen right now.
window.occConsole = {
  valveOnScreen: (id) => {
    if (!state.scene) return null;
    const valve = id ? (state.scene.valves || []).find((v) => v.id === id) : state.scene.valve;
    return valve ? view.screenOf(valve.position) : null;
  },
  state,
  view,
  showSkills,
};
