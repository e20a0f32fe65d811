// Launches Debian's Chromium through playwright-core (never a downloaded browser) with the flags
// that give wgpu a working WebGL2 in headless mode (docs/design.md §6), and reads the console's page
// state (#console-state, JSON) so tests wait on state, not on sleeps.
"use strict";
const fs = require("node:fs");
const os = require("node:os");
const path = require("node:path");
const { chromium } = require("playwright-core");

const CHROMIUM = process.env.CHROMIUM || "/usr/bin/chromium";

// Base flags: headless as root, no network chatter (this machine's network is closed), and
// SwiftShader for WebGL2 (headless Chromium has no WebGPU adapter).
const FLAGS = [
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--disable-dev-shm-usage",
  "--enable-unsafe-swiftshader",
];

// PNEUMARM_E2E_WEBGPU=1: the WebGPU path instead (Vulkan on SwiftShader; docs/design.md §6).
const WEBGPU_FLAGS = FLAGS.filter((f) => f !== "--disable-gpu").concat([
  "--enable-unsafe-webgpu",
  "--enable-features=Vulkan",
  "--use-vulkan=swiftshader",
  "--use-angle=swiftshader",
]);

async function launch() {
  if (!fs.existsSync(CHROMIUM)) {
    throw new Error(`${CHROMIUM} not found: install Debian's chromium (scripts/setup.sh does)`);
  }
  const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), "pneumarm-chromium-"));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    args: process.env.PNEUMARM_E2E_WEBGPU === "1" ? WEBGPU_FLAGS : FLAGS,
    viewport: { width: 1280, height: 800 },
  });
  const close = async () => {
    await context.close();
    fs.rmSync(userDataDir, { recursive: true, force: true });
  };
  return { context, close };
}

async function pageState(page) {
  const text = await page.locator("#console-state").textContent();
  try {
    return JSON.parse(text || "{}");
  } catch {
    return {};
  }
}

// Polls the page state until `pred` holds; fails with the last state seen.
async function waitForState(page, pred, what, timeoutMs = 60000) {
  const t0 = Date.now();
  let last = {};
  while (Date.now() - t0 < timeoutMs) {
    last = await pageState(page);
    if (pred(last)) return last;
    await new Promise((r) => setTimeout(r, 100));
  }
  throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}; last page state: ${JSON.stringify(last)}`);
}

// Chromium with the console of `srv` open, once the page draws the arm on a live link and
// `ready(state)` holds: { page, close }.
async function openConsole(srv, ready = () => true, what = "the arm to be drawn") {
  const b = await launch();
  const page = await b.context.newPage();
  page.on("pageerror", (e) => console.log(`page error: ${e}`));
  await page.goto(srv.base + "/");
  await waitForState(page, (s) => s.arm_drawn && s.link === "open" && !s.stale && ready(s), what, 90000);
  return { page, close: b.close };
}

module.exports = { launch, openConsole, pageState, waitForState, FLAGS };
