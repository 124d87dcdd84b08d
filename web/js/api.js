// Every contact with the cloudpilot service lives in this module: URLs, auth
// headers, request bodies, and the translation of the server's JSON into the
// dashboard's own shapes. If the service's wire format moves, only this file
// changes.
//
// Server shapes assumed (src/service/*.rs, src/store/records.rs):
//   GET  /api/uavs            -> [UavStatus]
//        UavStatus = {id, connected, last_seen_secs_ago, flight_id,
//                     session: {state:[x,y,vx,vy]|null, tau_u_secs, tau_d_secs,
//                               clock_offset_secs, failsafe, tracking_rmse_m,
//                               model, trajectory, gp_learning, last_refit, compensation}}
//   PUT  /api/uavs/{id}/trajectory  body = Trajectory | {trajectory, override} -> 204 | 409 | 422 ErrorBody
//   POST /api/uavs/{id}/command     body = {"command":"hover"|"land"|"resume"} |
//                                    {"command":"gp_learning","enabled":b} |
//                                    {"command":"compensation","mode":"none"|"thesis"|"exact"} -> 204 | 422
//   GET  /api/flights          -> [{id, uav_id, started_at_unix_ms, ended_at_unix_ms,
//                                   model, settings, sample_count, source}]
//        (source: null for a live UAV's flight; {label, file, stretch, warnings, ...}
//        for an imported log)
//   GET  /api/alarms?state=   -> {alarms:[Alarm], counts:{up_unacked, up_acked,
//                                  cleared_unacked, cleared_acked}}
//        Alarm = {id, kind, uavs, detail, state:"up_unacked"|"up_acked"|"cleared_unacked"|
//                 "cleared_acked", raised_at_unix_ms, last_raised_at_unix_ms, count,
//                 acknowledged_at_unix_ms, acknowledged_by, cleared_at_unix_ms}
//   POST /api/alarms/{id}/ack -> Alarm | 404
//   GET  /api/flights/{id}/samples?from=&to= -> [Sample]
//        Sample = {flight_id, t_secs, x, y, vx, vy, ux, uy, tau_u_secs, tau_d_secs,
//                  desired_x, desired_y}
//   WS   /ws/operator?token=   and  /ws/replay/{id}?speed=&token=
//        text frames tagged by "type": fleet {uavs}, sample {uav_id, sample},
//        horizon {uav_id, horizon:{t_secs, seq, inputs, predicted:[[x,y,vx,vy]]}},
//        event {uav_id, event:{t_secs, kind, detail}}, replay_end {flight_id},
//        lagged {skipped}, alarm {change:"raised"|"repeated"|"acknowledged"|"cleared", alarm:Alarm},
//        fault {fault:{kind:"log_write_failed"|"log_dropped"|"session_panicked",
//                      uav_id|null, detail, at_unix_ms}},
//        separation {alarm:{state:"raised"|"cleared", uav_a, uav_b, closest_in_secs,
//                    first_loss_in_secs, min_distance_m, required_m, a_at_m, b_at_m}},
//        subscribed: summary {t_unix_ms, geofence_half_width_m, tracking_alarm_m, columns, rows},
//        status {uavs}, subscribed {uavs, summary_period_secs}, degraded {skipped},
//        error {code, message}   (docs/operator-stream.md)
//   409 separation_conflict body: {error, message, conflicts:[{other_uav_id,
//        closest_in_secs, new_at_m, other_at_m, distance_m, required_m, ...}]}
//   ErrorBody = {error: code, message}

/** An error answer of the API, with the server's own message. */
export class ApiError extends Error {
  constructor(status, code, message, body = null) {
    super(message);
    this.name = 'ApiError';
    /** HTTP status (0 when the server could not be reached). */
    this.status = status;
    /** Machine-readable code (`unprocessable`, `unauthorized`, ...). */
    this.code = code;
    /** The whole JSON error body (e.g. a 409's `conflicts`), or null. */
    this.body = body;
  }
}

const num = (v) => (typeof v === 'number' && Number.isFinite(v) ? v : null);

/** The server's trajectory JSON -> the dashboard's trajectory shape (or null). */
export function parseTrajectory(t) {
  if (!t || typeof t !== 'object') return null;
  switch (t.kind) {
    case 'hover':
      return { kind: 'hover', x: t.x_m, y: t.y_m };
    case 'circle':
      return {
        kind: 'circle', cx: t.center_x_m, cy: t.center_y_m, radius: t.radius_m,
        period: t.period_secs, phase: t.phase_rad ?? 0,
      };
    case 'lemniscate':
      return {
        kind: 'lemniscate', cx: t.center_x_m, cy: t.center_y_m,
        halfWidth: t.half_width_m, period: t.period_secs,
      };
    case 'waypoints':
      return { kind: 'waypoints', points: (t.points || []).map(([x, y]) => [x, y]), speed: t.speed_mps };
    default:
      return null;
  }
}

