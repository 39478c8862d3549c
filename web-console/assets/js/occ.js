// Which OCC this console talks to, in the top bar: hidden for a single OCC; for one of a standby
// pair (docs/deployment.md, "A standby OCC") its id and role, and on a standby which OCC commands
// and when this one last heard it. A change of role (the WebSocket's `occ` message) is said in
// words by the server (an alert), and the pill follows it at once: a standby refuses every
// commanding request, so the operator must know where to go.

import { api } from "./state.js";
import { $ } from "./ui.js";

// A pair's roles can change any second; a single OCC only becomes one of a pair by a restart, so
// it is asked again rarely.
const PAIR_POLL_MS = 2000;
const SINGLE_POLL_MS = 30000;

let timer = null;

function render(occ) {
  const pill = $("#occ-pill");
  if (!occ || !occ.pair) {
    pill.hidden = true;
    return;
  }
  pill.hidden = false;
  const term = occ.fence ? ` · term ${occ.fence.term}` : "";
  const heard = occ.peer_last_heard_ago_s == null ? "never heard" : `heard ${occ.peer_last_heard_ago_s.toFixed(1)} s ago`;
  if (occ.role === "active") {
    pill.textContent = `OCC ${occ.occ} · active${term}`;
    pill.className = "pill ok";
    pill.title = `This OCC commands the vehicles. Standby peer: ${occ.peer ? `${occ.peer.occ}, ${heard}` : "none heard"}.`;
  } else {
    const active = occ.active || "unknown";
    pill.textContent = `OCC ${occ.occ} · STANDBY · commands go through ${active}`;
    pill.className = "pill warn";
    pill.title = `This OCC watches and refuses commands; it takes over after ${occ.takeover_after_s} s without the active OCC (${heard}).`;
  }
  pill.dataset.role = occ.role;
}

async function poll() {
  let paired = true;
  try {
    const occ = await api.get("/occ", { quiet: true });
    paired = Boolean(occ && occ.pair);
    render(occ);
  } catch {
    // The server is away: the live pill says so; keep the last role shown.
  }
  clearTimeout(timer);
  timer = setTimeout(poll, paired ? PAIR_POLL_MS : SINGLE_POLL_MS);
}

/** The WebSocket's `{"type": "occ", "role", "message"}`: the role changed now. */
export function onOccMessage() {
  poll();
}

export function initOcc() {
  poll();
}
