// Frame maths of the page (run by tests/tests/console.rs with `node --test`): the console turns world
// targets into arm-base goals for previews and draws base-frame trajectories in the world, so these
// must match closed forms.
import assert from "node:assert/strict";
import { test } from "node:test";
import { baseInWorld, compose, interp, inverse, qmul, qrotate, rpy, unwrap } from "../assets/js/geom.js";

const close = (a, b, eps = 1e-12) => a.forEach((v, i) => assert.ok(Math.abs(v - b[i]) < eps, `${a} != ${b}`));
const yawQ = (a) => [Math.cos(a / 2), 0, 0, Math.sin(a / 2)];

test("a quarter turn about z (down) takes north to east", () => {
  close(qrotate(yawQ(Math.PI / 2), [1, 0, 0]), [0, 1, 0]);
});

test("roll, pitch, yaw of a ZYX composition come back", () => {
  const [r, p, y] = [0.3, -0.2, 2.5];
  const q = qmul(qmul(yawQ(y), [Math.cos(p / 2), 0, Math.sin(p / 2), 0]), [Math.cos(r / 2), Math.sin(r / 2), 0, 0]);
  close(rpy(q), [r, p, y], 1e-12);
});

test("compose with the inverse is the identity", () => {
  const a = { position: [1, -2, 95], orientation: qmul(yawQ(0.7), [Math.cos(0.1), Math.sin(0.1), 0, 0]) };
  const id = compose(a, inverse(a));
  close(id.position, [0, 0, 0]);
  close(id.orientation, [1, 0, 0, 0]);
});

test("the arm base comes from ee (world) and ee_base, and maps a base goal back to the world target", () => {
  // Vehicle at (10, 5, 95) heading east; base 1 m ahead and 0.5 m below the body origin.
  const body = { position: [10, 5, 95], orientation: yawQ(Math.PI / 2) };
  const baseTrue = compose(body, { position: [1, 0, 0.5], orientation: [1, 0, 0, 0] });
  const eeBase = { position: [0.8, 0.1, 0.3], orientation: yawQ(0.2) };
  const ee = compose(baseTrue, eeBase);
  const base = baseInWorld({ pose: body, ee, ee_base: eeBase });
  close(base.position, [10, 6, 95.5], 1e-12);
  const target = { position: [10.2, 7.1, 95.6], orientation: yawQ(1.2) };
  const goal = compose(inverse(base), target);
  close(compose(base, goal).position, target.position, 1e-12);
  // Heading east, 1.1 m east of the base is 1.1 m forward in the base frame.
  close(goal.position, [1.1, -0.2, 0.1], 1e-12);
});

test("unwrap removes 2 pi jumps and interp is linear and clamped", () => {
  close(unwrap([3.1, -3.1, -3.0]), [3.1, -3.1 + 2 * Math.PI, -3.0 + 2 * Math.PI]);
  assert.equal(interp([0, 1, 2], [0, 10, 20], 1.5), 15);
  assert.equal(interp([0, 1], [3, 4], -1), 3);
  assert.equal(interp([0, 1], [3, 4], 5), 4);
});

import { armChain } from "../assets/js/geom.js";

test("arm forward kinematics: home is stretched 1.6 m forward, shoulder up by 90 degrees points up", () => {
  const home = armChain([0, 0, 0, 0, 0, 0]);
  close(home.tool.position, [1.6, 0, 0], 1e-12);
  close(home.tool.orientation, [1, 0, 0, 0], 1e-12);
  // Joint 2 turns about +y through (0.15, 0, 0): +90 degrees takes +x to -z (up, since z is down).
  const up = armChain([0, Math.PI / 2, 0, 0, 0, 0]);
  close(up.tool.position, [0.15, 0, -1.45], 1e-12);
  // Azimuth +90 degrees about +z (down) swings the stretched arm to starboard (+y).
  const stbd = armChain([Math.PI / 2, 0, 0, 0, 0, 0]);
  close(stbd.tool.position, [0, 1.6, 0], 1e-12);
  // Elbow -90 degrees with the upper arm forward: forearm and wrist (0.75 m) point down (+z).
  const elbow = armChain([0, 0, -Math.PI / 2, 0, 0, 0]);
  close(elbow.tool.position, [0.85, 0, 0.75], 1e-12);
  assert.equal(armChain([0, 0]), null);
});
