// The fleet table, virtualised: a fixed row height, so only the rows in the scroller's
// view (plus a few either side) are in the DOM, whatever the fleet's size. Row
// elements are kept and refilled in place (a rebuild between a pointer's down and up
// would swallow the click), and a cell is written only when its content changed.

import { STATES, alarmWords, failsafeOf, isConnected, uavState } from './fleet.js';
import { describeTrajectory } from './trajectory.js';

/** Row height, px (style.css sets the same on `.fleet-table tr.uav-row`). */
export const ROW_HEIGHT_PX = 34;
const OVERSCAN_ROWS = 4;
const COLUMNS = ['check', 'id', 'state', 'link', 'pos', 'tauU', 'tauD', 'clock', 'failsafe', 'err', 'rmse', 'model', 'traj', 'gp'];
const NUMERIC = new Set(['pos', 'tauU', 'tauD', 'clock', 'err', 'rmse']);

const fmtMs = (secs) => (secs === null || secs === undefined ? '—' : (secs * 1000).toFixed(0));
const fmtM = (m, d = 2) => (m === null || m === undefined ? '—' : m.toFixed(d));

export function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
}

/** The HTML of each cell of UAV `u`'s row, by column. */
function cellHtml(u, checked) {
  const s = u.status;
  const state = uavState(u);
  const words = alarmWords(u);
  const refit = s && s.lastRefit;
  let gp = s && s.gpLearning ? '<span class="pill pill-ok pill-none">on</span>' : '<span class="pill pill-muted pill-none">off</span>';
  if (refit) {
    const [cls, word] = refit.adopted ? ['pill-ok', 'adopted'] : ['pill-muted', 'rejected'];
    gp += ` <span class="pill ${cls} refit">refit ${word}</span>`;
  }
  let link;
  if (isConnected(u)) {
    const ago = s && s.lastSeenSecsAgo !== null ? ` · ${s.lastSeenSecsAgo.toFixed(1)} s` : '';
    link = `<span class="pill pill-ok">up${ago}</span>`;
  } else link = (u.summary || s) ? '<span class="pill pill-bad">down</span>' : '<span class="pill pill-muted">unknown</span>';
  const fs = failsafeOf(u);
  const rmse = u.summary ? u.summary.trackingRmseM : (s ? s.trackingRmseM : null);
  return {
    check: `<input type="checkbox" class="row-check" aria-label="add ${escapeHtml(u.id)} to the group"${checked ? ' checked' : ''}>`,
    id: `<span class="uav-id"><i class="swatch" style="background:${u.color}"></i><span>${escapeHtml(u.id)}</span></span>`,
    state: state === 'ok'
      ? '<span class="state-dot" style="--c:#10b981"></span><span class="dim">ok</span>'
      : `<span class="state-dot" style="--c:${STATES[state].color}"></span><span class="state-words">${escapeHtml(words.join(', '))}</span>`,
    link,
    pos: u.position ? `${u.position[0].toFixed(2)}, ${u.position[1].toFixed(2)}` : '—',
    tauU: s ? fmtMs(s.tauUSecs) : '—',
    tauD: s ? fmtMs(s.tauDSecs) : '—',
    clock: s ? fmtMs(s.clockOffsetSecs) : '—',
    failsafe: fs ? `<span class="pill pill-bad">${escapeHtml(fs)}</span>` : '<span class="dim">none</span>',
    err: fmtM(u.errNow, 3),
    rmse: fmtM(rmse, 3),
    model: s && s.model ? `<span class="tag">${escapeHtml(s.model)}</span>` : '—',
    traj: s ? escapeHtml(describeTrajectory(s.trajectory)) : '—',
    gp,
  };
}

export class FleetTable {
  /**
   * `scroller`: the element that scrolls (fixed height); `body`: its table's tbody.
   * `onSelect(id, ev)`: a row was clicked or Enter pressed on it; `onCheck(id, on, ev)`:
   * its checkbox changed.
   */
  constructor(scroller, body, { onSelect, onCheck }) {
    this.scroller = scroller;
    this.body = body;
    this.rows = []; // the UAV views, in table order
    this.selected = null;
    this.group = new Set();
    this.pool = [];
    this.top = document.createElement('tr');
    this.bottom = document.createElement('tr');
    for (const spacer of [this.top, this.bottom]) {
      spacer.className = 'spacer';
      spacer.setAttribute('aria-hidden', 'true');
      spacer.innerHTML = `<td colspan="${COLUMNS.length}"></td>`;
    }
    this.empty = document.createElement('tr');
    this.empty.className = 'empty';
    this.empty.innerHTML = `<td colspan="${COLUMNS.length}">Waiting for UAVs…</td>`;
    body.textContent = '';
    body.append(this.top, this.empty, this.bottom);
    scroller.addEventListener('scroll', () => this.render(), { passive: true });
    body.addEventListener('change', (ev) => {
      const tr = ev.target.closest('tr.uav-row');
      if (tr && ev.target.classList.contains('row-check')) onCheck(tr.dataset.uav, ev.target.checked, ev);
    });
    body.addEventListener('click', (ev) => {
      const tr = ev.target.closest('tr.uav-row');
      if (!tr || ev.target.classList.contains('row-check')) return;
      onSelect(tr.dataset.uav, ev);
    });
    body.addEventListener('keydown', (ev) => {
      const tr = ev.target.closest('tr.uav-row');
      if (!tr || ev.target !== tr) return;
      if (ev.key === 'Enter' || ev.key === ' ') { ev.preventDefault(); onSelect(tr.dataset.uav, ev); }
      if (ev.key === 'ArrowDown' || ev.key === 'ArrowUp') {
        ev.preventDefault();
        const i = this.rows.findIndex((u) => u.id === tr.dataset.uav) + (ev.key === 'ArrowDown' ? 1 : -1);
        if (i >= 0 && i < this.rows.length) { onSelect(this.rows[i].id, ev); this.reveal(this.rows[i].id, true); }
      }
    });
  }

