#!/usr/bin/env node
// Real-viewer test: opens an MCAP recording (or a live Foxglove WebSocket) in the real
// Foxglove Studio web app (@foxglove/studio-base 1.48.0) inside headless Debian Chromium,
// checks what a user would see, saves screenshots and prints one JSON object of findings.
//
//   node run.mjs --mcap FILE.mcap [--out DIR] [--require LIST] [options]
//   node run.mjs --ws ws://127.0.0.1:8765 [--out DIR] [--require LIST] [options]
//
// See README.md. Exit code: 0 if every required check passed, 1 if one failed, 2 on usage or
// harness errors.
import fs from "node:fs";
import path from "node:path";
import { fileURLToPath } from "node:url";

import { chromium } from "playwright-core";

import { formatSec, readMcapSummary, toRfc3339 } from "./lib/mcap-summary.mjs";
import { startServer } from "./lib/server.mjs";

const HERE = path.dirname(fileURLToPath(import.meta.url));
const CHECKS = ["no_problems", "timeline", "depth_image", "no_missing_transform"];

const USAGE = `usage: node run.mjs (--mcap FILE | --ws ws://HOST:PORT) [options]
  --out DIR            where screenshots and findings.json go (default ./out)
  --require LIST       comma-separated checks that decide the exit code, or "all" (default)
                       or "none"; checks: ${CHECKS.join(", ")}
  --seek TIME          time to open at (ns since epoch or RFC 3339); default: the first
                       message on the depth topic (file mode only)
  --expect-start NS    expected first message time (default: from the MCAP file)
  --expect-end NS      expected last message time (default: from the MCAP file; ignored for ws)
  --layout FILE        layout JSON (default docs/foxglove/vinescan.json)
  --depth-topic TOPIC  (default /depth/image; must match the layout's depth panel)
  --depth-panel ID     panel id of the depth image panel (default ImageViewPanel!depth)
  --scene-panel ID     panel id of the 3D panel (default 3D!scene)
  --timeout-ms N       how long to wait for the depth image (default 60000)
  --settle-ms N        how long the 3D panel's errors must stay unchanged (default 3000)
  --chromium PATH      browser binary (default $CHROMIUM, else /usr/lib/chromium/chromium,
                       else /usr/bin/chromium)
  --viewport WxH       (default 1600x1000)
  --theme light|dark   (default light)
  --no-ws-shim         ws mode: offer only "foxglove.websocket.v1", as Studio 1.48 does; by
                       default the page also offers "foxglove.sdk.v1" (what current Foxglove
                       SDK servers require) and hides the new name from the 1.48 client`;

