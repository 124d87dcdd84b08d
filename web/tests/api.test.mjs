// The dashboard's translation of the service's JSON (web/js/api.js), checked on
// the shapes the service documents (src/service/*.rs, src/store/records.rs). No
// browser or server needed.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { parseAlarm, parseConflicts, parseMessage, parseStatus, parseTrajectory, trajectoryBody } from '../js/api.js';

// The four trajectory forms of `PUT /api/uavs/{id}/trajectory` (the core's serde form).
const TRAJECTORIES = [
  { kind: 'hover', x_m: 1.5, y_m: -2 },
  { kind: 'circle', center_x_m: 0.5, center_y_m: -1, radius_m: 0.5, period_secs: 10, phase_rad: 0.25 },
  { kind: 'lemniscate', center_x_m: 0, center_y_m: 1, half_width_m: 1.2, period_secs: 20 },
  { kind: 'waypoints', points: [[0, 0], [1, 0.5], [-1, 2]], speed_mps: 0.4 },
];

test('a trajectory read from the server and sent back is the same JSON', () => {
  for (const t of TRAJECTORIES) assert.deepEqual(trajectoryBody(parseTrajectory(t)), t);
});

test('a circle without phase_rad (the server defaults it) is sent with phase 0', () => {
  const t = { kind: 'circle', center_x_m: 0, center_y_m: 0, radius_m: 1, period_secs: 20 };
  assert.deepEqual(trajectoryBody(parseTrajectory(t)), { ...t, phase_rad: 0 });
});

test('an unknown trajectory kind is not drawn', () => {
  assert.equal(parseTrajectory({ kind: 'spiral' }), null);
  assert.equal(parseTrajectory(null), null);
});

test('a UavStatus maps onto the fleet-table fields, nulls staying null', () => {
  const s = parseStatus({
    id: 'uav-2', connected: true, last_seen_secs_ago: 0.05, flight_id: 7,
    session: {
      state: [1, 2, 0.1, -0.2], tau_u_secs: 0.12, tau_d_secs: null, clock_offset_secs: -0.004,
      failsafe: 'link_lost', tracking_rmse_m: 0.031, model: 'nominal+gp',
      trajectory: TRAJECTORIES[1], gp_learning: true, compensation: 'exact',
    },
  });
  assert.deepEqual(s.position, [1, 2]);
  assert.deepEqual(s.velocity, [0.1, -0.2]);
  assert.equal(s.tauUSecs, 0.12);
  assert.equal(s.tauDSecs, null);
  assert.equal(s.clockOffsetSecs, -0.004);
  assert.equal(s.failsafe, 'link_lost');
  assert.equal(s.trackingRmseM, 0.031);
  assert.equal(s.model, 'nominal+gp');
  assert.equal(s.trajectory.kind, 'circle');
  assert.equal(s.gpLearning, true);
  assert.equal(s.flightId, 7);
});

test('the last live refit is read with its outcome and reason', () => {
  const s = parseStatus({
    id: 'u', connected: true, last_seen_secs_ago: 0.1, flight_id: 1,
    session: {
      state: null, model: 'nominal+gp', gp_learning: true,
      last_refit: { adopted: false, reason: 'no better on 25 held-out windows: loss +40 %', p_value: 1, gain: -0.4, windows: 25, refits_adopted: 1, refits_rejected: 2 },
    },
  });
  assert.deepEqual(s.lastRefit, { adopted: false, reason: 'no better on 25 held-out windows: loss +40 %', refitsAdopted: 1, refitsRejected: 2 });
  const none = parseStatus({ id: 'u', connected: false, session: { state: null, model: 'nominal', gp_learning: false } });
  assert.equal(none.lastRefit, null);
});

test('a UAV that never sent a state has no position', () => {
  const s = parseStatus({ id: 'u', connected: false, last_seen_secs_ago: null, flight_id: null, session: { state: null, model: 'nominal', gp_learning: false } });
  assert.equal(s.position, null);
  assert.equal(s.lastSeenSecsAgo, null);
});

