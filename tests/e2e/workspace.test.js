// End-to-end test of the reachable workspace in the console: the region the server computes
// (`GET /api/workspace`) is shaded under the arm and shaded anew when the payload changes (the
// `workspace` event); a click outside it goes to the closest reachable point the preview showed;
// a drag that leaves it keeps the server in teleop and the tool on the boundary, sliding along
// it. Geometry comes from the server's own answers; what the page shows is read from pixels and
// the page state, what the arm does from /api/state.
//
// Two servers, each with its own console: the payload change runs on a fresh arm of its own, so
// that what it does to the arm does not decide the other tests.
//
// Needs what console.test.js needs (server.js: PNEUMARM_BIN, PNEUMARM_WEB_DIR, PNEUMARM_E2E_PLANT).
"use strict";
const { describe, test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const fs = require("node:fs");
const path = require("node:path");
const { openConsole, pageState, waitForState } = require("./browser.js");
const { analyse } = require("./pixels.js");
const { startServer, armConfig, until, sleep, PLANT } = require("./server.js");

const OUT_DIR = path.join(__dirname, "out");
// The console's colours (frontend/src/draw.rs): the region's shade and the background.
const REGION = [32, 62, 54];
const BACKGROUND = [24, 26, 30];

let srv, closeBrowser, page, config;
const api = (...a) => srv.api(...a);

const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
const near = (c, want) => c.every((v, i) => Math.abs(v - want[i]) <= 8);

// Even-odd inside test over every ring, and the distance to the nearest boundary edge, m.
function inside(rings, p) {
  let odd = false;
  for (const r of rings) {
    for (let i = 0; i < r.length; i++) {
      const a = r[i], b = r[(i + 1) % r.length];
      if ((a[1] > p[1]) !== (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0])) odd = !odd;
    }
  }
  return odd;
}
function boundaryDist(rings, p) {
  let best = Infinity;
  for (const r of rings) {
    for (let i = 0; i < r.length; i++) {
      const a = r[i], b = r[(i + 1) % r.length];
      const ab = [b[0] - a[0], b[1] - a[1]], ap = [p[0] - a[0], p[1] - a[1]];
      const t = Math.max(0, Math.min(1, (ap[0] * ab[0] + ap[1] * ab[1]) / (ab[0] ** 2 + ab[1] ** 2 || 1)));
      best = Math.min(best, Math.hypot(ap[0] - t * ab[0], ap[1] - t * ab[1]));
    }
  }
  return best;
}

// A grid of candidate points over the upper half-disc of the arm's reach, m.
function grid(reach_m) {
  const pts = [];
  for (let x = -reach_m; x <= reach_m; x += 0.01) {
    for (let y = 0.05; y <= reach_m; y += 0.01) {
      if (Math.hypot(x, y) < reach_m - 0.02) pts.push([x, y]);
    }
  }
  return pts;
}

// The default arm with a 3 s teleop watchdog instead of 250 ms. The page sends its teleop
// keep-alive once per frame, and on this shared machine under load SwiftShader draws 3-4
// frames/s with single gaps over 1 s (the page's timers fire no more often: its main thread waits
// for the renderer), so with 250 ms the watchdog holds the arm between frames of a drag that
// never stopped; what the drag test checks is that a drag out of the region stays in teleop and
// is tracked along the boundary instead of being refused, not how fast the page draws.
// The operator lease must outlive the teleop watchdog ([safety] lease_timeout_ms is validated so):
// it goes with it.
const SLOW_WATCHDOG = { teleop_watchdog_ms: 3000, lease_timeout_ms: 6000 };

// A server on the slow-watchdog config with the arm `plant` and a console on it, for the tests that
// follow.
async function open(plant = PLANT) {
  fs.mkdirSync(OUT_DIR, { recursive: true });
  config = armConfig(SLOW_WATCHDOG);
  srv = await startServer({ command: ["serve", "--plant", plant], args: ["--config", config.file] });
  ({ page, close: closeBrowser } = await openConsole(srv, (s) => s.workspace_payload_kg !== null, "the arm and the region to be drawn"));
}

