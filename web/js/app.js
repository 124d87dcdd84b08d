// The dashboard: sign-in, the live fleet (table, map, plots, events), commands and
// replay. Server contact goes through api.js only.

import { ApiError, createApi, parseTrajectory } from './api.js';
import { FleetMap } from './map.js';
import { TimePlot } from './plot.js';
import { Replay } from './replay.js';
import {
  describeTrajectory, formatPoints, parsePoints, trajectoryPath, trajectorySpeed,
} from './trajectory.js';

const TOKEN_KEY = 'cloudpilot.operatorToken';
const COLORS = ['#2563eb', '#dc2626', '#059669', '#d97706', '#7c3aed', '#0891b2', '#db2777', '#4d7c0f'];
const TRAIL_SAMPLES = 1200; // one sample per telemetry: 60 s at the default 20 Hz
const PLOT_WINDOW_SECS = 30;
const FRAME_MS = 66; // ~15 frames/s: smooth enough, light on shared CPUs

const $ = (id) => document.getElementById(id);

const app = {
  api: null,
  conflict: null, // the last assignment refused for a separation conflict
  live: null, // the operator stream
  liveUp: false,
  uavs: new Map(), // id -> UAV view state
  selected: null,
  replay: null,
  flights: [],
  events: [],
  faults: 0,
  previewOn: false,
  t0: performance.now() / 1000,
};

const nowSecs = () => performance.now() / 1000 - app.t0;

// ---------------------------------------------------------------- sign-in

function takeToken() {
  const url = new URL(window.location.href);
  const fromUrl = url.searchParams.get('token');
  if (fromUrl) {
    sessionStorage.setItem(TOKEN_KEY, fromUrl);
    // Keep the token out of the address bar, history and screenshots.
    url.searchParams.delete('token');
    window.history.replaceState(null, '', url.pathname + url.search + url.hash);
    return fromUrl;
  }
  return sessionStorage.getItem(TOKEN_KEY);
}

function showLogin(message) {
  $('dashboard').hidden = true;
  $('logout').hidden = true;
  $('login').hidden = false;
  $('login-error').hidden = !message;
  $('login-error').textContent = message || '';
  $('token-input').focus();
}

async function signIn(token) {
  const api = createApi(token);
  let uavs;
  try {
    uavs = await api.listUavs();
  } catch (e) {
    sessionStorage.removeItem(TOKEN_KEY);
    showLogin(e instanceof ApiError && (e.status === 401 || e.status === 403)
      ? `The server refused this token: ${e.message}`
      : `Could not sign in: ${e.message}`);
    return;
  }
  sessionStorage.setItem(TOKEN_KEY, token);
  app.api = api;
  $('login').hidden = true;
  $('dashboard').hidden = false;
  $('logout').hidden = false;
  onFleet(uavs);
  connectLive();
  refreshFlights();
}

function signOut() {
  sessionStorage.removeItem(TOKEN_KEY);
  if (app.live) app.live.close();
  app.live = null;
  app.api = null;
  stopReplay();
  setLink('offline');
  showLogin('');
}

// ---------------------------------------------------------------- live stream

function setLink(kind) {
  const el = $('link-status');
  const map = {
    live: ['pill pill-ok', 'live'],
    connecting: ['pill pill-warn', 'connecting…'],
    offline: ['pill pill-bad', 'offline'],
  };
  [el.className, el.textContent] = map[kind];
}

function connectLive() {
  if (!app.api) return;
  setLink('connecting');
  const api = app.api;
  app.live = api.operatorStream({
    onOpen: () => { app.liveUp = true; setLink('live'); },
    onMessage: onLiveMessage,
    onClose: () => {
      app.liveUp = false;
      if (app.api !== api) return; // signed out
      setLink('offline');
      setTimeout(() => { if (app.api === api) connectLive(); }, 1500);
    },
  });
}

