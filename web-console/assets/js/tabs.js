// Tab switching: the side panels (Status … Act) and the two views on the left (3D view, Learning plots).

import { $, $$ } from "./ui.js";

export function initTabs() {
  for (const b of $$(".tabs button")) {
    b.onclick = () => {
      $$(".tabs button").forEach((x) => x.classList.toggle("active", x === b));
      $$(".tab").forEach((t) => t.classList.toggle("active", t.id === b.dataset.tab));
    };
  }
  for (const b of $$(".view-tabs button")) b.onclick = () => showView(b.dataset.view);
}

/** Shows the view `name` ("view3d" or "plots") on the left. */
export function showView(name) {
  $$(".view-tabs button").forEach((x) => x.classList.toggle("active", x.dataset.view === name));
  $$(".view").forEach((v) => v.classList.toggle("active", v.id === name));
  $("#view-hint").hidden = name !== "view3d";
}
