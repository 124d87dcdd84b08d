// Browser tests of the operator dashboard against a running server: by default the
// real `cloudpilot demo` (CLOUDPILOT_BIN, default target/release/cloudpilot), or the
// node fake with FAKE=1. Run: node --test web/tests/   (from the repository root).
//
// Each check has its own bounded wait; the server and browser are stopped in
// `after` whatever happened. Results the UI shows are compared with the REST API
// (an independent view of the same server), not with the UI's own code.

import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';

import { OUT_DIR, poll, within, withDashboard } from './harness.mjs';

const UAVS = 3;

let server;
let page;
let api;

/** The positions the fleet table shows, by UAV id. */
async function shownPositions() {
  return page.$$eval('[data-testid^="uav-pos-"]', (cells) => Object.fromEntries(cells
    .filter((c) => c.dataset.x !== undefined)
    .map((c) => [c.dataset.testid.slice('uav-pos-'.length), [Number(c.dataset.x), Number(c.dataset.y)]])));
}

async function shownIds() {
  return page.$$eval('[data-testid^="uav-row-"]', (rows) => rows.map((r) => r.dataset.uav));
}

/** Fills the command form for `id` with a trajectory of `kind` and `fields` (testid suffix -> value). */
async function fillTrajectory(id, kind, fields) {
  await page.selectOption('[data-testid="cmd-uav"]', id);
  await page.selectOption('[data-testid="traj-kind"]', kind);
  for (const [k, v] of Object.entries(fields)) await page.fill(`[data-testid="traj-${k}"]`, String(v));
}

const text = (testid) => page.textContent(`[data-testid="${testid}"]`);
const visible = (testid) => page.isVisible(`[data-testid="${testid}"]`);

