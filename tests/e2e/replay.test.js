// End-to-end test of the console's replay time bar: the real `pneumarm serve` records a few
// seconds of a moving arm, `pneumarm replay` serves that file, and the console it serves, in
// headless Chromium, shows the time bar; clicks on it pause, seek (a click and a drag on the bar)
// and play the replay, which the server's `GET /api/replay` and `GET /api/state` confirm and the
// page's drawn state follows.
//
// Needs what console.test.js needs (server.js: PNEUMARM_BIN, PNEUMARM_WEB_DIR, PNEUMARM_E2E_PLANT).
"use strict";
const { test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const fs = require("node:fs");
const os = require("node:os");
const path = require("node:path");
const { launch, pageState, waitForState } = require("./browser.js");
const { startServer, until, PLANT } = require("./server.js");

const OUT_DIR = path.join(__dirname, "out");

let dir, replay, closeBrowser, page;
const logs = [];

// Records about 10 s (5000 cycles at 500 Hz) of the arm moving to a goal and holding into `file`.
async function record(file) {
  const live = await startServer({ command: ["serve", "--plant", PLANT, "--record", file] });
  try {
    const from = (await live.api("GET", "/api/state")).json.cycle;
    const goal = await live.api("POST", "/api/goal", { x_m: 0.1, y_m: 0.5 });
    assert.equal(goal.status, 202, goal.text);
    await until("5000 cycles recorded", async () => {
      const st = (await live.api("GET", "/api/state")).json;
      return { ok: st.cycle >= from + 5000, cycle: st.cycle };
    }, 60000);
    const stopped = await live.api("DELETE", "/api/recording");
    assert.equal(stopped.status, 200, stopped.text);
  } finally {
    await live.stop();
    logs.push(live.log);
  }
}

before(async () => {
  fs.mkdirSync(OUT_DIR, { recursive: true });
  dir = fs.mkdtempSync(path.join(os.tmpdir(), "pneumarm-replay-e2e-"));
  const file = path.join(dir, "run.mcap");
  await record(file);
  replay = await startServer({ command: ["replay", file] });
  const b = await launch();
  closeBrowser = b.close;
  page = await b.context.newPage();
  page.on("pageerror", (e) => console.log(`page error: ${e}`));
  await page.goto(replay.base + "/");
  await waitForState(page, (s) => s.arm_drawn && s.link === "open" && s.replay && s.replay.bar_px,
    "the arm and the replay's time bar", 90000);
});

after(async () => {
  if (closeBrowser) await closeBrowser().catch(() => {});
  if (replay) {
    await replay.stop();
    logs.push(replay.log);
  }
  fs.writeFileSync(path.join(OUT_DIR, "replay-server.log"), logs.join("\n---- replay ----\n"));
  if (dir) fs.rmSync(dir, { recursive: true, force: true });
});

const server = async () => (await replay.api("GET", "/api/replay")).json;

// The point of the bar at fraction `f` of its length.
const onBar = (s, f) => [s.replay.bar_px[0] + f * (s.replay.bar_px[1] - s.replay.bar_px[0]), s.replay.bar_px[2]];

// The bar's resolution: one pixel of it, s (a click lands within a pixel or two).
const pixelS = (s) => s.replay.duration_s / (s.replay.bar_px[1] - s.replay.bar_px[0]);

// egui acts on a press where the pointer already hovers: move there, let a frame or two draw,
// then click.
async function clickAt(px) {
  const { frames } = await pageState(page);
  await page.mouse.move(px[0], px[1]);
  await waitForState(page, (p) => p.frames >= frames + 2, "frames after the pointer moved", 20000);
  await page.mouse.click(px[0], px[1]);
}

// Clicks Play/Pause and waits until the server and the page agree it plays (`playing`) or not.
async function playPause(playing) {
  const s = await pageState(page);
  await clickAt(s.replay.button_px);
  await until(`the server ${playing ? "playing" : "paused"}`, async () => {
    const r = await server();
    return { ok: r.playing === playing, r };
  }, 20000);
  return waitForState(page, (p) => p.replay.playing === playing, "the bar to show it", 20000);
}

// After a seek while paused: the server stands near `want_s`, the page shows that position, and
// the state the page draws is the one the server serves there (once `GET /api/replay` shows a
// position, `GET /api/state` serves the state due there: docs/api.md, `POST /api/replay`).
async function expectAt(want_s, tolerance_s) {
  const st = await until(`the server at ${want_s.toFixed(2)} s`, async () => {
    const r = await server();
    return { ok: Math.abs(r.t_s - want_s) <= tolerance_s && !r.playing, r };
  }, 20000);
  const served = (await replay.api("GET", "/api/state")).json;
  const shown = await waitForState(page,
    (p) => p.time_s === served.time_s && Math.abs(p.replay.t_s - st.r.t_s) < 1e-6,
    `the page to show the state at ${st.r.t_s} s (server time ${served.time_s})`, 20000);
  return { server: st.r, served, shown };
}

test("the console shows a time bar for a replay: seek by drag and by click, play, pause", async () => {
  const info = await server();
  assert.ok(info.duration_s > 6, `recorded ${info.duration_s} s`);
  // A known start: the replay plays from its start once served, and may have reached its end
  // while the page loaded (the page's bar shows what it last heard). Paused at the start through
  // the API, and the bar shows it, before the bar is used.
  for (const body of [{ action: "pause" }, { action: "seek", t_s: 0 }]) {
    const r = await replay.api("POST", "/api/replay", body);
    assert.equal(r.status, 200, r.text);
  }
  const s0 = await waitForState(page, (p) => p.replay && !p.replay.playing && p.replay.t_s < 1e-6,
    "the bar to show the replay paused at its start", 20000);
  assert.ok(Math.abs(s0.replay.duration_s - info.duration_s) < 1e-9);

  // Play and pause with the bar's button: the server follows.
  await playPause(true);
  await until("the server plays", async () => {
    const r = await server();
    return { ok: r.t_s > 0.3, r };
  }, 20000);
  await playPause(false);

  // Seek with a drag along the bar to three quarters.
  let s = await pageState(page);
  const [from, to] = [onBar(s, 0.3), onBar(s, 0.75)];
  await page.mouse.move(...from);
  await waitForState(page, (p) => p.frames >= s.frames + 2, "frames after the pointer moved", 20000);
  await page.mouse.down();
  for (let k = 1; k <= 10; k++) {
    await page.mouse.move(from[0] + (k / 10) * (to[0] - from[0]), from[1]);
  }
  await page.mouse.up();
  const three = await expectAt(0.75 * info.duration_s, 3 * pixelS(s));
  console.log(`# replay: drag to 75 % → server t_s ${three.server.t_s.toFixed(3)} of ${info.duration_s.toFixed(3)} s`);

  // Seek with a click at a tenth: an earlier position shows an earlier state.
  s = await pageState(page);
  await clickAt(onBar(s, 0.1));
  const tenth = await expectAt(0.1 * info.duration_s, 3 * pixelS(s));
  assert.ok(tenth.served.time_s < three.served.time_s, "an earlier position shows an earlier state");

  // Play: the server and the page move on from there.
  await playPause(true);
  await until("the server plays on", async () => {
    const r = await server();
    return { ok: r.t_s > tenth.server.t_s + 0.3, r };
  }, 20000);
  await waitForState(page, (p) => p.time_s > tenth.served.time_s, "the page to play on", 20000);

  // Pause before the end: the position stands (two reads agree exactly) and the page shows the
  // state the server serves there.
  await playPause(false);
  const [a, b] = [await server(), await server()];
  assert.equal(a.t_s, b.t_s, "paused: the position does not move");
  assert.ok(a.t_s < info.duration_s, `paused at ${a.t_s} s, before the end`);
  await expectAt(a.t_s, 1e-9);

  // Arm commands stay refused in a replay.
  const goal = await replay.api("POST", "/api/goal", { x_m: 0.1, y_m: 0.5 });
  assert.equal(goal.status, 409);
});
