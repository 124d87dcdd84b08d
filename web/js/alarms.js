// The alarm list: separation alarms (raised and cleared by the service's live check),
// failsafes, lost links and tracking/refit warnings (edges of the summary's alarm
// flags) and faults of the service. Newest first; an alarm stays listed after it
// clears (dimmed) until the list is full. Clicking one selects its UAV.

import { escapeHtml } from './fleet_table.js';

const MAX_ALARMS = 200;

/** Alarm kinds: label and severity class. */
export const ALARM_KINDS = {
  separation: { label: 'Separation', cls: 'bad' },
  failsafe: { label: 'Failsafe', cls: 'bad' },
  link: { label: 'Link lost', cls: 'bad' },
  tracking: { label: 'Tracking error', cls: 'warn' },
  refit: { label: 'Refit rejected', cls: 'warn' },
  fault: { label: 'Service fault', cls: 'bad' },
};

export class AlarmList {
  /** `list`: the <ol>; `onSelect(uavId)`: an alarm was clicked. */
  constructor(list, { onSelect }) {
    this.list = list;
    this.alarms = []; // newest first: {key, kind, uavs, detail, raisedAt, lastAt, clearedAt, count}
    this.seq = 0;
    this.dirty = true;
    list.addEventListener('click', (ev) => {
      const li = ev.target.closest('li[data-uav]');
      if (li && li.dataset.uav) onSelect(li.dataset.uav);
    });
    list.addEventListener('keydown', (ev) => {
      const li = ev.target.closest('li[data-uav]');
      if (li && (ev.key === 'Enter' || ev.key === ' ')) { ev.preventDefault(); onSelect(li.dataset.uav); }
    });
  }

  /** Alarms up now. */
  activeCount() {
    return this.alarms.filter((a) => a.clearedAt === null).length;
  }

  /** Raises alarm `key` (if it is up already, counts it again): `kind` of ALARM_KINDS,
   *  the UAVs it concerns (the first is selected on a click), a detail line. A null
   *  key raises a new alarm each time. */
  raise(key, kind, uavs, detail) {
    // A condition that repeats while up (a fault every second) is one alarm with a
    // count, not a new entry each time: it must not push the others off the top.
    const up = key && this.alarms.find((a) => a.key === key && a.clearedAt === null);
    if (up) { up.detail = detail; up.count += 1; up.lastAt = new Date(); this.dirty = true; return; }
    this.alarms.unshift({ key: key || `once-${++this.seq}`, kind, uavs, detail, raisedAt: new Date(), lastAt: null, clearedAt: null, count: 1 });
    if (this.alarms.length > MAX_ALARMS) this.alarms.length = MAX_ALARMS;
    this.dirty = true;
  }

  /** Clears alarm `key` if it is up. */
  clear(key) {
    const up = this.alarms.find((a) => a.key === key && a.clearedAt === null);
    if (up) { up.clearedAt = new Date(); this.dirty = true; }
  }

  /** Whether alarm `key` is up. */
  isUp(key) {
    return this.alarms.some((a) => a.key === key && a.clearedAt === null);
  }

  render() {
    if (!this.dirty) return;
    this.dirty = false;
    const time = (d) => d.toLocaleTimeString([], { hour: '2-digit', minute: '2-digit', second: '2-digit', hourCycle: 'h23' });
    this.list.innerHTML = this.alarms.map((a) => {
      const k = ALARM_KINDS[a.kind] || { label: a.kind, cls: 'bad' };
      const state = a.clearedAt === null ? 'up' : 'cleared';
      const who = a.uavs.length ? a.uavs.map(escapeHtml).join(' ↔ ') : 'service';
      return `<li class="alarm alarm-${k.cls} alarm-${state}" data-testid="alarm" data-kind="${a.kind}" data-state="${state}" data-raised="${a.raisedAt.getTime()}"`
        + ` data-uav="${escapeHtml(a.uavs[0] || '')}" data-uavs="${escapeHtml(a.uavs.join(','))}"${a.uavs.length ? ' tabindex="0" role="button"' : ''}>`
        + `<span class="alarm-kind">${escapeHtml(k.label)}</span><span class="alarm-who">${who}</span>`
        + `<span class="alarm-time">${time(a.raisedAt)}${a.count > 1 ? ` · ×${a.count}, last ${time(a.lastAt)}` : ''}`
        + `${a.clearedAt ? ` · cleared ${time(a.clearedAt)}` : ''}</span>`
        + `<span class="alarm-detail">${escapeHtml(a.detail)}</span></li>`;
    }).join('');
  }
}
