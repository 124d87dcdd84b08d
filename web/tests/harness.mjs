// Test plumbing: start the server under test (the real `cloudpilot demo`, or the
// fake with FAKE=1), read the dashboard URL it prints, launch the system Chromium
// through playwright-core, and tear everything down, with bounded waits.

import { spawn } from 'node:child_process';
import crypto from 'node:crypto';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { after, before } from 'node:test';
import { chromium } from 'playwright-core';

export const REPO_ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..');
export const OUT_DIR = path.join(REPO_ROOT, 'web', 'tests', 'out');
const CHROMIUM = process.env.CHROMIUM_BIN || '/usr/bin/chromium';
const DASHBOARD_LINE = /dashboard:\s+(http:\/\/\S+)/;

/** Resolves with `promise`, or rejects after `ms` with `what` in the message. */
export function within(ms, what, promise) {
  let timer;
  return Promise.race([
    promise,
    new Promise((_, reject) => { timer = setTimeout(() => reject(new Error(`timed out after ${ms} ms: ${what}`)), ms); }),
  ]).finally(() => clearTimeout(timer));
}

/** Polls `fn` until it returns a truthy value (returned), or fails after `ms`. */
export async function poll(ms, what, fn, everyMs = 200) {
  const end = Date.now() + ms;
  let last;
  for (;;) {
    try {
      last = await fn();
      if (last) return last;
    } catch (e) {
      last = e;
    }
    if (Date.now() > end) throw new Error(`timed out after ${ms} ms waiting for ${what} (last: ${last instanceof Error ? last.message : JSON.stringify(last)})`);
    await new Promise((r) => setTimeout(r, everyMs));
  }
}

/**
 * Starts the server: `$CLOUDPILOT_BIN demo ...` (default target/release/cloudpilot), or
 * the fake when FAKE=1. The real binary runs in a fresh temporary directory with no
 * `web/` beside it, so every browser test loads the dashboard built into the binary,
 * as an installed binary or a service manager would run it.
 * Returns {url, token, origin, proc, stop(), output()}.
 */
export async function startServer({ uavs = 3, durationSecs = 120, extraArgs = [] } = {}) {
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'cloudpilot-web-'));
  const token = crypto.randomBytes(16).toString('hex');
  const args = ['demo', '--uavs', String(uavs), '--duration', String(durationSecs),
    '--addr', '127.0.0.1:0', '--db', path.join(tmp, 't.db'), '--token', token, ...extraArgs];
  // CLOUDPILOT_WEB=web serves the dashboard from disk instead of the binary's copy
  // (edit the page, rerun the tests, no rebuild).
  if (process.env.CLOUDPILOT_WEB) args.push('--web', path.resolve(REPO_ROOT, process.env.CLOUDPILOT_WEB));
  let cmd;
  let argv;
  if (process.env.FAKE === '1') {
    cmd = process.execPath;
    argv = [path.join(REPO_ROOT, 'web', 'tests', 'fake_server.mjs'), ...args];
  } else {
    cmd = path.resolve(REPO_ROOT, process.env.CLOUDPILOT_BIN || 'target/release/cloudpilot');
    if (!fs.existsSync(cmd)) {
      throw new Error(`no server binary at ${cmd}: build it (cargo build --release), set CLOUDPILOT_BIN, or run with FAKE=1`);
    }
    argv = args;
  }
  const proc = spawn(cmd, argv, { cwd: tmp, stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, RUST_LOG: process.env.RUST_LOG || 'warn' } });
  let out = '';
  let err = '';
  proc.stderr.on('data', (d) => { err = (err + d).slice(-20000); });
  const url = await within(90000, 'the server to print its dashboard URL', new Promise((resolve, reject) => {
    proc.stdout.on('data', (d) => {
      out += d;
      const m = out.match(DASHBOARD_LINE);
      if (m) resolve(m[1]);
    });
    proc.on('exit', (code) => reject(new Error(`the server exited (${code}) before printing its URL:\n${out}\n${err}`)));
    proc.on('error', reject);
  })).catch((e) => { proc.kill('SIGKILL'); throw e; });
  const origin = new URL(url).origin;

  const stop = async () => {
    if (proc.exitCode !== null || proc.signalCode !== null) return;
    const exited = new Promise((r) => proc.once('exit', r));
    proc.kill('SIGINT');
    try {
      await within(15000, 'the server to shut down', exited);
    } catch {
      proc.kill('SIGKILL');
      await within(5000, 'the killed server to exit', exited).catch(() => {});
    }
    fs.rmSync(tmp, { recursive: true, force: true });
  };
  return { url, token, origin, proc, stop, output: () => `${out}\n${err}` };
}

