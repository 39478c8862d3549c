// Skill commands as they come back over the delayed link: the command box in Act (state, progress,
// final error, reason) and the Recent commands table. Pushed on the socket, polled as a fallback.

import { notify } from "./api.js";
import { deg, fmt } from "./geom.js";
import { api, state } from "./state.js";
import { $ } from "./ui.js";

const FINAL = new Set(["succeeded", "failed", "aborted"]);

/** The last eight commands the server knows of (shown before any is sent from this page). */
export function loadCommands() {
  return api.get("/commands", { quiet: true }).then((list) => {
    if (Array.isArray(list)) list.slice(0, 8).reverse().forEach((c) => state.commands.set(c.command_id, c));
    renderCommands();
  }).catch(() => {});
}

/** Pushed command updates arrive on the socket; polling covers a socket that is down or late. */
export async function pollCommand(id) {
  while (state.command === id) {
    await new Promise((r) => setTimeout(r, 1000));
    const c = state.commands.get(id);
    if (c && FINAL.has(c.state)) return;
    try {
      onCommand(await api.get(`/commands/${encodeURIComponent(id)}`, { quiet: true }));
    } catch (e) {
      notify("warning", `cannot read the command's state: ${e.message}`);
    }
  }
}

export function onCommand(c) {
  if (!c || !c.command_id) return;
  const prev = state.commands.get(c.command_id);
  // Every update is the whole record: an upload that is over leaves no `upload` behind.
  state.commands.set(c.command_id, { ...prev, ...c, upload: c.upload });
  if (c.command_id === state.command) {
    const merged = state.commands.get(c.command_id);
    $("#command-id").textContent = merged.command_id;
    const stateEl = $("#command-state");
    stateEl.textContent = merged.paused && merged.state === "running" ? "running (paused)" : merged.state;
    stateEl.className = `state ${merged.state}`;
    $("#command-bar").style.width = `${(100 * Math.max(0, Math.min(1, merged.progress ?? 0))).toFixed(1)}%`;
    const fe = merged.final_error;
    const up = merged.upload;
    $("#command-detail").textContent = [
      up ? uploadText(up) : null,
      `progress ${fmt(100 * (merged.progress ?? 0), 0)}%`,
      fe ? `final error ${fmt(fe.position_m * 1000, 1)} mm, ${fmt(deg(fe.orientation_rad), 2)}°` : null,
      merged.reason ? `reason: ${merged.reason}` : null,
      Number.isFinite(merged.updated_at_s) && Number.isFinite(merged.sent_at_s) ? `${fmt(merged.updated_at_s - merged.sent_at_s, 1)} s since sent` : null,
    ].filter(Boolean).join(" · ");
    if (prev && prev.state !== merged.state && FINAL.has(merged.state)) {
      notify(merged.state === "succeeded" ? "ok" : "error", `command ${merged.command_id} ${merged.state}${merged.reason ? `: ${merged.reason}` : ""}`);
    }
  }
  renderCommands();
}

/** A skill upload on its way, in words: what the vehicle holds and the time left. */
export function uploadText(up) {
  const bytes = (n) => Number(n).toLocaleString("en-US");
  return `uploading the skill: ${bytes(up.held_bytes)} of ${bytes(up.bytes)} B on board `
    + `(${up.held_chunks} of ${up.chunks} chunks), about ${fmt(up.eta_s, 1)} s left`;
}

function renderCommands() {
  const rows = [...state.commands.values()].slice(-8).reverse().map((c) => `<tr><td class="mono">${c.command_id}</td><td>${c.vehicle ?? ""}</td><td>${c.skill ?? ""}</td><td class="state ${c.state}">${c.state}</td><td class="num">${fmt(100 * (c.progress ?? 0), 0)}%</td></tr>`);
  $("#command-table").innerHTML = `<tr><th>command</th><th>vehicle</th><th>skill</th><th>state</th><th class="num">progress</th></tr>${rows.join("")}`;
}
