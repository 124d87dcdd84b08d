// A stand-in for `cloudpilot demo`, for developing the dashboard (and running its
// browser tests with FAKE=1) before the real service exists. Node built-ins only.
//
// It mimics the service's REST and WebSocket shapes (see web/js/api.js for the
// list) with a crude simulation: first-order velocity UAVs (tau 0.3 s) under a
// saturated proportional tracker (|u| <= 0.6 m/s), 10 Hz, delays drawn per UAV.
// It is not a model of the real controller; only the wire format matters here.
//
// Usage: node fake_server.mjs [demo] [--uavs N] [--duration S] [--addr HOST:PORT]
//                             [--token T] [--db PATH (ignored)]
// Prints `dashboard: http://HOST:PORT/?token=TOKEN` once listening.

import http from 'node:http';
import crypto from 'node:crypto';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const WEB_DIR = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const DT = 0.1;
const H = 20;
const U_MAX = 0.6;
const TAU = 0.3;
// The demo's grid (src/demo.rs): cells 2.5 m apart, as square as it gets, centred.
const PITCH = 2.5;
const COLUMNS = Math.max(1, Math.ceil(Math.sqrt(opts_uavs())));
const GEOFENCE = Math.max(5, Math.ceil(((COLUMNS - 1) / 2) * PITCH + 0.6 + 1));
function opts_uavs() {
  const i = process.argv.indexOf('--uavs');
  return i >= 0 ? Number(process.argv[i + 1]) : 3;
}

function parseArgs(argv) {
  const o = { uavs: 3, duration: 120, addr: '127.0.0.1:0', token: crypto.randomBytes(12).toString('hex') };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    const next = () => argv[++i];
    if (a === '--uavs') o.uavs = Number(next());
    else if (a === '--duration') o.duration = Number(next());
    else if (a === '--addr') o.addr = next();
    else if (a === '--token') o.token = next();
    else if (a === '--db') next();
  }
  return o;
}

const opts = parseArgs(process.argv.slice(2));
const startMs = Date.now();
const nowSecs = () => (Date.now() - startMs) / 1000;

// ---- trajectories (the core's semantics) ----
function desiredAt(tr, t) {
  t = Math.max(0, t);
  switch (tr.kind) {
    case 'hover': return [tr.x_m, tr.y_m, 0, 0];
    case 'circle': {
      const w = (2 * Math.PI) / tr.period_secs;
      const th = (tr.phase_rad || 0) + w * t;
      const r = tr.radius_m;
      return [tr.center_x_m + r * Math.cos(th), tr.center_y_m + r * Math.sin(th), -r * w * Math.sin(th), r * w * Math.cos(th)];
    }
    case 'lemniscate': {
      const w = (2 * Math.PI) / tr.period_secs;
      const s = Math.sin(w * t), c = Math.cos(w * t), a = tr.half_width_m;
      return [tr.center_x_m + a * s, tr.center_y_m + a * s * c, a * w * c, a * w * (c * c - s * s)];
    }
    case 'waypoints': {
      let rem = t * tr.speed_mps;
      const p = tr.points;
      for (let i = 0; i + 1 < p.length; i++) {
        const dx = p[i + 1][0] - p[i][0], dy = p[i + 1][1] - p[i][1];
        const len = Math.hypot(dx, dy);
        if (len <= 0) continue;
        if (rem <= len) {
          const s = rem / len;
          return [p[i][0] + s * dx, p[i][1] + s * dy, (tr.speed_mps * dx) / len, (tr.speed_mps * dy) / len];
        }
        rem -= len;
      }
      const last = p[p.length - 1];
      return [last[0], last[1], 0, 0];
    }
    default: return [0, 0, 0, 0];
  }
}

class Unprocessable extends Error {}

