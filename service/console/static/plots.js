// Live plots of the state stream with uPlot: measured against commanded per axis, the drives' tracking error, the
// loop's rate and response latency, over the last 10-60 s. States are kept in a ring at the stream's rate (at most
// 50 Hz, so 3000 for 60 s); the plots redraw on animation frames, at most `REDRAW_HZ` times a second.

import uPlot from "./vendor/uPlot.esm.js";

const KEEP_S = 60;
const MAX_POINTS = 50 * KEEP_S;
const REDRAW_HZ = 10;
const AXES = ["x", "y", "z", "roll", "pitch", "yaw"];
const DRIVE_COLORS = ["#d1242f", "#bc4c00", "#9a6700", "#1a7f37", "#0969da", "#8250df"];

function css(name) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

// Columns: time, then one per series; null where there is no value (commanded while the drives are off).
class Ring {
  constructor(columns) {
    this.columns = Array.from({ length: columns }, () => []);
  }
  push(row) {
    row.forEach((v, i) => this.columns[i].push(v));
    if (this.columns[0].length > MAX_POINTS) for (const c of this.columns) c.splice(0, c.length - MAX_POINTS);
  }
  since(t0) {
    const times = this.columns[0];
    let lo = 0, hi = times.length;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (times[mid] < t0) lo = mid + 1; else hi = mid; }
    return this.columns.map((c) => c.slice(lo));
  }
}

function axesOpts(unit) {
  const stroke = css("--muted"), grid = css("--line");
  return [
    { stroke, grid: { stroke: grid }, ticks: { stroke: grid } },
    { stroke, grid: { stroke: grid }, ticks: { stroke: grid }, label: unit, size: 50 },
  ];
}

export class Plots {
  constructor(container) {
    this.container = container;
    this.window = 30;
    this.lastDraw = 0;
    this.dirty = false;
    const unit = (axis) => (AXES.indexOf(axis) < 3 ? "mm" : "°");
    this.specs = [
      ...AXES.map((axis) => ({ title: `${axis} (${unit(axis)}): measured solid, commanded dashed`, unit: unit(axis), series: [
        { label: axis, stroke: css("--measured") || "#1f6feb", width: 1.5 },
        { label: `${axis} commanded`, stroke: css("--commanded") || "#bf8700", width: 1.5, dash: [6, 4] },
      ] })),
      { title: "Drive error |commanded − measured| (°) and tracking error", unit: "°", series: [
        ...DRIVE_COLORS.map((c, i) => ({ label: `drive ${i}`, stroke: c, width: 1 })),
        { label: "tracking", stroke: css("--fg") || "#888", width: 2 },
      ] },
      { title: "Loop rate (Hz) and response latency p50 / p99 (µs)", unit: "Hz / µs", series: [
        { label: "rate Hz", stroke: "#0969da", width: 1.5 },
        { label: "latency p50 µs", stroke: "#1a7f37", width: 1 },
        { label: "latency p99 µs", stroke: "#cf222e", width: 1 },
      ] },
    ];
    this.rings = this.specs.map((s) => new Ring(s.series.length + 1));
    this.plots = this.specs.map((spec) => {
      const figure = document.createElement("figure");
      const caption = document.createElement("figcaption");
      caption.textContent = spec.title;
      figure.append(caption);
      container.append(figure);
      const opts = {
        width: 320, height: 170,
        scales: { x: { time: true } },
        series: [{}, ...spec.series.map((s) => ({ ...s, points: { show: false }, spanGaps: false }))],
        axes: axesOpts(spec.unit),
        legend: { live: false },
        cursor: { drag: { x: false, y: false } },
      };
      return { figure, plot: new uPlot(opts, spec.series.map(() => []).concat([[]]), figure) };
    });
    new ResizeObserver(() => this.resize()).observe(container);
    this.resize();
  }

  resize() {
    for (const { figure, plot } of this.plots) {
      const width = Math.max(figure.clientWidth, 160);
      plot.setSize({ width, height: Math.round(Math.min(200, Math.max(120, width * 0.4))) });
    }
    this.dirty = true;
  }

  setWindow(seconds) {
    this.window = seconds;
    this.dirty = true;
  }

  push(state) {
    const t = state.stamp;
    const m = state.measured, c = state.commanded;
    const pm = m ? AXES.map((a) => m.pose[a]) : AXES.map(() => null);
    const pc = c ? AXES.map((a) => c.pose[a]) : AXES.map(() => null);
    AXES.forEach((_, i) => this.rings[i].push([t, pm[i], pc[i]]));
    const errors = m && c ? m.drive_angles.map((a, i) => Math.abs(c.drive_angles[i] - a)) : [null, null, null, null, null, null];
    this.rings[6].push([t, ...errors, state.tracking_error ?? null]);
    const loop = state.loop;
    this.rings[7].push([t, loop.rate_hz, loop.latency_p50_us, loop.latency_p99_us]);
    this.dirty = true;
  }

  // Called once per animation frame.
  draw(now) {
    if (!this.dirty || now - this.lastDraw < 1000 / REDRAW_HZ) return;
    this.lastDraw = now;
    this.dirty = false;
    const newest = this.rings[0].columns[0].at(-1);
    if (newest === undefined) return;
    this.plots.forEach(({ plot }, i) => plot.setData(this.rings[i].since(newest - this.window)));
  }
}
