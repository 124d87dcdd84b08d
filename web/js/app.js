// The dashboard: sign-in, the live fleet (table, alarms, map, plots, events), commands
// for one UAV or a group, and replay. Server contact goes through api.js only.
//
// The live view is the operator stream's subscription (docs/operator-stream.md): a
// summary of every UAV each second, and full-rate samples and horizons only for the
// UAVs subscribed here: the selected one, the group, and those in a zoomed-in map's
// view. The table's other columns (delays, model, trajectory) come from the full
// status: at sign-in for all, every second for the subscribed ones, every few seconds
// for the rows in view.

import { ApiError, createApi, parseConflicts, parseTrajectory } from './api.js';
import { AlarmList } from './alarms.js';
import {
  COLORS, STATES, compareIds, newUavView, orderFleet, subscriptionSet, uavState,
} from './fleet.js';
import { FleetTable, escapeHtml } from './fleet_table.js';
import { describeResults, runForEach } from './group.js';
import { FleetMap } from './map.js';
import { TimePlot } from './plot.js';
import { Replay } from './replay.js';
import {
  describeTrajectory, formatPoints, parsePoints, trajectoryPath, trajectorySpeed,
} from './trajectory.js';

const TOKEN_KEY = 'cloudpilot.operatorToken';
const TRAIL_SAMPLES = 1200; // one sample per telemetry: 60 s at the default 20 Hz
const PLOT_WINDOW_SECS = 30;
const FRAME_MS = 66; // ~15 frames/s: smooth enough, light on shared CPUs
const TABLE_MS = 250; // table, alarms and header refresh
/** Up to this many UAVs, every one is drawn in detail and subscribed. */
const SMALL_FLEET = 12;
/** Most UAVs subscribed at full rate (the server allows 256; each costs ~30 msg/s). */
const SUBSCRIBE_CAP = 48;
/** A zoomed-in view with at most this many UAVs subscribes them and labels them. */
const IN_VIEW_CAP = 24;
/** How often the rows in the table's view refresh their full status, ms. */
const VISIBLE_STATUS_MS = 5000;
/** A UAV's position comes from its samples while they are this fresh, ms. */
const SAMPLE_FRESH_MS = 1500;

const $ = (id) => document.getElementById(id);