function parseArgs(argv) {
  const o = {
    out: "out",
    require: "all",
    layout: path.join(HERE, "..", "..", "docs", "foxglove", "vinescan.json"),
    depthTopic: "/depth/image",
    depthPanel: "ImageViewPanel!depth",
    scenePanel: "3D!scene",
    timeoutMs: 60000,
    settleMs: 3000,
    viewport: "1600x1000",
    theme: "light",
    wsShim: true,
  };
  const keys = {
    "--mcap": "mcap", "--ws": "ws", "--out": "out", "--require": "require", "--seek": "seek",
    "--expect-start": "expectStart", "--expect-end": "expectEnd", "--layout": "layout",
    "--depth-topic": "depthTopic", "--depth-panel": "depthPanel", "--scene-panel": "scenePanel",
    "--timeout-ms": "timeoutMs", "--settle-ms": "settleMs", "--chromium": "chromium",
    "--viewport": "viewport", "--theme": "theme",
  };
  for (let i = 0; i < argv.length; i++) {
    let a = argv[i];
    let v;
    if (a === "--no-ws-shim") {
      o.wsShim = false;
      continue;
    }
    if (a === "-h" || a === "--help") {
      console.error(USAGE);
      process.exit(0);
    }
    const eq = a.indexOf("=");
    if (eq > 0) {
      v = a.slice(eq + 1);
      a = a.slice(0, eq);
    }
    const k = keys[a];
    if (!k) throw new Error(`unknown argument ${a}`);
    if (v === undefined) {
      v = argv[++i];
      if (v === undefined) throw new Error(`${a} needs a value`);
    }
    o[k] = v;
  }
  if (!o.mcap === !o.ws) throw new Error("give exactly one of --mcap FILE or --ws URL");
  if (o.ws && !/^wss?:\/\//.test(o.ws)) throw new Error("--ws must be a ws:// or wss:// URL");
  o.timeoutMs = Number(o.timeoutMs);
  o.settleMs = Number(o.settleMs);
  const [w, h] = o.viewport.split("x").map(Number);
  o.viewport = { width: w, height: h };
  o.required =
    o.require === "all" ? [...CHECKS] : o.require === "none" ? [] : o.require.split(",").map((s) => s.trim()).filter(Boolean);
  for (const c of o.required) if (!CHECKS.includes(c)) throw new Error(`unknown check ${c}`);
  return o;
}

/** ns (BigInt) from "123…" (ns) or an RFC 3339 string. */
function parseTime(s) {
  if (s === undefined) return undefined;
  if (/^\d+$/.test(s)) return BigInt(s);
  const m = /^(.*T\d\d:\d\d:\d\d)(?:\.(\d{1,9}))?(Z|[+-]\d\d:\d\d)$/.exec(s);
  if (!m) throw new Error(`bad time ${s}`);
  const ms = Date.parse(`${m[1]}${m[3]}`);
  if (Number.isNaN(ms)) throw new Error(`bad time ${s}`);
  return BigInt(ms) * 1_000_000n + BigInt((m[2] ?? "0").padEnd(9, "0"));
}

function findChromium(explicit) {
  const candidates = [explicit, process.env.CHROMIUM, "/usr/lib/chromium/chromium", "/usr/bin/chromium"].filter(Boolean);
  for (const c of candidates) if (fs.existsSync(c)) return c;
  throw new Error(`no Chromium found (tried ${candidates.join(", ")}); apt-get install chromium or set CHROMIUM`);
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const panelSel = (id) => `[data-testid="panel-mouseenter-container ${id}"]`;

/** What the "Data source" sidebar shows: source, start/end time, duration, problem count. */
async function readDataSourceInfo(page) {
  return await page.evaluate(() => {
    const out = {};
    const labels = [...document.querySelectorAll("span, p, div")].filter(
      (e) => e.children.length === 0 && /^(Current source|Start time|End time|Duration)$/.test(e.textContent.trim()),
    );
    for (const l of labels) {
      // The value's pieces (e.g. date and time) are separate elements: join their texts.
      const box = l.parentElement;
      const parts = [];
      const walk = document.createTreeWalker(box, NodeFilter.SHOW_TEXT);
      for (let n = walk.nextNode(); n; n = walk.nextNode()) {
        if (!l.contains(n) && n.textContent.trim()) parts.push(n.textContent.trim());
      }
      out[l.textContent.trim()] = parts.join(" ");
    }
    const tab = [...document.querySelectorAll('[role="tab"]')].find((t) => t.textContent.trim().startsWith("Problems"));
    out.problemsTabPresent = tab != undefined;
    out.problemCount = tab ? Number(tab.textContent.trim().replace(/^Problems/, "") || "0") : undefined;
    const pt = document.querySelector('[data-testid="PlaybackTime-text"] input');
    out.playbackTime = pt ? pt.value : undefined;
    return out;
  });
}

/**
 * What a canvas screenshot (PNG, decoded by the browser) shows. `background` is the colour
 * behind the canvas (the image is letterboxed in "fit" mode; default: the corner pixel).
 * "drawn" pixels differ from it; "detail" pixels also differ from the commonest drawn colour
 * (e.g. the black of zero depth) and are not on an edge, so a blank or saturated image does not
 * count as a picture.
 */
async function analysePng(page, png, background) {
  return await page.evaluate(async ([b64, background]) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement("canvas");
    c.width = img.width;
    c.height = img.height;
    const ctx = c.getContext("2d");
    ctx.drawImage(img, 0, 0);
    const d = ctx.getImageData(0, 0, c.width, c.height).data;
    const far = (i, r, g, b) => Math.abs(d[i] - r) + Math.abs(d[i + 1] - g) + Math.abs(d[i + 2] - b) > 24;
    const [br, bg, bb] = background ?? [d[0], d[1], d[2]];
    const hist = new Map();
    let drawn = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (!far(i, br, bg, bb)) continue;
      drawn++;
      const k = (d[i] << 16) | (d[i + 1] << 8) | d[i + 2];
      hist.set(k, (hist.get(k) ?? 0) + 1);
    }
    let mode = 0;
    let modeN = -1;
    for (const [k, n] of hist) if (n > modeN) [mode, modeN] = [k, n];
    const mr = mode >> 16, mg = (mode >> 8) & 255, mb = mode & 255;
    // Edges of the drawn area (borders, the image's own edge against the letterbox) don't count:
    // a detail pixel's neighbours 2 px away on all four sides must be drawn too.
    const W = c.width;
    const H = c.height;
    const drawnAt = (x, y) => x >= 0 && y >= 0 && x < W && y < H && far((y * W + x) * 4, br, bg, bb);
    let detail = 0;
    for (let y = 0; y < H; y++) {
      for (let x = 0; x < W; x++) {
        const i = (y * W + x) * 4;
        if (!far(i, br, bg, bb) || !far(i, mr, mg, mb)) continue;
        if (drawnAt(x - 2, y) && drawnAt(x + 2, y) && drawnAt(x, y - 2) && drawnAt(x, y + 2)) detail++;
      }
    }
    const total = d.length / 4;
    const hex = (r, g, b) => `#${((r << 16) | (g << 8) | b).toString(16).padStart(6, "0")}`;
    return {
      width: c.width,
      height: c.height,
      backgroundColour: hex(br, bg, bb),
      commonestDrawnColour: hist.size ? hex(mr, mg, mb) : undefined,
      distinctDrawnColours: hist.size,
      drawnFraction: drawn / total,
      detailFraction: detail / total,
    };
  }, [png.toString("base64"), background]);
}

