// The two plots, drawn with uPlot (web/vendor/uplot): the approach of the gripper to the
// reference point per axis against repetition (as the paper's Fig. 10), and loop timing.

const AXIS = { stroke: "#8396a8", grid: { stroke: "#1e2936", width: 1 }, ticks: { stroke: "#253242", width: 1 } };
const COLORS = { x: "#ff6b6b", y: "#5fd37a", z: "#5aa9ff" };

function sizeOf(el) {
  const r = el.getBoundingClientRect();
  return { width: Math.max(200, Math.floor(r.width)), height: Math.max(140, Math.floor(r.height) - 30) };
}

/** Legend values: under the cursor, else the latest repetition's. */
function latest(u, v, si, idx, show) {
  if (idx === null || idx === undefined) {
    const d = u.data[si];
    v = d && d.length ? d[d.length - 1] : null;
  }
  return v === null || v === undefined ? "—" : show(v);
}

function fmt(v, digits = 1) {
  return v === null || v === undefined || Number.isNaN(v) ? "—" : v.toFixed(digits);
}

/** A band around zero: ±tolerance, where the loop counts the reference point reached. */
function tolerancePlugin(getTol) {
  return {
    hooks: {
      drawClear: (u) => {
        const tol = getTol();
        const y0 = u.valToPos(tol, "y", true);
        const y1 = u.valToPos(-tol, "y", true);
        const { left, width, top, height } = u.bbox;
        const ctx = u.ctx;
        ctx.save();
        ctx.beginPath();
        ctx.rect(left, top, width, height);
        ctx.clip();
        ctx.fillStyle = "rgba(53, 194, 139, 0.12)";
        ctx.fillRect(left, Math.min(y0, y1), width, Math.abs(y1 - y0));
        ctx.strokeStyle = "rgba(53, 194, 139, 0.55)";
        ctx.setLineDash([4, 4]);
        ctx.lineWidth = 1;
        for (const y of [y0, y1]) {
          ctx.beginPath();
          ctx.moveTo(left, y);
          ctx.lineTo(left + width, y);
          ctx.stroke();
        }
        ctx.restore();
      },
    },
  };
}

function axisSeries(name) {
  return {
    label: name,
    stroke: COLORS[name],
    width: 2,
    points: { show: true, size: 6, fill: COLORS[name] },
    value: (u, v, si, idx) => latest(u, v, si, idx, (x) => `${x >= 0 ? "+" : ""}${fmt(x, 2)}`),
  };
}

export class Plots {
  constructor(approachEl, timingEl) {
    this.tolerance = 1.0;
    this.approachEl = approachEl;
    this.timingEl = timingEl;
    this.approach = new uPlot(
      {
        ...sizeOf(approachEl),
        scales: {
          x: { time: false, range: (u, min, max) => [1, Math.max(max ?? 1, 5)] },
          y: {
            range: (u, min, max) => {
              const tol = this.tolerance * 2;
              const lo = Math.min(min ?? -tol, -tol);
              const hi = Math.max(max ?? tol, tol);
              const pad = (hi - lo) * 0.08;
              return [lo - pad, hi + pad];
            },
          },
        },
        axes: [
          { ...AXIS, label: "repetition", labelSize: 18, size: 32, space: 24, incrs: [1, 2, 5, 10], values: (u, vals) => vals.map((v) => (Number.isInteger(v) ? v : "")) },
          { ...AXIS, label: "Δ to the reference point (mm)", labelSize: 18, size: 48 },
        ],
        legend: { live: true },
        cursor: { drag: { x: false, y: false } },
        series: [{ label: "rep", value: (u, v, si, idx) => latest(u, v, si, idx, (x) => `#${x}`) }, axisSeries("x"), axisSeries("y"), axisSeries("z")],
        plugins: [tolerancePlugin(() => this.tolerance)],
      },
      [[], [], [], []],
      approachEl,
    );
    const bars = uPlot.paths.bars({ size: [0.6, 40] });
    this.timing = new uPlot(
      {
        ...sizeOf(timingEl),
        scales: {
          x: { time: false, range: (u, min, max) => [0.5, Math.max(max ?? 1, 5) + 0.5] },
          y: { range: (u, min, max) => [0, Math.max(max ?? 0, 10) * 1.15] },
          c: { range: (u, min, max) => [0, Math.max(max ?? 0, 1) * 1.6] },
        },
        axes: [
          { ...AXIS, label: "repetition", labelSize: 18, size: 32, space: 24, incrs: [1, 2, 5, 10], values: (u, vals) => vals.map((v) => (Number.isInteger(v) ? v : "")) },
          { ...AXIS, label: "look to look (ms)", labelSize: 18, size: 52 },
          { ...AXIS, scale: "c", side: 1, grid: { show: false }, label: "estimate (ms)", labelSize: 18, size: 46, stroke: "#c9973a" },
        ],
        cursor: { drag: { x: false, y: false } },
        series: [
          { label: "rep", value: (u, v, si, idx) => latest(u, v, si, idx, (x) => `#${x}`) },
          {
            label: "period",
            stroke: "#3fa7ff",
            fill: "rgba(63, 167, 255, 0.35)",
            paths: bars,
            points: { show: false },
            value: (u, v, si, idx) => latest(u, v, si, idx, (x) => `${fmt(x, 0)} ms`),
          },
          {
            label: "estimate",
            scale: "c",
            stroke: "#f2b134",
            width: 2,
            points: { show: true, size: 5, fill: "#f2b134" },
            value: (u, v, si, idx) => latest(u, v, si, idx, (x) => `${fmt(x, 2)} ms`),
          },
        ],
      },
      [[], [], []],
      timingEl,
    );
    const observer = new ResizeObserver(() => this.resize());
    observer.observe(approachEl);
    observer.observe(timingEl);
  }

  resize() {
    for (const [plot, el] of [[this.approach, this.approachEl], [this.timing, this.timingEl]]) {
      if (el.offsetParent === null) continue; // in a hidden tab: sized when shown
      const size = sizeOf(el);
      if (size.width !== plot.width || size.height !== plot.height) plot.setSize(size);
    }
  }

  /** Draw a grasp's repetitions: one point per repetition in both plots. */
  show(grasp) {
    const reps = grasp ? grasp.reps.filter(Boolean) : [];
    const xs = reps.map((r) => r.repetition);
    const err = [0, 1, 2].map((k) => reps.map((r) => (r.error_mm ? r.error_mm[k] : null)));
    this.approach.setData([xs, ...err]);
    // Time per repetition: from the look before (the first: from the start, which holds
    // the vergence settling and the search for the gripper, so it is left out of the bars).
    const period = reps.map((r, i) => {
      if (i === 0) return null;
      return (r.time - reps[i - 1].time) * 1000;
    });
    const compute = reps.map((r) => (typeof r.compute_ms === "number" ? r.compute_ms : null));
    this.timing.setData([xs, period, compute]);
    const valid = period.filter((v) => v !== null);
    const mean = valid.length ? valid.reduce((a, b) => a + b, 0) / valid.length : null;
    return { points: xs.length, meanPeriodMs: mean };
  }
}