function uavView(id) {
  let u = app.uavs.get(id);
  if (!u) {
    u = {
      id,
      color: COLORS[app.uavs.size % COLORS.length],
      status: null,
      position: null,
      velocity: null,
      desired: null,
      trail: [],
      horizon: null,
      errNow: null,
      lastSampleAt: null,
      series: { tauU: [], tauD: [], err: [] },
    };
    app.uavs.set(id, u);
    if (!app.selected) app.selected = id;
    rebuildFleetRows();
  }
  return u;
}

function onFleet(statuses) {
  for (const s of statuses) {
    const u = uavView(s.id);
    u.status = s;
    // Positions come from the samples (one per telemetry); the 1 Hz status is the
    // fallback when no sample arrived lately (stream just opened, or samples dropped).
    const stale = !u.lastSampleAt || performance.now() - u.lastSampleAt > 1500;
    if (stale && s.position) { u.position = s.position; u.velocity = s.velocity; }
  }
}

function pushCapped(list, item, cap) {
  list.push(item);
  if (list.length > cap) list.splice(0, list.length - cap);
}

function onLiveMessage(m) {
  switch (m.type) {
    case 'fleet':
      onFleet(m.uavs);
      break;
    case 'sample': {
      const u = uavView(m.uavId);
      const s = m.sample;
      const t = nowSecs();
      u.lastSampleAt = performance.now();
      u.position = [s.x, s.y];
      u.velocity = [s.vx, s.vy];
      u.desired = s.desired;
      u.errNow = Math.hypot(s.x - s.desired[0], s.y - s.desired[1]);
      pushCapped(u.trail, [s.x, s.y], TRAIL_SAMPLES);
      pushCapped(u.series.tauU, [t, s.tauUSecs], TRAIL_SAMPLES);
      pushCapped(u.series.tauD, [t, s.tauDSecs], TRAIL_SAMPLES);
      pushCapped(u.series.err, [t, u.errNow], TRAIL_SAMPLES);
      break;
    }
    case 'horizon':
      uavView(m.uavId).horizon = m.predicted;
      break;
    case 'event':
      addEvent(m);
      break;
    case 'lagged':
      addEvent({ uavId: '—', t: null, kind: 'lagged', detail: `skipped ${m.skipped} messages` });
      break;
    case 'fault':
      onFault(m);
      break;
    default:
      break;
  }
}

/** A fault inside the service: counted in the header, listed with the events. */
function onFault(f) {
  app.faults += 1;
  const el = $('fault-status');
  el.hidden = false;
  el.textContent = `${app.faults} fault${app.faults === 1 ? '' : 's'}`;
  el.title = `${f.kind}: ${f.detail}`;
  addEvent({ uavId: f.uavId ?? '—', t: null, kind: `fault ${f.kind}`, detail: f.detail });
}

/** An event's detail in a few words: a trajectory described, an object as k=v pairs. */
function describeDetail(d) {
  if (d === null || d === undefined) return '';
  if (typeof d !== 'object') return String(d);
  // A live GP refit: adopted or rejected by the gate, and why.
  if (typeof d.adopted === 'boolean' && typeof d.reason === 'string') {
    return `${d.adopted ? 'adopted' : 'rejected, model kept'}: ${d.reason}`;
  }
  const t = parseTrajectory(d) || (d.trajectory && parseTrajectory(d.trajectory));
  if (t) return describeTrajectory(t);
  return Object.entries(d)
    .map(([k, v]) => (k === 'command' ? String(v) : `${k}=${typeof v === 'object' ? JSON.stringify(v) : v}`))
    .join(' ');
}

function addEvent(e) {
  app.events.unshift(e);
  app.events.length = Math.min(app.events.length, 100);
  const li = document.createElement('li');
  const detail = describeDetail(e.detail);
  li.innerHTML = '<span class="t"></span><span class="k"></span><span class="d"></span>';
  li.children[0].textContent = e.t === null || e.t === undefined ? '' : `${e.t.toFixed(1)} s`;
  li.children[1].textContent = e.uavId;
  li.children[2].textContent = `${e.kind}  ${detail ?? ''}`;
  li.children[2].title = li.children[2].textContent;
  const ol = $('events');
  ol.prepend(li);
  while (ol.children.length > 100) ol.lastChild.remove();
}

// ---------------------------------------------------------------- fleet table

