// The 2-D map: metres, equal axes, a grid with labels, the geofence. It fits what is
// drawn until the operator zooms (wheel) or pans (drag); "Fit" goes back. Detailed
// UAVs (the selected ones, or all of a small fleet) get their desired trajectory
// (dashed), flown path (solid), predicted horizon X(k) (dots), position and desired
// point; every other UAV is a dot coloured by its state. A refused assignment's
// conflict (closest approach of both UAVs) is drawn on top until dismissed.

import { fitCanvas, niceStep } from './plot.js';

/** Pointer travel that turns a press into a pan instead of a click, px. */
const DRAG_PX = 5;

export class FleetMap {
  constructor(canvas) {
    this.canvas = canvas;
    this.view = null; // smoothed {cx, cy, span} (span: world metres across the width)
    this.manual = false; // the operator zoomed or panned: no auto-fit
    this.transform = null; // {ox, oy, s, w, h} of the last frame
    // While the pointer is over the map the view holds still, so that a click lands
    // where the operator aimed (auto-fit would otherwise drift under the cursor).
    this.hold = false;
    this.press = null; // {x, y, view, panned} while a button is down
    this.justPanned = false;
    canvas.addEventListener('pointerenter', () => { this.hold = true; });
    canvas.addEventListener('pointerleave', () => { this.hold = false; });
    canvas.addEventListener('wheel', (ev) => {
      ev.preventDefault();
      const [px, py] = this.local(ev);
      this.zoomAt(px, py, Math.exp(ev.deltaY * 0.0015));
    }, { passive: false });
    canvas.addEventListener('pointerdown', (ev) => {
      if (ev.button !== 0 || !this.view) return;
      this.press = { x: ev.clientX, y: ev.clientY, view: { ...this.view }, panned: false };
    });
    canvas.addEventListener('pointermove', (ev) => {
      const p = this.press;
      if (!p || !this.transform) return;
      if (ev.buttons === 0) { this.press = null; return; } // released outside the map
      const dx = ev.clientX - p.x; const dy = ev.clientY - p.y;
      if (!p.panned && Math.hypot(dx, dy) < DRAG_PX) return;
      if (!p.panned) { p.panned = true; canvas.setPointerCapture(ev.pointerId); }
      this.manual = true;
      const s = this.transform.s;
      this.view = { cx: p.view.cx - dx / s, cy: p.view.cy + dy / s, span: p.view.span };
    });
    const release = () => { if (this.press) this.justPanned = this.press.panned; this.press = null; };
    canvas.addEventListener('pointerup', release);
    canvas.addEventListener('pointercancel', release);
  }

  local(ev) {
    const r = this.canvas.getBoundingClientRect();
    return [ev.clientX - r.left, ev.clientY - r.top];
  }

  /** Whether the click that follows a press was a pan (true once per pan). */
  takePan() {
    const p = this.justPanned;
    this.justPanned = false;
    return p;
  }

  /** Zooms by `factor` (< 1: in) keeping the world point under (px, py) in place. */
  zoomAt(px, py, factor) {
    const at = this.toWorld(px, py);
    if (!at || !this.view) return;
    const span = Math.min(1e4, Math.max(0.5, this.view.span * factor));
    const k = span / this.view.span;
    this.manual = true;
    this.view = { cx: at[0] + (this.view.cx - at[0]) * k, cy: at[1] + (this.view.cy - at[1]) * k, span };
  }

  /** Zooms about the centre (buttons). */
  zoom(factor) {
    if (!this.transform) return;
    this.zoomAt(this.transform.w / 2, this.transform.h / 2, factor);
  }

  /** Back to fitting what is drawn. */
  fit() { this.manual = false; }

  /** Centres the view on `at` (m), `span` metres across, until "Fit". */
  focus(at, span) {
    this.manual = true;
    this.view = { cx: at[0], cy: at[1], span };
  }

  /** The UAV drawn nearest to (px, py) (CSS px, relative to the canvas) within
   *  `radius` px, or null. */
  hit(px, py, radius) {
    let best = null;
    let bestD = radius;
    for (const [id, x, y] of this.drawn || []) {
      const d = Math.hypot(x - px, y - py);
      if (d <= bestD) { best = id; bestD = d; }
    }
    return best;
  }

  /** Screen px (CSS, relative to the canvas) -> world metres. */
  toWorld(px, py) {
    const tr = this.transform;
    if (!tr) return null;
    return [(px - tr.ox) / tr.s, (tr.oy - py) / tr.s];
  }

  /** The world box in view, {x0, x1, y0, y1} m, or null before the first frame. */
  viewBox() {
    const tr = this.transform;
    if (!tr) return null;
    return { x0: -tr.ox / tr.s, x1: (tr.w - tr.ox) / tr.s, y0: (tr.oy - tr.h) / tr.s, y1: tr.oy / tr.s };
  }