/** The dashboard's trajectory shape -> the body of `PUT /api/uavs/{id}/trajectory`. */
export function trajectoryBody(t) {
  switch (t.kind) {
    case 'hover':
      return { kind: 'hover', x_m: t.x, y_m: t.y };
    case 'circle':
      return {
        kind: 'circle', center_x_m: t.cx, center_y_m: t.cy, radius_m: t.radius,
        period_secs: t.period, phase_rad: t.phase ?? 0,
      };
    case 'lemniscate':
      return {
        kind: 'lemniscate', center_x_m: t.cx, center_y_m: t.cy,
        half_width_m: t.halfWidth, period_secs: t.period,
      };
    case 'waypoints':
      return { kind: 'waypoints', points: t.points.map(([x, y]) => [x, y]), speed_mps: t.speed };
    default:
      throw new Error(`unknown trajectory kind ${t.kind}`);
  }
}

/** A UavStatus -> the dashboard's UAV status shape. */
export function parseStatus(u) {
  // Session fields are nested under `session`; accept them flat too.
  const s = u.session || u;
  const st = Array.isArray(s.state) ? s.state : null;
  return {
    id: String(u.id),
    connected: Boolean(u.connected),
    lastSeenSecsAgo: num(u.last_seen_secs_ago),
    flightId: u.flight_id ?? null,
    position: st ? [st[0], st[1]] : null,
    velocity: st ? [st[2], st[3]] : null,
    tauUSecs: num(s.tau_u_secs),
    tauDSecs: num(s.tau_d_secs),
    clockOffsetSecs: num(s.clock_offset_secs),
    failsafe: s.failsafe ?? null,
    trackingRmseM: num(s.tracking_rmse_m),
    model: s.model ?? '',
    trajectory: parseTrajectory(s.trajectory),
    gpLearning: Boolean(s.gp_learning),
    lastRefit: s.last_refit ? {
      adopted: Boolean(s.last_refit.adopted),
      reason: String(s.last_refit.reason ?? ''),
      refitsAdopted: s.last_refit.refits_adopted ?? 0,
      refitsRejected: s.last_refit.refits_rejected ?? 0,
    } : null,
    compensation: s.compensation ?? null,
  };
}

function parseSample(s) {
  return {
    t: s.t_secs, x: s.x, y: s.y, vx: s.vx, vy: s.vy, ux: s.ux, uy: s.uy,
    tauUSecs: num(s.tau_u_secs), tauDSecs: num(s.tau_d_secs),
    desired: [s.desired_x, s.desired_y],
  };
}

/** Alarm flags of a summary row (docs/operator-stream.md). */
export const ALARM = { failsafe: 1, linkDown: 2, tracking: 4, refitRejected: 8, separation: 16 };

/** One row of a `summary`, read by its `columns` (so added columns do not break it). */
function parseSummaryRow(columns, row) {
  const at = (name) => { const i = columns.indexOf(name); return i < 0 ? null : row[i]; };
  const x = num(at('x_m'));
  const y = num(at('y_m'));
  const alarms = Number(at('alarms')) || 0;
  return {
    id: String(at('id')),
    position: x === null || y === null ? null : [x, y],
    connected: at('connected') === true,
    failsafe: ['off', 'hold', 'landing'][Number(at('failsafe'))] || 'off',
    trackingRmseM: num(at('tracking_rmse_m')),
    alarms: {
      failsafe: (alarms & ALARM.failsafe) !== 0,
      linkDown: (alarms & ALARM.linkDown) !== 0,
      tracking: (alarms & ALARM.tracking) !== 0,
      refitRejected: (alarms & ALARM.refitRejected) !== 0,
      separation: (alarms & ALARM.separation) !== 0,
    },
  };
}

