// The console's state: one object every panel reads and writes (views are redrawn from it), the API
// client for the current operator token, and the small session checks panels make before a request.

import { Api, loadToken, notify, saveToken } from "./api.js";

export const state = {
  token: loadToken(),
  watchOnly: true,
  serverOffset: 0, // server clock - client clock, seconds (from the hello message)
  vehicles: new Map(), // id -> {id, alive, controller, status, receivedAt (client s), received_s}
  selected: null,
  scene: null,
  link: null, // {uplink, downlink, profile}
  linkStats: null,
  demos: [],
  checkedDemos: new Set(),
  demoCache: new Map(), // id -> trajectory
  outliers: new Map(), // demonstration id -> {index, distance, reason}: flagged by the last learn
  leftOut: new Set(), // demonstration ids ticked but left out of learning (the request's exclude)
  skills: [],
  lease: null, // {vehicle, lease, operator}
  recording: null, // {vehicle, started}
  target: null,
  command: null,
  commands: new Map(),
  alerts: [], // {vehicle, level, message, at}
  video: null,
  replay: null, // {id, vehicle, t, status, statusT, frameT}: a recording shown instead of live (replay.js)
};

/** The API client for the current token (a live binding: importers always see the current one). */
export let api = new Api(state.token);

/** Takes another operator token: remembered in this browser, used by every later request. */
export function setToken(token) {
  state.token = token;
  saveToken(token);
  api = new Api(token);
}

/** Our lease on the selected vehicle, to name in requests (the server then says if it was taken over). */
export function leaseFor(vehicleId) {
  return state.lease && state.lease.vehicle === vehicleId ? { lease: state.lease.lease } : {};
}

export function needToken() {
  if (!state.token) {
    notify("warning", "enter the operator token (top right) first: without it the console only watches");
    return false;
  }
  return true;
}

/** A demonstration's trajectory, fetched once and kept in `state.demoCache` (Teach and Learn use it). */
export async function demoTrajectory(id) {
  if (!state.demoCache.has(id)) {
    const d = await api.get(`/demonstrations/${encodeURIComponent(id)}`);
    state.demoCache.set(id, d.trajectory);
  }
  return state.demoCache.get(id);
}
