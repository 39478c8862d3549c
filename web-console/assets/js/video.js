// The video stand-in over the 3D view: the selected vehicle's latest camera frame and its caption.

import { fmt } from "./geom.js";
import { state } from "./state.js";
import { $ } from "./ui.js";

/** A pushed frame: shown when it is from the selected vehicle (and no recording is replayed). */
export function onVideo(msg) {
  if (msg.vehicle === state.selected && !state.replay) {
    $("#video").src = `data:image/${msg.format};base64,${msg.data}`;
    $("#video").hidden = false;
    $("#video-none").hidden = true;
    state.video = { at: Date.now() / 1000, width: msg.width, height: msg.height, format: msg.format };
  }
}

/** The caption: size, format and age of the frame shown. */
export function renderVideo() {
  // While replaying, replay.js writes the caption.
  if (state.video && !state.replay) {
    const ago = Date.now() / 1000 - state.video.at;
    $("#video-caption").textContent = `video ${state.video.width}x${state.video.height} ${state.video.format}, ${fmt(ago, 1)} s ago`;
  }
}