const app = {
  api: null,
  conflict: null, // a refused assignment: {uavId, trajectory, conflicts, overridable}
  live: null, // the operator stream
  liveUp: false,
  uavs: new Map(), // id -> UAV view (fleet.js)
  selected: null,
  group: new Set(), // UAVs ticked for group commands
  lastClicked: null, // for shift-click ranges
  pendingGroup: null, // {label, ids, send} awaiting confirmation
  subscribed: [], // ids asked of the server, in order
  subscribedKey: null,
  subscribeAt: 0,
  geofence: null,
  idsDirty: false,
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
  onStatuses(uavs);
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
  app.live = api.operatorSummaryStream({
    onOpen: () => {
      app.liveUp = true;
      setLink('live');
      app.subscribedKey = null; // a new connection starts with nothing selected
      updateSubscription(true);
      loadAlarms(api);
    },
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
    u = newUavView(id, app.uavs.size);
    app.uavs.set(id, u);
    if (!app.selected) app.selected = id;
    app.idsDirty = true;
  }
  return u;
}

const sampleFresh = (u) => u.lastSampleAt && performance.now() - u.lastSampleAt < SAMPLE_FRESH_MS;

/** Full statuses (REST, or the stream's `status`): the table's every column. */
function onStatuses(statuses) {
  for (const s of statuses) {
    const u = uavView(s.id);
    u.status = s;
    if (s.connected) u.everConnected = true;
    if (!sampleFresh(u) && s.position) { u.position = s.position; u.velocity = s.velocity; }
  }
}

/** The fleet summary: positions, links, failsafes, alarm flags. */
function onSummary(m) {
  if (m.geofenceHalfWidthM !== null) app.geofence = m.geofenceHalfWidthM;
  for (const row of m.uavs) {
    const u = uavView(row.id);
    u.summary = row;
    u.separation = row.alarms.separation;
    if (row.connected) u.everConnected = true;
    if (!sampleFresh(u) && row.position) { u.position = row.position; u.velocity = null; }
  }
}

/** The UAVs of separation alarms up are highlighted (table order, map colour). */
function markSeparation(ids) {
  for (const id of ids) uavView(id).separation = alarms.separationUp(id);
}

/** A change of the service's alarm list. */
function onAlarm(m) {
  alarms.apply(m.alarm);
  if (m.alarm.kind === 'separation') markSeparation(m.alarm.uavs);
}

/** The service's alarm list, fetched at each (re)connection of the live stream. */
function loadAlarms(api) {
  alarms.loading();
  api.listAlarms().then((list) => {
    if (app.api !== api) return;
    alarms.replaceAll(list);
    for (const u of app.uavs.values()) u.separation = false;
    markSeparation(new Set(list.filter((a) => a.kind === 'separation').flatMap((a) => a.uavs)));
  }).catch((e) => {
    alarms.replaceAll([]);
    addEvent({ uavId: '—', t: null, kind: 'alarms', detail: `could not load the alarm list: ${e.message}` });
  });
}

/** Acknowledges alarms on the server; the stream's change updates the list. */
async function acknowledge(ids) {
  const api = app.api;
  if (!api) return;
  // A few at a time: "acknowledge all" may be hundreds.
  const queue = [...ids];
  const worker = async () => {
    for (let id = queue.shift(); id !== undefined; id = queue.shift()) {
      try {
        alarms.apply(await api.ackAlarm(id));
      } catch (e) {
        addEvent({ uavId: '—', t: null, kind: 'alarms', detail: `acknowledging alarm ${id} failed: ${e.message}` });
      }
    }
  };
  await Promise.all(Array.from({ length: Math.min(6, queue.length) }, worker));
  refreshTable();
}

function pushCapped(list, item, cap) {
  list.push(item);
  if (list.length > cap) list.splice(0, list.length - cap);
}

function onLiveMessage(m) {
  switch (m.type) {
    case 'summary':
      onSummary(m);
      break;
    case 'status':
    case 'fleet':
      onStatuses(m.uavs);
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
    case 'alarm':
      onAlarm(m);
      break;
    case 'subscribed':
      break;
    case 'degraded':
      // This dashboard fell behind: the server dropped its selection; ask again.
      addEvent({ uavId: '—', t: null, kind: 'degraded', detail: `fell behind by ${m.skipped} messages: full-rate data paused` });
      app.subscribedKey = null;
      break;
    case 'error':
      addEvent({ uavId: '—', t: null, kind: `stream ${m.code}`, detail: m.message });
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

/** A fault inside the service: counted in the header, listed with the alarms and events. */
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
  // An alarm's change (docs/alarms.md): what changed, which alarm, why.
  if (typeof d.change === 'string' && d.alarm && typeof d.alarm === 'object') {
    const a = d.alarm;
    const by = d.change === 'acknowledged' && a.acknowledged_by ? ` by ${a.acknowledged_by}` : '';
    return `${d.change}${by}: #${a.id} ${a.kind}${a.count > 1 ? ` ×${a.count}` : ''} · ${a.detail}`;
  }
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

// ---------------------------------------------------------------- subscription

/** UAVs in the map's view, nearest its centre first, if the view is zoomed in far
 *  enough to hold at most IN_VIEW_CAP of them; else none. */
function uavsInView() {
  if (!mapView.manual || app.uavs.size <= SMALL_FLEET) return [];
  const box = mapView.viewBox();
  if (!box) return [];
  const cx = (box.x0 + box.x1) / 2; const cy = (box.y0 + box.y1) / 2;
  const inside = [];
  for (const u of app.uavs.values()) {
    const p = u.position;
    if (p && p[0] >= box.x0 && p[0] <= box.x1 && p[1] >= box.y0 && p[1] <= box.y1) {
      inside.push([Math.hypot(p[0] - cx, p[1] - cy), u.id]);
      if (inside.length > IN_VIEW_CAP) return [];
    }
  }
  return inside.sort((a, b) => a[0] - b[0]).map(([, id]) => id);
}

/** Subscribes what should be at full rate now (unless it is already). */
function updateSubscription(force = false) {
  if (!app.live || !app.liveUp) return;
  const ids = app.uavs.size <= SMALL_FLEET
    ? [...app.uavs.keys()]
    : subscriptionSet(app.selected, app.group, uavsInView(), SUBSCRIBE_CAP);
  const key = [...ids].sort().join(',');
  if (!force && key === app.subscribedKey) return;
  if (!app.live.subscribe(ids, 1)) return;
  const dropped = app.subscribed.filter((id) => !ids.includes(id));
  for (const id of dropped) {
    // Its full-rate data stops: drop what would go stale (the summary moves its dot).
    const u = app.uavs.get(id);
    if (!u) continue;
    u.trail = []; u.horizon = null; u.desired = null; u.errNow = null; u.lastSampleAt = null;
    u.series = { tauU: [], tauD: [], err: [] };
  }
  app.subscribed = ids;
  app.subscribedKey = key;
  app.subscribeAt = performance.now();
}

/** Refreshes the full status of the table rows in view that are not subscribed. */
async function refreshVisibleStatuses() {
  if (!app.api || document.hidden) return;
  const subscribed = new Set(app.subscribed);
  const ids = table.visibleIds().filter((id) => !subscribed.has(id));
  const api = app.api;
  const results = await runForEach(ids, async (id) => {
    const s = await api.getUav(id);
    if (app.api === api) onStatuses([s]);
  });
  return results;
}

// ---------------------------------------------------------------- fleet table

const table = new FleetTable($('fleet-scroll'), $('fleet-body'), {
  onSelect: (id, ev) => onRowClick(id, ev),
  onCheck: (id, on, ev) => {
    if (ev.shiftKey && app.lastClicked) checkRange(app.lastClicked, id, on);
    else setInGroup(id, on);
    app.lastClicked = id;
  },
});

const alarms = new AlarmList($('alarms'), {
  onSelect: (id) => selectUav(id, { reveal: true }),
  onAck: (id) => acknowledge([id]),
});

function shownRows() {
  return orderFleet(app.uavs.values(), $('fleet-search').value, $('fleet-attention').checked);
}

function onRowClick(id, ev) {
  if (ev.shiftKey && app.lastClicked) checkRange(app.lastClicked, id, true);
  else if (ev.ctrlKey || ev.metaKey) setInGroup(id, !app.group.has(id));
  else selectUav(id);
  app.lastClicked = id;
}

function setInGroup(id, on) {
  if (on) app.group.add(id); else app.group.delete(id);
  refreshGroupBar();
  refreshTable();
}

/** Ticks (or unticks) every row between `a` and `b` in the table's order. */
function checkRange(a, b, on) {
  const ids = table.rows.map((u) => u.id);
  const i = ids.indexOf(a); const j = ids.indexOf(b);
  if (i < 0 || j < 0) { setInGroup(b, on); return; }
  for (const id of ids.slice(Math.min(i, j), Math.max(i, j) + 1)) {
    if (on) app.group.add(id); else app.group.delete(id);
  }
  refreshGroupBar();
  refreshTable();
}

function rebuildUavOptions() {
  const sel = $('cmd-uav');
  const ids = [...app.uavs.keys()].sort(compareIds);
  sel.innerHTML = ids.map((id) => `<option value="${escapeHtml(id)}">${escapeHtml(id)}</option>`).join('');
  if (app.selected) sel.value = app.selected;
}

function refreshTable() {
  if (app.idsDirty) { app.idsDirty = false; rebuildUavOptions(); }
  table.selected = app.selected;
  table.group = app.group;
  const rows = shownRows();
  const q = $('fleet-search').value.trim();
  table.setRows(rows, q ? `No UAV matches “${q}”.` : 'Waiting for UAVs…');
  let linked = 0;
  let attention = 0;
  for (const u of app.uavs.values()) {
    if (u.summary ? u.summary.connected : (u.status && u.status.connected)) linked += 1;
    if (uavState(u) !== 'ok') attention += 1;
  }
  const n = app.uavs.size;
  $('fleet-count').textContent = `${n} UAV${n === 1 ? '' : 's'} · ${linked} linked`;
  $('fleet-shown').textContent = rows.length === n
    ? `${attention} need${attention === 1 ? 's' : ''} attention`
    : `${rows.length} of ${n} shown · ${attention} need${attention === 1 ? 's' : ''} attention`;
  const all = $('group-all');
  all.checked = rows.length > 0 && rows.every((u) => app.group.has(u.id));
  all.indeterminate = !all.checked && rows.some((u) => app.group.has(u.id));
  alarms.render();
  // The header counts what needs an operator: alarms up and not acknowledged.
  const unacked = alarms.upUnackedCount();
  const pill = $('alarm-status');
  pill.textContent = `${unacked} alarm${unacked === 1 ? '' : 's'}`;
  pill.title = `${unacked} up and unacknowledged, ${alarms.upCount()} up`;
  pill.className = `pill ${unacked ? 'pill-bad' : 'pill-muted'}`;
  const up = alarms.upCount();
  $('alarm-count').textContent = up ? `${up} up · ${unacked} unacknowledged` : 'none up';
  $('alarm-ack-all').disabled = alarms.unacked().length === 0;
  const sel = app.uavs.get(app.selected);
  if (sel && sel.status && document.activeElement !== $('cmd-gp')) $('cmd-gp').checked = sel.status.gpLearning;
  if (sel && sel.status && sel.status.compensation && document.activeElement !== $('cmd-comp')) {
    $('cmd-comp').value = sel.status.compensation;
  }
  $('sel-name').textContent = app.selected ? `· ${app.selected}` : '';
}

function selectUav(id, { reveal = false } = {}) {
  if (!id) return;
  app.selected = id;
  $('cmd-uav').value = id;
  if (reveal) {
    // Make sure the row is in the table: clear a search that hides it.
    if (!shownRows().some((u) => u.id === id)) { $('fleet-search').value = ''; $('fleet-attention').checked = false; }
  }
  refreshTable();
  if (reveal) table.reveal(id);
  updateSubscription();
  // Its full status now, not at the next summary.
  const api = app.api;
  if (api) api.getUav(id).then((s) => { if (app.api === api) onStatuses([s]); }).catch(() => {});
}

// ---------------------------------------------------------------- group commands

const GROUP_COMMANDS = {
  hover: { label: 'Hover', send: (id) => app.api.hover(id) },
  land: { label: 'Land', send: (id) => app.api.land(id) },
  resume: { label: 'Resume', send: (id) => app.api.resume(id) },
};

function refreshGroupBar() {
  const n = app.group.size;
  $('group-bar').hidden = n === 0;
  $('group-count').textContent = `${n} UAV${n === 1 ? '' : 's'} in the group`;
  if (n === 0) cancelGroup();
}

function askGroup(kind) {
  const ids = [...app.group].sort(compareIds);
  if (!ids.length) return;
  const c = GROUP_COMMANDS[kind];
  app.pendingGroup = { kind, ids };
  const names = ids.length <= 6 ? ids.join(', ') : `${ids.slice(0, 5).join(', ')} and ${ids.length - 5} more`;
  $('group-confirm-text').textContent = `${c.label} ${ids.length} UAV${ids.length === 1 ? '' : 's'} (${names})?`;
  $('group-confirm').hidden = false;
  $('group-confirm-yes').textContent = `${c.label} ${ids.length}`;
  $('group-confirm-yes').focus();
}

function cancelGroup() {
  app.pendingGroup = null;
  $('group-confirm').hidden = true;
}

async function confirmGroup() {
  const p = app.pendingGroup;
  if (!p) return;
  cancelGroup();
  const c = GROUP_COMMANDS[p.kind];
  const out = $('group-result');
  out.hidden = false;
  out.className = 'group-result';
  out.textContent = `${c.label} → ${p.ids.length} UAVs: sending…`;
  const results = await runForEach(p.ids, c.send);
  const refused = results.filter((r) => !r.ok);
  out.className = `group-result ${refused.length ? 'error' : 'ok'}`;
  out.textContent = describeResults(c.label, results);
  out.dataset.accepted = results.filter((r) => r.ok).map((r) => r.id).join(',');
  out.dataset.refused = refused.map((r) => r.id).join(',');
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
  // The conflict stays on the map until dismissed; "Assign anyway" is for the
  // trajectory that was refused, not for an edited one.
  if (app.conflict) app.conflict.overridable = false;
}

/** Removes a refused assignment's conflict from the map. */
function dismissConflict() {
  app.conflict = null;
  $('assign-override').hidden = true;
  $('map-conflict').hidden = true;
}

/** Shows a refused assignment's first conflict over the map. */
function showConflict() {
  const c = app.conflict && app.conflict.conflicts[0];
  const el = $('map-conflict');
  if (!c || !c.newAtM || !c.otherAtM) { el.hidden = true; return; }
  const mid = [(c.newAtM[0] + c.otherAtM[0]) / 2, (c.newAtM[1] + c.otherAtM[1]) / 2];
  el.dataset.uavs = `${app.conflict.uavId},${c.otherUavId}`;
  el.dataset.x = String(mid[0]);
  el.dataset.y = String(mid[1]);
  el.dataset.distance = String(c.distanceM);
  $('map-conflict-text').textContent = `Refused: ${app.conflict.uavId} would pass ${c.otherUavId} at `
    + `${c.distanceM.toFixed(2)} m (${c.requiredM.toFixed(2)} m needed) in ${c.closestInSecs.toFixed(1)} s, `
    + `near (${mid[0].toFixed(2)}, ${mid[1].toFixed(2)}) m`;
  el.hidden = false;
  // In a large fleet the place is a few pixels: zoom the map onto it ("Fit" goes back).
  if (app.uavs.size > SMALL_FLEET) mapView.focus(mid, Math.max(6, 6 * c.requiredM));
}

async function runCommand(label, fn, onRefused = null) {
  const id = $('cmd-uav').value;
  if (!id) { showResult(false, 'No UAV selected.'); return; }
  try {
    await fn(id);
    showResult(true, `${label} → ${id}: accepted`);
    const api = app.api;
    api.getUav(id).then((st) => { if (app.api === api) onStatuses([st]); }).catch(() => {});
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

/** Assigns `t` to the selected UAV; a separation conflict (409) is drawn on the map
 *  (closest approach, both UAVs, distance) until dismissed, and can be accepted
 *  knowingly ("Assign anyway"). */
async function assignTrajectory(t, override) {
  $('assign-override').hidden = true;
  const label = `Assign ${describeTrajectory(t)}${override ? ' despite the conflict' : ''}`;
  const ok = await runCommand(label, (id) => app.api.setTrajectory(id, t, override), (e) => {
    if (e.status !== 409 || e.code !== 'separation_conflict') return;
    const conflicts = parseConflicts(e.body);
    app.conflict = { uavId: $('cmd-uav').value, trajectory: t, conflicts, overridable: true };
    const c = conflicts[0];
    if (c && c.newAtM) {
      const at = c.newAtM.map((v) => v.toFixed(2)).join(', ');
      $('cmd-error').textContent += ` — closest to ${c.otherUavId} in ${c.closestInSecs.toFixed(1)} s at (${at}) m: ${c.distanceM.toFixed(2)} m apart, ${c.requiredM.toFixed(2)} m needed.`;
    }
    $('assign-override').hidden = false;
    showConflict();
  });
  if (!ok) return;
  app.previewOn = false;
  // Accepted anyway, the conflict is still ahead: it stays on the map until dismissed.
  if (override && app.conflict) app.conflict.overridable = false;
  else dismissConflict();
}

/** A click on a UAV's dot (within this many px of it) selects it. */
const HIT_PX = 8;

function onMapClick(ev) {
  if (app.replay || mapView.takePan()) return;
  const rect = ev.currentTarget.getBoundingClientRect();
  const hit = mapView.hit(ev.clientX - rect.left, ev.clientY - rect.top, HIT_PX);
  if (hit) { selectUav(hit, { reveal: true }); return; }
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

// A trajectory's drawn path, computed once per trajectory object.
const paths = new WeakMap();
function pathOf(t) {
  if (!t) return [];
  let p = paths.get(t);
  if (!p) { p = trajectoryPath(t); paths.set(t, p); }
  return p;
}

function conflictScene() {
  const k = app.conflict;
  const c = k && k.conflicts[0];
  if (!c || !c.newAtM || !c.otherAtM) return null;
  return {
    a: { id: k.uavId, at: c.newAtM }, b: { id: c.otherUavId, at: c.otherAtM },
    distanceM: c.distanceM, requiredM: c.requiredM, inSecs: c.closestInSecs, path: trajectoryPath(k.trajectory),
  };
}

function drawLive() {
  const pv = preview();
  const small = app.uavs.size <= SMALL_FLEET;
  // Level of detail: a small fleet is drawn whole; a large one as dots, with the
  // selected, grouped and (zoomed in) in-view UAVs in detail.
  const detailed = new Set(small ? app.uavs.keys() : [app.selected, ...app.group, ...uavsInView()]);
  const uavs = [];
  const dots = [];
  for (const u of app.uavs.values()) {
    const state = uavState(u);
    if (detailed.has(u.id)) {
      uavs.push({
        id: u.id,
        color: u.color,
        selected: u.id === app.selected,
        alarmed: state !== 'ok' && state !== 'down',
        desiredPath: u.status ? pathOf(u.status.trajectory) : [],
        trail: u.trail,
        horizon: u.horizon,
        position: u.position,
        velocity: u.velocity,
        desired: u.desired,
      });
    } else dots.push({ id: u.id, position: u.position, color: STATES[state].color, alarmed: state !== 'ok' });
  }
  if (pv.path.length) uavs.push({ id: 'preview', color: '#111827', selected: false, desiredPath: pv.path, trail: [], horizon: null, position: null });
  const labels = !small && mapView.manual && uavsInView().length > 0;
  mapView.draw({
    uavs, dots, labels, geofence: app.geofence, conflict: conflictScene(), draft: pv.draft, marker: pv.marker,
  });
  $('map-lod').textContent = small ? '' : `${dots.length} as dots · ${uavs.length} in detail`;
  const t1 = Math.max(nowSecs(), PLOT_WINDOW_SECS);
  const t0 = t1 - PLOT_WINDOW_SECS;
  const delays = [];
  const errs = [];
  for (const id of app.subscribed) {
    const u = app.uavs.get(id);
    if (!u || !u.series.tauU.length) continue;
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
    dots: [],
    geofence: app.geofence,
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
let lastVisibleRefresh = 0;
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
  if (ts - lastTable > TABLE_MS) {
    lastTable = ts;
    refreshTable();
    updateSubscription();
  }
  if (ts - lastVisibleRefresh > VISIBLE_STATUS_MS) {
    lastVisibleRefresh = ts;
    refreshVisibleStatuses().catch(() => {});
  }
}

// ---------------------------------------------------------------- wiring

function wire() {
  $('login-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    const token = $('token-input').value.trim();
    if (token) signIn(token);
  });
  $('logout').addEventListener('click', signOut);
  $('cmd-uav').addEventListener('change', () => selectUav($('cmd-uav').value, { reveal: true }));
  $('traj-kind').addEventListener('change', () => { showKindFields(); app.previewOn = true; clearResult(); });
  $('cmd-form').addEventListener('input', () => { app.previewOn = true; clearResult(); updateHint(); });
  $('cmd-form').addEventListener('submit', async (ev) => {
    ev.preventDefault();
    let t;
    try { t = formTrajectory(); } catch (e) { showResult(false, e.message); return; }
    await assignTrajectory(t, false);
  });
  $('assign-override').addEventListener('click', async () => {
    if (app.conflict && app.conflict.overridable) await assignTrajectory(app.conflict.trajectory, true);
  });
  $('map-conflict-dismiss').addEventListener('click', dismissConflict);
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

  // Fleet table: search, attention filter, group selection.
  $('fleet-search').addEventListener('input', () => { $('fleet-scroll').scrollTop = 0; refreshTable(); });
  $('fleet-search').addEventListener('keydown', (ev) => {
    if (ev.key !== 'Enter') return;
    ev.preventDefault();
    const first = shownRows()[0];
    if (first) { selectUav(first.id); table.reveal(first.id, true); }
  });
  $('fleet-attention').addEventListener('change', () => { $('fleet-scroll').scrollTop = 0; refreshTable(); });
  $('group-all').addEventListener('change', (ev) => {
    for (const u of shownRows()) { if (ev.target.checked) app.group.add(u.id); else app.group.delete(u.id); }
    refreshGroupBar();
    refreshTable();
  });
  for (const kind of Object.keys(GROUP_COMMANDS)) $(`group-${kind}`).addEventListener('click', () => askGroup(kind));
  $('group-confirm-yes').addEventListener('click', confirmGroup);
  $('group-confirm-no').addEventListener('click', cancelGroup);
  $('group-clear').addEventListener('click', () => {
    app.group.clear();
    $('group-result').hidden = true;
    refreshGroupBar();
    refreshTable();
  });

  $('alarm-ack-all').addEventListener('click', () => {
    const ids = alarms.unacked();
    if (!ids.length) return;
    app.pendingAck = ids;
    $('alarm-confirm-text').textContent = `Acknowledge ${ids.length} alarm${ids.length === 1 ? '' : 's'} shown?`;
    $('alarm-confirm').hidden = false;
  });
  $('alarm-confirm-yes').addEventListener('click', () => {
    const ids = app.pendingAck || [];
    app.pendingAck = null;
    $('alarm-confirm').hidden = true;
    acknowledge(ids);
  });
  $('alarm-confirm-no').addEventListener('click', () => {
    app.pendingAck = null;
    $('alarm-confirm').hidden = true;
  });

  const canvas = $('map');
  canvas.addEventListener('click', onMapClick);
  canvas.addEventListener('mousemove', (ev) => {
    const rect = canvas.getBoundingClientRect();
    const p = mapView.toWorld(ev.clientX - rect.left, ev.clientY - rect.top);
    $('map-coords').textContent = p ? `x ${p[0].toFixed(2)} m · y ${p[1].toFixed(2)} m` : '';
  });
  canvas.addEventListener('mouseleave', () => { $('map-coords').textContent = ''; });
  $('map-zoom-in').addEventListener('click', () => mapView.zoom(1 / 1.6));
  $('map-zoom-out').addEventListener('click', () => mapView.zoom(1.6));
  $('map-fit').addEventListener('click', () => mapView.fit());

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
