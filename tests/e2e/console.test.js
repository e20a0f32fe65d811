// End-to-end test of the operator console: the real `pneumarm serve` on 127.0.0.1, the console it
// serves opened in headless Chromium (Debian's, via playwright-core), and checks a person would
// make: the arm is drawn (pixels, not the backend's word), a click moves the real arm there (seen
// through /api/state), a drag streams teleop goals the arm follows, and e-stop (Esc and the
// button) latches. The link's reconnect is in link.test.js; the reachable region, clicks outside
// it and drags that leave it in workspace.test.js.
//
// Needs the release server binary and the built console (server.js: PNEUMARM_BIN,
// PNEUMARM_WEB_DIR, PNEUMARM_E2E_PLANT). Prints the figures it measures on the way.
"use strict";
const { test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const fs = require("node:fs");
const path = require("node:path");
const { launch, pageState, waitForState } = require("./browser.js");
const { analyse } = require("./pixels.js");
const { startServer, until, sleep } = require("./server.js");

const OUT_DIR = path.join(__dirname, "out");

let srv, browser, closeBrowser, page;
const api = (...a) => srv.api(...a);

const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);

before(async () => {
  fs.mkdirSync(OUT_DIR, { recursive: true });
  srv = await startServer();
  ({ context: browser, close: closeBrowser } = await launch());
  page = await browser.newPage();
  page.on("pageerror", (e) => console.log(`page error: ${e}`));
  const t0 = Date.now();
  await page.goto(srv.base + "/");
  const s = await waitForState(page, (s) => s.arm_drawn && s.link === "open" && !s.stale, "the arm to be drawn", 90000);
  console.log(`# figure: first drawn arm ${s.first_arm_ms.toFixed(0)} ms after navigation start (page state), ${Date.now() - t0} ms as seen by the test`);
});

after(async () => {
  if (closeBrowser) await closeBrowser().catch(() => {});
  if (srv) {
    await srv.stop();
    fs.writeFileSync(path.join(OUT_DIR, "server.log"), srv.log);
  }
});

test("the console draws the arm: a screenshot that is not blank and shows the arm where it is", async () => {
  // The screenshot must show the arm where the page state says it is: retry until the drawn
  // joints did not move (by more than a pixel) while the picture was taken.
  const samePose = (a, b) => a.joints_px.length === b.joints_px.length &&
    a.joints_px.every((p, i) => dist(p, b.joints_px[i]) <= 1);
  let s, png, same = false;
  for (let i = 0; i < 20 && !same; i++) {
    s = await pageState(page);
    png = await page.screenshot({ path: path.join(OUT_DIR, "console.png") });
    same = samePose(s, await pageState(page));
  }
  assert.ok(same, "the drawn arm moved during every screenshot: cannot match it to the page state");
  const r = await analyse(page, png, s);
  console.log(`# pixels: ${JSON.stringify(r)}`);
  assert.ok(r.distinctColours > 20, `the page looks blank: ${r.distinctColours} colours`);
  assert.ok(r.nonBackground > 0.05, `the page looks blank: ${r.nonBackground} not background`);
  assert.ok(r.onArm >= 0.8, `only ${(r.onArm * 100).toFixed(0)} % of the points along the arm are arm-coloured`);
  assert.ok(r.offArm <= 0.1, `${(r.offArm * 100).toFixed(0)} % of empty points are arm-coloured: not the arm`);
  // The drawn arm matches the state the server publishes (the joints' screen positions are the
  // server's q through the page's own transform).
  const st = (await api("GET", "/api/state")).json;
  const tip = s.joints_px[s.joints_px.length - 1];
  const tool = [(tip[0] - s.origin_px[0]) / s.px_per_m, (s.origin_px[1] - tip[1]) / s.px_per_m];
  assert.ok(dist(tool, st.tool_m) < 0.01, `drawn tool ${tool} vs server ${st.tool_m}`);
});

