// Replay of a telemetry recording (GET /api/v1/recordings...): pick one, play / pause, speed, a time
// slider. While replaying, the 3D view, the status readouts and the video show the recorded vehicle
// at the slider's time, marked REPLAY (banner over the view, the Status tab, the HUD, the video
// caption); "Back to live" returns every panel to live. The live vehicles go on meanwhile: Fly and
// Act still act on them. What is shown is read from the server a window at a time; the page keeps
// only the window it plays.

import { fmt } from "./geom.js";
import { api, state } from "./state.js";
import { $, action } from "./ui.js";
import { view } from "./view.js";

/** Seconds of statuses read at once (the server allows up to 120). */
const WINDOW_S = 30;
const TICK_MS = 100;

/** What plays: the recording, the window of statuses read, where it is, how fast. */
let player = null;

const path = (id, tail = "") => `/recordings/${encodeURIComponent(id)}${tail}`;

export function initReplay() {
  action($("#replay-refresh"), loadRecordings);
  action($("#replay-open"), () => open($("#replay-select").value));
  $("#replay-play").onclick = () => setPlaying(!(player && player.playing));
  $("#replay-speed").onchange = (e) => {
    if (player) player.speed = Number(e.target.value);
  };
  $("#replay-slider").oninput = (e) => seek(Number(e.target.value));
  $("#replay-exit").onclick = leave;
  $("#replay-banner-exit").onclick = leave;
  // The list is read when the tab is opened (tabs.js switches it).
  $("button[data-tab=tab-replay]").addEventListener("click", () => loadRecordings().catch(() => {}));
  setInterval(tick, TICK_MS);
  renderControls();
}

function clock(unixS) {
  return new Date(unixS * 1000).toISOString().replace("T", " ").slice(0, 19);
}

export async function loadRecordings() {
  const list = await api.get("/recordings");
  const sel = $("#replay-select");
  const keep = sel.value;
  sel.innerHTML = list.length
    ? list.map((r) => `<option value="${r.id}" data-vehicle="${r.vehicle}">${r.vehicle} · ${r.start ? clock(r.start_unix_s) : "empty"} UTC · ${fmt(r.duration_s, 0)} s${r.complete ? "" : " · being written"}</option>`).join("")
    : "<option value=''>no recording yet</option>";
  if (list.some((r) => r.id === keep)) sel.value = keep;
  $("#replay-list-info").textContent = `${list.length} recording(s) in the server's data folder`;
  return list;
}

async function open(id) {
  if (!id) return;
  const info = await api.get(path(id));
  if (!info.start) {
    $("#replay-info").textContent = `${id} holds no message yet`;
    return;
  }
  if (player) leave();
  player = { info, window: null, t: 0, playing: false, speed: Number($("#replay-speed").value) || 1, loading: null, frameT: null, infoAt: Date.now() };
  state.replay = { id, vehicle: info.vehicle, t: 0, status: null, frameT: null };
  view.clearFlown();
  view.select(info.vehicle);
  document.body.classList.add("replaying");
  $("#replay-banner").hidden = false;
  $("#replay-slider").max = String(info.duration_s);
  $("#replay-download").href = `/api/v1${path(id, "/mcap")}`;
  $("#replay-download").hidden = false;
  $("#replay-info").textContent = `${info.vehicle}, ${clock(info.start_unix_s)} UTC, ${fmt(info.duration_s, 1)} s, ${info.messages} messages, ${fmt(info.bytes / 1e6, 1)} MB${info.complete ? "" : ", still being written"}`;
  await ensureWindow(0);
  show(0);
}

/** Reads the window of statuses around `t` unless the one held covers it (one read at a time). */
function ensureWindow(t) {
  const p = player;
  const w = p.window;
  const covered = w && t >= w.from && t < w.to - (p.playing ? 5 : 0);
  if (covered || p.loading) return p.loading || Promise.resolve();
  const from = Math.max(0, t - 1);
  p.loading = api
    .get(path(p.info.id, `/statuses?from=${from.toFixed(3)}&to=${(from + WINDOW_S).toFixed(3)}`))
    .then((got) => {
      if (player === p) p.window = { from: got.from, to: got.to, statuses: got.statuses, times: got.statuses.map((s) => s.t), video: got.video };
    })
    .catch(() => {
      if (player === p) setPlaying(false);
    })
    .finally(() => {
      p.loading = null;
    });
  return p.loading;
}

