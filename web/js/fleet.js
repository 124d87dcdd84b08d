// The fleet as the dashboard holds it: one view per UAV (what the summary, the full
// status and, for subscribed UAVs, the samples and horizons said), how much attention
// each needs, and the table's order (search, then attention first, then id). Pure: no
// DOM, no server contact, so it is tested in node (web/tests/fleet_model.test.mjs).

/** Per-UAV colours for the selected UAVs' lines and plots. */
export const COLORS = ['#2563eb', '#dc2626', '#059669', '#d97706', '#7c3aed', '#0891b2', '#db2777', '#4d7c0f'];

/** A UAV's state for the map's dots and the table's state column, most urgent first. */
export const STATES = {
  separation: { rank: 0, label: 'separation', color: '#dc2626' },
  failsafe: { rank: 1, label: 'failsafe', color: '#ea580c' },
  down: { rank: 2, label: 'link down', color: '#64748b' },
  warn: { rank: 3, label: 'warning', color: '#ca8a04' },
  ok: { rank: 4, label: 'ok', color: '#2563eb' },
};

/** A fresh view of UAV `id`; `index` picks its colour. */
export function newUavView(id, index) {
  return {
    id,
    color: COLORS[index % COLORS.length],
    status: null, // the full status (REST, or `status` messages while subscribed)
    summary: null, // the newest summary row
    separation: false, // in an alarmed pair (the newest `separation` message says)
    everConnected: false,
    position: null,
    velocity: null,
    desired: null,
    trail: [],
    horizon: null,
    errNow: null,
    lastSampleAt: null,
    series: { tauU: [], tauD: [], err: [] },
  };
}

/** Whether a UAV's link is up: the newest summary, else the full status. */
export function isConnected(u) {
  if (u.summary) return u.summary.connected;
  return Boolean(u.status && u.status.connected);
}

/** The failsafe a UAV reports (`hold`, `landing`), or null. */
export function failsafeOf(u) {
  if (u.summary) return u.summary.failsafe === 'off' ? null : u.summary.failsafe;
  return (u.status && u.status.failsafe) || null;
}

/** The most urgent state of a UAV (a key of STATES). */
export function uavState(u) {
  if (u.separation) return 'separation';
  if (failsafeOf(u)) return 'failsafe';
  if (!isConnected(u)) return 'down';
  const a = u.summary && u.summary.alarms;
  if (a && (a.tracking || a.refitRejected)) return 'warn';
  return 'ok';
}

/** What is wrong with a UAV, in words (empty when nothing is). */
export function alarmWords(u) {
  const words = [];
  if (u.separation) words.push('separation');
  const fs = failsafeOf(u);
  if (fs) words.push(`failsafe ${fs}`);
  if (!isConnected(u)) words.push(u.everConnected ? 'link lost' : 'not connected');
  const a = u.summary && u.summary.alarms;
  if (a && a.tracking) words.push('tracking error');
  if (a && a.refitRejected) words.push('refit rejected');
  return words;
}

// One collator for every sort (localeCompare with options builds one per call,
// which dominates sorting a fleet of thousands four times a second).
const collator = new Intl.Collator(undefined, { numeric: true });
/** Compares UAV ids so that uav-2 comes before uav-10. */
export const compareIds = (a, b) => collator.compare(a, b);
const byId = (a, b) => compareIds(a.id, b.id);

/**
 * The table's rows: the UAVs whose id contains `query` (case-insensitive; all when
 * empty), only those needing attention when `attentionOnly`, sorted most urgent
 * state first, then by id (uav-2 before uav-10).
 */
export function orderFleet(uavs, query = '', attentionOnly = false) {
  const q = query.trim().toLowerCase();
  const rows = [];
  for (const u of uavs) {
    if (q && !u.id.toLowerCase().includes(q)) continue;
    const state = uavState(u);
    if (attentionOnly && state === 'ok') continue;
    rows.push({ u, rank: STATES[state].rank });
  }
  rows.sort((a, b) => a.rank - b.rank || byId(a.u, b.u));
  return rows.map((r) => r.u);
}

/**
 * The UAVs whose full-rate stream the dashboard subscribes: the selected one, the
 * group, then those in view (nearest the view's centre first), at most `cap`, no
 * duplicates, in that order.
 */
export function subscriptionSet(selected, group, inView, cap) {
  const out = [];
  const seen = new Set();
  const add = (id) => { if (id && !seen.has(id) && out.length < cap) { seen.add(id); out.push(id); } };
  add(selected);
  for (const id of group) add(id);
  for (const id of inView) add(id);
  return out;
}