test('operator-stream messages are read by their type tag', () => {
  const sample = parseMessage({
    type: 'sample', uav_id: 'a',
    sample: { flight_id: 1, t_secs: 2.5, x: 1, y: 2, vx: 3, vy: 4, ux: 5, uy: 6, tau_u_secs: 0.1, tau_d_secs: 0.2, desired_x: 7, desired_y: 8 },
  });
  assert.deepEqual(sample, {
    type: 'sample', uavId: 'a',
    sample: { t: 2.5, x: 1, y: 2, vx: 3, vy: 4, ux: 5, uy: 6, tauUSecs: 0.1, tauDSecs: 0.2, desired: [7, 8] },
  });
  const horizon = parseMessage({
    type: 'horizon', uav_id: 'a',
    horizon: { flight_id: 1, t_secs: 3, seq: 9, inputs: [[0, 0], [0, 0]], predicted: [[1, 2, 0, 0], [3, 4, 0, 0]] },
  });
  assert.deepEqual(horizon, { type: 'horizon', uavId: 'a', t: 3, seq: 9, predicted: [[1, 2], [3, 4]] });
  assert.deepEqual(parseMessage({ type: 'replay_end', flight_id: 4 }), { type: 'replay_end', flightId: 4 });
  assert.deepEqual(parseMessage({ type: 'lagged', skipped: 12 }), { type: 'lagged', skipped: 12 });
  assert.deepEqual(
    parseMessage({ type: 'fault', fault: { kind: 'log_write_failed', uav_id: null, detail: 'database is locked', at_unix_ms: 5 } }),
    { type: 'fault', kind: 'log_write_failed', uavId: null, detail: 'database is locked', atUnixMs: 5 },
  );
  assert.equal(parseMessage({ type: 'fault', fault: { kind: 'session_panicked', uav_id: 'a', detail: 'x', at_unix_ms: 1 } }).uavId, 'a');
  assert.equal(parseMessage({ type: 'fleet', uavs: [] }).uavs.length, 0);
  assert.equal(parseMessage({ type: 'something_new' }), null);
});

test('the subscribed stream\'s messages are read as src/service/operator_summary.rs writes them', () => {
  const summary = parseMessage({
    type: 'summary', t_unix_ms: 10, geofence_half_width_m: 30, tracking_alarm_m: 0.5,
    columns: ['id', 'x_m', 'y_m', 'connected', 'failsafe', 'tracking_rmse_m', 'alarms'],
    rows: [['uav-1', 1.5, -2, true, 0, 0.03, 0], ['uav-2', null, null, false, 1, null, 1 | 2 | 8 | 16]],
  });
  assert.equal(summary.geofenceHalfWidthM, 30);
  assert.deepEqual(summary.uavs[0], {
    id: 'uav-1', position: [1.5, -2], connected: true, failsafe: 'off', trackingRmseM: 0.03,
    alarms: { failsafe: false, linkDown: false, tracking: false, refitRejected: false, separation: false },
  });
  assert.deepEqual(summary.uavs[1], {
    id: 'uav-2', position: null, connected: false, failsafe: 'hold', trackingRmseM: null,
    alarms: { failsafe: true, linkDown: true, tracking: false, refitRejected: true, separation: true },
  });
  // Columns are read by name: a reordered summary reads the same.
  const reordered = parseMessage({
    type: 'summary', columns: ['alarms', 'id', 'y_m', 'x_m'], rows: [[4, 'uav-3', 2, 1]],
  });
  assert.deepEqual(reordered.uavs[0].position, [1, 2]);
  assert.equal(reordered.uavs[0].alarms.tracking, true);
  assert.deepEqual(parseMessage({ type: 'subscribed', uavs: ['b'], summary_period_secs: 1 }),
    { type: 'subscribed', uavs: ['b'], summaryPeriodSecs: 1 });
  assert.deepEqual(parseMessage({ type: 'degraded', skipped: 7 }), { type: 'degraded', skipped: 7 });
  assert.deepEqual(parseMessage({ type: 'error', code: 'bad_subscribe', message: 'm' }),
    { type: 'error', code: 'bad_subscribe', message: 'm' });
  assert.equal(parseMessage({ type: 'status', uavs: [] }).uavs.length, 0);
});