  /**
   * scene = {uavs: [{id, color, selected, desiredPath, trail, horizon, position,
   *          velocity, desired}] (drawn in detail), dots: [{id, position, color,
   *          alarmed}] (drawn as dots), labels: bool (label the dots), geofence: half
   *          width m | null, conflict: {a: {id, at}, b: {id, at}, distanceM, requiredM,
   *          inSecs, path} | null, draft: [[x,y]...] | null, marker: [x,y] | null}
   */
  draw(scene) {
    const [ctx, w, h] = fitCanvas(this.canvas);
    ctx.clearRect(0, 0, w, h);
    const dots = scene.dots || [];

    // Bounds of everything drawn (at least 2 m across), padded, smoothed so the view
    // does not jump with every sample.
    let x0 = Infinity; let x1 = -Infinity; let y0 = Infinity; let y1 = -Infinity;
    const grow = (p) => {
      if (!p || !Number.isFinite(p[0]) || !Number.isFinite(p[1])) return;
      x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]);
      y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]);
    };
    for (const u of scene.uavs) {
      u.desiredPath.forEach(grow); u.trail.forEach(grow); (u.horizon || []).forEach(grow);
      grow(u.position);
    }
    for (const d of dots) grow(d.position);
    const g = scene.geofence;
    // A large fleet is framed by its airspace; a small one by where it flies.
    if (g && dots.length) { grow([-g, -g]); grow([g, g]); }
    // The operator's draft is drawn but does not move the view (a mistyped centre
    // 100 m away must not shrink the fleet to a dot).
    if (!Number.isFinite(x0)) { x0 = -1; x1 = 1; y0 = -1; y1 = 1; }
    const target = {
      cx: (x0 + x1) / 2,
      cy: (y0 + y1) / 2,
      span: Math.max(2, (x1 - x0) * 1.08 + 0.4, ((y1 - y0) * 1.08 + 0.4) * (w / h)),
    };
    if (!this.view) this.view = target;
    else if (!this.hold && !this.manual) {
      const a = 0.15;
      this.view = {
        cx: this.view.cx + a * (target.cx - this.view.cx),
        cy: this.view.cy + a * (target.cy - this.view.cy),
        span: this.view.span + a * (target.span - this.view.span),
      };
    }
    const s = w / this.view.span;
    const ox = w / 2 - this.view.cx * s;
    const oy = h / 2 + this.view.cy * s;
    this.transform = { ox, oy, s, w, h };
    // What the tests (and tools) need to aim at a drawn UAV: px = ox + x·s, py = oy − y·s.
    this.canvas.dataset.transform = `${ox.toFixed(2)},${oy.toFixed(2)},${s.toFixed(4)}`;
    const X = (x) => ox + x * s;
    const Y = (y) => oy - y * s;
    // Where each UAV was drawn, for `hit`.
    this.drawn = [];
    for (const d of [...scene.dots, ...scene.uavs]) {
      if (d.position && d.id !== 'preview') this.drawn.push([d.id, X(d.position[0]), Y(d.position[1])]);
    }

    // grid
    const wx0 = -ox / s; const wx1 = (w - ox) / s;
    const wy0 = (oy - h) / s; const wy1 = oy / s;
    const step = niceStep(wx1 - wx0, 8);
    ctx.lineWidth = 1;
    ctx.font = '11px ui-monospace, "DejaVu Sans Mono", monospace';
    ctx.fillStyle = '#9ca3af';
    for (let x = Math.ceil(wx0 / step) * step; x <= wx1; x += step) {
      const px = Math.round(X(x)) + 0.5;
      ctx.strokeStyle = Math.abs(x) < step / 2 ? '#cbd5e1' : '#eceff3';
      ctx.beginPath(); ctx.moveTo(px, 0); ctx.lineTo(px, h); ctx.stroke();
      ctx.textAlign = 'left'; ctx.textBaseline = 'bottom';
      ctx.fillText(`${Number(x.toFixed(3))}`, px + 3, h - 4);
    }
    for (let y = Math.ceil(wy0 / step) * step; y <= wy1; y += step) {
      const py = Math.round(Y(y)) + 0.5;
      ctx.strokeStyle = Math.abs(y) < step / 2 ? '#cbd5e1' : '#eceff3';
      ctx.beginPath(); ctx.moveTo(0, py); ctx.lineTo(w, py); ctx.stroke();
      ctx.textAlign = 'left'; ctx.textBaseline = 'top';
      ctx.fillText(`${Number(y.toFixed(3))}`, 4, py + 2);
    }
    // scale bar
    ctx.strokeStyle = '#475569'; ctx.fillStyle = '#475569'; ctx.lineWidth = 2;
    const bar = step * s;
    ctx.beginPath(); ctx.moveTo(w - 16 - bar, 18); ctx.lineTo(w - 16, 18); ctx.stroke();
    ctx.textAlign = 'right'; ctx.textBaseline = 'top';
    ctx.fillText(`${Number(step.toFixed(3))} m`, w - 16, 22);

    // The geofence: every trajectory stays inside it.
    if (g) {
      ctx.strokeStyle = '#ef4444'; ctx.lineWidth = 1.5; ctx.setLineDash([8, 5]); ctx.globalAlpha = 0.7;
      ctx.strokeRect(X(-g), Y(g), 2 * g * s, 2 * g * s);
      ctx.setLineDash([]); ctx.globalAlpha = 1;
      ctx.fillStyle = '#ef4444'; ctx.textAlign = 'left'; ctx.textBaseline = 'bottom';
      ctx.font = '600 11px Inter, system-ui, "DejaVu Sans", sans-serif';
      ctx.fillText(`geofence ±${Number(g.toFixed(2))} m`, X(-g) + 4, Y(g) - 3);
    }

    const line = (pts, color, width, dash) => {
      if (pts.length < 2) return;
      ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash);
      ctx.beginPath();
      ctx.moveTo(X(pts[0][0]), Y(pts[0][1]));
      for (let i = 1; i < pts.length; i++) ctx.lineTo(X(pts[i][0]), Y(pts[i][1]));
      ctx.stroke();
      ctx.setLineDash([]);
    };
    ctx.lineJoin = 'round'; ctx.lineCap = 'round';
    const label = (text, px, py, color = '#111827') => {
      ctx.font = '600 12px Inter, "Segoe UI", system-ui, "DejaVu Sans", sans-serif';
      ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
      const tw = ctx.measureText(text).width;
      ctx.fillStyle = 'rgba(255,255,255,.9)';
      ctx.fillRect(px + 10, py - 17, tw + 8, 16);
      ctx.fillStyle = color;
      ctx.fillText(text, px + 14, py - 9);
    };

    // The fleet at a glance: one dot per UAV, batched by colour; alarmed ones ringed.
    const r = Math.max(2.2, Math.min(5, s * 0.25));
    const byColor = new Map();
    for (const d of dots) {
      if (!d.position) continue;
      if (!byColor.has(d.color)) byColor.set(d.color, []);
      byColor.get(d.color).push(d);
    }
    for (const [color, list] of byColor) {
      ctx.fillStyle = color;
      ctx.beginPath();
      for (const d of list) {
        const px = X(d.position[0]); const py = Y(d.position[1]);
        if (px < -10 || px > w + 10 || py < -10 || py > h + 10) continue;
        ctx.moveTo(px + r, py); ctx.arc(px, py, r, 0, 2 * Math.PI);
      }
      ctx.fill();
    }
    ctx.lineWidth = 2;
    for (const d of dots) {
      if (!d.alarmed || !d.position) continue;
      ctx.strokeStyle = d.color;
      ctx.beginPath(); ctx.arc(X(d.position[0]), Y(d.position[1]), r + 4, 0, 2 * Math.PI); ctx.stroke();
    }
    if (scene.labels) {
      for (const d of dots) if (d.position) label(d.id, X(d.position[0]), Y(d.position[1]), '#374151');
    }

    // Unselected UAVs first so the selected one is on top.
    const ordered = [...scene.uavs].sort((a, b) => Number(a.selected) - Number(b.selected));
    for (const u of ordered) {
      const wide = u.selected ? 1.4 : 1;
      if (u.desiredPath.length === 1) {
        const [dx, dy] = u.desiredPath[0];
        ctx.strokeStyle = u.color; ctx.lineWidth = 1.5; ctx.globalAlpha = 0.7;
        ctx.beginPath();
        ctx.moveTo(X(dx) - 7, Y(dy)); ctx.lineTo(X(dx) + 7, Y(dy));
        ctx.moveTo(X(dx), Y(dy) - 7); ctx.lineTo(X(dx), Y(dy) + 7);
        ctx.stroke();
        ctx.globalAlpha = 1;
      } else {
        ctx.globalAlpha = 0.55;
        line(u.desiredPath, u.color, 1.5 * wide, [6, 5]);
        ctx.globalAlpha = 1;
      }
      ctx.globalAlpha = 0.9;
      line(u.trail, u.color, 2 * wide, []);
      ctx.globalAlpha = 1;
      if (u.horizon && u.horizon.length) {
        // X(k): a soft band from the current position through the predicted states.
        const band = u.position ? [u.position, ...u.horizon] : u.horizon;
        ctx.globalAlpha = 0.22;
        line(band, u.color, 7, []);
        ctx.globalAlpha = 1;
        ctx.fillStyle = u.color; ctx.strokeStyle = '#fff'; ctx.lineWidth = 1;
        for (const p of u.horizon) {
          ctx.beginPath(); ctx.arc(X(p[0]), Y(p[1]), 2.6, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
        }
      }
      if (u.desired) {
        ctx.strokeStyle = u.color; ctx.lineWidth = 1.5;
        ctx.beginPath(); ctx.arc(X(u.desired[0]), Y(u.desired[1]), 5, 0, 2 * Math.PI); ctx.stroke();
      }
      if (u.position) {
        const px = X(u.position[0]); const py = Y(u.position[1]);
        if (u.velocity && Math.hypot(u.velocity[0], u.velocity[1]) > 0.02) {
          const ang = Math.atan2(-u.velocity[1], u.velocity[0]);
          ctx.strokeStyle = u.color; ctx.lineWidth = 2;
          ctx.beginPath(); ctx.moveTo(px, py);
          ctx.lineTo(px + 16 * Math.cos(ang), py + 16 * Math.sin(ang)); ctx.stroke();
        }
        ctx.fillStyle = u.color; ctx.strokeStyle = '#fff'; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.arc(px, py, u.selected ? 7.5 : 6.5, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
        if (u.alarmed) {
          ctx.strokeStyle = '#dc2626'; ctx.lineWidth = 2.5;
          ctx.beginPath(); ctx.arc(px, py, 12, 0, 2 * Math.PI); ctx.stroke();
        }
        label(u.id, px, py);
      }
    }

    // A refused assignment: the trajectory refused, both UAVs at the closest
    // approach, the gap between them and the distance.
    const c = scene.conflict;
    if (c) {
      ctx.globalAlpha = 0.8;
      line(c.path || [], '#dc2626', 2, [3, 4]);
      ctx.globalAlpha = 1;
      const [ax, ay] = [X(c.a.at[0]), Y(c.a.at[1])];
      const [bx, by] = [X(c.b.at[0]), Y(c.b.at[1])];
      ctx.strokeStyle = '#dc2626'; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
      const mx = (ax + bx) / 2; const my = (ay + by) / 2;
      const ring = Math.max(14, (c.requiredM * s) / 2);
      ctx.fillStyle = 'rgba(220, 38, 38, .12)';
      ctx.beginPath(); ctx.arc(mx, my, ring, 0, 2 * Math.PI); ctx.fill();
      ctx.setLineDash([4, 3]); ctx.stroke(); ctx.setLineDash([]);
      for (const [px, py, id] of [[ax, ay, c.a.id], [bx, by, c.b.id]]) {
        ctx.fillStyle = '#fff'; ctx.strokeStyle = '#dc2626'; ctx.lineWidth = 2.5;
        ctx.beginPath(); ctx.arc(px, py, 6, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
        label(id, px, py, '#b91c1c');
      }
      const text = `${c.distanceM.toFixed(2)} m apart (${c.requiredM.toFixed(2)} m needed) in ${c.inSecs.toFixed(1)} s`;
      ctx.font = '600 12px Inter, "Segoe UI", system-ui, "DejaVu Sans", sans-serif';
      const tw = ctx.measureText(text).width;
      const tx = Math.min(Math.max(8, mx - tw / 2 - 6), w - tw - 20);
      const ty = Math.max(8, my - ring - 30);
      ctx.fillStyle = '#b91c1c';
      ctx.fillRect(tx, ty, tw + 12, 20);
      ctx.fillStyle = '#fff'; ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
      ctx.fillText(text, tx + 6, ty + 10.5);
    }

    // The operator's draft (waypoints being placed, or the point/centre chosen).
    if (scene.draft && scene.draft.length) {
      line(scene.draft, '#111827', 1.5, [4, 3]);
      ctx.font = '600 11px Inter, system-ui, "DejaVu Sans", sans-serif';
      ctx.textAlign = 'center'; ctx.textBaseline = 'middle';
      scene.draft.forEach((p, i) => {
        ctx.fillStyle = '#111827';
        ctx.beginPath(); ctx.arc(X(p[0]), Y(p[1]), 8, 0, 2 * Math.PI); ctx.fill();
        ctx.fillStyle = '#fff';
        ctx.fillText(String(i + 1), X(p[0]), Y(p[1]) + 0.5);
      });
    }
    if (scene.marker) {
      const [mx, my] = [X(scene.marker[0]), Y(scene.marker[1])];
      ctx.strokeStyle = '#111827'; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.arc(mx, my, 6, 0, 2 * Math.PI);
      ctx.moveTo(mx - 10, my); ctx.lineTo(mx + 10, my); ctx.moveTo(mx, my - 10); ctx.lineTo(mx, my + 10);
      ctx.stroke();
    }
  }
}
