// The live socket: its pill in the top bar, and where each message the server pushes goes.

import { Live, notify } from "./api.js";
import { onScene } from "./act.js";
import { onAlert } from "./alerts.js";
import { onCommand } from "./commands.js";
import { onLinkMessage } from "./link.js";
import { onOccMessage } from "./occ.js";
import { state } from "./state.js";
import { onHello } from "./token.js";
import { $ } from "./ui.js";
import { onPrediction, onSelect, onStatusMessage, onVehicleMessage, refreshVehicles } from "./vehicles.js";
import { onVideo } from "./video.js";

function onLive(msg) {
  switch (msg.type) {
    case "hello":
      state.serverOffset = msg.server_time_s - Date.now() / 1000;
      onHello(msg);
      refreshVehicles();
      break;
    case "status":
      onStatusMessage(msg);
      break;
    case "video":
      onVideo(msg);
      break;
    case "prediction":
      onPrediction(msg);
      break;
    case "link":
      onLinkMessage(msg);
      break;
    case "command":
      onCommand(msg.command);
      break;
    case "scene":
      onScene(msg.scene);
      break;
    case "vehicle":
      onVehicleMessage(msg);
      break;
    case "alert":
      onAlert(msg);
      break;
    case "occ":
      onOccMessage(msg);
      break;
    case "error":
      notify("error", `server: ${msg.message}`);
      break;
    default:
      break;
  }
}

/**
 * Tells the server which vehicle this console shows: it then sends that vehicle's status and video
 * at full rate and only a status a second of the others (enough for the vehicle list), so that a
 * console on a large fleet is not sent every vehicle's video (docs/api.md, "watch").
 */
function watchSelected(live) {
  if (state.selected) live.send({ type: "watch", vehicles: [state.selected] });
}

/** Opens the socket with the current token; the returned `Live` sends teleop and reconnects. */
export function connectLive() {
  const live = new Live(state.token, onLive, (s) => {
    const pill = $("#ws-state");
    pill.textContent = { open: "live", closed: "disconnected: retrying", connecting: "connecting…" }[s];
    pill.className = `pill ${s === "open" ? "ok" : s === "closed" ? "err" : "warn"}`;
    // A new connection watches everything until told otherwise.
    if (s === "open") watchSelected(live);
  });
  onSelect(() => watchSelected(live));
  live.connect();
  return live;
}
