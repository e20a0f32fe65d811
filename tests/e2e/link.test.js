// End-to-end test of the console's link: the server goes away under an open console, and comes
// back on the same address. The console must say the link is down (banner, tab title, the arm
// drawn grey as stale), retry by itself with back-off, and re-subscribe to the new server so
// that state flows again, all without a reload.
//
// Needs what console.test.js needs (server.js: PNEUMARM_BIN, PNEUMARM_WEB_DIR, PNEUMARM_E2E_PLANT).
"use strict";
const { test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const fs = require("node:fs");
const path = require("node:path");
const { openConsole, pageState, waitForState } = require("./browser.js");
const { analyse } = require("./pixels.js");
const { startServer, until, sleep } = require("./server.js");

const OUT_DIR = path.join(__dirname, "out");

let srv, closeBrowser, page;
const logs = [];

before(async () => {
  fs.mkdirSync(OUT_DIR, { recursive: true });
  srv = await startServer();
  ({ page, close: closeBrowser } = await openConsole(srv));
});

after(async () => {
  if (closeBrowser) await closeBrowser().catch(() => {});
  if (srv) {
    await srv.stop();
    logs.push(srv.log);
  }
  fs.writeFileSync(path.join(OUT_DIR, "link-server.log"), logs.join("\n---- restarted ----\n"));
});

// A screenshot taken while the page state says the arm is where it was drawn.
async function shot(file) {
  const s = await pageState(page);
  const png = await page.screenshot({ path: path.join(OUT_DIR, file) });
  return analyse(page, png, s);
}

test("the server goes away: link down and stale are shown, and the console reconnects by itself", async () => {
  const s0 = await pageState(page);
  assert.equal(await page.title(), "pneumarm console");
  assert.equal(s0.banner, null, `a banner while all is well: ${s0.banner}`);
  const up = await shot("link-up.png");
  assert.ok(up.onArm >= 0.8, `the live arm is not drawn in the arm colour: ${JSON.stringify(up)}`);
  const addr = new URL(srv.base).host;
  // Let the first server's clock run well past where a fresh one will be when the console is
  // back, so the state shown afterwards can be told apart by its time.
  const last = await waitForState(page, (s) => s.time_s > 12, "the first server to run 12 s", 30000);

  await srv.stop();
  logs.push(srv.log);
  const tDown = Date.now();
  const down = await waitForState(page, (s) => s.link !== "open" && s.stale && /^LINK DOWN/.test(s.banner || ""),
    "the console to show the link down", 20000);
  console.log(`# figure: link down shown ${Date.now() - tDown} ms after the server stopped: "${down.banner}"`);
  assert.match(await page.title(), /^LINK DOWN/);
  // The last known arm stays on screen, drawn grey: not in the live arm's colour.
  const grey = await shot("link-down.png");
  assert.ok(grey.onArm <= 0.2, `the stale arm is still drawn in the live colour: ${JSON.stringify(grey)}`);
  assert.ok(grey.distinctColours > 20, "the page went blank when the link went down");

  // Down long enough for a few failed attempts: the back-off grows (0.25 s, 0.5 s, 1 s, 2 s ...).
  await sleep(3000);
  const attemptOf = (st) => Number((/attempt (\d+)/.exec(st.banner || "") || [])[1]);
  const retrying = await waitForState(page, (st) => attemptOf(st) >= 4, "retries while down", 20000);
  const attempt = attemptOf(retrying);
  assert.equal(retrying.connects, s0.connects, "connected to nothing?");

  srv = await startServer({ addr });
  const tUp = Date.now();
  const back = await waitForState(page, (s) => s.link === "open" && !s.stale && s.connects === s0.connects + 1,
    "the console to reconnect by itself", 30000);
  console.log(`# figure: reconnected and receiving state ${Date.now() - tUp} ms after the server came back (attempt ${attempt} was shown while down)`);
  assert.equal(back.banner, null, `the banner stays after the reconnect: ${back.banner}`);
  // It re-subscribed to the new server: the state shown is the new server's (its clock started
  // again), and it keeps coming.
  const st = (await srv.api("GET", "/api/state")).json;
  assert.ok(back.time_s < last.time_s && back.time_s <= st.time_s + 0.1,
    `the state shown (${back.time_s} s) is not the new server's (now ${st.time_s} s; the old one was at ${last.time_s} s)`);
  const later = await waitForState(page, (s) => s.time_s > back.time_s + 0.5, "state to keep flowing", 20000);
  assert.ok(!later.stale);
  await until("the tab title to clear", async () => ({ ok: (await page.title()) === "pneumarm console", title: await page.title() }), 10000);
  const again = await shot("link-again.png");
  assert.ok(again.onArm >= 0.8, `the arm is not live again after the reconnect: ${JSON.stringify(again)}`);
  // And commands go through the new link.
  await page.keyboard.press("Escape");
  await until("e-stop over the new link", async () => {
    const st2 = (await srv.api("GET", "/api/state")).json;
    return { ok: st2.mode === "estop", mode: st2.mode };
  }, 20000);
});
