// A small canvas chart for previews: one strip per column against time, each with its own
// range (min and max written at its left), min/max decimation so that a million samples draw
// as fast as a thousand.

const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b'];

/**
 * Draws columns of `data` (column-major arrays) named `columns` over time `t` (or sample index)
 * into a new canvas of the given CSS size; returns the canvas. `unitOf(name)` gives the label
 * unit and `scale(name)` a factor (radians to degrees, say).
 */
export function stripChart({ columns, data, dt, width = 900, stripHeight = 90, unitOf = () => '', scale = () => 1, title = '' }) {
  const idxT = columns.indexOf('t');
  const shown = columns.map((c, i) => i).filter((i) => i !== idxT);
  const dpr = window.devicePixelRatio || 1;
  const height = shown.length * stripHeight + 28;
  const canvas = document.createElement('canvas');
  canvas.width = Math.round(width * dpr);
  canvas.height = Math.round(height * dpr);
  canvas.style.width = width + 'px';
  canvas.style.maxWidth = '100%';
  canvas.setAttribute('role', 'img');
  const rows = data.length ? data[0].length : 0;
  const t0 = idxT >= 0 && rows ? data[idxT][0] : 0;
  const span = rows > 1 ? (idxT >= 0 ? data[idxT][rows - 1] - t0 : (rows - 1) * dt) : 1;
  canvas.setAttribute('aria-label', `${title || 'preview'}: ${shown.map((i) => columns[i]).join(', ')} over ${span.toFixed(3)} s`);
  const g = canvas.getContext('2d');
  g.scale(dpr, dpr);
  g.fillStyle = '#fff';
  g.fillRect(0, 0, width, height);
  g.font = '12px system-ui, sans-serif';
  const left = 110;
  const right = 12;
  const plotW = width - left - right;
  shown.forEach((ci, k) => {
    const col = data[ci];
    const f = scale(columns[ci]);
    let lo = Infinity;
    let hi = -Infinity;
    for (const v of col) {
      const x = v * f;
      if (x < lo) lo = x;
      if (x > hi) hi = x;
    }
    if (!(hi > lo)) {
      hi = lo + 1;
      lo -= 1;
    }
    const top = 8 + k * stripHeight;
    const hgt = stripHeight - 16;
    g.strokeStyle = '#e3e6ea';
    g.strokeRect(left, top, plotW, hgt);
    g.fillStyle = '#222';
    const unit = unitOf(columns[ci]);
    g.fillText(columns[ci] + (unit ? ` [${unit}]` : ''), 8, top + hgt / 2 + 4);
    g.fillStyle = '#666';
    g.fillText(fmt(hi), 8, top + 10);
    g.fillText(fmt(lo), 8, top + hgt);
    // min/max per pixel column
    g.strokeStyle = COLORS[k % COLORS.length];
    g.lineWidth = 1.2;
    g.beginPath();
    const n = col.length;
    const perPx = Math.max(1, n / plotW);
    for (let px = 0; px < plotW && n; ++px) {
      const a = Math.floor(px * perPx);
      const b = Math.min(n, Math.max(a + 1, Math.floor((px + 1) * perPx)));
      if (a >= n) break;
      let mn = Infinity;
      let mx = -Infinity;
      for (let i = a; i < b; ++i) {
        const x = col[i] * f;
        if (x < mn) mn = x;
        if (x > mx) mx = x;
      }
      const X = left + (n <= plotW ? (a / Math.max(1, n - 1)) * plotW : px);
      const y1 = top + hgt - ((mx - lo) / (hi - lo)) * hgt;
      const y0 = top + hgt - ((mn - lo) / (hi - lo)) * hgt;
      if (px === 0) g.moveTo(X, y0);
      g.lineTo(X, y0);
      if (y1 !== y0) g.lineTo(X, y1);
    }
    g.stroke();
  });
  g.fillStyle = '#444';
  g.fillText(`0 s`, left, height - 8);
  const endLabel = `${span.toFixed(3)} s`;
  g.fillText(endLabel, width - right - g.measureText(endLabel).width, height - 8);
  g.fillText('time →', left + plotW / 2 - 20, height - 8);
  return canvas;
}

function fmt(v) {
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
  return String(Number(v.toPrecision(4)));
}