/** The colour behind a canvas: the first opaque background of it or its ancestors. */
async function backgroundBehind(locator) {
  return await locator.evaluate((el) => {
    for (let e = el; e; e = e.parentElement) {
      const m = /rgba?\((\d+), (\d+), (\d+)(?:, ([\d.]+))?\)/.exec(getComputedStyle(e).backgroundColor);
      if (m && (m[4] === undefined || Number(m[4]) > 0.5)) return [Number(m[1]), Number(m[2]), Number(m[3])];
    }
    return undefined;
  });
}

/** One look at the depth image panel: its text and what its canvas shows. */
async function lookAtImagePanel(page, panelId) {
  const panel = page.locator(panelSel(panelId));
  if ((await panel.count()) === 0) return { present: false };
  const text = (await panel.innerText()).trim();
  const canvases = panel.locator("canvas");
  const n = await canvases.count();
  let best;
  for (let i = 0; i < n; i++) {
    const box = await canvases.nth(i).boundingBox();
    if (box && box.width > 0 && box.height > 0 && (!best || box.width * box.height > best.area)) {
      best = { i, area: box.width * box.height, box };
    }
  }
  const look = { present: true, text: text.slice(0, 300), canvasCount: n };
  if (/Waiting for images|Error:/.test(text) || !best) return look;
  const canvas = canvases.nth(best.i);
  const png = await canvas.screenshot();
  look.canvasBox = best.box;
  look.pixels = await analysePng(page, png, await backgroundBehind(canvas));
  look.png = png;
  return look;
}

