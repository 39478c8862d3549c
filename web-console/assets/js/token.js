// The operator token (top bar): the Token form, and the pill that says whether the server accepted
// it (operator) or the console only watches.

import { notify } from "./api.js";
import { setToken, state } from "./state.js";
import { $ } from "./ui.js";

/** Wires the Token form; `onChange(token)` runs after a new token was taken (to reconnect the socket). */
export function initToken(onChange) {
  $("#token-input").value = state.token;
  $("#token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    setToken($("#token-input").value.trim());
    onChange(state.token);
    notify("info", state.token ? "operator token saved in this browser" : "operator token removed: watching only");
  });
}

/** The socket's hello says whether the token was accepted. */
export function onHello(msg) {
  state.watchOnly = !!msg.watch_only;
  $("#watch-pill").textContent = state.watchOnly ? "watch only" : "operator";
  $("#watch-pill").className = `pill ${state.watchOnly ? "warn" : "ok"}`;
  if (state.token && state.watchOnly) notify("warning", "the server did not accept the operator token: watching only");
}
