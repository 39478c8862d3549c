// The 3D view's frame budget (run by tests/tests/console.rs with `node --test`): simulated animation
// frames at 60 Hz where a rendered frame delays the next one by its cost, as a blocking WebGL
// read-back does.
import assert from "node:assert/strict";
import { test } from "node:test";
import { FrameBudget, SCALES } from "../assets/js/framebudget.js";

const PERIOD = 1000 / 60;

/** Runs `seconds` of animation frames; `costAt(scale)` is what one rendered frame blocks (ms). */
function run(budget, seconds, costAt, start = 0) {
  let t = start;
  let busy = 0;
  let frames = 0;
  let longestGap = 0;
  let lastRender = null;
  while (t < start + seconds * 1000) {
    if (budget.frame(t)) {
      const c = costAt(budget.scale);
      busy += c;
      frames++;
      if (lastRender !== null) longestGap = Math.max(longestGap, t - lastRender);
      lastRender = t;
      t += PERIOD + c;
    } else {
      t += PERIOD;
    }
  }
  return { end: t, share: busy / (t - start), fps: frames / seconds, longestGap };
}

test("with a GPU (frames cost ~1 ms) every animation frame renders at full resolution", () => {
  const b = new FrameBudget();
  const r = run(b, 5, () => 1);
  assert.equal(b.scale, 1);
  assert.ok(r.fps > 55, `fps ${r.fps}`);
  assert.equal(b.throttled(r.end), false);
});

test("software rendering (150 ms a full frame) gives up resolution and keeps its share", () => {
  const b = new FrameBudget({ share: 0.25, budgetMs: 20 });
  const costAt = (s) => 150 * s * s;
  run(b, 10, costAt);
  // Settled: the cost of one frame is under the budget, or the scale is the smallest there is.
  assert.ok(costAt(b.scale) <= 20 || b.scale === SCALES[SCALES.length - 1], `scale ${b.scale}`);
  const settled = run(b, 10, costAt, 10_000);
  assert.ok(settled.share <= 0.25 + 0.02, `render share ${settled.share}`);
  assert.ok(settled.fps >= 5, `fps ${settled.fps}`);
  assert.ok(b.throttled(settled.end));
});

test("the resolution comes back when frames get cheap again", () => {
  const b = new FrameBudget();
  const r = run(b, 10, (s) => 150 * s * s);
  assert.ok(b.scale < 1);
  run(b, 10, () => 1, r.end);
  assert.equal(b.scale, 1);
});

test("a frame rate limited only by the share: 40 ms frames render at most every 160 ms", () => {
  // budgetMs above the cost: the resolution stays, only the rate yields.
  const b = new FrameBudget({ share: 0.25, budgetMs: 100 });
  const r = run(b, 10, () => 40);
  assert.equal(b.scale, 1);
  assert.ok(r.share <= 0.26, `render share ${r.share}`);
  assert.ok(r.fps > 5 && r.fps <= 6.3, `fps ${r.fps}`);
});