/** The REST API with the operator token, for checks independent of the UI. */
export function rest(server) {
  return async (method, p, body) => {
    const res = await fetch(server.origin + p, {
      method,
      headers: { Authorization: `Bearer ${server.token}`, ...(body ? { 'Content-Type': 'application/json' } : {}) },
      body: body ? JSON.stringify(body) : undefined,
      signal: AbortSignal.timeout(10000),
    });
    const text = await res.text();
    let json = null;
    try { json = text ? JSON.parse(text) : null; } catch { /* not JSON */ }
    return { status: res.status, json, text };
  };
}

/**
 * Launches the system Chromium (never a downloaded one) on a fresh profile directory
 * (playwright takes the profile as `launchPersistentContext`'s first argument, which
 * becomes `--user-data-dir`). Returns {context, close()}.
 */
export async function launchBrowser({ viewport = { width: 1440, height: 1000 } } = {}) {
  if (!fs.existsSync(CHROMIUM)) throw new Error(`no browser at ${CHROMIUM}: run .ci/browser-tests or apt-get install chromium`);
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'cloudpilot-chromium-'));
  const context = await within(60000, 'chromium to start', chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    viewport,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  }));
  const close = async () => {
    await within(15000, 'chromium to close', context.close()).catch(() => {});
    fs.rmSync(profile, { recursive: true, force: true });
  };
  return { context, close };
}

/**
 * The set-up and teardown every browser test file shares, registered as the calling
 * `describe`'s `before` and `after` hooks: start the demo (`startServer`'s options),
 * open the dashboard in Chromium at `viewport`, collect the page's script errors in
 * `page.errors`, and at the end screenshot a failure to `OUT_DIR/failureShot`, close
 * the browser and stop the server. `onPage(page)` runs before the page loads (to
 * watch its sockets). Returns the object the hooks fill in:
 * {server, api, browser, page, startSecs} (startSecs: how long the demo took to print
 * its URL).
 */
export function withDashboard({
  uavs = 3, durationSecs = 120, extraArgs = [], viewport = { width: 1440, height: 1000 },
  failureShot = 'failure.png', onPage = null,
} = {}) {
  const d = { server: null, api: null, browser: null, page: null, startSecs: null };
  before(async () => {
    fs.mkdirSync(OUT_DIR, { recursive: true });
    const t0 = Date.now();
    d.server = await startServer({ uavs, durationSecs, extraArgs });
    d.startSecs = (Date.now() - t0) / 1000;
    d.api = rest(d.server);
    try {
      d.browser = await launchBrowser({ viewport });
      const page = d.browser.context.pages()[0] || (await d.browser.context.newPage());
      page.setDefaultTimeout(15000);
      page.errors = [];
      page.on('pageerror', (e) => page.errors.push(e));
      if (onPage) onPage(page);
      d.page = page;
      await within(30000, 'the dashboard to load', page.goto(d.server.url));
    } catch (e) {
      if (d.browser) await d.browser.close();
      d.browser = null;
      await d.server.stop();
      throw e;
    }
  });
  after(async () => {
    if (d.page && process.exitCode) {
      await d.page.screenshot({ path: path.join(OUT_DIR, failureShot), fullPage: true }).catch(() => {});
    }
    if (d.browser) await d.browser.close();
    if (d.server) await d.server.stop();
  });
  return d;
}
