// The dashboard at fleet scale: 500 UAVs of the real `cloudpilot demo` (or the fake
// with FAKE=1). The table is virtualised, search finds a UAV, selecting it subscribes
// its full-rate stream (checked on the page's own WebSocket frames), a separation
// alarm is at the top of the alarm list, a group land/resume/hover reaches every UAV of
// the group (checked on the server's state) and its failsafes head the alarm list, a
// click on a UAV's dot selects it, a forced failsafe heads the alarm list within 2 s
// and its Acknowledge button acknowledges it on the server (checked by REST), and the
// page fits a 390 px phone (screenshots at 1440 px and 390 px). Frame times, the JS heap, the stream's bytes/s and the
// demo's start-up time are reported (`fleet:` lines in the report), not asserted:
// speed is for benchmarks.

import assert from 'node:assert/strict';
import path from 'node:path';
import { before, describe, test } from 'node:test';

import { OUT_DIR, poll, withDashboard } from './harness.mjs';

const UAVS = 500;
const FAKE = process.env.FAKE === '1';

let page;
let api;
const frames = []; // [arrival ms, operator-stream message] as the page received them

const report = (what) => console.log(`fleet: ${what}`);
const text = (testid) => page.textContent(`[data-testid="${testid}"]`);
const visible = (testid) => page.isVisible(`[data-testid="${testid}"]`);
const domRows = () => page.$$eval('[data-testid^="uav-row-"]', (rows) => rows.map((r) => r.dataset.uav));

/** Operator-stream messages of `type` (and for `uav`) received since `sinceMs`. */
function received(type, uav, sinceMs) {
  return frames.filter(([at, m]) => at >= sinceMs && m.type === type && (uav === undefined || m.uav_id === uav));
}

async function search(q) {
  await page.fill('[data-testid="fleet-search"]', q);
  await poll(5000, `the table to show only matches of ${q}`, async () => (await domRows()).every((id) => id.includes(q)));
}

/**
 * The alarm list's entries, and where the first entry matching `match` is. The list is
 * newest first: other UAVs' alarms raised after it may sit above it (a loaded 2-core
 * machine puts a few UAVs of 500 in failsafe now and then), older ones may not.
 */
async function alarmAt(match) {
  const list = await page.$$eval('[data-testid="alarms"] li', (lis) => lis.map((li) => ({ ...li.dataset })));
  const i = list.findIndex(match);
  if (i < 0) throw new Error(`not in the alarm list (top: ${JSON.stringify(list.slice(0, 3))})`);
  const older = list.slice(0, i).filter((a) => Number(a.raised) < Number(list[i].raised));
  assert.deepEqual(older, [], `alarms raised before it are above it: ${JSON.stringify(older)}`);
  return { index: i, alarm: list[i], list };
}

/** The server's speed of `id`, m/s. */
async function speed(id) {
  const s = (await api('GET', `/api/uavs/${id}`)).json.session.state;
  return s ? Math.hypot(s[2], s[3]) : null;
}