// Closes them again, the server's log into out/`log`.
async function close(log) {
  if (closeBrowser) await closeBrowser().catch(() => {});
  if (srv) {
    await srv.stop();
    fs.writeFileSync(path.join(OUT_DIR, log), srv.log);
  }
  if (config) config.remove();
  srv = closeBrowser = page = config = undefined;
}

// Screen points of arm points `pts` that are at least `clear_px` from the drawn arm, so the arm
// does not cover what is checked.
function clearOfArm(s, pts, clear_px = 30) {
  const toPx = (p) => [s.origin_px[0] + p[0] * s.px_per_m, s.origin_px[1] - p[1] * s.px_per_m];
  const j = s.joints_px;
  const segDist = (q) => Math.min(...j.slice(1).map((b, i) => {
    const a = j[i], ab = [b[0] - a[0], b[1] - a[1]], aq = [q[0] - a[0], q[1] - a[1]];
    const t = Math.max(0, Math.min(1, (aq[0] * ab[0] + aq[1] * ab[1]) / (ab[0] ** 2 + ab[1] ** 2 || 1)));
    return Math.hypot(aq[0] - t * ab[0], aq[1] - t * ab[1]);
  }));
  return pts.map((p) => ({ m: p, px: toPx(p) })).filter((q) => segDist(q.px) > clear_px);
}

// Samples the tool (/api/state) every ~50 ms until stopped: the largest distance from where it was
// when sampling began, m.
function toolStill() {
  let running = true, worst = 0;
  const done = (async () => {
    const at0 = (await api("GET", "/api/state")).json.tool_m;
    while (running) {
      worst = Math.max(worst, dist((await api("GET", "/api/state")).json.tool_m, at0));
      await sleep(50);
    }
  })();
  return async () => { running = false; await done; return worst; };
}

// The tool of an arm at rest may move at most this far on a payload change, m: the 99th percentile
// the hold in real time is held to (3 mm; in lockstep server/tests/hold.rs asks 2 mm at most). The
// change is no unknown load: the limits, the controllers' feed-forward and the simulated arm take
// it in the same cycle (docs/api.md, `PUT /api/payload`).
const PAYLOAD_STILL_M = 0.003;
// How long after a payload change the tool is watched, ms: long enough for a hold that cannot
// carry the load to show (an upright simulated arm falling over is tens of mm off after 2 s).
const STILL_MS = 2000;

async function shownAt(s, pts) {
  const png = await page.screenshot();
  return { png, colours: (await analyse(page, png, s, pts.map((q) => q.px))).probes };
}

// The arm's reach, m, the candidate points over it, and which of them are off the reach circle and
// the floor line the view also draws.
const REACH_M = 0.6;
const PTS = grid(REACH_M);
const offLines = (p) => Math.abs(Math.hypot(p[0], p[1]) - REACH_M) > 0.02 && p[1] > 0.03;

// The pointer off the arm view (no preview drawn over the region), the page showing the region of
// the current payload and an arm at rest: the page state.
async function atRest(payload_kg) {
  await page.mouse.move(1270, 790);
  return waitForState(page, (p) => p.workspace_payload_kg === payload_kg && (p.mode === "holding" || p.mode === "idle"),
    "the region of the current payload and an arm at rest", 20000);
}