/** One operator-stream message -> the dashboard's message shape (or null if unknown). */
export function parseMessage(m) {
  switch (m && m.type) {
    case 'summary': {
      const columns = Array.isArray(m.columns) ? m.columns : [];
      return {
        type: 'summary', atUnixMs: m.t_unix_ms, geofenceHalfWidthM: num(m.geofence_half_width_m),
        trackingAlarmM: num(m.tracking_alarm_m),
        uavs: (m.rows || []).map((r) => parseSummaryRow(columns, r)),
      };
    }
    case 'status':
      return { type: 'status', uavs: (m.uavs || []).map(parseStatus) };
    case 'subscribed':
      return { type: 'subscribed', uavs: (m.uavs || []).map(String), summaryPeriodSecs: m.summary_period_secs };
    case 'degraded':
      return { type: 'degraded', skipped: m.skipped };
    case 'error':
      return { type: 'error', code: String(m.code), message: String(m.message) };
    case 'fleet':
      return { type: 'fleet', uavs: (m.uavs || []).map(parseStatus) };
    case 'sample':
      return { type: 'sample', uavId: String(m.uav_id), sample: parseSample(m.sample) };
    case 'horizon':
      return {
        type: 'horizon', uavId: String(m.uav_id), t: m.horizon.t_secs, seq: m.horizon.seq,
        predicted: (m.horizon.predicted || []).map((p) => [p[0], p[1]]),
      };
    case 'event':
      return {
        type: 'event', uavId: String(m.uav_id), t: m.event.t_secs, kind: m.event.kind,
        detail: m.event.detail,
      };
    case 'separation': {
      const a = m.alarm || {};
      const at = (p) => (Array.isArray(p) && p.length === 2 ? [Number(p[0]), Number(p[1])] : null);
      return {
        type: 'separation', state: String(a.state), uavA: String(a.uav_a), uavB: String(a.uav_b),
        closestInSecs: num(a.closest_in_secs), firstLossInSecs: num(a.first_loss_in_secs),
        minDistanceM: num(a.min_distance_m), requiredM: num(a.required_m),
        aAtM: at(a.a_at_m), bAtM: at(a.b_at_m),
      };
    }
    case 'alarm':
      return { type: 'alarm', change: String(m.change), alarm: parseAlarm(m.alarm || {}) };
    case 'replay_end':
      return { type: 'replay_end', flightId: m.flight_id };
    case 'lagged':
      return { type: 'lagged', skipped: m.skipped };
    case 'fault':
      return {
        type: 'fault', kind: String(m.fault.kind), uavId: m.fault.uav_id === null ? null : String(m.fault.uav_id),
        detail: String(m.fault.detail), atUnixMs: m.fault.at_unix_ms,
      };
    default:
      return null;
  }
}

/** An alarm of the service's alarm list, in the dashboard's terms. */
export function parseAlarm(a) {
  const ms = (v) => (typeof v === 'number' && Number.isFinite(v) ? v : null);
  return {
    id: Number(a.id),
    kind: String(a.kind),
    uavs: (a.uavs || []).map(String),
    detail: String(a.detail ?? ''),
    state: String(a.state),
    raisedAtMs: ms(a.raised_at_unix_ms),
    lastRaisedAtMs: ms(a.last_raised_at_unix_ms),
    count: Number(a.count) || 1,
    ackedAtMs: ms(a.acknowledged_at_unix_ms),
    ackedBy: a.acknowledged_by == null ? null : String(a.acknowledged_by),
    clearedAtMs: ms(a.cleared_at_unix_ms),
  };
}

/** The conflicts of a 409 `separation_conflict` answer, in the dashboard's terms. */
export function parseConflicts(body) {
  const list = body && Array.isArray(body.conflicts) ? body.conflicts : [];
  const at = (p) => (Array.isArray(p) && p.length === 2 ? [Number(p[0]), Number(p[1])] : null);
  return list.map((c) => ({
    otherUavId: String(c.other_uav_id),
    closestInSecs: num(c.closest_in_secs),
    newAtM: at(c.new_at_m),
    otherAtM: at(c.other_at_m),
    distanceM: num(c.distance_m),
    requiredM: num(c.required_m),
  }));
}

function parseFlight(f) {
  return {
    id: f.id, uavId: String(f.uav_id), startedAtMs: f.started_at_unix_ms,
    endedAtMs: f.ended_at_unix_ms ?? null, model: f.model, sampleCount: f.sample_count ?? 0,
    sourceLabel: f.source?.label ?? null,
  };
}

/**
 * A client for one server, authenticated with the operator token.
 * `base` is the server's origin (default: the page's).
 */
/** The discrepancy report, in the dashboard's terms. */
export function parseDiscrepancy(r) {
  const num = (v) => (typeof v === 'number' && Number.isFinite(v) ? v : null);
  return {
    flightId: r.flight_id,
    verdict: r.verdict,
    summary: String(r.summary || ''),
    effects: (r.effects || []).map((e) => ({ name: String(e.name), params: { ...(e.params || {}) } })),
    gapBefore: num(r.gap_before),
    gapAfter: num(r.gap_after),
    unexplained: r.unexplained ? {
      gapM: num(r.unexplained.gap_m),
      overNoise: num(r.unexplained.over_noise),
      dependsOn: (r.unexplained.depends_on || []).map(String),
    } : null,
    rejected: ((r.selection && r.selection.rejected) || []).map((c) => ({
      name: String(c.name), reason: String(c.reason),
      pValue: num(c.p_value), gain: num(c.gain),
    })),
    analysed: r.analysed ? {
      fromSecs: num(r.analysed.from_secs), toSecs: num(r.analysed.to_secs),
      dtSecs: num(r.analysed.dt_secs), samples: r.analysed.samples,
    } : null,
  };
}