const fmtMs = (secs) => (secs === null ? '—' : (secs * 1000).toFixed(0));
const fmtM = (m, d = 2) => (m === null || m === undefined ? '—' : m.toFixed(d));

function rebuildFleetRows() {
  const body = $('fleet-body');
  body.textContent = '';
  const sel = $('cmd-uav');
  const keep = sel.value;
  sel.textContent = '';
  for (const u of [...app.uavs.values()].sort((a, b) => a.id.localeCompare(b.id, undefined, { numeric: true }))) {
    const tr = document.createElement('tr');
    tr.dataset.testid = `uav-row-${u.id}`;
    tr.dataset.uav = u.id;
    tr.tabIndex = 0;
    const cells = ['id', 'link', 'pos', 'tauU', 'tauD', 'clock', 'failsafe', 'err', 'rmse', 'model', 'traj', 'gp'];
    for (const c of cells) {
      const td = document.createElement('td');
      td.dataset.col = c;
      td.dataset.testid = `uav-${c}-${u.id}`;
      if (['pos', 'tauU', 'tauD', 'clock', 'err', 'rmse'].includes(c)) td.className = 'num';
      tr.append(td);
    }
    tr.children[0].innerHTML = '<span class="uav-id"><i class="swatch"></i><span></span></span>';
    tr.children[0].querySelector('.swatch').style.background = u.color;
    tr.children[0].querySelector('span span').textContent = u.id;
    const select = () => selectUav(u.id);
    tr.addEventListener('click', select);
    tr.addEventListener('keydown', (ev) => { if (ev.key === 'Enter' || ev.key === ' ') { ev.preventDefault(); select(); } });
    body.append(tr);
    const opt = document.createElement('option');
    opt.value = u.id; opt.textContent = u.id;
    sel.append(opt);
  }
  sel.value = keep && app.uavs.has(keep) ? keep : app.selected;
  updateFleetRows();
}

function updateFleetRows() {
  let linked = 0;
  for (const u of app.uavs.values()) {
    const tr = document.querySelector(`tr[data-uav="${CSS.escape(u.id)}"]`);
    if (!tr) continue;
    const s = u.status;
    const cell = (c) => tr.querySelector(`td[data-col="${c}"]`);
    tr.classList.toggle('selected', u.id === app.selected);
    tr.setAttribute('aria-selected', String(u.id === app.selected));
    if (s && s.connected) linked += 1;
    const link = cell('link');
    if (!s) link.innerHTML = '<span class="pill pill-muted">unknown</span>';
    else if (s.connected) {
      const ago = s.lastSeenSecsAgo === null ? '' : ` · ${s.lastSeenSecsAgo.toFixed(1)} s`;
      link.innerHTML = `<span class="pill pill-ok">up${ago}</span>`;
    } else link.innerHTML = '<span class="pill pill-bad">down</span>';
    const pos = cell('pos');
    if (u.position) {
      pos.textContent = `${u.position[0].toFixed(2)}, ${u.position[1].toFixed(2)}`;
      pos.dataset.x = String(u.position[0]);
      pos.dataset.y = String(u.position[1]);
    } else pos.textContent = '—';
    cell('tauU').textContent = s ? fmtMs(s.tauUSecs) : '—';
    cell('tauD').textContent = s ? fmtMs(s.tauDSecs) : '—';
    cell('clock').textContent = s ? fmtMs(s.clockOffsetSecs) : '—';
    const fs = cell('failsafe');
    if (s && s.failsafe) fs.innerHTML = `<span class="pill pill-bad">${escapeHtml(s.failsafe)}</span>`;
    else fs.innerHTML = '<span class="dim">none</span>';
    cell('err').textContent = fmtM(u.errNow, 3);
    cell('rmse').textContent = s ? fmtM(s.trackingRmseM, 3) : '—';
    cell('model').innerHTML = s && s.model ? `<span class="tag">${escapeHtml(s.model)}</span>` : '—';
    const traj = cell('traj');
    traj.textContent = s ? describeTrajectory(s.trajectory) : '—';
    traj.dataset.kind = s && s.trajectory ? s.trajectory.kind : '';
    const gp = cell('gp');
    gp.innerHTML = s && s.gpLearning ? '<span class="pill pill-ok pill-none">on</span>' : '<span class="pill pill-muted pill-none">off</span>';
    // The last live refit: adopted (flying) or rejected (the model stayed), and why.
    const refit = s && s.lastRefit;
    if (refit) {
      const [cls, word] = refit.adopted ? ['pill-ok', 'adopted'] : ['pill-muted', 'rejected'];
      gp.insertAdjacentHTML('beforeend', ` <span class="pill ${cls} refit">refit ${word}</span>`);
      gp.title = `last refit ${word}: ${refit.reason} (${refit.refitsAdopted} adopted, ${refit.refitsRejected} rejected)`;
    } else gp.title = '';
  }
  $('fleet-count').textContent = `${app.uavs.size} UAV${app.uavs.size === 1 ? '' : 's'} · ${linked} linked`;
  const sel = app.uavs.get(app.selected);
  if (sel && sel.status && document.activeElement !== $('cmd-gp')) $('cmd-gp').checked = sel.status.gpLearning;
  if (sel && sel.status && sel.status.compensation && document.activeElement !== $('cmd-comp')) {
    $('cmd-comp').value = sel.status.compensation;
  }
}

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
}