function validateTrajectory(tr) {
  if (!tr || typeof tr !== 'object') throw new Unprocessable('the body must be a JSON object');
  const fields = {
    hover: ['x_m', 'y_m'],
    circle: ['center_x_m', 'center_y_m', 'radius_m', 'period_secs'],
    lemniscate: ['center_x_m', 'center_y_m', 'half_width_m', 'period_secs'],
    waypoints: ['speed_mps'],
  }[tr.kind];
  if (!fields) throw new Unprocessable(`unknown variant \`${tr.kind}\`, expected one of \`hover\`, \`circle\`, \`lemniscate\`, \`waypoints\``);
  for (const f of fields) {
    if (tr[f] === undefined) throw new Unprocessable(`missing field \`${f}\``);
    if (typeof tr[f] !== 'number' || !Number.isFinite(tr[f])) throw new Unprocessable(`\`${f}\` must be a finite number`);
  }
  const positive = (f) => { if (!(tr[f] > 0)) throw new Unprocessable(`\`${f}\` = ${tr[f]} is invalid: must be positive`); };
  let speed = 0;
  let pts = [];
  if (tr.kind === 'hover') pts = [[tr.x_m, tr.y_m]];
  if (tr.kind === 'circle') {
    positive('radius_m'); positive('period_secs');
    speed = (2 * Math.PI * tr.radius_m) / tr.period_secs;
  }
  if (tr.kind === 'lemniscate') {
    positive('half_width_m'); positive('period_secs');
    speed = ((2 * Math.PI) / tr.period_secs) * tr.half_width_m * Math.SQRT2;
  }
  if (tr.kind === 'waypoints') {
    positive('speed_mps');
    if (!Array.isArray(tr.points) || tr.points.length === 0) throw new Unprocessable('`points` = 0 is invalid: at least one point is needed');
    for (const p of tr.points) {
      if (!Array.isArray(p) || p.length !== 2 || !p.every(Number.isFinite)) throw new Unprocessable('`points` must be finite numbers');
    }
    pts = tr.points;
    speed = tr.speed_mps;
  }
  if (tr.kind === 'circle' || tr.kind === 'lemniscate') {
    for (let i = 0; i < 400; i++) pts.push(desiredAt(tr, (tr.period_secs * i) / 400));
  }
  for (const p of pts) {
    if (Math.abs(p[0]) > GEOFENCE || Math.abs(p[1]) > GEOFENCE) {
      throw new Unprocessable(`the trajectory leaves the geofence (|x|, |y| ≤ ${GEOFENCE} m) at (${p[0].toFixed(3)}, ${p[1].toFixed(3)})`);
    }
  }
  if (speed > U_MAX + 1e-9) throw new Unprocessable(`the trajectory needs ${speed.toFixed(3)} m/s, above the limit of ${U_MAX} m/s`);
}

// ---- simulated fleet ----
const flights = [];
const uavs = [];
const delayMeans = [0.05, 0.15, 0.5, 0.1, 0.3];
for (let i = 0; i < opts.uavs; i++) {
  const id = `uav-${i + 1}`;
  const rows = Math.ceil(opts.uavs / COLUMNS);
  const cx = ((i % COLUMNS) - (COLUMNS - 1) / 2) * PITCH;
  const cy = ((rows - 1) / 2 - Math.floor(i / COLUMNS)) * PITCH;
  const flight = { id: i + 1, uav_id: id, started_at_unix_ms: startMs, ended_at_unix_ms: null, model: i === 2 ? 'nominal+gp' : 'nominal', settings: {}, samples: [], horizons: [], events: [] };
  flights.push(flight);
  uavs.push({
    id, flight,
    x: [cx + 0.5, cy, 0, 0],
    trajectory: { kind: 'circle', center_x_m: cx, center_y_m: cy, radius_m: 0.5, period_secs: 10, phase_rad: 0 },
    trajStart: 0,
    delayMean: delayMeans[i % delayMeans.length],
    clockOffset: 0.02 * (i + 1) - 0.03,
    tauU: null, tauD: null, seq: 0, errSq: 0, n: 0,
    gp: i === 2, mode: 'track', failsafe: null,
  });
}

function controller(u, x, t) {
  const d = desiredAt(u.trajectory, t - u.trajStart);
  if (u.mode === 'land') return [[0, 0], d];
  let ux = d[2] + 1.5 * (d[0] - x[0]);
  let uy = d[3] + 1.5 * (d[1] - x[1]);
  const n = Math.hypot(ux, uy);
  if (n > U_MAX) { ux *= U_MAX / n; uy *= U_MAX / n; }
  return [[ux, uy], d];
}

function step(x, uu) {
  const a = Math.exp(-DT / TAU);
  const vx = uu[0] + (x[2] - uu[0]) * a;
  const vy = uu[1] + (x[3] - uu[1]) * a;
  return [x[0] + (DT * (x[2] + vx)) / 2, x[1] + (DT * (x[3] + vy)) / 2, vx, vy];
}

const noise = () => (Math.random() + Math.random() + Math.random() - 1.5) * 0.4;

