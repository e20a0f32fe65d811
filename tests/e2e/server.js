// Starts the real `pneumarm serve` on 127.0.0.1 port 0 for the browser tests and the bench, and
// talks to its REST API.
"use strict";
const { spawn } = require("node:child_process");
const fs = require("node:fs");
const os = require("node:os");
const path = require("node:path");

const ROOT = path.resolve(__dirname, "../..");
// A debug build cannot hold the 500 Hz loop, and the simulated arm then shakes: use release.
const BIN = process.env.PNEUMARM_BIN || path.join(ROOT, "target/release/pneumarm");
const WEB_DIR = process.env.PNEUMARM_WEB_DIR || path.join(ROOT, "web-dist");
// The plant behind the server: `sim` (the simulated arm on the truth plant of assets/arm.toml
// [sim.truth], what `pneumarm serve` runs, under its default controller) unless
// PNEUMARM_E2E_PLANT names another: `ideal` (the first-order stand-in the server ships for tests:
// it reaches every goal exactly and never falls) tells a console or API fault from the arm's.
const PLANT = process.env.PNEUMARM_E2E_PLANT || "sim";

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
// A sleep for the losing side of a race: it does not keep node alive once the race is decided
// (a plain 60 s timer left pending would hold every test run open for a minute).
const raceSleep = (ms) => new Promise((r) => setTimeout(r, ms).unref());

// Whether `method path` needs the operator lease.
function needsLease(method, p) {
  const path = p.split("?")[0];
  return (method === "POST" && ["/api/goal", "/api/joints", "/api/reset", "/api/replay", "/api/recording"].includes(path))
    || (method === "PUT" && ["/api/controller", "/api/payload"].includes(path))
    || (method === "DELETE" && path === "/api/recording");
}

async function until(what, fn, timeoutMs) {
  const t0 = Date.now();
  let last;
  while (Date.now() - t0 < timeoutMs) {
    last = await fn();
    if (last.ok) return last;
    await sleep(100);
  }
  throw new Error(`timed out after ${timeoutMs} ms: ${what}; last: ${JSON.stringify(last)}`);
}

// `addr`: where to listen (port 0 by default: the server picks a free one; a test that restarts
// the server passes the first one's address so the console's reconnect finds it again).
// `command`: the subcommand and its own arguments (default `serve --plant PLANT`; `["replay",
// FILE]` serves a recording). `args`: more arguments after them (`["--config", FILE]`).
async function startServer({ addr = "127.0.0.1:0", command = ["serve", "--plant", PLANT], args = [] } = {}) {
  for (const f of [BIN, path.join(WEB_DIR, "index.html")]) {
    if (!fs.existsSync(f)) throw new Error(`${f} is missing: build it first (scripts/test.sh does)`);
  }
  const srv = { log: "", base: null };
  // The server prints the address it listens on as its first stdout line.
  srv.child = spawn(BIN, [...command, "--addr", addr, "--web-dir", WEB_DIR, ...args], {
    stdio: ["ignore", "pipe", "pipe"],
    env: { ...process.env, RUST_LOG: process.env.RUST_LOG || "info" },
  });
  const exited = new Promise((r) => srv.child.on("exit", (code) => r(code)));
  const listening = new Promise((resolve) => {
    srv.child.stdout.on("data", (d) => {
      srv.log += d;
      const m = /listening on (http:\/\/[0-9.:]+)/.exec(srv.log);
      if (m) resolve(m[1]);
    });
  });
  srv.child.stderr.on("data", (d) => { srv.log += d; });
  srv.base = await Promise.race([
    listening,
    exited.then((code) => { throw new Error(`the server exited (${code}):\n${srv.log}`); }),
    raceSleep(60000).then(() => { throw new Error(`the server printed no address in 60 s:\n${srv.log}`); }),
  ]);
  const call = async (method, p, body, headers = {}) => {
    const res = await fetch(srv.base + p, {
      method,
      headers: body ? { "content-type": "application/json", ...headers } : headers,
      body: body ? JSON.stringify(body) : undefined,
    });
    const text = await res.text();
    let json = null;
    try { json = JSON.parse(text); } catch { /* not JSON: keep the text */ }
    return { status: res.status, json, text };
  };
  // A motion or mode command (docs/api.md, "The operator lease") takes the lease for itself and
  // returns it at once, so that the console under test finds it free again.
  srv.api = async (method, p, body) => {
    if (!needsLease(method, p)) return call(method, p, body);
    const grant = await call("POST", "/api/lease/take", { client: "e2e" });
    const lease = { "x-pneumarm-lease": grant.json.lease_id };
    const answer = await call(method, p, body, lease);
    await call("DELETE", "/api/lease", undefined, lease);
    return answer;
  };
  srv.stop = async () => {
    if (srv.child.exitCode !== null) return;
    srv.child.kill("SIGINT");
    const done = await Promise.race([exited.then(() => true), raceSleep(5000).then(() => false)]);
    if (!done) srv.child.kill("SIGKILL");
  };
  await until("the server's /api/health", async () => {
    try { return { ok: (await srv.api("GET", "/api/health")).status === 200 }; } catch (e) { return { ok: false, e: String(e) }; }
  }, 30000);
  return srv;
}

// A copy of assets/arm.toml with the `key = value` lines of `values` ({ key: value }) set, in a new
// temporary directory (pass `--config FILE` to the server): { file, remove }. Throws when a key has
// no line of its own.
function armConfig(values) {
  let text = fs.readFileSync(path.join(ROOT, "assets/arm.toml"), "utf8");
  for (const [key, value] of Object.entries(values)) {
    const line = new RegExp(`^${key} = .*$`, "m");
    if (!line.test(text)) throw new Error(`assets/arm.toml has no ${key} line`);
    text = text.replace(line, `${key} = ${value}`);
  }
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), "pneumarm-e2e-config-"));
  const file = path.join(dir, "arm.toml");
  fs.writeFileSync(file, text);
  return { file, remove: () => fs.rmSync(dir, { recursive: true, force: true }) };
}

module.exports = { startServer, armConfig, until, sleep, ROOT, WEB_DIR, PLANT };