function selectUav(id) {
  app.selected = id;
  $('cmd-uav').value = id;
  updateFleetRows();
}

// ---------------------------------------------------------------- commands

const field = (id) => $(id);

function numberField(id, label) {
  const el = field(id);
  const v = el.valueAsNumber;
  if (!Number.isFinite(v)) throw new Error(`${label} must be a number`);
  return v;
}

/** The trajectory the form describes (dashboard shape). Throws with a message. */
function formTrajectory() {
  const kind = $('traj-kind').value;
  switch (kind) {
    case 'hover':
      return { kind, x: numberField('p-x', 'x'), y: numberField('p-y', 'y') };
    case 'circle':
      return {
        kind, cx: numberField('p-cx', 'centre x'), cy: numberField('p-cy', 'centre y'),
        radius: numberField('p-radius', 'radius'), period: numberField('p-period', 'period'), phase: 0,
      };
    case 'lemniscate':
      return {
        kind, cx: numberField('p-cx', 'centre x'), cy: numberField('p-cy', 'centre y'),
        halfWidth: numberField('p-half', 'half-width'), period: numberField('p-lperiod', 'period'),
      };
    case 'waypoints': {
      const points = parsePoints($('p-points').value);
      if (!points.length) throw new Error('add at least one waypoint (type them or click the map)');
      return { kind, points, speed: numberField('p-speed', 'speed') };
    }
    default:
      throw new Error(`unknown trajectory kind ${kind}`);
  }
}

function showKindFields() {
  const kind = $('traj-kind').value;
  for (const el of document.querySelectorAll('.params')) {
    el.hidden = !el.dataset.kind.split(' ').includes(kind);
  }
  $('map-hint').textContent = {
    hover: 'Click the map to set the hover point',
    circle: 'Click the map to set the circle’s centre',
    lemniscate: 'Click the map to set the figure eight’s centre',
    waypoints: 'Click the map to add waypoints',
  }[kind];
  updateHint();
}

function updateHint() {
  const hint = $('traj-hint');
  try {
    const t = formTrajectory();
    const v = trajectorySpeed(t);
    hint.textContent = t.kind === 'hover' ? describeTrajectory(t) : `${describeTrajectory(t)} · asks for up to ${v.toFixed(2)} m/s`;
  } catch (e) {
    hint.textContent = e.message;
  }
}

function showResult(ok, message) {
  $('cmd-error').hidden = ok;
  $('cmd-ok').hidden = !ok;
  (ok ? $('cmd-ok') : $('cmd-error')).textContent = message;
}

function clearResult() {
  $('cmd-error').hidden = true;
  $('cmd-ok').hidden = true;
  $('assign-override').hidden = true;
  app.conflict = null;
}