function status(u) {
  return {
    id: u.id, connected: true, last_seen_secs_ago: Math.random() * 0.1, flight_id: u.flight.id,
    session: {
      state: u.x, tau_u_secs: u.tauU, tau_d_secs: u.tauD, clock_offset_secs: u.clockOffset,
      failsafe: u.failsafe, tracking_rmse_m: u.n ? Math.sqrt(u.errSq / u.n) : null,
      model: u.gp ? 'nominal+gp' : 'nominal', trajectory: u.trajectory, gp_learning: u.gp, compensation: u.mode_comp || 'exact',
    },
  };
}

// Listeners: `ws.sub` is null for the firehose, else {uavs: Set} (docs/operator-stream.md).
const operators = new Set();
function broadcast(msg, fullRateOf = null) {
  let text = null;
  for (const ws of operators) {
    if (ws.sub && (msg.type === 'fleet' || (fullRateOf !== null && !ws.sub.uavs.has(fullRateOf)))) continue;
    text ??= JSON.stringify(msg);
    ws.send(text);
  }
}

const ALARM_FAILSAFE = 1; const ALARM_LINK_DOWN = 2; const ALARM_TRACKING = 4; const ALARM_SEPARATION = 16;
/** The pairs with a separation alarm up (`a:b`), as the test hook raised them. */
const separationPairs = new Set();
const separationAlarmed = (id) => [...separationPairs].some((k) => k.split(':').includes(id));
function summary() {
  return {
    type: 'summary', t_unix_ms: Date.now(), geofence_half_width_m: GEOFENCE, tracking_alarm_m: 0.5,
    columns: ['id', 'x_m', 'y_m', 'connected', 'failsafe', 'tracking_rmse_m', 'alarms'],
    rows: uavs.map((u) => {
      const rmse = u.n ? Math.sqrt(u.errSq / u.n) : null;
      const fs = u.failsafe === 'hold' ? 1 : u.failsafe === 'landing' ? 2 : 0;
      const alarms = (fs ? ALARM_FAILSAFE : 0) | (u.connected === false ? ALARM_LINK_DOWN : 0) | (rmse > 0.5 ? ALARM_TRACKING : 0)
        | (separationAlarmed(u.id) ? ALARM_SEPARATION : 0);
      return [u.id, Math.round(u.x[0] * 1000) / 1000, Math.round(u.x[1] * 1000) / 1000, u.connected !== false, fs, rmse, alarms];
    }),
  };
}

function onOperatorText(ws, text) {
  let m;
  try { m = JSON.parse(text); } catch { m = null; }
  if (!m || m.type !== 'subscribe' || !Array.isArray(m.uavs)) {
    ws.send(JSON.stringify({ type: 'error', code: 'bad_message', message: 'expected {"type": "subscribe", "uavs": [...]}' }));
    return;
  }
  if (m.uavs.length > 256) {
    ws.send(JSON.stringify({ type: 'error', code: 'bad_subscribe', message: `${m.uavs.length} UAVs selected, at most 256` }));
    return;
  }
  ws.sub = { uavs: new Set(m.uavs.map(String)) };
  ws.send(JSON.stringify({ type: 'subscribed', uavs: [...ws.sub.uavs].sort(), summary_period_secs: 1 }));
  ws.send(JSON.stringify(summary()));
}

function event(u, kind, detail) {
  const e = { flight_id: u.flight.id, t_secs: nowSecs(), kind, detail };
  u.flight.events.push(e);
  broadcast({ type: 'event', uav_id: u.id, event: e });
}

function tick() {
  const t = nowSecs();
  for (const u of uavs) {
    const [uu, d] = controller(u, u.x, t);
    u.x = step(u.x, uu);
    u.tauU = Math.max(0.005, u.delayMean * (1 + noise()));
    u.tauD = Math.max(0.005, u.delayMean * (1 + noise()));
    const err2 = (u.x[0] - d[0]) ** 2 + (u.x[1] - d[1]) ** 2;
    u.errSq += err2; u.n += 1;
    const sample = {
      flight_id: u.flight.id, t_secs: t, x: u.x[0], y: u.x[1], vx: u.x[2], vy: u.x[3], ux: uu[0], uy: uu[1],
      tau_u_secs: u.tauU, tau_d_secs: u.tauD, desired_x: d[0], desired_y: d[1],
    };
    u.flight.samples.push(sample);
    u.flight.ended_at_unix_ms = null;
    broadcast({ type: 'sample', uav_id: u.id, sample }, u.id);
    const inputs = [], predicted = [];
    let xp = u.x;
    for (let k = 1; k <= H; k++) {
      const [up] = controller(u, xp, t + k * DT);
      xp = step(xp, up);
      inputs.push(up); predicted.push(xp);
    }
    const horizon = { flight_id: u.flight.id, t_secs: t, seq: ++u.seq, inputs, predicted };
    u.flight.horizons.push(horizon);
    broadcast({ type: 'horizon', uav_id: u.id, horizon }, u.id);
  }
}

