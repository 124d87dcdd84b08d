// A small time-series plot on a canvas: lines over a time window, nice ticks,
// crisp on high-DPI screens. Enough for delays and tracking errors; no library.

/** "Nice" tick step for a span split into about `n` parts. */
export function niceStep(span, n = 5) {
  const raw = span / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
}

function fmt(v, step) {
  const d = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  return v.toFixed(Math.min(d, 4));
}

/** Sizes a canvas's backing store to its CSS box; returns [ctx, width, height] in CSS px. */
export function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, canvas.clientWidth);
  const h = Math.max(1, canvas.clientHeight);
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext('2d');
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [ctx, w, h];
}

export class TimePlot {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{unit: string, scale?: number, minSpan?: number}} opts  `scale` multiplies values
   *   before drawing (e.g. 1000 for s -> ms); `minSpan` is the smallest y span shown.
   */
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.opts = { scale: 1, minSpan: 1, ...opts };
  }

  /**
   * Draws `series` ([{color, dash, label, points: [[t, v], ...]}]) over [t0, t1].
   */
  draw(series, t0, t1) {
    const [ctx, w, h] = fitCanvas(this.canvas);
    const pad = { l: 46, r: 12, t: 10, b: 24 };
    const pw = w - pad.l - pad.r;
    const ph = h - pad.t - pad.b;
    ctx.clearRect(0, 0, w, h);
    const k = this.opts.scale;
    let lo = Infinity;
    let hi = -Infinity;
    for (const s of series) {
      for (const [t, v] of s.points) {
        if (t < t0 || t > t1 || v === null) continue;
        lo = Math.min(lo, v * k);
        hi = Math.max(hi, v * k);
      }
    }
    if (!Number.isFinite(lo)) { lo = 0; hi = this.opts.minSpan; }
    lo = Math.min(0, lo);
    hi = Math.max(hi * 1.1, lo + this.opts.minSpan);
    const ystep = niceStep(hi - lo, 4);
    hi = Math.ceil(hi / ystep) * ystep;
    const X = (t) => pad.l + ((t - t0) / (t1 - t0 || 1)) * pw;
    const Y = (v) => pad.t + ph - ((v - lo) / (hi - lo || 1)) * ph;

    ctx.font = '11px ui-monospace, "DejaVu Sans Mono", monospace';
    ctx.lineWidth = 1;
    ctx.strokeStyle = '#eef0f3';
    ctx.fillStyle = '#6b7280';
    ctx.textAlign = 'right';
    ctx.textBaseline = 'middle';
    for (let v = lo; v <= hi + 1e-9; v += ystep) {
      const y = Math.round(Y(v)) + 0.5;
      ctx.beginPath(); ctx.moveTo(pad.l, y); ctx.lineTo(pad.l + pw, y); ctx.stroke();
      ctx.fillText(fmt(v, ystep), pad.l - 6, y);
    }
    const tstep = niceStep(t1 - t0, 6);
    ctx.textAlign = 'center';
    ctx.textBaseline = 'top';
    for (let t = Math.ceil(t0 / tstep) * tstep; t <= t1 + 1e-9; t += tstep) {
      const x = Math.round(X(t)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x, pad.t); ctx.lineTo(x, pad.t + ph); ctx.stroke();
      ctx.fillText(`${fmt(t, tstep)} s`, x, pad.t + ph + 6);
    }
    ctx.strokeStyle = '#d1d5db';
    ctx.strokeRect(pad.l + 0.5, pad.t + 0.5, pw, ph);

    ctx.save();
    ctx.beginPath(); ctx.rect(pad.l, pad.t, pw, ph); ctx.clip();
    ctx.lineJoin = 'round';
    for (const s of series) {
      ctx.strokeStyle = s.color;
      ctx.lineWidth = s.width || 1.6;
      ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      let pen = false;
      for (const [t, v] of s.points) {
        if (t < t0 - 1 || v === null) { pen = false; continue; }
        if (pen) ctx.lineTo(X(t), Y(v * k)); else ctx.moveTo(X(t), Y(v * k));
        pen = true;
      }
      ctx.stroke();
    }
    ctx.restore();
    ctx.setLineDash([]);
  }
}
