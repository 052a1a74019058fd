// Line charts as SVG: a few series of (x, y) points on shared axes, with an optional
// cursor line at one x. Small on purpose: the UI draws a handful of curves of at most a
// few thousand points, which SVG polylines handle without a charting library.

const SVG = "http://www.w3.org/2000/svg";

function el(name, attrs = {}, text) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function extent(values) {
  let lo = Infinity, hi = -Infinity;
  for (const v of values) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (lo === Infinity) return [0, 1];
  if (lo === hi) return [lo - 0.5, hi + 0.5];
  return [lo, hi];
}

function tick(v) {
  const a = Math.abs(v);
  if (a >= 1e5) return v.toExponential(1);
  if (a >= 100) return v.toFixed(0);
  if (a >= 1) return v.toFixed(2);
  return v.toPrecision(2);
}

/**
 * series: [{ name, color, points: [[x, y], ...], dashed }]; `cursor` an x to mark.
 * The chart's `data-points` attribute is its first series' length (the tests read it).
 */
export function lineChart({ title, series, width = 360, height = 200, cursor }) {
  // The legend follows the title, on as many lines as it needs.
  const lines = [[]];
  let x = 52 + 7 * title.length + 14;
  for (const s of series) {
    const w = 7 * s.name.length + 12;
    if (x + w > width && lines[lines.length - 1].length) { lines.push([]); x = 52; }
    lines[lines.length - 1].push([s, x]);
    x += w;
  }
  const pad = { l: 52, r: 10, t: 10 + 12 * lines.length, b: 26 };
  const svg = el("svg", { width, height, class: "chart", viewBox: `0 0 ${width} ${height}` });
  svg.dataset.points = String(series[0]?.points.length ?? 0);
  svg.append(el("text", { x: pad.l, y: 14, "font-weight": "600" }, title));
  lines.forEach((line, i) => {
    for (const [s, lx] of line) {
      // A style, not a fill attribute, so that the stylesheet does not grey it out.
      svg.append(el("text", { x: lx, y: 14 + 12 * i, style: `fill: ${s.color}` }, s.name));
    }
  });
  const xs = series.flatMap((s) => s.points.map((p) => p[0]));
  const ys = series.flatMap((s) => s.points.map((p) => p[1]));
  const [x0, x1] = extent(xs);
  const [y0, y1] = extent(ys);
  const sx = (x) => pad.l + ((x - x0) / (x1 - x0)) * (width - pad.l - pad.r);
  const sy = (y) => height - pad.b - ((y - y0) / (y1 - y0)) * (height - pad.t - pad.b);
  svg.append(el("rect", { x: pad.l, y: pad.t, width: width - pad.l - pad.r,
    height: height - pad.t - pad.b, fill: "none", stroke: "#ccd" }));
  for (const y of [y0, (y0 + y1) / 2, y1]) {
    svg.append(el("text", { x: pad.l - 4, y: sy(y) + 4, "text-anchor": "end" }, tick(y)));
  }
  svg.append(el("text", { x: sx(x0), y: height - 8, "text-anchor": "start" }, tick(x0)));
  svg.append(el("text", { x: sx(x1), y: height - 8, "text-anchor": "end" }, tick(x1)));
  for (const s of series) {
    const pts = s.points.filter((p) => Number.isFinite(p[1]))
      .map((p) => `${sx(p[0]).toFixed(1)},${sy(p[1]).toFixed(1)}`).join(" ");
    svg.append(el("polyline", { points: pts, fill: "none", stroke: s.color, "stroke-width": 1.5,
      "stroke-dasharray": s.dashed ? "4 3" : "none", "data-series": s.name }));
  }
  if (cursor !== undefined && xs.length) {
    svg.append(el("line", { x1: sx(cursor), x2: sx(cursor), y1: pad.t, y2: height - pad.b,
      stroke: "#b3261e", "stroke-width": 1 }));
  }
  return svg;
}