// ---- minimal WebSocket server (RFC 6455 text frames, enough for the dashboard) ----
function upgrade(req, socket) {
  const key = req.headers['sec-websocket-key'];
  const accept = crypto.createHash('sha1').update(key + '258EAFA5-E914-47DA-95CA-C5AB0DC85B11').digest('base64');
  socket.write(`HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: ${accept}\r\n\r\n`);
  const ws = {
    open: true,
    onclose: () => {},
    send(text) {
      if (!this.open) return;
      const payload = Buffer.from(text);
      let header;
      if (payload.length < 126) header = Buffer.from([0x81, payload.length]);
      else if (payload.length < 65536) { header = Buffer.alloc(4); header[0] = 0x81; header[1] = 126; header.writeUInt16BE(payload.length, 2); }
      else { header = Buffer.alloc(10); header[0] = 0x81; header[1] = 127; header.writeBigUInt64BE(BigInt(payload.length), 2); }
      socket.write(Buffer.concat([header, payload]));
    },
    close(code = 1000) {
      if (!this.open) return;
      const b = Buffer.alloc(4); b[0] = 0x88; b[1] = 2; b.writeUInt16BE(code, 2);
      socket.write(b); this.open = false; socket.end(); this.onclose();
    },
  };
  // Client frames are masked; text frames go to `ws.ontext`, a close closes.
  let pending = Buffer.alloc(0);
  socket.on('data', (buf) => {
    pending = Buffer.concat([pending, buf]);
    for (;;) {
      if (pending.length < 2) return;
      const op = pending[0] & 0x0f;
      let len = pending[1] & 0x7f;
      let at = 2;
      if (len === 126) { if (pending.length < 4) return; len = pending.readUInt16BE(2); at = 4; }
      else if (len === 127) { if (pending.length < 10) return; len = Number(pending.readBigUInt64BE(2)); at = 10; }
      const masked = (pending[1] & 0x80) !== 0;
      const need = at + (masked ? 4 : 0) + len;
      if (pending.length < need) return;
      const mask = masked ? pending.subarray(at, at + 4) : null;
      const payload = Buffer.from(pending.subarray(need - len, need));
      if (mask) for (let i = 0; i < payload.length; i++) payload[i] ^= mask[i & 3];
      pending = pending.subarray(need);
      if (op === 0x8) { ws.close(); return; }
      if (op === 0x1 && ws.ontext) ws.ontext(payload.toString('utf8'));
    }
  });
  socket.on('close', () => { if (ws.open) { ws.open = false; ws.onclose(); } });
  socket.on('error', () => {});
  return ws;
}

// ---- HTTP ----
const TYPES = { '.html': 'text/html; charset=utf-8', '.js': 'text/javascript; charset=utf-8', '.css': 'text/css; charset=utf-8', '.svg': 'image/svg+xml', '.png': 'image/png' };

function send(res, code, body) {
  if (body === undefined) { res.writeHead(code); res.end(); return; }
  res.writeHead(code, { 'Content-Type': 'application/json' });
  res.end(JSON.stringify(body));
}
const err = (res, code, error, message) => send(res, code, { error, message });

function authorized(req, url) {
  const h = req.headers.authorization || '';
  if (h.startsWith('Bearer ') && h.slice(7).trim() === opts.token) return true;
  return req.headers.upgrade === 'websocket' && url.searchParams.get('token') === opts.token;
}

async function readJson(req) {
  let text = '';
  for await (const chunk of req) text += chunk;
  return JSON.parse(text);
}

