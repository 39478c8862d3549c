// The console's OCC pill in headless Chromium (Debian's /usr/bin/chromium through playwright-core):
// opens the console of OCC_URL and waits for the pill to show each text of OCC_EXPECT (a JSON list
// of substrings) in turn, printing "seen N: <pill>" as each appears, so that a test can act (kill
// the active OCC) between them. Started by tests/tests/standby.rs; by hand:
//
//   OCC_URL=http://127.0.0.1:8081 OCC_EXPECT='["STANDBY", "active"]' node e2e/occ-role.e2e.mjs
//
// Prints "OK" when all were seen, or "FAIL: <what>" and exits 1; bounded by OCC_E2E_TIMEOUT_S
// (default 60 s).

import { mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { chromium } from "playwright-core";

const BASE = (process.env.OCC_URL || "http://127.0.0.1:8080").replace(/\/$/, "");
const EXPECT = JSON.parse(process.env.OCC_EXPECT || "[]");
const BUDGET_S = Number(process.env.OCC_E2E_TIMEOUT_S || 60);
const CHROMIUM = process.env.CHROMIUM || "/usr/bin/chromium";

const watchdog = setTimeout(() => {
  console.log(`FAIL: the OCC pill did not show all of ${JSON.stringify(EXPECT)} within ${BUDGET_S} s`);
  process.exit(1);
}, BUDGET_S * 1000);

const profile = mkdtempSync(join(tmpdir(), "occ-role-e2e-"));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: CHROMIUM,
  headless: true,
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
let code = 0;
try {
  const page = context.pages()[0] || (await context.newPage());
  await page.goto(`${BASE}/`);
  for (const [i, text] of EXPECT.entries()) {
    const pill = page.locator("#occ-pill");
    await pill.filter({ hasText: text }).waitFor({ state: "visible", timeout: BUDGET_S * 1000 });
    console.log(`seen ${i + 1}: ${(await pill.textContent()).trim()} | ${await pill.getAttribute("title")}`);
  }
  // A change of role is also said in the message list.
  if (EXPECT.length > 1) {
    // Only the lines about the OCC: a vehicle's alerts may fill the list.
    const lines = await page.locator("#messages li").allTextContents();
    const said = lines.filter((l) => /OCC/.test(l)).join(" | ");
    console.log(`messages: ${said.replace(/\s+/g, " ").trim()}`);
  }
  console.log("OK");
} catch (e) {
  console.log(`FAIL: ${e.message.split("\n")[0]}`);
  code = 1;
} finally {
  clearTimeout(watchdog);
  await context.close();
  rmSync(profile, { recursive: true, force: true });
}
process.exit(code);
