// The browser check: opens the demo served on 127.0.0.1 in Debian's headless Chromium (WebGL2 on
// SwiftShader), waits until the app reports processed frame pairs, fails on any console error or
// uncaught exception, takes a screenshot and checks that every marker colour is on it.
//
// Usage: node web/check.mjs URL [SCREENSHOT.png]   (exit 0: passed)
import { chromium } from "playwright-core";

const url = process.argv[2] ?? "http://127.0.0.1:8080/";
const screenshot = process.argv[3] ?? "web/dist/check.png";
const FRAMES_WANTED = 5;
const TIMEOUT_MS = 300_000;

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
  args: [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
  ],
});
const errors = [];
let failed = false;
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.on("console", (message) => {
    const text = message.text();
    if (message.type() === "error") {
      errors.push(`console error: ${text}`);
    }
    if (/armsight|panicked|error/i.test(text)) {
      console.log(`[page ${message.type()}] ${text}`);
    }
  });
  page.on("pageerror", (error) => errors.push(`uncaught: ${error.message}`));

  const started = Date.now();
  await page.goto(url);

  let first = null;
  while (Date.now() - started < TIMEOUT_MS && errors.length === 0) {
    const frames = Number(await page.evaluate(() => document.body.dataset.frames ?? "0"));
    if (frames > 0 && first === null) {
      // The page's own stamp (its clock from navigation start); this loop only polls.
      const stamp = await page.evaluate(() => document.body.dataset.firstFrameMs);
      first = stamp ? Number(stamp) / 1000 : (Date.now() - started) / 1000;
      console.log(`check: first frame pair processed ${first.toFixed(2)} s after opening the page`);
    }
    if (frames >= FRAMES_WANTED) {
      break;
    }
    await page.waitForTimeout(500);
  }
  // Asked only now: a WebGL context of its own during the start would take CPU from the page's.
  const renderer = await page.evaluate(() => {
    const gl = document.createElement("canvas").getContext("webgl2");
    const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
    return gl ? (info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : "webgl2") : "no webgl2";
  });
  console.log(`check: renderer ${renderer}; page address now ${page.url()}`);
  const status = await page.evaluate(() => document.getElementById("status")?.textContent ?? "");
  const frames = Number(await page.evaluate(() => document.body.dataset.frames ?? "0"));
  console.log(`check: status "${status}"`);
  if (frames < FRAMES_WANTED) {
    errors.push(`only ${frames} frame pairs processed in ${TIMEOUT_MS / 1000} s`);
  }

  // The page's controls: a step while paused processes exactly one more frame pair; the joints
  // by hand move the commanded pose; the class overlay and the error plot draw.
  const frameCount = async () => Number(await page.evaluate(() => document.body.dataset.frames));
  await page.click("#pause");
  await page.waitForTimeout(1500);
  const before = await frameCount();
  await page.click("#step");
  const stepStarted = Date.now();
  while ((await frameCount()) === before && Date.now() - stepStarted < 30_000) {
    await page.waitForTimeout(250);
  }
  await page.waitForTimeout(1500);
  const after = await frameCount();
  console.log(`check: one step while paused: ${before} -> ${after} frame pairs`);
  if (after !== before + 1) errors.push(`a step processed ${after - before} frame pairs, not 1`);

  await page.check("#manual");
  await page.$eval("#sliders input", (s) => {
    s.value = "0.6";
    s.dispatchEvent(new Event("input"));
  });
  await page.click("#pause");
  const manualStarted = Date.now();
  let commanded = [];
  while (Date.now() - manualStarted < 60_000) {
    commanded = (await page.evaluate(() => document.body.dataset.commanded ?? "")).split(",").map(Number);
    if (Math.abs(commanded[0] - 0.6) < 0.01) break;
    await page.waitForTimeout(500);
  }
  console.log(`check: joint1 set by hand to 0.6, commanded ${commanded[0]}`);
  if (!(Math.abs(commanded[0] - 0.6) < 0.01)) errors.push(`joint1 by hand: commanded ${commanded[0]}, not 0.6`);

  await page.check("[data-overlay=classes]");
  await page.waitForTimeout(3000);
  const drawn = await page.evaluate(() => {
    const lit = (id) => {
      const c = document.getElementById(id);
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 120) n += 1;
      return n;
    };
    return { plot: lit("plot"), camera1: lit("camera1") };
  });
  console.log(`check: bright pixels on the error plot ${drawn.plot}, on camera1 ${drawn.camera1}`);
  if (drawn.plot < 50) errors.push(`the error plot is empty (${drawn.plot} bright pixels)`);

  const png = await page.screenshot({ path: screenshot });
  console.log(`check: screenshot ${screenshot}`);
  // Count the marker colours on the screenshot, decoded by the page itself. A pixel counts for a
  // colour when its chromaticity (rgb over the largest channel) is near the colour's.
  const counts = await page.evaluate(async (b64) => {
    const image = new Image();
    image.src = `data:image/png;base64,${b64}`;
    await image.decode();
    const canvas = document.createElement("canvas");
    canvas.width = image.width;
    canvas.height = image.height;
    const context = canvas.getContext("2d");
    context.drawImage(image, 0, 0);
    const data = context.getImageData(0, 0, image.width, image.height).data;
    const colours = {
      green: [0, 1, 0], yellow: [1, 1, 0], blue: [0, 0, 1], red: [1, 0, 0], orange: [1, 0.5, 0],
    };
    const linear = (c) => {
      const s = c / 255;
      return s <= 0.04045 ? s / 12.92 : Math.pow((s + 0.055) / 1.055, 2.4);
    };
    const counts = Object.fromEntries(Object.keys(colours).map((k) => [k, 0]));
    for (let i = 0; i < data.length; i += 4) {
      const rgb = [linear(data[i]), linear(data[i + 1]), linear(data[i + 2])];
      const m = Math.max(...rgb);
      if (m < 0.01) continue;
      for (const [name, c] of Object.entries(colours)) {
        if (rgb.every((v, k) => Math.abs(v / m - c[k]) < 0.2)) counts[name] += 1;
      }
    }
    return counts;
  }, png.toString("base64"));
  console.log(`check: marker-colour pixels on the screenshot ${JSON.stringify(counts)}`);
  for (const [name, n] of Object.entries(counts)) {
    if (n < 30) errors.push(`too few ${name} pixels on the screenshot (${n})`);
  }
} catch (e) {
  errors.push(`check failed: ${e}`);
} finally {
  await browser.close();
}
if (errors.length > 0) {
  failed = true;
  for (const e of errors) console.error(`check: ${e}`);
}
console.log(failed ? "check: FAILED" : "check: passed");
process.exit(failed ? 1 : 0);