  /** New rows (UAV views in table order); redraws what is in view. */
  setRows(rows, emptyText = 'Waiting for UAVs…') {
    this.rows = rows;
    this.empty.firstChild.textContent = emptyText;
    this.render();
  }

  /** The ids of the rows now in the DOM's view (not the overscan). */
  visibleIds() {
    const h = this.scroller.clientHeight || 400;
    const first = Math.floor(this.scroller.scrollTop / ROW_HEIGHT_PX);
    return this.rows.slice(first, first + Math.ceil(h / ROW_HEIGHT_PX) + 1).map((u) => u.id);
  }

  /** Scrolls row `id` into view (if it is in the table); focuses it when `focus`. */
  reveal(id, focus = false) {
    const i = this.rows.findIndex((u) => u.id === id);
    if (i < 0) return;
    const head = this.scroller.querySelector('thead');
    const headH = head ? head.offsetHeight : 0;
    const y = i * ROW_HEIGHT_PX;
    const view = this.scroller.clientHeight - headH;
    if (y < this.scroller.scrollTop) this.scroller.scrollTop = y;
    else if (y + ROW_HEIGHT_PX > this.scroller.scrollTop + view) this.scroller.scrollTop = y + ROW_HEIGHT_PX - view;
    this.render();
    if (focus) {
      const tr = this.pool.find((r) => r.dataset.uav === id);
      if (tr) tr.focus({ preventScroll: true });
    }
  }

  render() {
    const n = this.rows.length;
    this.empty.hidden = n > 0;
    const h = this.scroller.clientHeight || 400;
    const first = Math.max(0, Math.floor(this.scroller.scrollTop / ROW_HEIGHT_PX) - OVERSCAN_ROWS);
    const count = Math.max(0, Math.min(n - first, Math.ceil(h / ROW_HEIGHT_PX) + 2 * OVERSCAN_ROWS));
    while (this.pool.length < count) this.pool.push(this.newRow());
    while (this.pool.length > count) this.pool.pop().remove();
    this.top.firstChild.style.height = `${first * ROW_HEIGHT_PX}px`;
    this.bottom.firstChild.style.height = `${Math.max(0, n - first - count) * ROW_HEIGHT_PX}px`;
    this.top.hidden = first === 0;
    this.bottom.hidden = n - first - count <= 0;
    for (let i = 0; i < count; i++) this.fill(this.pool[i], this.rows[first + i]);
    // Keep the DOM order: top spacer, rows, bottom spacer.
    let prev = this.top;
    for (const tr of this.pool) {
      if (prev.nextSibling !== tr) prev.after(tr);
      prev = tr;
    }
  }

  newRow() {
    const tr = document.createElement('tr');
    tr.className = 'uav-row';
    tr.tabIndex = 0;
    for (const c of COLUMNS) {
      const td = document.createElement('td');
      td.dataset.col = c;
      if (NUMERIC.has(c)) td.className = 'num';
      td.html = null;
      tr.append(td);
    }
    this.top.after(tr);
    return tr;
  }

  fill(tr, u) {
    if (tr.dataset.uav !== u.id) {
      tr.dataset.uav = u.id;
      tr.dataset.testid = `uav-row-${u.id}`;
      for (const td of tr.children) td.dataset.testid = `uav-${td.dataset.col}-${u.id}`;
    }
    const state = uavState(u);
    tr.dataset.state = state;
    tr.classList.toggle('selected', u.id === this.selected);
    tr.classList.toggle('in-group', this.group.has(u.id));
    tr.classList.toggle('alarmed', state !== 'ok');
    tr.setAttribute('aria-selected', String(u.id === this.selected));
    const html = cellHtml(u, this.group.has(u.id));
    for (const td of tr.children) {
      const c = td.dataset.col;
      if (td.html !== html[c]) { td.innerHTML = html[c]; td.html = html[c]; }
      if (c === 'check') td.firstChild.checked = this.group.has(u.id);
    }
    const pos = tr.children[COLUMNS.indexOf('pos')];
    if (u.position) { pos.dataset.x = String(u.position[0]); pos.dataset.y = String(u.position[1]); } else {
      delete pos.dataset.x; delete pos.dataset.y;
    }
    const traj = tr.children[COLUMNS.indexOf('traj')];
    traj.dataset.kind = u.status && u.status.trajectory ? u.status.trajectory.kind : '';
    traj.title = traj.textContent;
    const refit = u.status && u.status.lastRefit;
    tr.children[COLUMNS.indexOf('gp')].title = refit
      ? `last refit ${refit.adopted ? 'adopted' : 'rejected'}: ${refit.reason} (${refit.refitsAdopted} adopted, ${refit.refitsRejected} rejected)`
      : '';
  }
}