const server = http.createServer(async (req, res) => {
  const url = new URL(req.url, 'http://x');
  const p = url.pathname;
  if (p.startsWith('/api/')) {
    if (!authorized(req, url)) return err(res, 401, 'unauthorized', 'the operator token is missing or wrong');
    let m;
    if (req.method === 'GET' && p === '/api/uavs') return send(res, 200, uavs.map(status));
    // Test hook (not in the real API): raise a service fault on the operator stream,
    // shaped as the real server's `fault` message.
    if (req.method === 'POST' && p === '/api/__test/fault') {
      const body = await readJson(req);
      broadcast({ type: 'fault', fault: { kind: body.kind, uav_id: body.uav_id ?? null, detail: body.detail, at_unix_ms: Date.now() } });
      return send(res, 204);
    }
    // Test hook (not in the real API): a separation alarm between two UAVs, shaped as
    // the real server's `separation` message.
    if (req.method === 'POST' && p === '/api/__test/separation') {
      const body = await readJson(req);
      const [a, b] = [body.uav_a, body.uav_b].sort();
      const raised = body.state !== 'cleared';
      if (raised) separationPairs.add(`${a}:${b}`);
      else separationPairs.delete(`${a}:${b}`);
      broadcast({
        type: 'separation',
        alarm: {
          state: raised ? 'raised' : 'cleared', uav_a: a, uav_b: b,
          closest_in_secs: raised ? 2.5 : null, first_loss_in_secs: raised ? 1.5 : null,
          min_distance_m: raised ? 0.12 : null, required_m: raised ? 0.9 : null,
          a_at_m: raised ? [0, 0] : null, b_at_m: raised ? [0.12, 0] : null,
        },
      });
      return send(res, 204);
    }
    if ((m = p.match(/^\/api\/uavs\/([^/]+)(\/trajectory|\/command)?$/))) {
      const u = uavs.find((v) => v.id === decodeURIComponent(m[1]));
      if (!u) return err(res, 404, 'not_found', `no UAV \`${m[1]}\` is registered`);
      if (!m[2] && req.method === 'GET') return send(res, 200, status(u));
      let body;
      try { body = await readJson(req); } catch (e) { return err(res, 400, 'bad_request', `Failed to parse the request body as JSON: ${e.message}`); }
      if (m[2] === '/trajectory' && req.method === 'PUT') {
        try { validateTrajectory(body); } catch (e) {
          if (e instanceof Unprocessable) return err(res, 422, 'unprocessable', e.message);
          throw e;
        }
        u.trajectory = body; u.trajStart = nowSecs(); u.mode = 'track';
        event(u, 'trajectory', body);
        return send(res, 204);
      }
      if (m[2] === '/command' && req.method === 'POST') {
        if (body.command === 'hover') { u.trajectory = { kind: 'hover', x_m: u.x[0], y_m: u.x[1] }; u.mode = 'track'; }
        else if (body.command === 'land') { u.mode = 'land'; u.failsafe = 'landing'; }
        else if (body.command === 'resume') { u.mode = 'track'; u.failsafe = null; }
        else if (body.command === 'gp_learning' && typeof body.enabled === 'boolean') u.gp = body.enabled;
        else if (body.command === 'compensation' && ['none', 'thesis', 'exact'].includes(body.mode)) u.mode_comp = body.mode;
        else return err(res, 422, 'unprocessable', `unknown command ${JSON.stringify(body.command)}`);
        event(u, 'command', body);
        return send(res, 204);
      }
      return err(res, 404, 'not_found', 'no such endpoint');
    }
    if (req.method === 'GET' && p === '/api/flights') {
      return send(res, 200, [...flights].reverse().map(({ samples, horizons, events, ...f }) => ({ ...f, sample_count: samples.length })));
    }
    if ((m = p.match(/^\/api\/flights\/(\d+)\/samples$/))) {
      const f = flights.find((v) => v.id === Number(m[1]));
      if (!f) return err(res, 404, 'not_found', `no flight ${m[1]}`);
      const from = url.searchParams.has('from') ? Number(url.searchParams.get('from')) : -Infinity;
      const to = url.searchParams.has('to') ? Number(url.searchParams.get('to')) : Infinity;
      return send(res, 200, f.samples.filter((s) => s.t_secs >= from && s.t_secs <= to));
    }
    if ((m = p.match(/^\/api\/flights\/(\d+)\/discrepancy$/)) && req.method === 'POST') {
      const f = flights.find((v) => v.id === Number(m[1]));
      if (!f) return err(res, 404, 'not_found', `no flight ${m[1]}`);
      if (f.samples.length < 50) return err(res, 422, 'unprocessable', `flight ${f.id} cannot be analysed: ${f.samples.length} samples, need at least 50`);
      const t = f.samples.map((s) => s.t_secs);
      return send(res, 200, {
        flight_id: f.id,
        analysed: { from_secs: t[0], to_secs: t[t.length - 1], dt_secs: 0.05, samples: t.length },
        effects: [{ name: 'linear_drag', params: { c_per_sec: 0.4 } }],
        gap_before: 0.05, gap_after: 0.01, verdict: 'effects_named', selection: { rejected: [] }, unexplained: null,
        summary: 'named: linear_drag (c_per_sec=0.4000)',
      });
    }
    return err(res, 404, 'not_found', 'no such endpoint');
  }
  // static files
  let rel = decodeURIComponent(p === '/' ? '/index.html' : p);
  const file = path.resolve(WEB_DIR, '.' + rel);
  if (!file.startsWith(WEB_DIR) || file.includes('node_modules') || !fs.existsSync(file) || fs.statSync(file).isDirectory()) {
    res.writeHead(404); res.end('not found'); return;
  }
  res.writeHead(200, { 'Content-Type': TYPES[path.extname(file)] || 'application/octet-stream' });
  fs.createReadStream(file).pipe(res);
});

