// Copies the front-end libraries the console uses from node_modules into assets/vendor, with their
// licence and version, so that the server binary embeds them and nothing is fetched at run time.
// Refresh: `npm ci && npm run vendor` in web-console/, then commit assets/vendor.
import { copyFileSync, mkdirSync, readFileSync, writeFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { THREE_FILES } from "./vendored.mjs";

const root = join(dirname(fileURLToPath(import.meta.url)), "..");
const three = join(root, "node_modules", "three");
const out = join(root, "assets", "vendor", "three");
mkdirSync(out, { recursive: true });

for (const [from, to] of THREE_FILES) copyFileSync(join(three, from), join(out, to));

const version = JSON.parse(readFileSync(join(three, "package.json"), "utf8")).version;
writeFileSync(join(out, "VERSION"), `three ${version} (npm registry), MIT licence (see LICENSE)\n`);
console.log(`vendored three ${version} into ${out}`);
