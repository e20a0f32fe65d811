// Take control between two consoles (docs/api.md, "The operator lease"): two Chromium pages on
// one server. A's first command takes the free lease; B shows A as the holder and is read-only;
// B's "Take control" takes it; A becomes a watcher whose motion commands are not sent while its
// E-STOP still works, and the `lease` event names who lost it to whom. Every wait is on a state.
"use strict";
const { test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const { launch, waitForState } = require("./browser.js");
const { startServer, armConfig } = require("./server.js");

let srv, closeBrowser, a, b, config;

// The default arm with a 6 s lease timeout instead of 2 s. Each console keeps its lease with a
// browser timer every 0.5 s; two consoles drawing on SwiftShader on this shared machine under load
// (≈ 9 on 2 cores) starve their pages' timers for over 2 s at times (the main thread waits for the
// renderer), and B's lease then goes stale between retains, so that A's click takes the free lease
// instead of staying home. What this test checks is who holds the lease and what a watcher may
// send, not how often a starved page's timers fire.
const SLOW_LEASE = { lease_timeout_ms: 6000 };

const ready = (s) => s.arm_drawn && s.link === "open" && !s.stale && s.estop_px;

// `waitForState`, and on a timeout the lease events seen so far and the other page's state too:
// a lease that changed hands unexpectedly shows there.
async function waitLease(page, pred, what, timeoutMs) {
  try {
    return await waitForState(page, pred, what, timeoutMs);
  } catch (e) {
    const events = await b.evaluate(() => window.leaseEvents).catch(() => null);
    const other = await (page === a ? b : a).locator("#console-state").textContent().catch(() => null);
    const t = await b.evaluate(() => performance.now()).catch(() => null);
    throw new Error(`${e.message}; lease events (page time ${t} ms): ${JSON.stringify(events)}; the other page: ${other}`);
  }
}

before(async () => {
  config = armConfig(SLOW_LEASE);
  srv = await startServer({ args: ["--config", config.file] });
  const br = await launch();
  closeBrowser = br.close;
  // Two tabs: each its own sessionStorage, so each console its own name.
  a = await br.context.newPage();
  b = await br.context.newPage();
  for (const p of [a, b]) {
    p.on("pageerror", (e) => console.log(`page error: ${e}`));
    await p.goto(srv.base + "/");
    await waitForState(p, ready, "the console to be drawn on a live link", 90000);
  }
});

after(async () => {
  if (closeBrowser) await closeBrowser().catch(() => {});
  if (srv) await srv.stop();
  if (config) config.remove();
});

test("B takes control from A: A watches, its motion commands stay home, its E-STOP still works", async () => {
  // A watcher of the lease events, from B's page (its own origin, so the gates let it in).
  await b.evaluate((base) => {
    window.leaseEvents = [];
    const ws = new WebSocket(base.replace("http", "ws") + "/ws");
    ws.onmessage = (m) => {
      const v = JSON.parse(m.data);
      if (v.type === "event" && v.kind === "lease") window.leaseEvents.push({ ...v, page_ms: performance.now() });
    };
    return new Promise((r) => { ws.onopen = r; });
  }, srv.base);

  // A's first command (a click on a reachable point) takes the free lease.
  const s0 = await waitForState(a, ready, "A ready");
  const goal = [0.12, 0.5];
  assert.equal((await srv.api("GET", `/api/ik?x_m=${goal[0]}&y_m=${goal[1]}`)).status, 200);
  await a.mouse.click(s0.origin_px[0] + goal[0] * s0.px_per_m, s0.origin_px[1] - goal[1] * s0.px_per_m);
  const sa = await waitLease(a, (s) => s.lease_mine && /^console-[0-9a-f]{4}$/.test(s.lease_holder || ""), "A to hold the lease", 30000);
  const nameA = sa.lease_holder;

  // B shows A as the holder and offers to take control.
  const sb = await waitLease(b, (s) => s.lease_holder === nameA && !s.lease_mine && s.take_control_px, "B to show A as the holder", 30000);
  await b.mouse.click(sb.take_control_px[0], sb.take_control_px[1]);
  const sb2 = await waitLease(b, (s) => s.lease_mine && s.lease_holder && s.lease_holder !== nameA, "B to hold the lease", 30000);
  const nameB = sb2.lease_holder;
  assert.match(nameB, /^console-[0-9a-f]{4}$/);

  // A is a watcher now, and says who took control.
  const sa2 = await waitLease(a, (s) => !s.lease_mine && s.lease_holder === nameB && s.take_control_px, "A to watch B", 30000);
  assert.ok((sa2.notice || "").includes(`${nameB} took control`), sa2.notice);

  // The lease event names who lost it to whom.
  await b.waitForFunction(() => window.leaseEvents.some((v) => v.reason === "taken"), null, { timeout: 20000 });
  const taken = (await b.evaluate(() => window.leaseEvents)).find((v) => v.reason === "taken");
  assert.equal(taken.previous, nameA);
  assert.equal(taken.holder, nameB);

  // A's motion commands are not sent...
  const sa3 = await waitForState(a, ready, "A ready");
  await a.mouse.click(sa3.origin_px[0] - 0.12 * sa3.px_per_m, sa3.origin_px[1] - 0.5 * sa3.px_per_m);
  await waitLease(a, (s) => (s.notice || "").includes(`not sent, ${nameB} has control`), "A's click to stay home", 20000);
  assert.equal((await srv.api("GET", "/api/lease")).json.holder, nameB);
  // ...while its E-STOP gets through.
  await a.mouse.click(sa3.estop_px[0], sa3.estop_px[1]);
  await waitForState(a, (s) => s.mode === "estop", "A's e-stop to latch", 20000);
  assert.equal((await srv.api("GET", "/api/state")).json.mode, "estop");
});