server.on('upgrade', (req, socket) => {
  const url = new URL(req.url, 'http://x');
  if (!authorized(req, url)) {
    socket.end('HTTP/1.1 401 Unauthorized\r\nContent-Length: 0\r\n\r\n');
    return;
  }
  if (url.pathname === '/ws/operator') {
    const ws = upgrade(req, socket);
    ws.sub = url.searchParams.get('stream') === 'summary' ? { uavs: new Set() } : null;
    operators.add(ws);
    ws.onclose = () => operators.delete(ws);
    ws.ontext = (text) => onOperatorText(ws, text);
    if (ws.sub) ws.send(JSON.stringify(summary()));
    else ws.send(JSON.stringify({ type: 'fleet', uavs: uavs.map(status) }));
    return;
  }
  const m = url.pathname.match(/^\/ws\/replay\/(\d+)$/);
  const f = m && flights.find((v) => v.id === Number(m[1]));
  if (!f) { socket.end('HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n'); return; }
  const speed = url.searchParams.has('speed') ? Number(url.searchParams.get('speed')) : 1;
  if (!(speed > 0 && speed <= 1000)) { socket.end('HTTP/1.1 422 Unprocessable Entity\r\nContent-Length: 0\r\n\r\n'); return; }
  const ws = upgrade(req, socket);
  const records = [
    ...f.samples.map((s) => [s.t_secs, 0, { type: 'sample', uav_id: f.uav_id, sample: s }]),
    ...f.horizons.map((h) => [h.t_secs, 1, { type: 'horizon', uav_id: f.uav_id, horizon: h }]),
    ...f.events.map((e) => [e.t_secs, 2, { type: 'event', uav_id: f.uav_id, event: e }]),
  ].sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  const t0 = records.length ? records[0][0] : 0;
  const began = Date.now();
  let i = 0;
  const pump = () => {
    if (!ws.open) return;
    const elapsed = ((Date.now() - began) / 1000) * speed;
    while (i < records.length && records[i][0] - t0 <= elapsed) ws.send(JSON.stringify(records[i++][2]));
    if (i >= records.length) { ws.send(JSON.stringify({ type: 'replay_end', flight_id: f.id })); ws.close(); return; }
    setTimeout(pump, 20);
  };
  pump();
});

const [host, port] = [opts.addr.slice(0, opts.addr.lastIndexOf(':')), Number(opts.addr.slice(opts.addr.lastIndexOf(':') + 1))];
server.listen(port, host, () => {
  const a = server.address();
  process.stdout.write(`dashboard: http://${a.address}:${a.port}/?token=${opts.token}\n`);
});
const ticker = setInterval(tick, DT * 1000);
const fleetTimer = setInterval(() => {
  broadcast({ type: 'fleet', uavs: uavs.map(status) });
  let text = null;
  for (const ws of operators) {
    if (!ws.sub) continue;
    text ??= JSON.stringify(summary());
    ws.send(text);
    const selected = uavs.filter((u) => ws.sub.uavs.has(u.id));
    if (selected.length) ws.send(JSON.stringify({ type: 'status', uavs: selected.map(status) }));
  }
}, 1000);

function shutdown() {
  clearInterval(ticker); clearInterval(fleetTimer);
  for (const f of flights) f.ended_at_unix_ms = Date.now();
  for (const ws of operators) ws.close(1001);
  server.close();
  server.closeAllConnections?.();
  setTimeout(() => process.exit(0), 50);
}
process.on('SIGINT', shutdown);
process.on('SIGTERM', shutdown);
setTimeout(shutdown, opts.duration * 1000);