async function runCommand(label, fn, onRefused = null) {
  const id = $('cmd-uav').value;
  if (!id) { showResult(false, 'No UAV selected.'); return; }
  try {
    await fn(id);
    showResult(true, `${label} → ${id}: accepted`);
    return true;
  } catch (e) {
    if (e instanceof ApiError) {
      showResult(false, `${label} refused (${e.status} ${e.code}): ${e.message}`);
      if (onRefused) onRefused(e);
    } else {
      showResult(false, `${label}: ${e.message}`);
    }
    return false;
  }
}

/** Assigns `t` to the selected UAV; a separation conflict (409) is shown with its
 *  closest approach and can then be accepted knowingly ("Assign anyway"). */
async function assignTrajectory(t, override) {
  $('assign-override').hidden = true;
  app.conflict = null;
  const label = `Assign ${describeTrajectory(t)}${override ? ' despite the conflict' : ''}`;
  const ok = await runCommand(label, (id) => app.api.setTrajectory(id, t, override), (e) => {
    if (e.status !== 409 || e.code !== 'separation_conflict') return;
    const conflicts = (e.body && Array.isArray(e.body.conflicts)) ? e.body.conflicts : [];
    app.conflict = { trajectory: t, conflicts };
    const c = conflicts[0];
    if (c) {
      const at = c.new_at_m.map((v) => v.toFixed(2)).join(', ');
      $('cmd-error').textContent += ` — closest to ${c.other_uav_id} in ${c.closest_in_secs.toFixed(1)} s at (${at}) m: ${c.distance_m.toFixed(2)} m apart, ${c.required_m.toFixed(2)} m needed.`;
    }
    $('assign-override').hidden = false;
  });
  if (ok) app.previewOn = false;
}

function onMapClick(ev) {
  if (app.replay) return;
  const rect = ev.currentTarget.getBoundingClientRect();
  const p = mapView.toWorld(ev.clientX - rect.left, ev.clientY - rect.top);
  if (!p) return;
  const [x, y] = p.map((v) => Math.round(v * 100) / 100);
  const kind = $('traj-kind').value;
  if (kind === 'hover') { field('p-x').value = x; field('p-y').value = y; }
  else if (kind === 'circle' || kind === 'lemniscate') { field('p-cx').value = x; field('p-cy').value = y; }
  else {
    let pts = [];
    try { pts = parsePoints($('p-points').value); } catch { pts = []; }
    pts.push([x, y]);
    $('p-points').value = formatPoints(pts);
  }
  app.previewOn = true;
  updateHint();
}

function preview() {
  if (!app.previewOn || app.replay) return { draft: null, marker: null, path: [] };
  let t;
  try { t = formTrajectory(); } catch { return { draft: null, marker: null, path: [] }; }
  if (t.kind === 'hover') return { draft: null, marker: [t.x, t.y], path: [] };
  if (t.kind === 'waypoints') return { draft: t.points, marker: null, path: [] };
  return { draft: null, marker: [t.cx, t.cy], path: trajectoryPath(t) };
}

// ---------------------------------------------------------------- replay

async function refreshFlights() {
  if (!app.api) return;
  const sel = $('flight-select');
  try {
    app.flights = await app.api.listFlights();
  } catch (e) {
    $('replay-info').textContent = `flights: ${e.message}`;
    return;
  }
  const keep = sel.value;
  sel.textContent = '';
  if (!app.flights.length) {
    const opt = document.createElement('option');
    opt.value = ''; opt.textContent = 'no recorded flights yet';
    sel.append(opt);
  }
  for (const f of app.flights) {
    const opt = document.createElement('option');
    opt.value = String(f.id);
    const when = new Date(f.startedAtMs).toLocaleTimeString([], { hour: '2-digit', minute: '2-digit', second: '2-digit', hourCycle: 'h23' });
    const span = f.endedAtMs === null ? 'still flying' : `${((f.endedAtMs - f.startedAtMs) / 1000).toFixed(0)} s`;
    // An imported log says where it came from instead of a UAV and a wall-clock time.
    opt.textContent = f.sourceLabel
      ? `#${f.id} · ${f.sourceLabel} · ${span}`
      : `#${f.id} · ${f.uavId} · ${when} · ${span}`;
    sel.append(opt);
  }
  if (keep && app.flights.some((f) => String(f.id) === keep)) sel.value = keep;
}