test("a click on a reachable point moves the real arm there", async () => {
  const s0 = await pageState(page);
  const st0 = (await api("GET", "/api/state")).json;
  // A point the server can reach, away from where the tool is now.
  const candidates = [[0.2, 0.4], [-0.2, 0.4], [0.15, 0.45], [-0.15, 0.45], [0.12, 0.5], [-0.12, 0.5]];
  let goal = null;
  for (const c of candidates) {
    if (dist(c, st0.tool_m) < 0.1) continue;
    if ((await api("GET", `/api/ik?x_m=${c[0]}&y_m=${c[1]}`)).status === 200) { goal = c; break; }
  }
  assert.ok(goal, "no candidate goal is reachable");
  const px = [s0.origin_px[0] + goal[0] * s0.px_per_m, s0.origin_px[1] - goal[1] * s0.px_per_m];
  await page.mouse.move(px[0], px[1]);
  await page.mouse.click(px[0], px[1]);
  const tol_m = 2 / s0.px_per_m; // the click lands within about a pixel
  const t0 = Date.now();
  const f0 = (await pageState(page)).frames;
  const accepted = await until("the server to take the clicked goal", async () => {
    const st = (await api("GET", "/api/state")).json;
    return { ok: st.goal_m && dist(st.goal_m, goal) < tol_m + 1e-3, goal_m: st.goal_m, mode: st.mode };
  }, 30000);
  const reached = await until("the arm to reach the goal and hold", async () => {
    const st = (await api("GET", "/api/state")).json;
    return { ok: dist(st.tool_m, st.goal_m) < 0.003 && st.mode === "holding", tool_m: st.tool_m, goal_m: st.goal_m, mode: st.mode };
  }, 60000);
  const s1 = await pageState(page);
  const secs = (Date.now() - t0) / 1000;
  // And it stays there: not a swing through the goal.
  let worst = 0;
  for (const tEnd = Date.now() + 1000; Date.now() < tEnd; await sleep(50)) {
    const st = (await api("GET", "/api/state")).json;
    worst = Math.max(worst, dist(st.tool_m, goal));
  }
  console.log(`# figure: the tool reached the clicked goal ${secs.toFixed(1)} s after the click, then stayed within ${(worst * 1e3).toFixed(1)} mm for 1 s`);
  assert.ok(worst < 0.005, `the tool did not stay at the goal: ${(worst * 1e3).toFixed(1)} mm off within 1 s of reaching it`);
  console.log(`# figure: ${((s1.frames - f0) / secs).toFixed(1)} frames/s in headless Chromium while the arm moved (${s1.frames - f0} frames in ${secs.toFixed(1)} s)`);
  assert.ok(dist(st0.tool_m, reached.tool_m) > 0.05, "the arm did not move");
  assert.ok(dist(accepted.goal_m, goal) < tol_m + 1e-3);
  // The console shows where the arm is now (its drawn tool follows the server).
  const s2 = await waitForState(page, (s) => {
    const tip = s.joints_px[s.joints_px.length - 1];
    const tool = [(tip[0] - s.origin_px[0]) / s.px_per_m, (s.origin_px[1] - tip[1]) / s.px_per_m];
    // The page draws at ~2 frames/s on SwiftShader: wait until it has caught up with the
    // server's mode too, not only with the arm's position.
    return !s.stale && dist(tool, reached.tool_m) < 0.01 && s.mode === "holding";
  }, "the drawn arm to follow and show holding", 20000);
  assert.equal(s2.mode, "holding");
  await page.screenshot({ path: path.join(OUT_DIR, "console-moved.png") });
  if (process.env.PNEUMARM_SCREENSHOT) fs.copyFileSync(path.join(OUT_DIR, "console-moved.png"), process.env.PNEUMARM_SCREENSHOT);
});