export function createApi(token, base = window.location.origin) {
  const origin = new URL(base);
  const wsBase = `${origin.protocol === 'https:' ? 'wss:' : 'ws:'}//${origin.host}`;

  async function request(method, path, body) {
    let res;
    try {
      res = await fetch(new URL(path, origin), {
        method,
        headers: {
          Authorization: `Bearer ${token}`,
          ...(body === undefined ? {} : { 'Content-Type': 'application/json' }),
        },
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (e) {
      throw new ApiError(0, 'unreachable', `cannot reach the server (${e.message})`);
    }
    if (res.status === 204) return null;
    const text = await res.text();
    let json = null;
    try { json = text ? JSON.parse(text) : null; } catch { /* not JSON */ }
    if (!res.ok) {
      const message = (json && json.message) || text || res.statusText;
      const code = (json && json.error) || String(res.status);
      throw new ApiError(res.status, code, message, json);
    }
    return json;
  }

  /** Opens a WebSocket whose parsed messages go to `onMessage`; returns a closer. */
  function socket(path, { onMessage, onOpen, onClose }) {
    const sep = path.includes('?') ? '&' : '?';
    const ws = new WebSocket(`${wsBase}${path}${sep}token=${encodeURIComponent(token)}`);
    ws.onopen = () => onOpen && onOpen();
    ws.onmessage = (ev) => {
      let m;
      try { m = parseMessage(JSON.parse(ev.data)); } catch { return; }
      if (m) onMessage(m);
    };
    ws.onclose = (ev) => onClose && onClose(ev);
    return {
      close: () => ws.close(),
      /** Live stream only: summaries for all, samples and horizons of `uavs` (docs/operator-stream.md). */
      subscribe: (uavs, summaryPeriodSecs = 1) => {
        if (ws.readyState !== WebSocket.OPEN) return false;
        ws.send(JSON.stringify({ type: 'subscribe', uavs, summary_period_secs: summaryPeriodSecs }));
        return true;
      },
    };
  }

  return {
    listUavs: async () => (await request('GET', '/api/uavs')).map(parseStatus),
    getUav: async (id) => parseStatus(await request('GET', `/api/uavs/${encodeURIComponent(id)}`)),
    // `override`: accept a separation conflict knowingly (the server records it).
    setTrajectory: (id, trajectory, override = false) =>
      request('PUT', `/api/uavs/${encodeURIComponent(id)}/trajectory`,
        override ? { trajectory: trajectoryBody(trajectory), override: true } : trajectoryBody(trajectory)),
    hover: (id) => request('POST', `/api/uavs/${encodeURIComponent(id)}/command`, { command: 'hover' }),
    land: (id) => request('POST', `/api/uavs/${encodeURIComponent(id)}/command`, { command: 'land' }),
    /** Leave a commanded land/hold and fly the server's horizons again. */
    resume: (id) => request('POST', `/api/uavs/${encodeURIComponent(id)}/command`, { command: 'resume' }),
    setGpLearning: (id, enabled) =>
      request('POST', `/api/uavs/${encodeURIComponent(id)}/command`, { command: 'gp_learning', enabled }),
    /** Delay-compensation mode: `none`, `thesis` or `exact`. */
    setCompensation: (id, mode) =>
      request('POST', `/api/uavs/${encodeURIComponent(id)}/command`, { command: 'compensation', mode }),
    /** The service's alarm list (up and recent), newest first. */
    listAlarms: async () => ((await request('GET', '/api/alarms')).alarms || []).map(parseAlarm),
    /** Acknowledges alarm `id` as this operator: the alarm after it. */
    ackAlarm: async (id) => parseAlarm(await request('POST', `/api/alarms/${encodeURIComponent(id)}/ack`)),
    listFlights: async () => (await request('GET', '/api/flights')).map(parseFlight),
    flightSamples: async (id) =>
      (await request('GET', `/api/flights/${encodeURIComponent(id)}/samples`)).map(parseSample),
    /** Runs the model-discrepancy workflow on a stored flight (nominal start model). */
    flightDiscrepancy: async (id) => parseDiscrepancy(
      await request('POST', `/api/flights/${encodeURIComponent(id)}/discrepancy`, {})),
    /** The live stream of every UAV (every message until it subscribes). */
    operatorStream: (handlers) => socket('/ws/operator', handlers),
    /** The live stream, subscribed from the start: summaries, events and faults. */
    operatorSummaryStream: (handlers) => socket('/ws/operator?stream=summary', handlers),
    /** A stored flight's stream at `speed`× real time. */
    replayStream: (flightId, speed, handlers) =>
      socket(`/ws/replay/${encodeURIComponent(flightId)}?speed=${encodeURIComponent(speed)}`, handlers),
  };
}
