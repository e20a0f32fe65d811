// The console's figures (docs/results.md): wasm size raw and gzip, time from page load to the
// first drawn arm, and the frame rate in headless Chromium while the arm moves. `npm run bench`
// (after `cargo xtask web` and a release build of the server). Bounded: about a minute.
"use strict";
const fs = require("node:fs");
const path = require("node:path");
const zlib = require("node:zlib");
const { launch, pageState, waitForState } = require("./browser.js");
const { startServer, sleep, WEB_DIR } = require("./server.js");

const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];

(async () => {
  const wasm = fs.readFileSync(path.join(WEB_DIR, "pneumarm_console_bg.wasm"));
  const gz = zlib.gzipSync(wasm, { level: 9 }).length;
  console.log(`wasm: ${(wasm.length / 1e6).toFixed(2)} MB raw, ${(gz / 1e6).toFixed(2)} MB gzip -9 (goal <= 3 MB gzip)`);

  const srv = await startServer();
  const { context, close } = await launch();
  try {
    const page = await context.newPage();
    const loads = [];
    for (let i = 0; i < 3; i++) {
      await page.goto(srv.base + "/?load=" + i);
      const s = await waitForState(page, (s) => s.arm_drawn && !s.stale, "the arm", 90000);
      loads.push(s.first_arm_ms);
    }
    console.log(`first drawn arm after navigation start: median ${median(loads).toFixed(0)} ms of ${loads.map((x) => x.toFixed(0)).join(", ")} ms`);

    // The arm moves between two goals for 10 s while the page draws.
    const goals = [[0.15, 0.45], [-0.15, 0.45]];
    const f0 = (await pageState(page)).frames;
    const t0 = Date.now();
    let i = 0;
    while (Date.now() - t0 < 10000) {
      await srv.api("POST", "/api/goal", { x_m: goals[i % 2][0], y_m: goals[i % 2][1], duration_s: 1.0 });
      i++;
      await sleep(1250);
    }
    const f1 = (await pageState(page)).frames;
    const secs = (Date.now() - t0) / 1000;
    console.log(`frame rate while the arm moves (1280x800, ${process.env.PNEUMARM_E2E_WEBGPU === "1" ? "WebGPU on Vulkan/SwiftShader" : "WebGL2 on SwiftShader"}): ${((f1 - f0) / secs).toFixed(1)} frames/s (${f1 - f0} frames in ${secs.toFixed(1)} s, ${i} goals)`);
    const s = await pageState(page);
    console.log(`ping round trip seen by the page: ${s.latency_ms === null ? "-" : s.latency_ms.toFixed(1) + " ms"} (it includes the wait for the page's frame)`);
  } finally {
    await close();
    await srv.stop();
  }
})().catch((e) => {
  console.error(e);
  process.exit(1);
});
