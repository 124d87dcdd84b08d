// The 2-D map: metres, equal axes, auto-fit to what is drawn, a grid with labels.
// Per UAV: desired trajectory (dashed), flown path (solid), predicted horizon X(k)
// (dots), the current position and the desired point.

import { fitCanvas, niceStep } from './plot.js';

export class FleetMap {
  constructor(canvas) {
    this.canvas = canvas;
    this.view = null; // smoothed {cx, cy, span}
    this.transform = null; // {ox, oy, s, h} of the last frame
    // While the pointer is over the map the view holds still, so that a click lands
    // where the operator aimed (auto-fit would otherwise drift under the cursor).
    this.hold = false;
    canvas.addEventListener('pointerenter', () => { this.hold = true; });
    canvas.addEventListener('pointerleave', () => { this.hold = false; });
  }

  /** Screen px (CSS, relative to the canvas) -> world metres. */
  toWorld(px, py) {
    const tr = this.transform;
    if (!tr) return null;
    return [(px - tr.ox) / tr.s, (tr.oy - py) / tr.s];
  }

  /**
   * scene = {uavs: [{id, color, selected, desiredPath, trail, horizon, position,
   *          velocity, desired}], draft: [[x,y]...] | null, marker: [x,y] | null}
   */
  draw(scene) {
    const [ctx, w, h] = fitCanvas(this.canvas);
    ctx.clearRect(0, 0, w, h);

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
    // The operator's draft is drawn but does not move the view (a mistyped centre
    // 100 m away must not shrink the fleet to a dot).
    if (!Number.isFinite(x0)) { x0 = -1; x1 = 1; y0 = -1; y1 = 1; }
    const target = {
      cx: (x0 + x1) / 2,
      cy: (y0 + y1) / 2,
      span: Math.max(2, (x1 - x0) * 1.15 + 0.4, ((y1 - y0) * 1.15 + 0.4) * (w / h)),
    };
    if (!this.view) this.view = target;
    else if (!this.hold) {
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
    this.transform = { ox, oy, s, h };
    const X = (x) => ox + x * s;
    const Y = (y) => oy - y * s;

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
        ctx.font = '600 12px Inter, "Segoe UI", system-ui, "DejaVu Sans", sans-serif';
        ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
        const label = u.id;
        const tw = ctx.measureText(label).width;
        ctx.fillStyle = 'rgba(255,255,255,.9)';
        ctx.fillRect(px + 10, py - 17, tw + 8, 16);
        ctx.fillStyle = '#111827';
        ctx.fillText(label, px + 14, py - 9);
      }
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
