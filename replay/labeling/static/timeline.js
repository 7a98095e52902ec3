// The time-series canvas: a lane of this annotator's segments, a thin lane of the segments
// stored in the log, one plot per panel (min/max envelopes or full samples, as the server
// sent them), and the time axis; all share the view [t0, t1] (s from the log's start).

export const LEFT = 84, RIGHT = 10, LANE = 26, GT = 12, PANEL = 110, AXIS = 22;
const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];

export class Timeline {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.width = 800;
    this.nPanels = 0;
  }

  // Size the canvas for `nPanels` plots; returns the plot width in CSS px (for envelope n).
  layout(nPanels) {
    this.nPanels = nPanels;
    const dpr = window.devicePixelRatio || 1;
    this.width = Math.max(300, this.canvas.clientWidth || 800);
    this.height = LANE + GT + nPanels * PANEL + AXIS;
    this.canvas.style.height = `${this.height}px`;
    this.canvas.width = Math.round(this.width * dpr);
    this.canvas.height = Math.round(this.height * dpr);
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    return this.plotWidth();
  }

  plotWidth() { return this.width - LEFT - RIGHT; }
  x(t, v) { return LEFT + ((t - v.t0) / (v.t1 - v.t0)) * this.plotWidth(); }
  t(x, v) { return v.t0 + ((x - LEFT) / this.plotWidth()) * (v.t1 - v.t0); }

  // What lies at height y: "labels", "log", a panel index, or "axis".
  region(y) {
    if (y < LANE) return "labels";
    if (y < LANE + GT) return "log";
    const i = Math.floor((y - LANE - GT) / PANEL);
    return i < this.nPanels ? i : "axis";
  }

  draw(S) {
    const ctx = this.ctx, v = S.view, W = this.width;
    ctx.clearRect(0, 0, W, this.height);
    ctx.font = "11px system-ui, sans-serif";
    const colour = (label) => S.colours[label] || "#888";
    const X = (t) => this.x(t, v);
    const plotsTop = LANE + GT, plotsBottom = plotsTop + this.nPanels * PANEL;
    ctx.save();
    ctx.beginPath(); ctx.rect(LEFT, 0, this.plotWidth(), this.height); ctx.clip();
    // segments: a bar in the lane, a faint band over the plots
    S.labels.segments.forEach((s, i) => {
      const x0 = X(s.start / 1e9), x1 = X(s.end / 1e9);
      ctx.fillStyle = colour(s.label);
      ctx.globalAlpha = s.suggested ? 0.45 : 0.9; ctx.fillRect(x0, 3, x1 - x0, LANE - 6);
      ctx.globalAlpha = 0.12; ctx.fillRect(x0, plotsTop, x1 - x0, plotsBottom - plotsTop);
      ctx.globalAlpha = 1;
      if (x1 - x0 > 24) { ctx.fillStyle = "#fff"; ctx.fillText(s.label, x0 + 4, LANE - 9); }
      if (i === S.selected) { ctx.strokeStyle = "#000"; ctx.lineWidth = 2; ctx.strokeRect(x0, 2, x1 - x0, LANE - 4); }
    });
    for (const s of S.logSegments) {
      const x0 = X(s.start_rel_ns / 1e9), x1 = X(s.end_rel_ns / 1e9);
      ctx.fillStyle = colour(s.label); ctx.globalAlpha = 0.6;
      ctx.fillRect(x0, LANE + 2, x1 - x0, GT - 4); ctx.globalAlpha = 1;
    }
    if (S.pending) {
      const p = S.pending, end = p.end ?? S.cursorNs();
      const x0 = X(Math.min(p.start, end) / 1e9), x1 = X(Math.max(p.start, end) / 1e9);
      ctx.setLineDash([4, 3]); ctx.strokeStyle = p.label ? colour(p.label) : "#444"; ctx.lineWidth = 2;
      ctx.strokeRect(x0, 3, Math.max(1, x1 - x0), LANE - 6); ctx.setLineDash([]);
    }
    ctx.restore();
    S.panels.forEach((p, i) => this.drawPanel(p, plotsTop + i * PANEL, v));
    this.drawAxis(plotsBottom, v);
    ctx.fillStyle = "#555";
    ctx.fillText(S.annotator || "labels", 4, LANE - 9);
    ctx.fillText("in the log", 4, LANE + GT - 2);
    const cx = X(S.cursor);
    if (cx >= LEFT && cx <= W - RIGHT) {
      ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(cx + 0.5, 0); ctx.lineTo(cx + 0.5, plotsBottom); ctx.stroke();
    }
  }

  drawPanel(p, top, v) {
    const ctx = this.ctx, d = p.data, h = PANEL - 8, W = this.plotWidth();
    ctx.strokeStyle = "#ddd"; ctx.lineWidth = 1; ctx.strokeRect(LEFT + 0.5, top + 4.5, W, h);
    ctx.fillStyle = "#333";
    ctx.fillText(p.stream, 4, top + 16);
    p.columns.forEach((c, j) => {
      ctx.fillStyle = COLOURS[j % COLOURS.length];
      ctx.fillText(`${c}${p.units[j] ? ` (${p.units[j]})` : ""}`, 4 + (j % 2) * 40, top + 30 + Math.floor(j / 2) * 13);
    });
    if (!d) return;
    let lo = Infinity, hi = -Infinity;
    const inView = (t) => t >= v.t0 - (d.bucket_s || 0) && t <= v.t1;
    for (let c = 0; c < d.columns.length; c++) {
      const a = d.min[c], b = d.max ? d.max[c] : a;
      for (let i = 0; i < d.t.length; i++) {
        if (!inView(d.t[i]) || a[i] === null) continue;
        if (a[i] < lo) lo = a[i];
        if (b[i] > hi) hi = b[i];
      }
    }
    if (!(hi >= lo)) { lo = -1; hi = 1; }
    const pad = (hi - lo) * 0.08 || 1;
    lo -= pad; hi += pad;
    const Y = (y) => top + 4 + h - ((y - lo) / (hi - lo)) * h;
    ctx.fillStyle = "#777";
    ctx.fillText(hi.toPrecision(3), LEFT + 4, top + 16);
    ctx.fillText(lo.toPrecision(3), LEFT + 4, top + h);
    ctx.fillText(d.mode === "full" ? "samples" : "min/max", 4, top + h);
    ctx.save();
    ctx.beginPath(); ctx.rect(LEFT, top + 4, W, h); ctx.clip();
    if (lo < 0 && hi > 0) {
      ctx.strokeStyle = "#eee"; ctx.beginPath(); ctx.moveTo(LEFT, Y(0)); ctx.lineTo(LEFT + W, Y(0)); ctx.stroke();
    }
    const half = d.mode === "full" ? 0 : d.bucket_s / 2;
    for (let c = 0; c < d.columns.length; c++) {
      const a = d.min[c], b = d.max ? d.max[c] : null;
      ctx.strokeStyle = COLOURS[c % COLOURS.length]; ctx.lineWidth = 1;
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < d.t.length; i++) {
        if (a[i] === null) { pen = false; continue; }
        const x = this.x(d.t[i] + half, v);
        const y0 = Y(b ? b[i] : a[i]);
        pen ? ctx.lineTo(x, y0) : ctx.moveTo(x, y0);
        if (b) ctx.lineTo(x, Y(a[i]));
        pen = true;
      }
      ctx.stroke();
    }
    ctx.restore();
  }

  drawAxis(top, v) {
    const ctx = this.ctx, span = v.t1 - v.t0;
    const raw = span / Math.max(2, this.plotWidth() / 90);
    const mag = 10 ** Math.floor(Math.log10(raw));
    const step = [1, 2, 5, 10].map((k) => k * mag).find((s) => s >= raw);
    const digits = Math.max(0, -Math.floor(Math.log10(step)));
    ctx.fillStyle = "#444"; ctx.strokeStyle = "#999";
    for (let t = Math.ceil(v.t0 / step) * step; t <= v.t1; t += step) {
      const x = this.x(t, v);
      ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + 5); ctx.stroke();
      ctx.fillText(`${t.toFixed(digits)} s`, Math.min(x - 12, this.width - 44), top + 16);
    }
  }
}