async function startReplay() {
  const id = Number($('flight-select').value);
  const flight = app.flights.find((f) => f.id === id);
  if (!flight) { $('replay-info').textContent = 'choose a flight'; return; }
  stopReplay();
  $('replay-info').textContent = 'loading…';
  try {
    app.replay = await Replay.load(app.api, flight);
  } catch (e) {
    $('replay-info').textContent = `replay: ${e.message}`;
    return;
  }
  const r = app.replay;
  r.speed = Number($('replay-speed').value);
  const sc = $('replay-scrubber');
  sc.min = String(r.t0); sc.max = String(r.t1); sc.value = String(r.t0); sc.disabled = false;
  $('replay-exit').disabled = false;
  $('replay-info').textContent = `flight #${flight.id} · ${flight.uavId} · ${r.samples.length} samples`;
  $('map-mode').textContent = `replay of flight #${flight.id} (${flight.uavId})`;
  $('map-hint').textContent = 'Replay · commands still act on the live fleet';
  r.play();
  updateReplayUi();
}

function stopReplay() {
  if (app.replay) app.replay.close();
  app.replay = null;
  $('replay-exit').disabled = true;
  $('replay-scrubber').disabled = true;
  $('replay-play').textContent = 'Play';
  $('replay-play').setAttribute('aria-pressed', 'false');
  $('map-mode').textContent = 'live';
  $('replay-info').textContent = '';
  showKindFields();
}

function updateReplayUi() {
  const r = app.replay;
  const el = $('replay-time');
  if (!r) return;
  el.textContent = `${(r.cursor - r.t0).toFixed(1)} s / ${(r.t1 - r.t0).toFixed(1)} s`;
  el.dataset.t = String(r.cursor - r.t0);
  if (document.activeElement !== $('replay-scrubber')) $('replay-scrubber').value = String(r.cursor);
  $('replay-play').textContent = r.playing ? 'Pause' : 'Play';
  $('replay-play').setAttribute('aria-pressed', String(r.playing));
}

// ---------------------------------------------------------------- model discrepancy

async function runDiscrepancy() {
  const id = Number($('flight-select').value);
  const err = $('disc-error');
  err.hidden = true;
  if (!app.api || !id) { err.textContent = 'choose a flight in Replay first'; err.hidden = false; return; }
  const button = $('disc-run');
  button.disabled = true;
  $('disc-status').textContent = `analysing flight #${id}…`;
  try {
    const r = await app.api.flightDiscrepancy(id);
    showDiscrepancy(r);
    $('disc-status').textContent = `flight #${r.flightId}`;
  } catch (e) {
    $('disc-result').hidden = true;
    $('disc-status').textContent = '';
    err.textContent = e instanceof ApiError ? `${e.message} (${e.status})` : String(e.message || e);
    err.hidden = false;
  } finally {
    button.disabled = false;
  }
}

