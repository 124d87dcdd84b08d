// Trajectories in the dashboard's shape (see api.js parseTrajectory): their path
// for drawing, the speed they ask for (a hint next to the form), and reading the
// command form. The server validates; this only helps the operator.

/** Points `[x, y]` along the whole trajectory, for drawing. */
export function trajectoryPath(t, n = 240) {
  if (!t) return [];
  switch (t.kind) {
    case 'hover':
      return [[t.x, t.y]];
    case 'circle': {
      const pts = [];
      for (let i = 0; i <= n; i++) {
        const th = (2 * Math.PI * i) / n;
        pts.push([t.cx + t.radius * Math.cos(th), t.cy + t.radius * Math.sin(th)]);
      }
      return pts;
    }
    case 'lemniscate': {
      const pts = [];
      for (let i = 0; i <= n; i++) {
        const th = (2 * Math.PI * i) / n;
        const s = Math.sin(th);
        pts.push([t.cx + t.halfWidth * s, t.cy + t.halfWidth * s * Math.cos(th)]);
      }
      return pts;
    }
    case 'waypoints':
      return t.points.slice();
    default:
      return [];
  }
}

/** The largest speed the trajectory asks for, m/s. */
export function trajectorySpeed(t) {
  switch (t && t.kind) {
    case 'circle': return (2 * Math.PI * t.radius) / t.period;
    // Gerono: |v| = a·ω·sqrt(cos²θ + cos²2θ), largest (√2) at θ = 0.
    case 'lemniscate': return ((2 * Math.PI) / t.period) * t.halfWidth * Math.SQRT2;
    case 'waypoints': return t.speed;
    default: return 0;
  }
}

/** A short human description. */
export function describeTrajectory(t) {
  const f = (v) => (Number.isFinite(v) ? Number(v.toFixed(2)) : '?');
  switch (t && t.kind) {
    case 'hover': return `hover (${f(t.x)}, ${f(t.y)})`;
    case 'circle': return `circle r=${f(t.radius)} @ (${f(t.cx)}, ${f(t.cy)})`;
    case 'lemniscate': return `lemniscate a=${f(t.halfWidth)} @ (${f(t.cx)}, ${f(t.cy)})`;
    case 'waypoints': return `waypoints ×${t.points.length} @ ${f(t.speed)} m/s`;
    default: return '—';
  }
}

/** Parses the waypoint text ("x, y" per line, or "x y; x y"). Throws with a message. */
export function parsePoints(text) {
  const chunks = text.split(/[\n;]+/).map((s) => s.trim()).filter(Boolean);
  return chunks.map((c, i) => {
    const nums = c.split(/[\s,]+/).filter(Boolean).map(Number);
    if (nums.length !== 2 || !nums.every(Number.isFinite)) {
      throw new Error(`waypoint ${i + 1} ("${c}") must be two numbers: x, y`);
    }
    return nums;
  });
}

/** Formats waypoints for the text field. */
export function formatPoints(points) {
  return points.map(([x, y]) => `${x.toFixed(2)}, ${y.toFixed(2)}`).join('\n');
}
