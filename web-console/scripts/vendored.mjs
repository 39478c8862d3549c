// What scripts/vendor.mjs copies from node_modules/three into assets/vendor/three, and where the
// check in test/vendor.test.mjs looks: [file in the npm package, file in assets/vendor/three].
export const THREE_FILES = [
  ["build/three.module.js", "three.module.js"],
  ["build/three.core.js", "three.core.js"],
  ["examples/jsm/controls/OrbitControls.js", "OrbitControls.js"],
  ["LICENSE", "LICENSE"],
];