/** Opens the 3D panel's settings and reads every error the settings tree shows (by hovering). */
async function read3dErrors(page, panelId) {
  const panel = page.locator(panelSel(panelId));
  if ((await panel.count()) === 0) return { present: false, errors: [] };
  await panel.hover();
  const settingsButton = panel.locator('button:has([data-testid="SettingsIcon"])').first();
  await settingsButton.click({ timeout: 5000 });
  await page.getByText("Panel settings", { exact: false }).first().waitFor({ timeout: 5000 }).catch(() => {});
  await sleep(300);
  // "Transforms (N)": N is the number of coordinate frames the panel knows. Expand it so
  // errors on individual frames are shown too.
  const tfRow = page.getByText(/^Transforms \(\d+\)$/).first();
  let frames;
  if ((await tfRow.count()) > 0) {
    frames = Number(/\((\d+)\)/.exec(await tfRow.innerText())[1]);
    const collapsed = await tfRow.evaluate((el) => {
      for (let e = el, k = 0; e && k < 4; e = e.parentElement, k++) {
        if (e.querySelector('[data-testid="ArrowRightIcon"]')) return true;
        if (e.querySelector('[data-testid="ArrowDropDownIcon"]')) return false;
      }
      return false;
    });
    if (collapsed) {
      await tfRow.click();
      await sleep(300);
    }
  }
  const icons = page.locator("button.MuiIconButton-colorError");
  const n = await icons.count();
  const errors = [];
  for (let i = 0; i < n; i++) {
    const icon = icons.nth(i);
    if (!(await icon.isVisible())) continue;
    await icon.scrollIntoViewIfNeeded().catch(() => {});
    // The row's label: the closest settings-tree row that has text.
    const label = await icon.evaluate((el) => {
      let e = el.parentElement;
      for (let k = 0; k < 6 && e; k++, e = e.parentElement) {
        const t = e.textContent.trim();
        if (t) return t.slice(0, 80);
      }
      return "";
    });
    await icon.hover();
    const tip = page.locator('[role="tooltip"]').last();
    let message = "";
    try {
      await tip.waitFor({ state: "visible", timeout: 2000 });
      message = (await tip.innerText()).trim();
    } catch {
      message = "(no tooltip)";
    }
    errors.push({ node: label, message });
    await page.mouse.move(1, 1);
    await sleep(150);
  }
  return { present: true, frames, errors };
}