// Samples /api/state every ~50 ms until stopped: what the server did while the page was driven.
function sampler() {
  const samples = [];
  let running = true;
  const done = (async () => {
    while (running) {
      const st = (await api("GET", "/api/state")).json;
      samples.push({ t: Date.now(), mode: st.mode, tool_m: st.tool_m, goal_m: st.goal_m });
      await sleep(50);
    }
  })();
  return { samples, stop: async () => { running = false; await done; } };
}

test("a drag streams teleop goals: the tool follows, and holds when the drag stops", async () => {
  const s0 = await waitForState(page, (p) => !p.stale && p.mode === "holding", "a holding arm", 20000);
  const st0 = (await api("GET", "/api/state")).json;
  const toPx = (p) => [s0.origin_px[0] + p[0] * s0.px_per_m, s0.origin_px[1] - p[1] * s0.px_per_m];
  // A straight path from the tool to a point at least 0.12 m away, every point of it reachable
  // (the workspace's lower middle is not: the arm cannot curl that far).
  const from = st0.tool_m;
  const STEPS = 40;
  const line = (to) => [...Array(STEPS + 1).keys()].map((i) => [from[0] + (to[0] - from[0]) * i / STEPS, from[1] + (to[1] - from[1]) * i / STEPS]);
  let to = null;
  for (const c of [[0, 0.5], [-0.15, 0.5], [0.15, 0.5], [0.25, 0.45], [-0.25, 0.45]]) {
    if (dist(c, from) < 0.12) continue;
    let ok = true;
    for (const p of line(c).filter((_, i) => i % 4 === 0)) {
      if ((await api("GET", `/api/ik?x_m=${p[0]}&y_m=${p[1]}`)).status !== 200) { ok = false; break; }
    }
    if (ok) { to = c; break; }
  }
  assert.ok(to, `no reachable drag path from ${from}`);
  const path = line(to);
  const len2 = (to[0] - from[0]) ** 2 + (to[1] - from[1]) ** 2;
  const sent0 = s0.teleop_sent;
  const rec = sampler();
  const a = toPx(from);
  await page.mouse.move(a[0], a[1]);
  await page.mouse.down();
  const t0 = Date.now();
  // Along the path in 12 moves. Each move returns once the page has taken the event, which on
  // SwiftShader (~3 frames/s, the main thread busy drawing) is a few hundred ms.
  for (const p of path.filter((_, i) => i % 4 === 0 || i === STEPS)) {
    const q = toPx(p);
    await page.mouse.move(q[0], q[1]);
  }
  const sDrag = await pageState(page);
  const dragSecs = (Date.now() - t0) / 1000;
  const tUp = Date.now();
  await page.mouse.up();
  // The page sends the last goal when it sees the button go up, a frame later: then the watchdog.
  await waitForState(page, (p) => !p.dragging, "the page to end the drag", 20000);
  await until("the watchdog to hold the arm after the drag", async () => {
    const st = (await api("GET", "/api/state")).json;
    return { ok: st.mode === "holding", mode: st.mode, tool_m: st.tool_m };
  }, 10000);
  const holdMs = Date.now() - tUp;
  await sleep(1000);
  await rec.stop();
  const stEnd = (await api("GET", "/api/state")).json;
  const during = rec.samples.filter((x) => x.t > t0 + 300 && x.t < tUp);
  const teleop = during.filter((x) => x.mode === "teleop");
  const sEnd = await waitForState(page, (p) => p.mode === "holding", "the page to show holding", 20000);
  const sent = sEnd.teleop_sent - sent0;
  console.log(`# figure: drag of ${dragSecs.toFixed(1)} s: ${sent} teleop goals sent (${(sent / dragSecs).toFixed(1)}/s, ${sDrag.frames - s0.frames} frames), mode teleop in ${teleop.length} of ${during.length} samples, holding ${holdMs} ms after the button went up`);
  assert.ok(sDrag.dragging, "the page does not see a drag");
  assert.ok(teleop.length > 0, `the server never was in teleop during the drag: ${JSON.stringify(during.map((x) => x.mode))}`);
  // Throttled: at most 20 goals/s (+ the first and the last).
  assert.ok(sent >= 2 && sent <= 20 * dragSecs + 2, `${sent} teleop goals in ${dragSecs} s`);
  // The tool followed: it went most of the way along the path while the button was down, close
  // to the path all the way, and ended where the pointer was let go.
  const progress = (p) => ((p[0] - from[0]) * (to[0] - from[0]) + (p[1] - from[1]) * (to[1] - from[1])) / len2;
  const offLine = (p) => Math.abs((p[0] - from[0]) * (to[1] - from[1]) - (p[1] - from[1]) * (to[0] - from[0])) / Math.sqrt(len2);
  const atUp = during[during.length - 1];
  assert.ok(progress(atUp.tool_m) > 0.5, `the tool lagged: ${(progress(atUp.tool_m) * 100).toFixed(0)} % along when the button went up`);
  const offPath = Math.max(...during.map((x) => offLine(x.tool_m)));
  assert.ok(offPath < 0.03, `the tool left the path by ${offPath} m`);
  // The last goal the server had (a hold may clear it) is where the pointer was let go.
  const lastGoal = rec.samples.filter((x) => x.goal_m).map((x) => x.goal_m).pop();
  assert.ok(lastGoal && dist(lastGoal, to) < 0.005, `the last goal ${lastGoal} is not where the drag ended ${to}`);
  assert.ok(dist(stEnd.tool_m, to) < 0.01, `the tool ${stEnd.tool_m} is not where the drag ended ${to}`);
  // Holding: it stays put once held.
  const after = rec.samples.filter((x) => x.t > tUp + holdMs + 200);
  const drift = Math.max(...after.map((x) => dist(x.tool_m, after[0].tool_m)));
  assert.ok(after.length > 3 && drift < 0.003, `the held tool drifted ${drift} m`);
  assert.ok(after.every((x) => x.mode === "holding"), `not holding after the drag: ${after.map((x) => x.mode)}`);
});