/** The last of `times` (ascending) at or before `t`: its index, or -1. */
function lastAtOrBefore(times, t) {
  let lo = 0;
  let hi = times.length - 1;
  let found = -1;
  while (lo <= hi) {
    const mid = (lo + hi) >> 1;
    if (times[mid] <= t) {
      found = mid;
      lo = mid + 1;
    } else hi = mid - 1;
  }
  return found;
}

/** Shows the recorded vehicle at `t` (seconds from the recording's start). */
function show(t) {
  const p = player;
  p.t = t;
  state.replay.t = t;
  const w = p.window;
  if (w && w.statuses.length) {
    const i = lastAtOrBefore(w.times, t);
    if (i >= 0) {
      state.replay.status = w.statuses[i].status;
      state.replay.statusT = w.statuses[i].t;
      view.updateVehicle(p.info.vehicle, state.replay.status);
    }
    const f = lastAtOrBefore(w.video, t);
    if (f >= 0 && w.video[f] !== p.frameT) showFrame(w.video[f]);
  }
  renderControls();
}

/** Fetches the frame recorded at `frameT` (a time the window listed, so the server has it). */
function showFrame(frameT) {
  const p = player;
  if (p.frameLoading) return;
  p.frameT = frameT;
  p.frameLoading = true;
  api
    .get(path(p.info.id, `/video?at=${frameT}`), { quiet: true })
    .then((f) => {
      if (player !== p) return;
      $("#video").src = `data:image/${f.format};base64,${f.data}`;
      $("#video").hidden = false;
      $("#video-none").hidden = true;
      state.replay.frameT = f.t;
    })
    .catch(() => {})
    .finally(() => {
      p.frameLoading = false;
    });
}

async function seek(t) {
  if (!player) return;
  const p = player;
  p.t = t;
  await ensureWindow(t);
  if (player === p) show(p.t);
}

function setPlaying(on) {
  if (!player) return;
  player.playing = on;
  player.lastTick = performance.now();
  // Played to the end: play again from the start.
  if (on && player.t >= player.info.duration_s) seek(0);
  renderControls();
}

function tick() {
  const p = player;
  if (!p || !p.playing) return;
  const now = performance.now();
  const dt = ((now - p.lastTick) / 1000) * p.speed;
  p.lastTick = now;
  let t = p.t + dt;
  if (t >= p.info.duration_s) {
    t = p.info.duration_s;
    // A recording still being written has grown meanwhile: read how far it goes now.
    if (!p.info.complete && Date.now() - p.infoAt > 2000) {
      p.infoAt = Date.now();
      api.get(path(p.info.id), { quiet: true }).then((info) => {
        if (player === p && info.duration_s > p.info.duration_s) {
          p.info = info;
          $("#replay-slider").max = String(info.duration_s);
        }
      }).catch(() => {});
    } else if (p.info.complete) setPlaying(false);
  }
  ensureWindow(t);
  show(t);
}

/** Back to live: every panel shows the live vehicles again. */
export function leave() {
  if (!player) return;
  const vehicle = player.info.vehicle;
  player = null;
  state.replay = null;
  document.body.classList.remove("replaying");
  $("#replay-banner").hidden = true;
  view.clearFlown();
  if (!state.vehicles.has(vehicle)) view.removeVehicle(vehicle);
  for (const [id, v] of state.vehicles) if (v.status) view.updateVehicle(id, v.status);
  view.select(state.selected);
  $("#replay-info").textContent = "live";
  renderControls();
}

function renderControls() {
  const p = player;
  for (const id of ["replay-play", "replay-speed", "replay-slider", "replay-exit"]) $(`#${id}`).disabled = !p;
  if (!p) {
    $("#replay-time").textContent = "—";
    $("#replay-play").textContent = "Play";
    $("#replay-download").hidden = true;
    return;
  }
  $("#replay-play").textContent = p.playing ? "Pause" : "Play";
  const slider = $("#replay-slider");
  if (document.activeElement !== slider || p.playing) slider.value = String(p.t);
  const at = `${fmt(p.t, 1)} / ${fmt(p.info.duration_s, 1)} s · ${clock(p.info.start_unix_s + p.t)} UTC`;
  $("#replay-time").textContent = at;
  $("#replay-banner-text").textContent = `REPLAY · ${p.info.vehicle} · ${at}${p.playing ? ` · ${p.speed}x` : " · paused"}`;
  $("#video-caption").textContent = state.replay.frameT == null ? "REPLAY: no video frame yet" : `REPLAY video recorded at ${fmt(state.replay.frameT, 1)} s`;
}