async function main() {
  let o;
  try {
    o = parseArgs(process.argv.slice(2));
  } catch (e) {
    console.error(`${e.message}\n${USAGE}`);
    process.exit(2);
  }
  fs.mkdirSync(o.out, { recursive: true });
  const findings = {
    source: o.mcap ? { kind: "file", path: path.resolve(o.mcap) } : { kind: "ws", url: o.ws },
    required: o.required,
    checks: {},
    timings: {},
    screenshots: [],
    console: { errors: [], settingsWarnings: [] },
  };

  // What the file says (or what the caller says to expect).
  let expectStart = parseTime(o.expectStart);
  let expectEnd = o.ws ? undefined : parseTime(o.expectEnd);
  let seek = parseTime(o.seek);
  if (o.mcap) {
    const s = readMcapSummary(o.mcap);
    const depthTimes = s.topicTimes.get(o.depthTopic) ?? [];
    findings.file = {
      size: s.size,
      messageCount: Number(s.statistics?.messageCount ?? 0),
      chunkCount: s.chunkIndexes.length,
      chunksWithoutMessageIndexes: s.emptyChunks,
      firstMessage: s.statistics ? formatSec(s.statistics.messageStartTime) : undefined,
      lastMessage: s.statistics ? formatSec(s.statistics.messageEndTime) : undefined,
      depthFrames: depthTimes.length,
      firstDepthFrame: depthTimes[0] !== undefined ? formatSec(depthTimes[0]) : undefined,
    };
    expectStart ??= s.statistics?.messageStartTime;
    expectEnd ??= s.statistics?.messageEndTime;
    seek ??= depthTimes[0];
  }

  const routes = [
    ["/", path.join(HERE, "index.html")],
    ["/index.html", path.join(HERE, "index.html")],
    ["/main.js", path.join(HERE, "main.js")],
    ["/layout.json", path.resolve(o.layout)],
    ["/node_modules/", path.join(HERE, "node_modules")],
  ];
  let dataPath;
  if (o.mcap) {
    dataPath = `/data/${encodeURIComponent(path.basename(o.mcap))}`;
    routes.push([decodeURIComponent(dataPath), path.resolve(o.mcap)]);
  }
  const srv = await startServer(routes);
  const q = new URLSearchParams();
  if (o.mcap) {
    q.set("ds", "remote-file");
    q.set("ds.url", `${srv.url}${dataPath}`);
    if (seek !== undefined) q.set("time", toRfc3339(seek));
  } else {
    q.set("ds", "foxglove-websocket");
    q.set("ds.url", o.ws);
    if (o.wsShim) q.set("wsShim", "1");
  }
  q.set("theme", o.theme);
  const pageUrl = `${srv.url}/?${q}`;
  findings.pageUrl = pageUrl;
  findings.seek = seek !== undefined ? formatSec(seek) : undefined;

  const executablePath = findChromium(o.chromium);
  const browser = await chromium.launch({
    executablePath,
    headless: true,
    args: [
      "--no-sandbox",
      "--use-angle=swiftshader",
      "--enable-unsafe-swiftshader",
      "--disable-quic",
      "--no-first-run",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
      "--disable-dev-shm-usage",
    ],
  });
  findings.browser = { executablePath, version: browser.version() };
  let exitCode = 2;
  try {
    const context = await browser.newContext({ viewport: o.viewport, deviceScaleFactor: 1 });
    const page = await context.newPage();
    page.on("console", (m) => {
      const t = m.text();
      if (m.type() === "error" && findings.console.errors.length < 30) findings.console.errors.push(t.slice(0, 500));
      if (m.type() === "warning" && /^\[.*\] /.test(t) && !findings.console.settingsWarnings.includes(t)) {
        findings.console.settingsWarnings.push(t.slice(0, 300));
      }
    });
    page.on("pageerror", (e) => {
      if (findings.console.errors.length < 30) findings.console.errors.push(`pageerror: ${String(e).slice(0, 500)}`);
    });
    const shot = async (name) => {
      const p = path.join(o.out, name);
      await page.screenshot({ path: p });
      findings.screenshots.push(p);
    };

    const t0 = Date.now();
    await page.goto(pageUrl, { waitUntil: "load", timeout: 60000 });
    findings.timings.pageLoadMs = Date.now() - t0;
    await page.waitForFunction(() => window.__vinescanMounted || window.__vinescanMountError, undefined, {
      timeout: 60000,
    });
    const mountError = await page.evaluate(() => window.__vinescanMountError);
    if (mountError) throw new Error(`app did not mount: ${mountError}`);
    findings.timings.appMountedMs = Date.now() - t0;

    // (c) depth image drawn: poll until the panel's canvas shows something other than one colour.
    const depth = { pass: false, details: {} };
    let problemsSince;
    let last;
    while (Date.now() - t0 < o.timeoutMs) {
      last = await lookAtImagePanel(page, o.depthPanel);
      if (last.pixels && last.pixels.drawnFraction > 0.01 && last.pixels.detailFraction > 0.005) {
        depth.pass = true;
        findings.timings.pageOpenToDepthImageMs = Date.now() - t0;
        break;
      }
      // Stop early when the player reports problems and nothing gets drawn for a while.
      const info = await readDataSourceInfo(page);
      if (info.problemCount > 0) {
        problemsSince ??= Date.now();
        if (Date.now() - problemsSince > 8000) break;
      }
      await sleep(200);
    }
    if (last?.png) {
      const p = path.join(o.out, "depth-panel.png");
      fs.writeFileSync(p, last.png);
      findings.screenshots.push(p);
    }
    depth.details = {
      panel: o.depthPanel,
      topic: o.depthTopic,
      present: last?.present,
      panelText: last?.text,
      pixels: last?.pixels,
      waitedMs: Date.now() - t0,
    };
    findings.checks.depth_image = depth;
    await sleep(1000); // let the other panels catch up before the overview screenshot
    await shot("01-overview.png");

    // (b) the timeline: Data source sidebar's start/end time vs the file's first/last message.
    const info = await readDataSourceInfo(page);
    const num = (s) => (s ? (/(?:^|\s)(\d+\.\d{9})(?:\s|$)/.exec(s) ?? [])[1] : undefined);
    const shownStart = num(info["Start time"]);
    const shownEnd = num(info["End time"]);
    const tl = {
      shownStart: info["Start time"],
      shownEnd: info["End time"],
      shownDuration: info.Duration,
      playbackTime: info.playbackTime,
      expectedStart: expectStart !== undefined ? formatSec(expectStart) : undefined,
      expectedEnd: expectEnd !== undefined ? formatSec(expectEnd) : undefined,
    };
    let tlPass = shownStart !== undefined && Number(shownStart) > 946684800; // after 2000-01-01
    if (!tlPass) tl.reason = "no plausible start time shown (missing, or before 2000)";
    if (tlPass && expectStart !== undefined && shownStart !== formatSec(expectStart)) {
      tlPass = false;
      tl.reason = "start time differs from the first message";
    }
    if (tlPass && expectEnd !== undefined && shownEnd !== formatSec(expectEnd)) {
      tlPass = false;
      tl.reason = "end time differs from the last message";
    }
    findings.checks.timeline = { pass: tlPass, details: tl };

    // (a) the player's problems: the Problems tab of the Data source sidebar.
    const probs = { pass: false, details: { count: info.problemCount } };
    const tab = page.locator('[role="tab"]', { hasText: "Problems" }).first();
    if ((await tab.count()) > 0) {
      await tab.click();
      await sleep(400);
      const listed = await page.evaluate(() => {
        const none = [...document.querySelectorAll("*")].some(
          (e) => e.children.length === 0 && e.textContent.trim() === "No problems found",
        );
        const items = [...document.querySelectorAll("li .MuiListItemText-root")].map((e) => e.textContent.trim());
        return { none, items };
      });
      probs.details.noProblemsFoundShown = listed.none;
      probs.details.problems = listed.items;
      probs.pass = listed.none && listed.items.length === 0 && !(info.problemCount > 0);
      await shot("02-problems.png");
      await page.locator('[role="tab"]', { hasText: "Topics" }).first().click().catch(() => {});
    } else {
      probs.details.reason = "Problems tab not found (data source sidebar closed or no player)";
    }
    findings.checks.no_problems = probs;

    // (d) the 3D panel: no "Missing transform" in its settings tree (errors stabilised).
    const scene = { pass: false, details: {} };
    try {
      let errs = await read3dErrors(page, o.scenePanel);
      const settleStart = Date.now();
      let stableSince = Date.now();
      while (Date.now() - settleStart < o.settleMs * 4) {
        await sleep(500);
        const again = await read3dErrors(page, o.scenePanel);
        if (JSON.stringify(again.errors) !== JSON.stringify(errs.errors)) {
          errs = again;
          stableSince = Date.now();
        } else if (Date.now() - stableSince >= o.settleMs) {
          break;
        }
      }
      const missing = errs.errors.filter((e) => /Missing transform/i.test(e.message));
      scene.details = {
        panel: o.scenePanel,
        present: errs.present,
        framesKnown: errs.frames,
        errors: errs.errors,
        missingTransform: missing.length,
      };
      // Honest: a panel that received no transforms at all has nothing to complain about.
      scene.pass = errs.present && errs.frames > 0 && missing.length === 0;
      if (!(errs.frames > 0)) scene.details.reason = "the 3D panel knows no coordinate frames (no data reached it)";
      else if (missing.length > 0) scene.details.reason = "the 3D panel reports missing transforms";
      // Screenshot with the first error's tooltip open, if any.
      const first = page.locator("button.MuiIconButton-colorError").first();
      if ((await first.count()) > 0) await first.hover().catch(() => {});
      await sleep(300);
      await shot("03-3d-settings.png");
    } catch (e) {
      scene.details.error = String(e);
    }
    findings.checks.no_missing_transform = scene;

    if (o.ws) findings.websocket = await page.evaluate(() => window.__vinescanWs).catch(() => undefined);

    const failed = o.required.filter((c) => !findings.checks[c]?.pass);
    findings.allRequiredPassed = failed.length === 0;
    findings.failedRequired = failed;
    exitCode = failed.length === 0 ? 0 : 1;
  } catch (e) {
    findings.harnessError = String(e && e.stack ? e.stack : e);
    exitCode = 2;
  } finally {
    findings.http = {
      requests: srv.log.length,
      dataRequests: srv.log.filter((e) => e.path.startsWith("/data/")).map((e) => `${e.method} ${e.range ?? "-"} ${e.status}`),
      notFound: srv.log.filter((e) => e.status === 404).map((e) => e.path),
    };
    await browser.close().catch(() => {});
    srv.server.close();
  }
  fs.writeFileSync(path.join(o.out, "findings.json"), JSON.stringify(findings, null, 2));
  process.stdout.write(`${JSON.stringify(findings)}\n`);
  process.exit(exitCode);
}

main().catch((e) => {
  console.error(e);
  process.exit(2);
});