describe("at the default payload", () => {
  before(() => open());
  after(() => close("workspace-server.log"));

  test("the reachable region is shaded under the arm", async () => {
    const w0 = (await api("GET", "/api/workspace")).json;
    const s = await atRest(w0.payload_kg);
    // Well inside and well outside (8 mm from the boundary: the shading is exact to a pixel row),
    // and off the lines.
    const inPts = clearOfArm(s, PTS.filter((p) => offLines(p) && inside(w0.polygons, p) && boundaryDist(w0.polygons, p) > 0.008));
    const outPts = clearOfArm(s, PTS.filter((p) => offLines(p) && !inside(w0.polygons, p) && boundaryDist(w0.polygons, p) > 0.008));
    assert.ok(inPts.length > 50 && outPts.length > 50, `${inPts.length} inside, ${outPts.length} outside`);
    const shown0 = await shownAt(s, [...inPts, ...outPts]);
    fs.writeFileSync(path.join(OUT_DIR, "workspace.png"), shown0.png);
    const shadedIn = shown0.colours.slice(0, inPts.length).filter((c) => near(c, REGION)).length / inPts.length;
    const bareOut = shown0.colours.slice(inPts.length).filter((c) => near(c, BACKGROUND)).length / outPts.length;
    console.log(`# figure: ${(shadedIn * 100).toFixed(1)} % of ${inPts.length} points inside the region shaded, ${(bareOut * 100).toFixed(1)} % of ${outPts.length} outside not (payload ${w0.payload_kg} kg)`);
    assert.ok(shadedIn >= 0.99, `only ${(shadedIn * 100).toFixed(1)} % of the region's points are shaded`);
    assert.ok(bareOut >= 0.99, `${((1 - bareOut) * 100).toFixed(1)} % of the points outside the region are not background`);
  });

  test("a click outside the region moves the tool to the closest reachable point the preview showed", async () => {
    const w = (await api("GET", "/api/workspace")).json;
    const s0 = await waitForState(page, (p) => !p.stale, "a live page", 20000);
    // Straight below the arm's band: the arm cannot curl that far.
    const out = [0, 0.3];
    assert.ok(!inside(w.polygons, out), "the point is inside the region after all");
    const px = [s0.origin_px[0] + out[0] * s0.px_per_m, s0.origin_px[1] - out[1] * s0.px_per_m];
    await page.mouse.move(px[0], px[1]);
    const s1 = await waitForState(page, (p) => Array.isArray(p.preview_closest_m), "the preview of the closest reachable point", 20000);
    const shown = s1.preview_closest_m;
    await page.mouse.click(px[0], px[1]);
    const noticed = await waitForState(page, (p) => /out of reach, going to the closest reachable point/.test(p.notice || ""),
      "the notice to say where the click goes", 20000);
    console.log(`# notice shown: ${noticed.notice}`);
    const reached = await until("the arm to reach the clamped goal and hold", async () => {
      const st = (await api("GET", "/api/state")).json;
      return { ok: st.mode === "holding" && st.goal_m && dist(st.tool_m, st.goal_m) < 0.002, tool_m: st.tool_m, goal_m: st.goal_m, mode: st.mode };
    }, 60000);
    const off = dist(reached.tool_m, shown);
    console.log(`# figure: clicked (${out}) m outside the region; the preview showed (${shown.map((v) => v.toFixed(4))}), the tool ended ${(off * 1e3).toFixed(2)} mm from it, ${(boundaryDist(w.polygons, reached.tool_m) * 1e3).toFixed(2)} mm from the boundary`);
    assert.ok(off < 0.005, `the tool ended ${(off * 1e3).toFixed(1)} mm from the point the preview showed`);
    assert.ok(inside(w.polygons, shown), "the preview's point is not reachable");
  });

  test("a drag that leaves the region keeps teleop and slides the tool along the boundary", async () => {
    const w = (await api("GET", "/api/workspace")).json;
    // Start from the middle of the band above the base.
    const start = [0, 0.52];
    assert.ok(inside(w.polygons, start));
    assert.equal((await api("POST", "/api/goal", { x_m: start[0], y_m: start[1] })).status, 202);
    await until("the arm to reach the start", async () => {
      const st = (await api("GET", "/api/state")).json;
      return { ok: st.mode === "holding" && dist(st.tool_m, start) < 0.003, tool_m: st.tool_m, mode: st.mode };
    }, 60000);
    const s0 = await waitForState(page, (p) => !p.stale && p.mode === "holding", "the page to show holding", 20000);
    const toPx = (p) => [s0.origin_px[0] + p[0] * s0.px_per_m, s0.origin_px[1] - p[1] * s0.px_per_m];
    // Down out of the band, then sideways below it: two stops outside the region.
    const stops = [[0, 0.38], [0.12, 0.36]];
    for (const p of stops) assert.ok(!inside(w.polygons, p) && boundaryDist(w.polygons, p) > 0.03, `${p} is not well outside`);
    const samples = [];
    let sampling = true;
    const sampler = (async () => {
      while (sampling) {
        const st = (await api("GET", "/api/state")).json;
        samples.push({ t: Date.now(), mode: st.mode, tool_m: st.tool_m, goal_m: st.goal_m, q_ref_rad: st.q_ref_rad, q_rad: st.q_rad });
        await sleep(50);
      }
    })();
    const a = toPx(start);
    await page.mouse.move(a[0], a[1]);
    await page.mouse.down();
    let from = start;
    const ends = [];
    for (const stop of stops) {
      for (let k = 1; k <= 8; k++) {
        const q = toPx([from[0] + (stop[0] - from[0]) * k / 8, from[1] + (stop[1] - from[1]) * k / 8]);
        await page.mouse.move(q[0], q[1]);
      }
      from = stop;
      // The pointer rests outside: the tool settles on the boundary (the page keeps the teleop
      // stream alive while the button is down).
      const settled = await until("the tool to settle on the boundary", async () => {
        const recent = samples.slice(-10);
        const still = recent.length === 10 && Math.max(...recent.map((x) => dist(x.tool_m, recent[9].tool_m))) < 0.001;
        const tool = recent.length ? recent[recent.length - 1].tool_m : [0, 0];
        const last = recent.length ? recent[recent.length - 1] : {};
        return { ok: still && boundaryDist(w.polygons, tool) < 0.005, tool_m: tool, d: boundaryDist(w.polygons, tool), goal_m: last.goal_m, q_ref_rad: last.q_ref_rad, q_rad: last.q_rad };
      }, 30000);
      // Where the server aims (the clamped goal, the reference) against where the arm is: a tool
      // short of the boundary is either a reference short of the goal or a joint short of it.
      const last = samples[samples.length - 1];
      const lag = last.q_rad.map((q, i) => q - last.q_ref_rad[i]);
      const worst = lag.reduce((w, e, i) => (Math.abs(e) > Math.abs(lag[w]) ? i : w), 0);
      ends.push({ stop, t: Date.now(), tool_m: settled.tool_m, d: settled.d, goal_m: last.goal_m, joint: worst + 1, lag_rad: lag[worst] });
    }
    const tUp = Date.now();
    await page.mouse.up();
    sampling = false;
    await sampler;
    await waitForState(page, (p) => !p.dragging, "the page to end the drag", 20000);
    // From the first teleop sample to the button going up, the server stayed in teleop.
    const first = samples.findIndex((x) => x.mode === "teleop");
    assert.ok(first >= 0, "the server never went into teleop");
    const during = samples.slice(first).filter((x) => x.t < tUp - 100);
    const teleop = during.filter((x) => x.mode === "teleop").length;
    for (const e of ends) {
      const toGoal = e.goal_m ? `${(dist(e.tool_m, e.goal_m) * 1e3).toFixed(2)} mm from the server's goal (${e.goal_m.map((v) => v.toFixed(4))})` : "no goal";
      console.log(`# figure: pointer at (${e.stop}) m outside the region: the tool settled ${(e.d * 1e3).toFixed(2)} mm from the boundary at (${e.tool_m.map((v) => v.toFixed(4))}), ${toGoal}; largest joint error to the reference: joint ${e.joint} ${(e.lag_rad * 1e3).toFixed(1)} mrad`);
    }
    console.log(`# figure: mode teleop in ${teleop} of ${during.length} samples from the first teleop one to the button going up`);
    assert.equal(teleop, during.length, `left teleop during the drag: ${JSON.stringify(during.map((x) => x.mode))}`);
    for (const e of ends) assert.ok(e.d < 0.005, `the tool is ${(e.d * 1e3).toFixed(1)} mm from the boundary`);
    // It slid along the boundary with the pointer, not stopped where the pointer left the region.
    assert.ok(dist(ends[0].tool_m, ends[1].tool_m) > 0.03, `the tool moved only ${dist(ends[0].tool_m, ends[1].tool_m)} m along the boundary`);
    assert.ok(ends[1].tool_m[0] > ends[0].tool_m[0] + 0.03, "the tool did not follow the pointer sideways");
  });
});

