// The Messages list and the toasts: every notification (API failures in words, successes, warnings)
// lands here, and so do errors in the page itself.

import { notify, onNotify } from "./api.js";
import { $ } from "./ui.js";

export function initMessages() {
  onNotify((level, text) => {
    const li = document.createElement("li");
    li.className = level;
    const time = document.createElement("time");
    time.textContent = new Date().toLocaleTimeString();
    li.append(time, text);
    const list = $("#messages");
    list.prepend(li);
    while (list.children.length > 200) list.lastChild.remove();
    const toast = document.createElement("div");
    toast.className = `toast ${level}`;
    toast.textContent = text;
    $("#toasts").append(toast);
    setTimeout(() => toast.remove(), level === "error" ? 9000 : 4000);
  });
  $("#messages-clear").onclick = () => {
    $("#messages").innerHTML = "";
  };
  window.addEventListener("error", (e) => notify("error", `console bug: ${e.message}`));
  window.addEventListener("unhandledrejection", (e) => {
    // ApiErrors were already shown; anything else is a bug in the page and is shown too.
    if (!(e.reason && e.reason.constructor && e.reason.constructor.name === "ApiError")) {
      notify("error", `console bug: ${e.reason && e.reason.message ? e.reason.message : e.reason}`);
    }
    e.preventDefault();
  });
}