function showDiscrepancy(r) {
  const named = r.effects.length ? `Named: ${r.effects.map((e) => e.name).join(', ')}` : 'Nothing named';
  const verdict = $('disc-verdict');
  verdict.dataset.verdict = r.verdict;
  verdict.textContent = r.verdict === 'no_significant_discrepancy'
    ? 'No significant discrepancy: nothing adopted, and the residual depends on nothing measured.'
    : r.verdict === 'partially_explained'
      ? `Partially explained. ${named}.`
      : named;
  const unexplained = $('disc-unexplained');
  if (r.unexplained) {
    unexplained.dataset.dependsOn = r.unexplained.dependsOn.join(',');
    unexplained.textContent = `Unexplained: the remaining error depends on ${r.unexplained.dependsOn.join(', ')}`
      + (r.unexplained.gapM !== null ? ` (held-out gap ${(r.unexplained.gapM * 100).toFixed(1)} cm)` : '');
    unexplained.hidden = false;
  } else {
    unexplained.dataset.dependsOn = '';
    unexplained.textContent = '';
    unexplained.hidden = true;
  }
  const rejected = $('disc-rejected');
  rejected.textContent = '';
  for (const c of r.rejected) {
    const li = document.createElement('li');
    li.dataset.effect = c.name;
    const evidence = c.pValue !== null
      ? ` (p ${c.pValue.toExponential(1)}, gain ${((c.gain ?? 0) * 100).toFixed(0)} %)` : '';
    li.textContent = `${c.name}: rejected, ${c.reason.replaceAll('_', ' ')}${evidence}`;
    rejected.append(li);
  }
  const body = $('disc-effects');
  body.textContent = '';
  for (const e of r.effects) {
    const tr = document.createElement('tr');
    tr.dataset.effect = e.name;
    const params = Object.entries(e.params).map(([k, v]) => `${k} = ${Number(v).toFixed(4)}`).join(', ');
    tr.innerHTML = `<td>${escapeHtml(e.name)}</td><td class="mono">${escapeHtml(params)}</td>`;
    body.append(tr);
  }
  const gap = $('disc-gap');
  if (r.gapBefore !== null && r.gapAfter !== null) {
    const cut = r.gapBefore > 0 ? (1 - r.gapAfter / r.gapBefore) * 100 : 0;
    gap.textContent = `held-out gap ${(r.gapBefore * 100).toFixed(1)} cm → ${(r.gapAfter * 100).toFixed(1)} cm (−${cut.toFixed(0)} %)`;
    gap.dataset.before = String(r.gapBefore);
    gap.dataset.after = String(r.gapAfter);
  }
  const a = r.analysed;
  $('disc-stretch').textContent = a
    ? `analysed ${a.fromSecs.toFixed(1)}–${a.toSecs.toFixed(1)} s of the flight, ${a.samples} samples at ${(1 / a.dtSecs).toFixed(0)} Hz`
    : '';
  $('disc-result').hidden = false;
}

// ---------------------------------------------------------------- drawing

const mapView = new FleetMap($('map'));
const delayPlot = new TimePlot($('plot-delay'), { scale: 1000, minSpan: 50 });
const errorPlot = new TimePlot($('plot-error'), { minSpan: 0.1 });

function drawLive() {
  const pv = preview();
  const uavs = [...app.uavs.values()].map((u) => ({
    id: u.id,
    color: u.color,
    selected: u.id === app.selected,
    desiredPath: u.status ? trajectoryPath(u.status.trajectory) : [],
    trail: u.trail,
    horizon: u.horizon,
    position: u.position,
    velocity: u.velocity,
    desired: u.desired,
  }));
  if (pv.path.length) uavs.push({ id: 'preview', color: '#111827', selected: false, desiredPath: pv.path, trail: [], horizon: null, position: null });
  mapView.draw({ uavs, draft: pv.draft, marker: pv.marker });
  const t1 = Math.max(nowSecs(), PLOT_WINDOW_SECS);
  const t0 = t1 - PLOT_WINDOW_SECS;
  const delays = [];
  const errs = [];
  for (const u of app.uavs.values()) {
    delays.push({ color: u.color, points: u.series.tauU });
    delays.push({ color: u.color, points: u.series.tauD, dash: [5, 4] });
    errs.push({ color: u.color, points: u.series.err });
  }
  delayPlot.draw(delays, t0, t1);
  errorPlot.draw(errs, t0, t1);
}

function drawReplay() {
  const r = app.replay;
  const f = r.frame();
  const u = app.uavs.get(r.flight.uavId);
  const color = u ? u.color : COLORS[0];
  const s = f.sample;
  mapView.draw({
    uavs: [{
      id: r.flight.uavId,
      color,
      selected: true,
      desiredPath: f.desiredPath,
      trail: f.trail,
      horizon: f.horizon,
      position: s ? [s.x, s.y] : null,
      velocity: s ? [s.vx, s.vy] : null,
      desired: s ? s.desired : null,
    }],
    draft: null,
    marker: null,
  });
  const t1 = Math.max(r.cursor, r.t0 + PLOT_WINDOW_SECS);
  const t0 = t1 - PLOT_WINDOW_SECS;
  delayPlot.draw([
    { color, points: f.shown.map((x) => [x.t, x.tauUSecs]) },
    { color, points: f.shown.map((x) => [x.t, x.tauDSecs]), dash: [5, 4] },
  ], t0, t1);
  errorPlot.draw([
    { color, points: f.shown.map((x) => [x.t, Math.hypot(x.x - x.desired[0], x.y - x.desired[1])]) },
  ], t0, t1);
}