describe('operator dashboard', { timeout: 240000 }, () => {
  const d = withDashboard({ uavs: UAVS, durationSecs: 120, failureShot: 'failure.png' });
  before(() => { ({ server, api, page } = d); });

  test('takes the token from the URL and keeps it out of the address bar', async () => {
    await page.waitForSelector('[data-testid="fleet-table"]', { state: 'visible' });
    assert.ok(!page.url().includes('token='), `the token is still in ${page.url()}`);
    const stored = await page.evaluate(() => sessionStorage.getItem('cloudpilot.operatorToken'));
    assert.equal(stored, server.token);
  });

  test('lists the demo\'s UAVs, the same ones the REST API lists', async () => {
    await poll(30000, `${UAVS} rows in the fleet table`, async () => (await shownIds()).length === UAVS);
    const listed = await api('GET', '/api/uavs');
    assert.equal(listed.status, 200);
    assert.deepEqual((await shownIds()).sort(), listed.json.map((u) => u.id).sort());
    // Every row shows a link state, delays and the model from the API.
    for (const u of listed.json) {
      const model = (await text(`uav-model-${u.id}`)).trim();
      assert.equal(model, u.session.model || '—');
    }
  });

  test('shows every UAV moving', async () => {
    const first = await poll(30000, 'a position for every UAV', async () => {
      const p = await shownPositions();
      return Object.keys(p).length === UAVS && p;
    });
    await poll(20000, 'every UAV to move at least 2 cm', async () => {
      const now = await shownPositions();
      return Object.entries(first).every(([id, [x, y]]) => Math.hypot(now[id][0] - x, now[id][1] - y) > 0.02);
    });
    // Position, delays and the map are drawn from the live stream: the link pill says so.
    assert.equal((await text('link-status')).trim(), 'live');
  });

  test('assigns a hover point through the form and the UAV flies there', async () => {
    const [id] = (await shownIds()).sort();
    const start = (await shownPositions())[id];
    // A target at least 1 m from where the UAV is, inside the default geofence.
    const candidates = [[1.5, -1.0], [-1.5, 1.0], [1.0, 1.5]];
    const target = candidates.find(([x, y]) => Math.hypot(x - start[0], y - start[1]) > 1.0);
    await fillTrajectory(id, 'hover', { x: target[0], y: target[1] });
    await page.click('[data-testid="assign"]');
    await poll(10000, 'the assignment to be confirmed', () => visible('cmd-ok'));
    assert.equal(await visible('cmd-error'), false);

    const status = await api('GET', `/api/uavs/${id}`);
    assert.deepEqual(status.json.session.trajectory, { kind: 'hover', x_m: target[0], y_m: target[1] });

    const near = await poll(60000, `${id} to reach (${target})`, async () => {
      const p = (await shownPositions())[id];
      return Math.hypot(p[0] - target[0], p[1] - target[1]) < 0.2 && p;
    }, 250);
    // And the server agrees that it is there.
    const now = await api('GET', `/api/uavs/${id}`);
    const [x, y] = now.json.session.state;
    assert.ok(Math.hypot(x - target[0], y - target[1]) < 0.3, `REST says (${x}, ${y}), the UI said (${near})`);
    assert.match(await text(`uav-traj-${id}`), /^hover/);
  });

  test('places waypoints by clicking the map and assigns them', async () => {
    const id = (await shownIds()).sort()[1];
    await page.selectOption('[data-testid="cmd-uav"]', id);
    await page.selectOption('[data-testid="traj-kind"]', 'waypoints');
    await page.click('[data-testid="wp-clear"]');
    const box = await page.locator('[data-testid="map"]').boundingBox();
    const cx = box.x + box.width / 2;
    const cy = box.y + box.height / 2;
    await page.mouse.click(cx - 40, cy);
    await page.mouse.click(cx + 40, cy);
    await page.mouse.click(cx + 40, cy - 40);
    const lines = (await page.inputValue('[data-testid="traj-points"]')).trim().split('\n');
    assert.equal(lines.length, 3, `points: ${lines}`);
    const pts = lines.map((l) => l.split(',').map(Number));
    // Screen right is +x, screen up is +y; a horizontal move keeps y.
    assert.ok(pts[1][0] > pts[0][0], `x grows to the right: ${lines}`);
    assert.ok(Math.abs(pts[1][1] - pts[0][1]) < 0.02, `same row, same y: ${lines}`);
    assert.ok(pts[2][1] > pts[1][1], `y grows upwards: ${lines}`);
    assert.ok(Math.abs(pts[2][0] - pts[1][0]) < 0.02, `same column, same x: ${lines}`);

    await page.fill('[data-testid="traj-speed"]', '0.3');
    await page.click('[data-testid="assign"]');
    // Points around the map's centre may cross another UAV's path: the server refuses
    // them (409), the dashboard names the closest approach, and "Assign anyway" sends
    // them again with the override.
    await poll(10000, 'an answer to the waypoints', async () => (await visible('cmd-ok')) || (await visible('assign-override')));
    if (await visible('assign-override')) {
      assert.match(await text('cmd-error'), /409 separation_conflict.*closest to \S+ in [\d.]+ s at \(-?[\d.]+, -?[\d.]+\) m/);
      await page.click('[data-testid="assign-override"]');
    }
    await poll(10000, 'the waypoints to be accepted', () => visible('cmd-ok'));
    const status = await api('GET', `/api/uavs/${id}`);
    assert.equal(status.json.session.trajectory.kind, 'waypoints');
    assert.equal(status.json.session.trajectory.speed_mps, 0.3);
    const sent = status.json.session.trajectory.points;
    assert.equal(sent.length, 3);
    sent.forEach((p, i) => {
      assert.ok(Math.abs(p[0] - pts[i][0]) < 1e-9 && Math.abs(p[1] - pts[i][1]) < 1e-9, `point ${i}: ${p} vs ${pts[i]}`);
    });
  });

  test('shows the server\'s reason when it refuses a trajectory', async () => {
    const id = (await shownIds()).sort()[2];
    const before = (await api('GET', `/api/uavs/${id}`)).json.session.trajectory;
    const cases = [
      // 2π·3/2 ≈ 9.4 m/s: far above the speed limit.
      { ui: { cx: 0, cy: 0, radius: 3, period: 2 }, body: { kind: 'circle', center_x_m: 0, center_y_m: 0, radius_m: 3, period_secs: 2, phase_rad: 0 } },
      // Centred 100 m away: outside any sensible geofence.
      { ui: { cx: 100, cy: 0, radius: 0.5, period: 10 }, body: { kind: 'circle', center_x_m: 100, center_y_m: 0, radius_m: 0.5, period_secs: 10, phase_rad: 0 } },
    ];
    for (const c of cases) {
      const direct = await api('PUT', `/api/uavs/${id}/trajectory`, c.body);
      assert.equal(direct.status, 422, `the server accepted ${JSON.stringify(c.body)}`);
      await fillTrajectory(id, 'circle', c.ui);
      await page.click('[data-testid="assign"]');
      await poll(10000, 'the refusal to be shown', () => visible('cmd-error'));
      const shown = await text('cmd-error');
      assert.ok(shown.includes(direct.json.message), `UI shows "${shown}", the API said "${direct.json.message}"`);
      assert.ok(shown.includes('422'), shown);
      assert.equal(await visible('cmd-ok'), false);
    }
    const afterwards = (await api('GET', `/api/uavs/${id}`)).json.session.trajectory;
    assert.deepEqual(afterwards, before, 'a refused trajectory must not replace the current one');
  });

  test('toggles GP learning and the delay compensation through the UI', async () => {
    const id = (await shownIds()).sort()[2];
    const session = async () => (await api('GET', `/api/uavs/${id}`)).json.session;
    await page.selectOption('[data-testid="cmd-uav"]', id);
    // The checkbox shows the server's state of the selected UAV.
    const initial = (await session()).gp_learning;
    await poll(5000, 'the GP checkbox to show the server state', async () =>
      (await page.isChecked('[data-testid="cmd-gp"]')) === initial);
    for (const want of [!initial, initial]) {
      await page.setChecked('[data-testid="cmd-gp"]', want);
      await poll(10000, `gp_learning to become ${want} on the server`, async () => (await session()).gp_learning === want);
      assert.equal(await visible('cmd-error'), false, await text('cmd-error'));
    }
    const mode0 = (await session()).compensation;
    for (const mode of ['thesis', 'none', mode0]) {
      await page.selectOption('[data-testid="cmd-comp"]', mode);
      await poll(10000, `compensation to become ${mode} on the server`, async () => (await session()).compensation === mode);
    }
  });

  test('saves a screenshot of the live dashboard', async () => {
    // A sensible draft in the form, so the picture shows the preview too.
    await fillTrajectory((await shownIds()).sort()[0], 'circle', { cx: 0, cy: 0, radius: 0.5, period: 10 });
    await page.waitForTimeout(1500); // let the trails and plots fill in for the picture
    const file = path.join(OUT_DIR, 'dashboard.png');
    await page.screenshot({ path: file, fullPage: true });
    const png = fs.readFileSync(file);
    assert.deepEqual([...png.subarray(1, 4)], [0x50, 0x4e, 0x47]); // "PNG"
  });

  test('replays a recorded flight: play advances the cursor, pause holds it, the scrubber seeks', async () => {
    const flights = await api('GET', '/api/flights');
    assert.equal(flights.status, 200);
    assert.ok(flights.json.length >= UAVS, `expected a flight per UAV, got ${flights.json.length}`);
    await page.click('[data-testid="flights-refresh"]');
    const flight = flights.json.find((f) => f.sample_count > 20) || flights.json[0];
    await poll(10000, 'the flight in the list', async () =>
      (await page.$$eval('[data-testid="flight-select"] option', (os) => os.map((o) => o.value))).includes(String(flight.id)));
    await page.selectOption('[data-testid="flight-select"]', String(flight.id));
    await page.selectOption('[data-testid="replay-speed"]', '2');
    await page.click('[data-testid="replay-play"]');
    await poll(15000, 'the replay to start', async () =>
      (await text('map-mode')).includes(`#${flight.id}`) && (await text('replay-play')).trim() === 'Pause');
    const t = async () => Number(await page.getAttribute('[data-testid="replay-time"]', 'data-t'));
    const t1 = await t();
    await poll(10000, 'the replay time to advance by 1 s', async () => (await t()) > t1 + 1);
    const scrub1 = Number(await page.inputValue('[data-testid="replay-scrubber"]'));
    await poll(10000, 'the scrubber to follow', async () =>
      Number(await page.inputValue('[data-testid="replay-scrubber"]')) > scrub1);

    await page.click('[data-testid="replay-play"]'); // pause
    await poll(5000, 'the pause to show', async () => (await text('replay-play')).trim() === 'Play');
    const held = await t();
    await page.waitForTimeout(600);
    assert.equal(await t(), held, 'the cursor moved while paused');

    // Seek to the middle through the scrubber.
    const [lo, hi] = await page.$eval('[data-testid="replay-scrubber"]', (e) => [Number(e.min), Number(e.max)]);
    assert.ok(hi > lo, `the flight spans [${lo}, ${hi}] s`);
    const mid = (lo + hi) / 2;
    await page.$eval('[data-testid="replay-scrubber"]', (e, v) => {
      e.value = String(v);
      e.dispatchEvent(new Event('input', { bubbles: true }));
    }, mid);
    const atMid = await t();
    assert.ok(Math.abs(atMid - (mid - lo)) < 0.11, `after seeking to ${mid - lo} s the cursor is at ${atMid} s`);

    // The replayed span is the stored flight's: its samples from the REST API cover it.
    const samples = await api('GET', `/api/flights/${flight.id}/samples`);
    assert.equal(samples.status, 200);
    const stored = samples.json;
    assert.ok(Math.abs(stored[0].t_secs - lo) < 1e-6, `replay starts at ${lo}, the flight at ${stored[0].t_secs}`);
    assert.ok(stored[stored.length - 1].t_secs >= hi - 1e-6);
    await page.screenshot({ path: path.join(OUT_DIR, 'replay.png'), fullPage: true });

    await page.click('[data-testid="replay-exit"]');
    assert.equal((await text('map-mode')).trim(), 'live');
  });

  test('runs the model-discrepancy workflow on a flight and shows what the server answered', async () => {
    await page.click('[data-testid="flights-refresh"]');
    const flights = (await api('GET', '/api/flights')).json;
    // The longest flight: the most data to analyse.
    const flight = flights.reduce((a, b) => (b.sample_count > a.sample_count ? b : a));
    await poll(10000, 'the flight list to offer the flight', async () =>
      (await page.$$eval('[data-testid="flight-select"] option', (o) => o.map((x) => x.value))).includes(String(flight.id)));
    await page.selectOption('[data-testid="flight-select"]', String(flight.id));
    // The flight is still growing, so a second analysis would see more data: compare
    // the UI with the server's own answer to the UI's request.
    const answered = page.waitForResponse((r) => r.url().endsWith(`/api/flights/${flight.id}/discrepancy`), { timeout: 60000 });
    await page.click('[data-testid="disc-run"]');
    const response = await answered;
    assert.equal(response.status(), 200, await response.text());
    const report = await response.json();
    await poll(10000, 'the discrepancy result', async () => visible('disc-result'));
    assert.equal(await visible('disc-error'), false);
    const shown = await page.$$eval('[data-testid="disc-effects"] tr', (rows) => rows.map((r) => r.dataset.effect));
    assert.deepEqual(shown, report.effects.map((e) => e.name));
    const gap = await page.$eval('[data-testid="disc-gap"]', (el) => ({ before: Number(el.dataset.before), after: Number(el.dataset.after) }));
    assert.equal(gap.before, report.gap_before);
    assert.equal(gap.after, report.gap_after);
    assert.match(await text('disc-stretch'), new RegExp(`${report.analysed.samples} samples at \\d+ Hz`));
    assert.equal(await page.$eval('[data-testid="disc-verdict"]', (el) => el.dataset.verdict), report.verdict);
    const rejected = await page.$$eval('[data-testid="disc-rejected"] li', (rows) => rows.map((r) => r.dataset.effect));
    assert.deepEqual(rejected, report.selection.rejected.map((c) => c.name));
    const dependsOn = await page.$eval('[data-testid="disc-unexplained"]', (el) => el.dataset.dependsOn);
    assert.equal(dependsOn, report.unexplained ? report.unexplained.depends_on.join(',') : '');
    // The demo's UAVs fly with hidden effects: the workflow must find something.
    assert.equal(report.verdict, 'effects_named', report.summary);
    assert.ok(report.gap_after < report.gap_before, report.summary);
  });

  test('refuses a wrong token at the sign-in form and accepts the right one', async () => {
    const fresh = await d.browser.context.newPage(); // a new tab: empty sessionStorage
    try {
      await within(30000, 'the dashboard to load', fresh.goto(server.origin + '/'));
      await fresh.waitForSelector('[data-testid="login"]', { state: 'visible', timeout: 15000 });
      await fresh.fill('[data-testid="token-input"]', 'not-the-token');
      await fresh.click('[data-testid="login-submit"]');
      await fresh.waitForSelector('[data-testid="login-error"]', { state: 'visible', timeout: 15000 });
      // The same request without the browser: the UI must show the server's reason.
      const refused = await fetch(server.origin + '/api/uavs', {
        headers: { Authorization: 'Bearer not-the-token' }, signal: AbortSignal.timeout(10000),
      });
      assert.equal(refused.status, 401);
      const reason = (await refused.json()).message;
      const shown = await fresh.textContent('[data-testid="login-error"]');
      assert.ok(shown.includes(reason), `UI shows "${shown}", the API said "${reason}"`);
      await fresh.fill('[data-testid="token-input"]', server.token);
      await fresh.click('[data-testid="login-submit"]');
      await fresh.waitForSelector('[data-testid="fleet-table"]', { state: 'visible', timeout: 15000 });
      await poll(15000, 'the fleet rows', async () =>
        (await fresh.$$('[data-testid^="uav-row-"]')).length === UAVS);
    } finally {
      await fresh.close();
    }
  });

  // The fake raises a fault on request; the real server raises them only when its
  // database or a session fails (tests/service_faults.rs covers those on the stream),
  // so this view is checked with FAKE=1 only and is not registered against the real
  // demo (whose run must skip nothing).
  if (process.env.FAKE === '1') test('shows a fault of the service in the header and the event list', async () => {
    assert.equal(await visible('fault-status'), false);
    const raised = await api('POST', '/api/__test/fault', { kind: 'log_write_failed', detail: '12 flight-log records not written: database is locked' });
    assert.equal(raised.status, 204);
    await poll(10000, 'the fault count in the header', async () =>
      (await visible('fault-status')) && (await text('fault-status')).trim() === '1 fault');
    const events = await text('events');
    assert.ok(events.includes('fault log_write_failed') && events.includes('database is locked'), events);
  });

  test('raised no script errors', () => {
    assert.deepEqual(page.errors.map((e) => e.message), []);
  });
});
