// The console opened at `/#token=T` on a server started with `--token T` (docs/api.md, "Tokens"):
// its socket authenticates with a first `auth` message, so its commands get through; the token
// leaves the address bar at once and a reload of the tab keeps it; a console opened without it
// is refused `unauthorized` and says so. Every wait is on a state.
"use strict";
const { test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const crypto = require("node:crypto");
const { launch, waitForState } = require("./browser.js");
const { startServer, until } = require("./server.js");

const TOKEN = crypto.randomBytes(16).toString("hex");
let srv, closeBrowser, br;

const ready = (s) => s.arm_drawn && s.link === "open" && !s.stale && s.estop_px;

before(async () => {
  srv = await startServer({ args: ["--token", TOKEN] });
  br = await launch();
  closeBrowser = br.close;
});

after(async () => {
  if (closeBrowser) await closeBrowser().catch(() => {});
  if (srv) await srv.stop();
});

// A click on the tool goal (x, y) m on the console's arm view.
async function clickGoal(page, [x, y]) {
  const s = await waitForState(page, ready, "the console ready");
  await page.mouse.click(s.origin_px[0] + x * s.px_per_m, s.origin_px[1] - y * s.px_per_m);
}

test("a console opened at #token= commands the arm, the token leaves the address bar, a reload keeps it", async () => {
  const page = await br.context.newPage();
  page.on("pageerror", (e) => console.log(`page error: ${e}`));
  await page.goto(`${srv.base}/#token=${TOKEN}`);
  await waitForState(page, ready, "the console to be drawn on a live link", 90000);
  assert.equal(await page.evaluate(() => location.hash), "");
  assert.ok(!page.url().includes(TOKEN), page.url());

  await clickGoal(page, [0.12, 0.5]);
  const s = await waitForState(page, (st) => st.lease_mine && (st.notice || "").includes("accepted"), "the goal to be accepted under the lease", 30000);
  console.log(`# notice: ${s.notice}`);
  assert.equal((await srv.api("GET", "/api/lease")).json.holder, s.lease_holder);

  // A reload: the address has no token, the tab still has it.
  await page.reload();
  await waitForState(page, ready, "the reloaded console", 90000);
  assert.equal(await page.evaluate(() => location.hash), "");
  await clickGoal(page, [-0.05, 0.52]);
  await waitForState(page, (st) => st.lease_mine && (st.notice || "").includes("accepted"), "the reloaded console's goal to be accepted", 30000);
  await page.close();
});

test("a console opened without the token is refused unauthorized and says so", async () => {
  const page = await br.context.newPage();
  page.on("pageerror", (e) => console.log(`page error: ${e}`));
  await page.goto(`${srv.base}/`);
  await waitForState(page, ready, "the console to be drawn on a live link", 90000);
  // The first console's socket closed with its page, and its lease with it.
  await waitForState(page, (st) => st.lease_holder === null, "the lease to be free", 30000);
  // The first test's last goal may still be under way (on the simulated arm a move takes ~3 s):
  // from an arm at rest, a moving one afterwards would be this console's doing.
  await until("the arm at rest", async () => {
    const mode = (await srv.api("GET", "/api/state")).json.mode;
    return { ok: mode === "holding" || mode === "idle", mode };
  }, 30000);
  await clickGoal(page, [0.05, 0.5]);
  const s = await waitForState(page, (st) => (st.notice || "").includes("unauthorized"), "the refusal to be shown", 30000);
  console.log(`# notice shown: ${s.notice}`);
  assert.equal(s.lease_mine, false);
  // Nothing was commanded: the lease is still free and the arm is not moving.
  const lease = (await srv.api("GET", "/api/lease")).json;
  assert.equal(lease.holder, null);
  assert.notEqual((await srv.api("GET", "/api/state")).json.mode, "moving");
  await page.close();
});
