// The vendored three.js is the one web-console/package.json names: the version package.json asks
// for is the one npm installed (package-lock.json), assets/vendor/three/VERSION says it, and every
// vendored file is byte for byte the npm package's (a hand edit, or a package.json bump without
// `npm run vendor`, fails here).
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { THREE_FILES } from "../scripts/vendored.mjs";

const root = join(dirname(fileURLToPath(import.meta.url)), "..");
const json = (p) => JSON.parse(readFileSync(join(root, p), "utf8"));

test("the vendored three.js is package.json's, byte for byte", () => {
  const wanted = json("package.json").devDependencies.three;
  const installed = json("node_modules/three/package.json").version;
  assert.equal(installed, wanted, "node_modules/three is not package.json's version: run npm ci");
  assert.equal(json("package-lock.json").packages["node_modules/three"].version, wanted);
  const said = readFileSync(join(root, "assets/vendor/three/VERSION"), "utf8");
  assert.match(said, new RegExp(`^three ${wanted.replaceAll(".", "\\.")} `), `VERSION says ${said}`);
  for (const [from, to] of THREE_FILES) {
    const npm = readFileSync(join(root, "node_modules/three", from));
    const ours = readFileSync(join(root, "assets/vendor/three", to));
    assert.ok(npm.equals(ours), `assets/vendor/three/${to} differs from three ${wanted}'s ${from}: run npm run vendor`);
  }
});
