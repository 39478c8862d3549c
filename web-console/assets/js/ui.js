// DOM helpers shared by the panels: element lookup, and `action`, which runs a button's async work
// with the button disabled meanwhile.

import { notify } from "./api.js";

export const $ = (sel) => document.querySelector(sel);
export const $$ = (sel) => [...document.querySelectorAll(sel)];

const afterActions = [];
/** Runs `fn` after every action, once its button is enabled again (to redraw buttons that follow state). */
export function afterEachAction(fn) {
  afterActions.push(fn);
}

/** Runs an async action from a button: disables it meanwhile; errors were shown by the API layer. */
export function action(button, fn) {
  button.addEventListener("click", async (e) => {
    e.preventDefault();
    if (button.disabled) return;
    button.disabled = true;
    try {
      await fn();
    } catch (err) {
      if (!(err && err.constructor && err.constructor.name === "ApiError")) notify("error", err.message || String(err));
    } finally {
      button.disabled = false;
      for (const after of afterActions) after();
    }
  });
}