test("e-stop from Esc and from the button latches, and refusals show the server's reason", async () => {
  await page.keyboard.press("Escape");
  await until("e-stop after Esc", async () => {
    const st = (await api("GET", "/api/state")).json;
    return { ok: st.mode === "estop", mode: st.mode };
  }, 20000);
  await sleep(1000);
  assert.equal((await api("GET", "/api/state")).json.mode, "estop", "e-stop must stay latched");
  assert.equal((await api("POST", "/api/goal", { x_m: 0.1, y_m: 0.4 })).status, 409);
  // That script took the operator lease and returned it: once the console has seen it free, its
  // next command takes it again.
  await waitForState(page, (p) => p.lease_holder === null && !p.lease_mine, "the console to see the lease free", 20000);
  // A click while latched is refused, and the console says why.
  const s = await pageState(page);
  await page.mouse.click(s.origin_px[0] + 0.1 * s.px_per_m, s.origin_px[1] - 0.4 * s.px_per_m);
  const refused = await waitForState(page, (p) => /refused/.test(p.notice || "") && /latched/.test(p.notice || ""), "the refusal to show", 20000);
  console.log(`# notice shown: ${refused.notice}`);
  assert.equal((await api("POST", "/api/reset")).status < 300, true);
  await until("reset", async () => {
    const st = (await api("GET", "/api/state")).json;
    return { ok: st.mode !== "estop", mode: st.mode };
  }, 20000);
  const s2 = await waitForState(page, (p) => p.mode !== "estop" && !p.stale, "the console to see the reset", 20000);
  await page.mouse.click(s2.estop_px[0], s2.estop_px[1]);
  await until("e-stop after the button", async () => {
    const st = (await api("GET", "/api/state")).json;
    return { ok: st.mode === "estop", mode: st.mode };
  }, 20000);
  await waitForState(page, (p) => p.mode === "estop", "the console to show e-stop", 20000);
});