describe("a payload change", () => {
  // On the simulated arm: whether the controller holds an arm at rest through a load change is
  // the point, and the stand-in would hold any load.
  before(() => open("sim"));
  after(() => close("workspace-payload-server.log"));

  test("the region is shaded anew when the payload changes, and the arm at rest stays put", async () => {
    const w0 = (await api("GET", "/api/workspace")).json;
    const pay = (await api("GET", "/api/payload")).json;
    let s = await atRest(w0.payload_kg);
    // The heaviest payload: the server announces the new region and the page shades it, and the
    // arm at rest stays where it is (watched for at least STILL_MS after the change).
    const still = toolStill();
    const put = await api("PUT", "/api/payload", { mass_kg: pay.max_kg });
    assert.equal(put.status, 200, put.text);
    const tPut = Date.now();
    const w1 = (await api("GET", "/api/workspace")).json;
    assert.equal(w1.payload_kg, pay.max_kg);
    await waitForState(page, (p) => p.workspace_payload_kg === pay.max_kg, "the page to fetch the new region", 20000);
    const goneAll = PTS.filter((p) => offLines(p) && inside(w0.polygons, p) && !inside(w1.polygons, p) &&
      boundaryDist(w0.polygons, p) > 0.008 && boundaryDist(w1.polygons, p) > 0.008);
    const keptAll = PTS.filter((p) => offLines(p) && inside(w1.polygons, p) && boundaryDist(w1.polygons, p) > 0.008);
    // The page draws a frame or two after the fetch: wait for the picture, not for time. The
    // points the arm covers are left out as it is drawn in each picture (the check stays about
    // the shading, whatever the arm does; the arm's stillness is checked below).
    let goneBare = 0, keptShaded = 0, gone = [], kept = [];
    await until("the new region to be drawn", async () => {
      s = await pageState(page);
      gone = clearOfArm(s, goneAll);
      kept = clearOfArm(s, keptAll);
      assert.ok(gone.length > 20 && kept.length > 20, `${gone.length} points leave the region, ${kept.length} stay`);
      const shown = await shownAt(s, [...gone, ...kept]);
      goneBare = shown.colours.slice(0, gone.length).filter((c) => near(c, BACKGROUND)).length / gone.length;
      keptShaded = shown.colours.slice(gone.length).filter((c) => near(c, REGION)).length / kept.length;
      if (goneBare >= 0.99) fs.writeFileSync(path.join(OUT_DIR, "workspace-heavy.png"), shown.png);
      return { ok: goneBare >= 0.99 && keptShaded >= 0.99, goneBare, keptShaded };
    }, 20000);
    console.log(`# figure: at ${pay.max_kg} kg the region shrank from ${w0.area_m2.toFixed(4)} to ${w1.area_m2.toFixed(4)} m²; ${(goneBare * 100).toFixed(1)} % of ${gone.length} points it lost unshaded, ${(keptShaded * 100).toFixed(1)} % of ${kept.length} it kept shaded`);
    await sleep(Math.max(0, tPut + STILL_MS - Date.now()));
    const moved = await still();
    console.log(`# figure: the tool of the arm at rest moved at most ${(moved * 1e3).toFixed(1)} mm in the ${pay.max_kg} kg payload change (bound ${PAYLOAD_STILL_M * 1e3} mm)`);
    assert.ok(moved <= PAYLOAD_STILL_M, `the arm at rest moved ${(moved * 1e3).toFixed(1)} mm when the payload went to ${pay.max_kg} kg`);
    // And back to the default payload, the arm again staying put.
    const stillBack = toolStill();
    const back = await api("PUT", "/api/payload", { mass_kg: w0.payload_kg });
    assert.equal(back.status, 200, back.text);
    const tBack = Date.now();
    await waitForState(page, (p) => p.workspace_payload_kg === w0.payload_kg, "the page to fetch the first region again", 20000);
    await sleep(Math.max(0, tBack + STILL_MS - Date.now()));
    const movedBack = await stillBack();
    console.log(`# figure: the tool moved at most ${(movedBack * 1e3).toFixed(1)} mm in the change back to ${w0.payload_kg} kg`);
    assert.ok(movedBack <= PAYLOAD_STILL_M, `the arm at rest moved ${(movedBack * 1e3).toFixed(1)} mm when the payload went back to ${w0.payload_kg} kg`);
  });
});