test('a separation alarm and a 409\'s conflicts are read as src/service/separation_alarm.rs and core/src/separation/assignment.rs write them', () => {
  const raised = parseMessage({
    type: 'separation',
    alarm: {
      state: 'raised', uav_a: 'uav-1', uav_b: 'uav-2', closest_in_secs: 1.9, first_loss_in_secs: 1.2,
      min_distance_m: 0.31, required_m: 0.9, a_at_m: [1, 2], b_at_m: [1.2, 2.1],
    },
  });
  assert.deepEqual(raised, {
    type: 'separation', state: 'raised', uavA: 'uav-1', uavB: 'uav-2', closestInSecs: 1.9, firstLossInSecs: 1.2,
    minDistanceM: 0.31, requiredM: 0.9, aAtM: [1, 2], bAtM: [1.2, 2.1],
  });
  const cleared = parseMessage({
    type: 'separation',
    alarm: {
      state: 'cleared', uav_a: 'uav-1', uav_b: 'uav-2', closest_in_secs: null, first_loss_in_secs: null,
      min_distance_m: null, required_m: null, a_at_m: null, b_at_m: null,
    },
  });
  assert.equal(cleared.state, 'cleared');
  assert.equal(cleared.minDistanceM, null);
  assert.equal(cleared.aAtM, null);
  assert.equal('alarmedUavs' in cleared, false);
  const conflicts = parseConflicts({
    error: 'separation_conflict', message: 'm',
    conflicts: [{
      other_uav_id: 'uav-1', first_loss_server_nanos: 1, closest_server_nanos: 2, closest_in_secs: 7,
      new_at_m: [0.5, 0.8], other_at_m: [0.4, 0.9], distance_m: 0.14, required_m: 0.9,
    }],
  });
  assert.deepEqual(conflicts, [{
    otherUavId: 'uav-1', closestInSecs: 7, newAtM: [0.5, 0.8], otherAtM: [0.4, 0.9], distanceM: 0.14, requiredM: 0.9,
  }]);
  assert.deepEqual(parseConflicts(null), []);
  assert.deepEqual(parseConflicts({ error: 'unprocessable' }), []);
});

test('an alarm change and the alarm list are read as src/service/alarms.rs writes them; the list keeps newest first', async () => {
  const { AlarmList, alarmOrder } = await import('../js/alarms.js');
  const wire = {
    id: 7, kind: 'failsafe', uavs: ['uav-3'], detail: 'failsafe landing: commanded', state: 'up_acked',
    raised_at_unix_ms: 1000, last_raised_at_unix_ms: 1500, count: 2,
    acknowledged_at_unix_ms: 1200, acknowledged_by: 'operator@127.0.0.1', cleared_at_unix_ms: null,
  };
  const m = parseMessage({ type: 'alarm', change: 'repeated', alarm: wire });
  assert.deepEqual(m, {
    type: 'alarm', change: 'repeated',
    alarm: {
      id: 7, kind: 'failsafe', uavs: ['uav-3'], detail: 'failsafe landing: commanded', state: 'up_acked',
      raisedAtMs: 1000, lastRaisedAtMs: 1500, count: 2, ackedAtMs: 1200, ackedBy: 'operator@127.0.0.1', clearedAtMs: null,
    },
  });
  assert.equal(parseAlarm({ ...wire, acknowledged_by: null }).ackedBy, null);
  // The list's order (alarms.js needs a DOM only to render): newest occurrence first.
  {
    const a = parseAlarm({ ...wire, id: 1, last_raised_at_unix_ms: 10 });
    const b = parseAlarm({ ...wire, id: 2, last_raised_at_unix_ms: 30 });
    const c = parseAlarm({ ...wire, id: 3, last_raised_at_unix_ms: 30 });
    assert.deepEqual([a, b, c].sort(alarmOrder).map((x) => x.id), [3, 2, 1]);
    const list = new AlarmList({ addEventListener() {} }, { onSelect() {}, onAck() {} });
    list.loading();
    list.apply({ ...b, state: 'up_unacked', ackedAtMs: null }); // arrives while the list is fetched
    list.replaceAll([a, { ...b, state: 'cleared_acked' }]);
    assert.deepEqual(list.sorted.map((x) => [x.id, x.state]), [[2, 'up_unacked'], [1, 'up_acked']]);
    assert.equal(list.upUnackedCount(), 1);
    assert.deepEqual(list.unacked(), [2]);
  }
});
