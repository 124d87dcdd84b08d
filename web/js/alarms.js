// The alarm list: the service's own (GET /api/alarms at connect, then each `alarm`
// change of the operator stream). An alarm is raised, acknowledged by an operator and
// cleared when its condition ends; one cleared before anybody acknowledged it stays
// listed until acknowledged (ISA-18.2). Newest first. Clicking an alarm selects its
// UAV; its Acknowledge button acknowledges it on the server.

import { escapeHtml } from './fleet_table.js';

/** Alarms kept on the page (the server keeps its own bounded list). */
const MAX_ALARMS = 400;

/** Alarm kinds (the server's `AlarmKind`): label and severity class. */
export const ALARM_KINDS = {
  separation: { label: 'Separation', cls: 'bad' },
  failsafe: { label: 'Failsafe', cls: 'bad' },
  link_lost: { label: 'Link lost', cls: 'bad' },
  tracking: { label: 'Tracking error', cls: 'warn' },
  refit_rejected: { label: 'Refit rejected', cls: 'warn' },
  log_dropped: { label: 'Log records dropped', cls: 'bad' },
  log_write_failed: { label: 'Log write failed', cls: 'bad' },
  session_panicked: { label: 'Session panicked', cls: 'bad' },
};

/** How each lifecycle state reads. */
export const ALARM_STATES = {
  up_unacked: 'up · unacknowledged',
  up_acked: 'up · acknowledged',
  cleared_unacked: 'cleared · unacknowledged',
  cleared_acked: 'cleared · acknowledged',
};

/** Newest first: by when the condition last occurred, then by id. */
export function alarmOrder(a, b) {
  return (b.lastRaisedAtMs ?? 0) - (a.lastRaisedAtMs ?? 0) || b.id - a.id;
}

export class AlarmList {
  /** `list`: the <ol>; `onSelect(uavId)`: an alarm was clicked; `onAck(id)`: its
   *  Acknowledge button was. */
  constructor(list, { onSelect, onAck }) {
    this.list = list;
    this.byId = new Map();
    this.sorted = [];
    this.dirty = true;
    // Changes that arrive while the list is being fetched are applied after it.
    this.pending = null;
    list.addEventListener('click', (ev) => {
      const ack = ev.target.closest('button[data-ack]');
      if (ack) { ev.stopPropagation(); onAck(Number(ack.dataset.ack)); return; }
      const li = ev.target.closest('li[data-uav]');
      if (li && li.dataset.uav) onSelect(li.dataset.uav);
    });
    list.addEventListener('keydown', (ev) => {
      if (ev.target.closest('button')) return;
      const li = ev.target.closest('li[data-uav]');
      if (li && (ev.key === 'Enter' || ev.key === ' ')) { ev.preventDefault(); onSelect(li.dataset.uav); }
    });
  }

  /** From now on changes are held until `replaceAll` (a fetch of the list is under way). */
  loading() {
    this.pending = [];
  }

  /** The server's list; then the changes that arrived meanwhile. */
  replaceAll(alarms) {
    this.byId = new Map(alarms.map((a) => [a.id, a]));
    const held = this.pending || [];
    this.pending = null;
    for (const a of held) this.byId.set(a.id, a);
    this.resort();
  }

  /** One change of the operator stream (the alarm after it). */
  apply(alarm) {
    if (this.pending) { this.pending.push(alarm); return; }
    this.byId.set(alarm.id, alarm);
    this.resort();
  }

  resort() {
    this.sorted = [...this.byId.values()].sort(alarmOrder);
    for (const a of this.sorted.slice(MAX_ALARMS)) this.byId.delete(a.id);
    this.sorted.length = Math.min(this.sorted.length, MAX_ALARMS);
    this.dirty = true;
  }

  /** Up and not acknowledged: the header's count. */
  upUnackedCount() {
    return this.sorted.filter((a) => a.state === 'up_unacked').length;
  }

  /** Up (acknowledged or not). */
  upCount() {
    return this.sorted.filter((a) => a.state.startsWith('up')).length;
  }

  /** The ids of the listed alarms nobody acknowledged yet. */
  unacked() {
    return this.sorted.filter((a) => a.ackedAtMs === null).map((a) => a.id);
  }

  /** Whether `uavId` is in a separation alarm that is up. */
  separationUp(uavId) {
    return this.sorted.some((a) => a.kind === 'separation' && a.state.startsWith('up') && a.uavs.includes(uavId));
  }

  render() {
    if (!this.dirty) return;
    this.dirty = false;
    const time = (ms) => new Date(ms).toLocaleTimeString([], { hour: '2-digit', minute: '2-digit', second: '2-digit', hourCycle: 'h23' });
    this.list.innerHTML = this.sorted.map((a) => {
      const k = ALARM_KINDS[a.kind] || { label: a.kind, cls: 'bad' };
      const who = a.uavs.length ? a.uavs.map(escapeHtml).join(' ↔ ') : 'service';
      const when = [time(a.raisedAtMs)];
      if (a.count > 1) when.push(`×${a.count}, last ${time(a.lastRaisedAtMs)}`);
      if (a.clearedAtMs !== null) when.push(`cleared ${time(a.clearedAtMs)}`);
      if (a.ackedAtMs !== null) when.push(`ack ${time(a.ackedAtMs)}${a.ackedBy ? ` by ${escapeHtml(a.ackedBy)}` : ''}`);
      const ack = a.ackedAtMs === null
        ? `<button type="button" class="btn btn-small alarm-ack" data-ack="${a.id}" data-testid="alarm-ack">Acknowledge</button>`
        : '';
      return `<li class="alarm alarm-${k.cls} alarm-${a.state}" data-testid="alarm" data-id="${a.id}" data-kind="${escapeHtml(a.kind)}" data-state="${a.state}" data-raised="${a.lastRaisedAtMs}"`
        + ` data-uav="${escapeHtml(a.uavs[0] || '')}" data-uavs="${escapeHtml(a.uavs.join(','))}"${a.uavs.length ? ' tabindex="0" role="button"' : ''}>`
        + `<span class="alarm-kind">${escapeHtml(k.label)}</span><span class="alarm-who">${who}</span>`
        + `<span class="alarm-state">${ALARM_STATES[a.state] || escapeHtml(a.state)}</span>`
        + `<span class="alarm-time">${when.join(' · ')}</span>`
        + `<span class="alarm-detail">${escapeHtml(a.detail)}</span>${ack}</li>`;
    }).join('');
  }
}