describe('operator dashboard with 500 UAVs', { timeout: 420000 }, () => {
  // GP learning is not under test here, and 500 UAVs' live refits take a large
  // share of two cores: off, so that the fleet flies its 10 Hz loop on time.
  const d = withDashboard({
    uavs: UAVS,
    durationSecs: 300,
    extraArgs: ['--gp-learning', 'false'],
    viewport: { width: 1440, height: 1000 },
    failureShot: 'fleet-failure.png',
    onPage: (p) => p.on('websocket', (ws) => {
      if (!ws.url().includes('/ws/operator')) return;
      ws.on('framereceived', (f) => {
        try { frames.push([Date.now(), JSON.parse(f.payload), f.payload.length]); } catch { /* not JSON */ }
      });
    }),
  });
  before(() => {
    ({ api, page } = d);
    report(`demo --uavs ${UAVS} printed its dashboard URL after ${d.startSecs.toFixed(1)} s`);
  });

  test('lists every UAV in a virtualised table: far fewer rows in the DOM than UAVs', async () => {
    const t0 = Date.now();
    await poll(90000, `${UAVS} UAVs linked in the header`, async () =>
      (await text('fleet-count')).trim() === `${UAVS} UAVs · ${UAVS} linked`, 500);
    report(`every UAV linked ${((Date.now() - t0) / 1000).toFixed(1)} s after the page opened`);
    // The checks below want a settled fleet: every UAV on its trajectory (the demo's
    // UAVs hover at their start points until their links are up), nothing in failsafe,
    // no separation alarm up.
    const settled = await poll(120000, 'the fleet to settle (on their trajectories, no failsafe, no separation alarm)', async () => {
      const [uavs, metrics] = await Promise.all([api('GET', '/api/uavs'), api('GET', '/api/metrics')]);
      const waiting = uavs.json.filter((u) => u.session.failsafe !== null || u.session.trajectory.kind === 'hover').length;
      const alarms = metrics.json.separation ? metrics.json.separation.alarms_active : 0;
      return waiting === 0 && alarms === 0 && metrics.json;
    }, 1000);
    report(`fleet settled ${((Date.now() - t0) / 1000).toFixed(1)} s after the page opened; separation alarms raised by then: ${settled.separation ? settled.separation.alarms_raised : 'n/a'}`);
    const listed = (await api('GET', '/api/uavs')).json;
    assert.equal(listed.length, UAVS);
    const rows = await domRows();
    assert.ok(rows.length > 5 && rows.length < 60, `${rows.length} rows in the DOM for ${UAVS} UAVs`);
    // Scrolled to the end, the last UAVs are there and the first ones are gone.
    await page.$eval('[data-testid="fleet-scroll"]', (el) => { el.scrollTop = el.scrollHeight; });
    await poll(5000, 'the last rows after scrolling', async () => (await domRows()).includes(`uav-${UAVS}`));
    const end = await domRows();
    assert.ok(!end.includes('uav-1') && end.length < 60, `after scrolling: ${end.join(' ')}`);
    await page.$eval('[data-testid="fleet-scroll"]', (el) => { el.scrollTop = 0; });
  });

  test('uses the subscription: summaries for the fleet, no samples of unselected UAVs', async () => {
    const since = Date.now();
    await page.waitForTimeout(3000);
    const summaries = received('summary', undefined, since);
    assert.ok(summaries.length >= 2, `${summaries.length} summaries in 3 s`);
    assert.equal(summaries.at(-1)[1].rows.length, UAVS);
    const selected = new Set(received('subscribed', undefined, 0).at(-1)[1].uavs);
    assert.ok(selected.size >= 1 && selected.size <= 48, `subscribed ${[...selected]}`);
    const strays = received('sample', undefined, since).filter(([, m]) => !selected.has(m.uav_id));
    assert.equal(strays.length, 0, `samples of unsubscribed UAVs: ${strays.slice(0, 3).map(([, m]) => m.uav_id)}`);
    const bytes = frames.filter(([at]) => at >= since).reduce((n, f) => n + f[2], 0);
    report(`operator stream to the page: ${(bytes / 3 / 1000).toFixed(1)} kB/s, ${(frames.filter(([at]) => at >= since).length / 3).toFixed(0)} messages/s with ${selected.size} UAV(s) subscribed`);
  });

  test('search finds a UAV by id, and selecting it streams its full-rate data', async () => {
    const id = 'uav-377';
    await search(id);
    assert.deepEqual(await domRows(), [id]);
    assert.match(await text('fleet-shown'), /^1 of 500 shown/);
    await page.press('[data-testid="fleet-search"]', 'Enter');
    await poll(5000, `${id} selected`, async () => (await page.inputValue('[data-testid="cmd-uav"]')) === id);
    // Its samples (each telemetry the server logged) arrive, more often than the
    // summary's once a second; those of the UAV selected before stop.
    await poll(10000, `${id} in the subscription`, async () =>
      received('subscribed', undefined, 0).at(-1)[1].uavs.includes(id));
    const t1 = Date.now();
    await page.waitForTimeout(3000);
    const samples = received('sample', id, t1).length;
    assert.ok(samples >= 6, `${samples} samples of ${id} in 3 s`);
    assert.equal(received('sample', 'uav-1', t1 + 1000).length, 0, 'samples of uav-1 after it was deselected');
    report(`${id} selected: ${(samples / 3).toFixed(1)} samples/s and ${(received('horizon', id, t1).length / 3).toFixed(1)} horizons/s reached the page (20 and 10 at 3 UAVs)`);
    // The table shows what only the full-rate stream carries (the error now), and
    // a position the server agrees with.
    await poll(5000, `${id}'s error column`, async () => /^\d+\.\d{3}$/.test((await text(`uav-err-${id}`)).trim()));
    const shown = await page.$eval(`[data-testid="uav-pos-${id}"]`, (c) => [Number(c.dataset.x), Number(c.dataset.y)]);
    const [x, y] = (await api('GET', `/api/uavs/${id}`)).json.session.state;
    assert.ok(Math.hypot(shown[0] - x, shown[1] - y) < 0.5, `UI (${shown}) vs REST (${x}, ${y})`);
    await search('');
  });

  test('a refused assignment draws its conflict; overridden, its separation alarm heads the older alarms', async () => {
    const [a, b] = ['uav-1', 'uav-2'];
    const center = (await api('GET', `/api/uavs/${a}`)).json.session.trajectory;
    if (!FAKE) {
      // b hovers on a's circle's centre, 0.5 m from a's path: less than d_min + margins.
      await page.selectOption('[data-testid="cmd-uav"]', b);
      await page.selectOption('[data-testid="traj-kind"]', 'hover');
      await page.fill('[data-testid="traj-x"]', String(center.center_x_m));
      await page.fill('[data-testid="traj-y"]', String(center.center_y_m));
      const answered = page.waitForResponse((r) => r.url().endsWith(`/api/uavs/${b}/trajectory`));
      await page.click('[data-testid="assign"]');
      const response = await answered;
      assert.equal(response.status(), 409);
      const refused = (await response.json()).conflicts[0];
      await poll(10000, 'the conflict on the map', () => visible('map-conflict'));
      assert.match(await text('cmd-error'), /409 separation_conflict/);
      const c = await page.$eval('[data-testid="map-conflict"]', (el) => ({ ...el.dataset }));
      // The map shows the server's closest approach: a, and the point between them.
      assert.equal(refused.other_uav_id, a);
      assert.equal(c.uavs, `${b},${a}`);
      assert.equal(Number(c.x), (refused.new_at_m[0] + refused.other_at_m[0]) / 2);
      assert.equal(Number(c.y), (refused.new_at_m[1] + refused.other_at_m[1]) / 2);
      assert.equal(Number(c.distance), refused.distance_m);
      // b's hover point is a's centre, 0.5 m from a's circle.
      assert.ok(Math.abs(refused.distance_m - 0.5) < 0.01, JSON.stringify(refused));
      assert.ok(Math.hypot(Number(c.x) - center.center_x_m, Number(c.y) - center.center_y_m) < 0.26, JSON.stringify(c));
      await page.screenshot({ path: path.join(OUT_DIR, 'fleet-conflict.png') });
      await page.click('[data-testid="assign-override"]');
      await poll(10000, 'the override accepted', () => visible('cmd-ok'));
      await page.click('[data-testid="map-conflict-dismiss"]');
      assert.equal(await visible('map-conflict'), false);
    } else {
      const r = await api('POST', '/api/__test/separation', { uav_a: a, uav_b: b });
      assert.equal(r.status, 204);
    }
    const at = await poll(30000, `the separation alarm of ${a} and ${b} in the alarm list`, async () =>
      alarmAt((x) => x.kind === 'separation' && x.state.startsWith('up') && x.uavs === `${a},${b}`), 250);
    report(`separation alarm listed at position ${at.index + 1} (newest first; ${at.index} newer alarm(s) of other UAVs above it)`);
    assert.match(await text('alarm-status'), /^[1-9]\d* alarms?$/);
    // Alarmed UAVs head the table.
    const rows = await domRows();
    assert.deepEqual(rows.slice(0, 2).sort(), [a, b], `first rows: ${rows.slice(0, 4)}`);
    // A click on the alarm selects its UAV.
    await page.selectOption('[data-testid="cmd-uav"]', 'uav-100');
    await page.click(`[data-testid="alarms"] li[data-kind="separation"][data-uavs="${a},${b}"][data-state^="up"]`);
    await poll(5000, `${a} selected from the alarm`, async () => (await page.inputValue('[data-testid="cmd-uav"]')) === a);
  });

  test('a group land reaches every UAV of the group, its failsafes head the older alarms, a group resume clears them', async () => {
    const group = ['uav-10', 'uav-11', 'uav-12'];
    const control = 'uav-13';
    const failsafe = async (id) => (await api('GET', `/api/uavs/${id}`)).json.session.failsafe;
    for (const id of group) {
      await search(id);
      await page.check(`[data-testid="uav-check-${id}"] input`);
    }
    await search('');
    assert.match(await text('group-count'), /^3 UAVs in the group/);
    await page.click('[data-testid="group-land"]');
    assert.match(await text('group-confirm'), /Land 3 UAVs \(uav-10, uav-11, uav-12\)\?/);
    await page.click('[data-testid="group-confirm-yes"]');
    await poll(10000, 'the group result', async () => (await text('group-result')).startsWith('Land → 3 UAVs: 3 accepted'));
    assert.equal(await page.getAttribute('[data-testid="group-result"]', 'data-accepted'), group.join(','));
    // Every UAV of the group reports the landing failsafe to the server ...
    await poll(15000, 'every grouped UAV to report landing', async () =>
      (await Promise.all(group.map(failsafe))).every((f) => f === 'landing'), 100);
    const reported = Date.now();
    // ... and the dashboard lists the three failsafes first (newest first).
    const listed = await poll(10000, 'the three failsafes in the alarm list', async () => {
      const found = [];
      for (const id of group) found.push(await alarmAt((x) => x.kind === 'failsafe' && x.state.startsWith('up') && x.uav === id));
      return found;
    }, 100);
    report(`group land: the failsafes were listed ${((Date.now() - reported) / 1000).toFixed(2)} s after the server reported them, at positions ${listed.map((f) => f.index + 1).join(', ')} (newest first)`);
    assert.equal(await failsafe(control), null, `${control} (not in the group) is in failsafe`);
    await page.click('[data-testid="group-resume"]');
    await page.click('[data-testid="group-confirm-yes"]');
    await poll(10000, 'the resume result', async () => (await text('group-result')).startsWith('Resume → 3 UAVs: 3 accepted'));
    await poll(15000, 'every grouped UAV out of failsafe', async () =>
      (await Promise.all(group.map(failsafe))).every((f) => f === null), 200);
    await poll(10000, 'the failsafe alarms cleared', async () => {
      const states = await page.$$eval('[data-testid="alarms"] li[data-kind="failsafe"]', (lis) => lis.map((li) => li.dataset.state));
      return states.length >= 3 && states.every((st) => st.startsWith('cleared'));
    });
    await poll(20000, 'every grouped UAV to fly again', async () =>
      (await Promise.all(group.map(speed))).every((v) => v > 0.1), 500);
    // A group hover: each UAV is assigned a hover where it is.
    await page.click('[data-testid="group-hover"]');
    await page.click('[data-testid="group-confirm-yes"]');
    await poll(10000, 'the hover result', async () => (await text('group-result')).startsWith('Hover → 3 UAVs: 3 accepted'));
    for (const id of group) {
      assert.equal((await api('GET', `/api/uavs/${id}`)).json.session.trajectory.kind, 'hover', id);
    }
    assert.notEqual((await api('GET', `/api/uavs/${control}`)).json.session.trajectory.kind, 'hover');
    await page.click('[data-testid="group-clear"]');
    assert.equal(await visible('group-bar'), false);
  });

  test('a click on a UAV\'s dot on the map selects it', async () => {
    // A UAV amid the fleet (clear of the map's overlays), told to hover: its dot stays
    // where the server says it is.
    const id = 'uav-250';
    assert.equal((await api('POST', `/api/uavs/${id}/command`, { command: 'hover' })).status, 204);
    await page.selectOption('[data-testid="cmd-uav"]', 'uav-100');
    // The whole fleet in view (the conflict above zoomed the map in), settled; the
    // pointer off the map meanwhile (over the map, the view holds still).
    await page.$eval('[data-testid="map"]', (el) => el.scrollIntoView({ block: 'center' }));
    await page.click('[data-testid="map-fit"]');
    await page.mouse.move(5, 5);
    const [x, y] = (await api('GET', `/api/uavs/${id}`)).json.session.state;
    // Where the map draws it, once the view has settled (the fit glides there).
    let last = null;
    const { px, py } = await poll(30000, `${id}'s dot on a settled map`, async () => {
      const at = await page.$eval('[data-testid="map"]', (el) => {
        const r = el.getBoundingClientRect();
        return { left: r.left, top: r.top, t: el.dataset.transform };
      });
      const settled = last !== null && last === at.t;
      last = at.t;
      const [ox, oy, s] = at.t.split(',').map(Number);
      const p = { px: at.left + ox + x * s, py: at.top + oy - y * s };
      const onMap = await page.evaluate(([cx, cy]) => document.elementFromPoint(cx, cy)?.dataset.testid, [p.px, p.py]);
      if (settled && onMap !== 'map') throw new Error(`(${p.px}, ${p.py}) of ${id} at (${x}, ${y}) m is on ${onMap}, not the map`);
      return settled && p;
    }, 700);
    await page.mouse.move(px, py);
    await page.mouse.click(px, py);
    await poll(5000, `${id} selected from its dot`, async () => (await page.inputValue('[data-testid="cmd-uav"]')) === id);
    await page.screenshot({ path: path.join(OUT_DIR, 'fleet-dot-selected.png') });
  });

  test('a forced failsafe heads the alarm list within 2 s; Acknowledge acknowledges it on the server', async () => {
    const id = 'uav-200';
    const land = await api('POST', `/api/uavs/${id}/command`, { command: 'land' });
    assert.equal(land.status, 204, land.text);
    // The server's alarm: the moment it is listed by REST starts the 2 s.
    const up = await poll(15000, `${id}'s failsafe alarm in GET /api/alarms`, async () =>
      (await api('GET', '/api/alarms?state=up_unacked')).json.alarms
        .find((a) => a.kind === 'failsafe' && a.uavs[0] === id), 50);
    const listedAt = Date.now();
    const at = await poll(2000, `${id}'s failsafe at the top of the page's alarm list`, async () =>
      alarmAt((x) => x.id === String(up.id) && x.state === 'up_unacked'), 50);
    report(`forced failsafe: on the page ${((Date.now() - listedAt) / 1000).toFixed(2)} s after REST listed it, at position ${at.index + 1} (newest first)`);
    await page.$eval('[data-testid="alarms"]', (el) => { el.scrollTop = 0; el.scrollIntoView({ block: 'center' }); });
    await page.screenshot({ path: path.join(OUT_DIR, 'fleet-alarm.png') });
    // Acknowledge, on the page: the server records it, the page shows it.
    await page.click(`[data-testid="alarms"] li[data-id="${up.id}"] [data-testid="alarm-ack"]`);
    const acked = await poll(5000, 'the acknowledgement on the server', async () =>
      (await api('GET', '/api/alarms')).json.alarms.find((a) => a.id === up.id && a.state === 'up_acked'));
    assert.match(acked.acknowledged_by, /^operator@/);
    await poll(5000, 'the page to show it acknowledged', async () =>
      (await page.getAttribute(`[data-testid="alarms"] li[data-id="${up.id}"]`, 'data-state')) === 'up_acked');
    assert.equal(await page.$(`[data-testid="alarms"] li[data-id="${up.id}"] [data-testid="alarm-ack"]`), null);
    // The header counts alarms up and unacknowledged, as the server does.
    await poll(5000, 'the header count to match the server\'s', async () => {
      const shown = Number((await text('alarm-status')).match(/^(\d+)/)[1]);
      return shown === (await api('GET', '/api/alarms')).json.counts.up_unacked;
    });
    // The condition ends: cleared and acknowledged.
    assert.equal((await api('POST', `/api/uavs/${id}/command`, { command: 'resume' })).status, 204);
    await poll(15000, 'the alarm cleared on the page', async () =>
      (await page.getAttribute(`[data-testid="alarms"] li[data-id="${up.id}"]`, 'data-state')) === 'cleared_acked');
    // Acknowledge all shown, confirmed: every alarm unacknowledged on the page is
    // acknowledged on the server.
    const shown = await page.$$eval('[data-testid="alarms"] li[data-state$="_unacked"]', (lis) => lis.map((li) => Number(li.dataset.id)));
    if (shown.length) {
      await page.click('[data-testid="alarm-ack-all"]');
      assert.match(await text('alarm-confirm'), /Acknowledge \d+ alarms? shown\?/);
      await page.click('[data-testid="alarm-confirm-yes"]');
      // (An alarm the server has pushed out since is no longer unacknowledged either.)
      const t0 = Date.now();
      await poll(90000, 'every shown alarm acknowledged on the server', async () => {
        const unacked = (await api('GET', '/api/alarms?state=unacked')).json.alarms.filter((a) => shown.includes(a.id));
        if (unacked.length) throw new Error(`${unacked.length} of ${shown.length} still unacknowledged: ${JSON.stringify(unacked.slice(0, 2))}`);
        return true;
      }, 500);
      report(`acknowledge all shown: ${shown.length} alarm(s) acknowledged on the server within ${((Date.now() - t0) / 1000).toFixed(1)} s`);
    }
  });

  test('stays responsive: frame times and the JS heap over 20 s (reported)', async () => {
    const m = await page.evaluate(async () => {
      const heap = () => (performance.memory ? performance.memory.usedJSHeapSize : null);
      const heap0 = heap();
      const gaps = [];
      await new Promise((done) => {
        let last = performance.now();
        const end = last + 20000;
        const step = (t) => { gaps.push(t - last); last = t; if (t < end) requestAnimationFrame(step); else done(); };
        requestAnimationFrame(step);
      });
      gaps.sort((a, b) => a - b);
      const q = (p) => gaps[Math.min(gaps.length - 1, Math.floor(p * gaps.length))];
      return { n: gaps.length, p50: q(0.5), p95: q(0.95), max: gaps[gaps.length - 1], heap0, heap1: heap() };
    });
    report(`animation-frame gaps over 20 s: ${m.n} frames, p50 ${m.p50.toFixed(1)} ms, p95 ${m.p95.toFixed(1)} ms, max ${m.max.toFixed(0)} ms; JS heap ${(m.heap0 / 1e6).toFixed(1)} → ${(m.heap1 / 1e6).toFixed(1)} MB`);
    assert.ok(m.n > 0);
  });

  test('saves screenshots at 1440 px and 390 px; at 390 px nothing scrolls sideways and the header holds', async () => {
    await page.setViewportSize({ width: 1440, height: 1000 });
    await page.waitForTimeout(1000);
    await page.screenshot({ path: path.join(OUT_DIR, 'fleet-1440.png'), fullPage: true });
    await page.setViewportSize({ width: 390, height: 844 });
    await page.waitForTimeout(1000);
    const layout = await page.evaluate(() => {
      const box = (sel) => { const r = document.querySelector(sel).getBoundingClientRect(); return { l: r.left, r: r.right, t: r.top, b: r.bottom }; };
      return {
        scrollWidth: document.documentElement.scrollWidth,
        width: window.innerWidth,
        bar: box('.topbar'),
        brand: box('.brand'),
        right: box('.topbar-right'),
        items: [...document.querySelectorAll('.topbar-right > *')].filter((e) => e.offsetParent !== null).map((e) => {
          const r = e.getBoundingClientRect(); return { l: r.left, r: r.right, t: r.top, b: r.bottom };
        }),
      };
    });
    assert.ok(layout.scrollWidth <= layout.width, `the page is ${layout.scrollWidth} px wide in a ${layout.width} px viewport`);
    assert.ok(layout.brand.r <= layout.right.l, `brand ${JSON.stringify(layout.brand)} overlaps ${JSON.stringify(layout.right)}`);
    assert.ok(layout.right.r <= layout.width, `the header's right side ends at ${layout.right.r} px`);
    for (const it of [layout.brand, ...layout.items]) {
      assert.ok(it.t >= layout.bar.t && it.b <= layout.bar.b, `header item ${JSON.stringify(it)} outside the bar ${JSON.stringify(layout.bar)}`);
    }
    layout.items.slice(1).forEach((it, i) => assert.ok(layout.items[i].r <= it.l, `header items ${i} and ${i + 1} overlap`));
    await page.screenshot({ path: path.join(OUT_DIR, 'fleet-390.png'), fullPage: false });
    await page.setViewportSize({ width: 1440, height: 1000 });
  });

  test('raised no script errors', () => {
    assert.deepEqual(page.errors.map((e) => e.message), []);
  });
});