let lastFrame = 0;
let lastTable = 0;
function frame(ts) {
  requestAnimationFrame(frame);
  if (!app.api || ts - lastFrame < FRAME_MS) return;
  const dt = lastFrame ? (ts - lastFrame) / 1000 : 0;
  lastFrame = ts;
  if (app.replay) {
    app.replay.advance(dt);
    drawReplay();
    updateReplayUi();
  } else drawLive();
  if (ts - lastTable > 250) { lastTable = ts; updateFleetRows(); }
}

// ---------------------------------------------------------------- wiring

function wire() {
  $('login-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    const token = $('token-input').value.trim();
    if (token) signIn(token);
  });
  $('logout').addEventListener('click', signOut);
  $('cmd-uav').addEventListener('change', () => selectUav($('cmd-uav').value));
  $('traj-kind').addEventListener('change', () => { showKindFields(); app.previewOn = true; clearResult(); });
  $('cmd-form').addEventListener('input', () => { app.previewOn = true; clearResult(); updateHint(); });
  $('cmd-form').addEventListener('submit', async (ev) => {
    ev.preventDefault();
    let t;
    try { t = formTrajectory(); } catch (e) { showResult(false, e.message); return; }
    await assignTrajectory(t, false);
  });
  $('assign-override').addEventListener('click', async () => {
    if (app.conflict) await assignTrajectory(app.conflict.trajectory, true);
  });
  $('wp-clear').addEventListener('click', () => { $('p-points').value = ''; updateHint(); });
  $('cmd-hover').addEventListener('click', () => runCommand('Hover', (id) => app.api.hover(id)));
  $('cmd-land').addEventListener('click', () => runCommand('Land', (id) => app.api.land(id)));
  $('cmd-resume').addEventListener('click', () => runCommand('Resume', (id) => app.api.resume(id)));
  $('cmd-gp').addEventListener('change', (ev) => {
    const on = ev.target.checked;
    runCommand(`GP learning ${on ? 'on' : 'off'}`, (id) => app.api.setGpLearning(id, on));
  });
  $('cmd-comp').addEventListener('change', (ev) => {
    const mode = ev.target.value;
    runCommand(`Delay compensation ${mode}`, (id) => app.api.setCompensation(id, mode));
  });
  const canvas = $('map');
  canvas.addEventListener('click', onMapClick);
  canvas.addEventListener('mousemove', (ev) => {
    const rect = canvas.getBoundingClientRect();
    const p = mapView.toWorld(ev.clientX - rect.left, ev.clientY - rect.top);
    $('map-coords').textContent = p ? `x ${p[0].toFixed(2)} m · y ${p[1].toFixed(2)} m` : '';
  });
  canvas.addEventListener('mouseleave', () => { $('map-coords').textContent = ''; });

  $('flights-refresh').addEventListener('click', refreshFlights);
  $('replay-play').addEventListener('click', () => {
    const r = app.replay;
    if (!r || String(r.flight.id) !== $('flight-select').value) { startReplay(); return; }
    if (r.playing) r.pause(); else r.play();
    updateReplayUi();
  });
  $('replay-speed').addEventListener('change', () => {
    if (app.replay) app.replay.speed = Number($('replay-speed').value);
  });
  $('replay-scrubber').addEventListener('input', (ev) => {
    if (app.replay) { app.replay.seek(Number(ev.target.value)); updateReplayUi(); }
  });
  $('replay-exit').addEventListener('click', stopReplay);
  $('disc-run').addEventListener('click', runDiscrepancy);

  showKindFields();
  app.previewOn = false;
  requestAnimationFrame(frame);
}

wire();
const token = takeToken();
if (token) signIn(token); else showLogin('');
