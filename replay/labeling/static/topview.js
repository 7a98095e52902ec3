// The 2-D top view: world x to the right, y up (m). The box is a rectangle at its pose, the
// human's force a blue arrow from the human's handle, the robot's a red arrow from the robot's
// handle, the robot's goal a dashed red rectangle the size of the box.

const BOX_LENGTH_N = 20;  // an arrow as long as the box stands for this force (N)
const HUMAN = "#1f4fd6", ROBOT = "#d62728";

function fit(bounds, w, h) {
  const b = bounds || { xmin: -1, xmax: 1, ymin: -1, ymax: 1 };
  const sx = (b.xmax - b.xmin) || 1, sy = (b.ymax - b.ymin) || 1;
  const k = Math.min((w - 20) / sx, (h - 20) / sy);
  const cx = (b.xmin + b.xmax) / 2, cy = (b.ymin + b.ymax) / 2;
  return { k, X: (x) => w / 2 + (x - cx) * k, Y: (y) => h / 2 - (y - cy) * k };
}

function rect(ctx, m, x, y, yaw, len, wid) {
  const c = Math.cos(yaw), s = Math.sin(yaw);
  ctx.beginPath();
  [[-1, -1], [1, -1], [1, 1], [-1, 1]].forEach(([a, b], i) => {
    const px = x + (a * len / 2) * c - (b * wid / 2) * s;
    const py = y + (a * len / 2) * s + (b * wid / 2) * c;
    i ? ctx.lineTo(m.X(px), m.Y(py)) : ctx.moveTo(m.X(px), m.Y(py));
  });
  ctx.closePath();
}

function arrow(ctx, x0, y0, dx, dy, colour) {
  const len = Math.hypot(dx, dy);
  ctx.strokeStyle = ctx.fillStyle = colour;
  ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x0 + dx, y0 + dy); ctx.stroke();
  if (len < 4) return;
  const ux = dx / len, uy = dy / len, head = Math.min(10, len / 2);
  ctx.beginPath();
  ctx.moveTo(x0 + dx, y0 + dy);
  ctx.lineTo(x0 + dx - head * ux - head * 0.5 * uy, y0 + dy - head * uy + head * 0.5 * ux);
  ctx.lineTo(x0 + dx - head * ux + head * 0.5 * uy, y0 + dy - head * uy - head * 0.5 * ux);
  ctx.closePath(); ctx.fill();
}

export function drawTopView(canvas, top, frame) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  ctx.clearRect(0, 0, w, h);
  ctx.font = "12px system-ui, sans-serif";
  if (!top) return;
  const m = fit(top.bounds, w, h);
  const [len, wid] = top.box_m;
  ctx.fillStyle = "#666";
  const pxPerN = Math.max(0.5, (len * m.k) / BOX_LENGTH_N);
  ctx.fillText(`top view (x right, y up); an arrow the box's length is ${BOX_LENGTH_N} N`, 8, 16);
  ctx.fillStyle = HUMAN; ctx.fillText("human force", 8, 32);
  ctx.fillStyle = ROBOT; ctx.fillText("robot force, goal (dashed)", 90, 32);
  if (top.workspace) {
    const [x0, x1, y0, y1] = top.workspace;
    ctx.strokeStyle = "#ccc"; ctx.lineWidth = 1;
    ctx.strokeRect(m.X(x0), m.Y(y1), m.X(x1) - m.X(x0), m.Y(y0) - m.Y(y1));
  }
  ctx.fillStyle = "#999"; ctx.strokeStyle = "#bbb";
  for (const [name, [x, y]] of Object.entries(top.places || {})) {
    ctx.beginPath(); ctx.arc(m.X(x), m.Y(y), 4, 0, 2 * Math.PI); ctx.stroke();
    ctx.fillText(name, m.X(x) + 6, m.Y(y) - 4);
  }
  if (!frame) return;
  if (frame.goal) {
    ctx.setLineDash([6, 4]); ctx.strokeStyle = ROBOT; ctx.lineWidth = 2;
    rect(ctx, m, frame.goal.x, frame.goal.y, frame.goal.yaw || 0, len, wid); ctx.stroke();
    ctx.setLineDash([]);
  }
  const box = frame.box;
  if (!box || box.x === null || box.y === null) {
    ctx.fillStyle = "#999"; ctx.fillText("no object/pose at this time", 8, 48);
    return;
  }
  const yaw = box.yaw || 0;
  ctx.fillStyle = "rgba(140,110,60,0.25)"; ctx.strokeStyle = "#6b5a2e"; ctx.lineWidth = 2;
  rect(ctx, m, box.x, box.y, yaw, len, wid); ctx.fill(); ctx.stroke();
  for (const [who, colour] of [["human", HUMAN], ["robot", ROBOT]]) {
    const f = frame[who];
    if (!f || f.fx === null || f.fy === null) continue;
    const [hx, hy] = top.handles_m[who];
    const c = Math.cos(yaw), s = Math.sin(yaw);
    const px = m.X(box.x + hx * c - hy * s), py = m.Y(box.y + hx * s + hy * c);
    arrow(ctx, px, py, f.fx * pxPerN, -f.fy * pxPerN, colour);
  }
}
