// The dashboard's fleet model (web/js/fleet.js) and group-command runner
// (web/js/group.js): states, the table's order, the subscription set, per-UAV
// outcomes. No browser or server needed.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { alarmWords, newUavView, orderFleet, subscriptionSet, uavState } from '../js/fleet.js';
import { describeResults, runForEach } from '../js/group.js';

const flags = (f = {}) => ({ failsafe: false, linkDown: false, tracking: false, refitRejected: false, ...f });

/** A UAV view as a summary row would leave it. */
function uav(id, { connected = true, failsafe = 'off', alarms = {}, separation = false } = {}) {
  const u = newUavView(id, 0);
  u.summary = { id, position: [0, 0], connected, failsafe, trackingRmseM: 0.05, alarms: flags(alarms) };
  u.separation = separation;
  u.everConnected = true;
  return u;
}

test('a UAV\'s state is its most urgent condition', () => {
  assert.equal(uavState(uav('a')), 'ok');
  assert.equal(uavState(uav('a', { alarms: { tracking: true } })), 'warn');
  assert.equal(uavState(uav('a', { alarms: { refitRejected: true } })), 'warn');
  assert.equal(uavState(uav('a', { connected: false, alarms: { tracking: true } })), 'down');
  assert.equal(uavState(uav('a', { connected: false, failsafe: 'hold' })), 'failsafe');
  assert.equal(uavState(uav('a', { failsafe: 'landing', separation: true })), 'separation');
  // Before any summary the full status decides.
  const fresh = newUavView('b', 1);
  fresh.status = { connected: false, failsafe: null };
  assert.equal(uavState(fresh), 'down');
  fresh.status = { connected: true, failsafe: 'hold' };
  assert.equal(uavState(fresh), 'failsafe');
});

test('the alarm words say what is wrong, a never-connected UAV is not "lost"', () => {
  assert.deepEqual(alarmWords(uav('a')), []);
  assert.deepEqual(alarmWords(uav('a', { separation: true, failsafe: 'hold', alarms: { tracking: true } })),
    ['separation', 'failsafe hold', 'tracking error']);
  const lost = uav('a', { connected: false });
  assert.deepEqual(alarmWords(lost), ['link lost']);
  lost.everConnected = false;
  assert.deepEqual(alarmWords(lost), ['not connected']);
});

test('the table lists attention first, then ids in numeric order; search and the filter narrow it', () => {
  const fleet = [
    uav('uav-10'), uav('uav-2'), uav('uav-1'),
    uav('uav-7', { connected: false }),
    uav('uav-30', { failsafe: 'landing' }),
    uav('uav-4', { alarms: { tracking: true } }),
    uav('uav-12', { separation: true }),
  ];
  const ids = (list) => list.map((u) => u.id);
  assert.deepEqual(ids(orderFleet(fleet)), ['uav-12', 'uav-30', 'uav-7', 'uav-4', 'uav-1', 'uav-2', 'uav-10']);
  assert.deepEqual(ids(orderFleet(fleet, 'UAV-1')), ['uav-12', 'uav-1', 'uav-10']);
  assert.deepEqual(ids(orderFleet(fleet, '  3 ')), ['uav-30']);
  assert.deepEqual(ids(orderFleet(fleet, '', true)), ['uav-12', 'uav-30', 'uav-7', 'uav-4']);
  assert.deepEqual(ids(orderFleet(fleet, 'nothing')), []);
});

test('the subscription set: selected, then the group, then in view, capped, no repeats', () => {
  assert.deepEqual(subscriptionSet('a', new Set(['b', 'a', 'c']), ['d', 'b', 'e'], 10), ['a', 'b', 'c', 'd', 'e']);
  assert.deepEqual(subscriptionSet('a', ['b', 'c'], ['d'], 2), ['a', 'b']);
  assert.deepEqual(subscriptionSet(null, [], ['d'], 2), ['d']);
});

test('group commands: each UAV\'s outcome in the ids\' order, refusals named with their reason', async () => {
  const sent = [];
  const refuse = { status: 409, code: 'conflict', message: 'busy' };
  const results = await runForEach(['u1', 'u2', 'u3', 'u4', 'u5', 'u6', 'u7', 'u8', 'u9', 'u10'], async (id) => {
    sent.push(id);
    await new Promise((r) => setTimeout(r, id === 'u1' ? 20 : 1));
    if (id === 'u3' || id === 'u9') throw Object.assign(new Error(refuse.message), refuse);
  });
  assert.equal(sent.length, 10);
  assert.deepEqual(results.map((r) => [r.id, r.ok]),
    [['u1', true], ['u2', true], ['u3', false], ['u4', true], ['u5', true], ['u6', true], ['u7', true], ['u8', true], ['u9', false], ['u10', true]]);
  assert.equal(describeResults('Hover', results), 'Hover → 10 UAVs: 8 accepted, 2 refused: u3 (409 conflict: busy); u9 (409 conflict: busy)');
  assert.equal(describeResults('Land', results.slice(0, 1)), 'Land → 1 UAV: 1 accepted');
  assert.deepEqual(await runForEach([], async () => {}), []);
});
