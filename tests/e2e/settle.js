// How long the arm behind `pneumarm serve` takes to bring the tool to the goals the browser test
// clicks (docs/results.md, "Console").
// `npm run settle` (PNEUMARM_E2E_PLANT=sim|ideal, default sim as for the tests); a release server
// build first.
// Prints, per goal, the distance left after 1, 2, 4 and 8 s, and the time after which the tool
// stays within 3 mm of the goal with the server in `holding` (what the click test waits for).
// Each goal is watched for 10 s: about a minute in all.
"use strict";
const { startServer, sleep, PLANT } = require("./server.js");

// The click test's first candidates, and back to the upright arm's side.
const GOALS = [[0.2, 0.4], [0.15, 0.45], [-0.15, 0.45], [0, 0.5]];
const TOL_M = 0.003;
const WATCH_S = 10;

(async () => {
  const srv = await startServer();
  try {
    for (const [x, y] of GOALS) {
      const r = await srv.api("POST", "/api/goal", { x_m: x, y_m: y });
      if (r.status >= 300) {
        console.log(`goal (${x}, ${y}) m: refused ${r.status} ${r.text}`);
        continue;
      }
      const t0 = Date.now();
      const trace = [];
      while ((Date.now() - t0) / 1000 < WATCH_S) {
        const st = (await srv.api("GET", "/api/state")).json;
        trace.push({ secs: (Date.now() - t0) / 1000, d: Math.hypot(st.tool_m[0] - x, st.tool_m[1] - y), mode: st.mode });
        await sleep(50);
      }
      // Settled: within the tolerance and holding from then on, to the end of the watch.
      let settled = null;
      for (let i = trace.length - 1; i >= 0 && trace[i].d < TOL_M && trace[i].mode === "holding"; i--) settled = trace[i].secs;
      const at = (secs) => trace.find((p) => p.secs >= secs);
      const mm = (p) => (p ? (p.d * 1e3).toFixed(1) : "-");
      const lastMax = Math.max(...trace.filter((p) => p.secs > WATCH_S - 2).map((p) => p.d));
      console.log(`plant ${PLANT}, goal (${x}, ${y}) m: ${mm(at(1))} / ${mm(at(2))} / ${mm(at(4))} / ${mm(at(8))} mm left after 1 / 2 / 4 / 8 s, ` +
        `at most ${(lastMax * 1e3).toFixed(1)} mm in the last 2 s; ` +
        (settled === null ? `not settled within ${TOL_M * 1e3} mm in ${WATCH_S} s` : `settled within ${TOL_M * 1e3} mm (and holding) after ${settled.toFixed(1)} s`));
    }
  } finally {
    await srv.stop();
  }
})().catch((e) => {
  console.error(e);
  process.exit(1);
});
