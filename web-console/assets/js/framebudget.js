// How much of the page's main thread the 3D view may take. Teleoperation input (teleop.js, 25 Hz),
// the live status and the HUD share that thread with WebGL. With a GPU a frame costs a millisecond
// or two and the view renders at the display's rate. With software WebGL (no GPU: a headless
// browser, a virtual machine, a locked-down laptop) each frame is drawn by the CPU and read back for
// compositing; measured 2026-12-16 on a 2-core machine with Chromium 156, a 896 x 697 frame blocked
// the main thread for ~150 ms, and rendering every animation frame starved the teleop timer to
// ~4 Hz. The dead-man must stay on the main thread (a page that freezes must stop sending, so the
// vehicle holds), so the view yields instead: after a frame that cost c ms it waits until the idle
// time is c * (1 - share) / share, and while one frame costs more than the budget it lowers its
// resolution, step by step, back up when the cost allows.
//
// Pure logic with time as an argument; scene3d.js calls `frame(now)` at every animation frame.

/** Resolution scales tried, largest first (multiplied into the device pixel ratio). */
export const SCALES = [1, 0.75, 0.5, 0.35, 0.25];

export class FrameBudget {
  /**
   * share: the largest fraction of main-thread time rendering may take; budgetMs: the most one
   * frame may block the thread before the resolution goes down (a 25 Hz timer loses no tick to a
   * frame shorter than its 40 ms period).
   */
  constructor({ share = 0.25, budgetMs = 20, scales = SCALES } = {}) {
    this.share = share;
    this.budgetMs = budgetMs;
    this.scales = scales;
    this.level = 0;
    /** Smoothed cost of one rendered frame at the current scale (ms), null before the first. */
    this.cost = null;
    /** Smoothed interval between animation frames that did not render (ms): the display's period. */
    this.interval = 1000 / 60;
    this.samples = 0;
    this.lastFrame = null;
    this.renderedLast = false;
    this.notBefore = -Infinity;
    this.rendered = [];
  }

  get scale() {
    return this.scales[this.level];
  }

  /** Frames rendered in the last second before `now`. */
  fps(now) {
    this.rendered = this.rendered.filter((t) => now - t < 1000);
    return this.rendered.length;
  }

  /** True when the view is held below the display's rate or below full resolution. */
  throttled(now) {
    return this.level > 0 || this.fps(now) < 0.8 * (1000 / this.interval);
  }

  /** Called at each animation frame (`now` in ms); true when this frame should render. */
  frame(now) {
    if (this.lastFrame !== null) {
      const gap = now - this.lastFrame;
      if (this.renderedLast) this.measured(this.lastFrame, Math.max(0, gap - this.interval));
      else this.interval = clamp(0.8 * this.interval + 0.2 * gap, 4, 50);
    }
    this.lastFrame = now;
    this.renderedLast = now >= this.notBefore;
    if (this.renderedLast) {
      this.rendered.push(now);
      if (this.rendered.length > 240) this.rendered.splice(0, 120);
    }
    return this.renderedLast;
  }

  /** The frame rendered at `start` blocked the thread for `cost` ms. */
  measured(start, cost) {
    this.cost = this.cost === null ? cost : 0.6 * this.cost + 0.4 * cost;
    this.samples++;
    // Rendering at `start` for `cost`, then idle for cost * (1 - share) / share.
    this.notBefore = start + this.cost / this.share;
    // Three frames at a scale before judging it; cost goes with the pixel count, the scale squared.
    if (this.samples < 3) return;
    const ratio = (from, to) => (this.scales[to] / this.scales[from]) ** 2;
    if (this.cost > this.budgetMs && this.level < this.scales.length - 1) {
      this.setLevel(this.level + 1, ratio(this.level, this.level + 1));
    } else if (this.level > 0 && this.cost * ratio(this.level, this.level - 1) < 0.6 * this.budgetMs) {
      this.setLevel(this.level - 1, ratio(this.level, this.level - 1));
    }
  }

  setLevel(level, costRatio) {
    this.level = level;
    this.cost *= costRatio;
    this.samples = 0;
  }
}

const clamp = (v, lo, hi) => Math.min(hi, Math.max(lo, v));
