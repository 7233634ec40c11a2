// The platform in 3D: its parts for one frame, the camera (orbit, zoom) and the painter's
// algorithm on the 2D canvas, and the legend under it.
import { $, AXIS_COLORS, COLOR, FROM, NOT_IN_FILE, esc, flagColor, num, page } from './common.js';

// ---------------------------------------------------------------- math
// R = Rz(yaw)·Ry(pitch)·Rx(roll), row-major.
function rotation(roll, pitch, yaw) {
  const sr = Math.sin(roll), cr = Math.cos(roll);
  const sp = Math.sin(pitch), cp = Math.cos(pitch);
  const sy = Math.sin(yaw), cy = Math.cos(yaw);
  return [
    cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
    sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
    -sp, cp * sr, cp * cr,
  ];
}
const mul = (R, v) => [
  R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
  R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
  R[6] * v[0] + R[7] * v[1] + R[8] * v[2],
];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.hypot(a[0], a[1], a[2]);
const unit = (a) => { const n = norm(a) || 1; return scale(a, 1 / n); };

// World positions of every part for one frame.
function geometry(frame) {
  const scene = page.scene;
  const pose = frame.pose.map((v) => num(v, 0));
  const R = rotation(pose[3], pose[4], pose[5]);
  const t = [pose[0], pose[1], scene.home_height + pose[2]];
  const legs = scene.legs.map((leg, i) => {
    const anchor = add(t, mul(R, leg.anchor));
    const q = frame.theta[i];
    if (scene.kind === 'rotary') {
      // No position (a pose the inverse kinematics does not reach): no crank drawn.
      if (typeof q !== 'number' || !isFinite(q)) return { base: leg.base, tip: null, anchor, flags: frame.flags[i] | 0 };
      const d = leg.direction;
      const c = Math.cos(q), s = Math.sin(q);
      const tip = add(leg.base, scale([c * d[0], c * d[1], c * d[2] + 0], scene.crank_length));
      tip[2] += s * scene.crank_length;
      return { base: leg.base, tip, anchor, flags: frame.flags[i] | 0 };
    }
    return { base: leg.base, tip: leg.base, anchor, flags: frame.flags[i] | 0 };
  });
  return { R, t, legs, sensor: add(t, mul(R, scene.sensor)) };
}

// ---------------------------------------------------------------- camera
const canvas = $('scene');
const ctx = canvas.getContext('2d');
const camera = { az: 0, el: 0, dist: 1, target: [0, 0, 0] };
const FOV = 38 * Math.PI / 180; // vertical field of view
// Looking at the middle of the platform from the front left, far enough for all of it.
export function resetView() {
  const scene = page.scene;
  const h = scene ? scene.home_height : 0;
  camera.az = -0.9;
  camera.el = 0.38;
  camera.target = [0, 0, h * 0.5];
  let r = 0.2;
  if (scene) {
    for (const l of scene.legs) {
      r = Math.max(r, norm(sub(l.base, camera.target)), norm(sub(add(l.anchor, [0, 0, h]), camera.target)));
    }
  }
  const aspect = canvas.clientWidth > 0 ? canvas.clientWidth / Math.max(1, canvas.clientHeight) : 1.5;
  const half = Math.min(FOV / 2, Math.atan(Math.tan(FOV / 2) * aspect));
  camera.dist = 1.3 * r / Math.sin(half);
}
let view = null; // eye, basis and focal length for this draw
function setupView(w, h) {
  const ce = Math.cos(camera.el);
  const eye = add(camera.target, scale([ce * Math.cos(camera.az), ce * Math.sin(camera.az), Math.sin(camera.el)], camera.dist));
  const f = unit(sub(camera.target, eye));
  const r = unit(cross(f, [0, 0, 1]));
  const u = cross(r, f);
  const focal = 0.5 * h / Math.tan(FOV / 2);
  view = { eye, f, r, u, focal, cx: w / 2, cy: h / 2 };
}
// Screen x, y and depth of a world point.
function project(p) {
  const d = sub(p, view.eye);
  const z = Math.max(dot(d, view.f), 1e-3);
  return [view.cx + view.focal * dot(d, view.r) / z, view.cy - view.focal * dot(d, view.u) / z, z];
}

let drag = null;
canvas.addEventListener('pointerdown', (e) => {
  drag = { x: e.clientX, y: e.clientY };
  canvas.setPointerCapture(e.pointerId);
  canvas.classList.add('dragging');
});
canvas.addEventListener('pointermove', (e) => {
  if (!drag) return;
  camera.az -= (e.clientX - drag.x) * 0.008;
  camera.el = Math.min(1.5, Math.max(-0.15, camera.el + (e.clientY - drag.y) * 0.008));
  drag = { x: e.clientX, y: e.clientY };
});
const endDrag = () => { drag = null; canvas.classList.remove('dragging'); };
canvas.addEventListener('pointerup', endDrag);
canvas.addEventListener('pointercancel', endDrag);
canvas.addEventListener('wheel', (e) => {
  e.preventDefault();
  camera.dist = Math.min(20 * page.extent, Math.max(0.6 * page.extent, camera.dist * Math.exp(e.deltaY * 0.001)));
}, { passive: false });
canvas.addEventListener('dblclick', resetView);
$('reset').addEventListener('click', resetView);

// ---------------------------------------------------------------- the 3D view
// Painter's algorithm: every primitive gets the depth of its middle and is drawn far to near.
let sceneKey = '';
export function drawScene(frame) {
  const { scene, extent } = page;
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
  const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  // Nothing moved, nothing to draw.
  const key = frame ? `${frame.t}|${frame.flags}|${camera.az}|${camera.el}|${camera.dist}|${w}|${h}` : `none|${w}|${h}`;
  if (key === sceneKey) return;
  sceneKey = key;
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = '#101418';
  ctx.fillRect(0, 0, w, h);
  if (!scene || !frame) return;
  setupView(w, h);
  const px = dpr;
  const g = geometry(frame);
  const prims = [];
  const line = (a, b, width, color, z) => prims.push({ k: 'line', a, b, width: width * px, color, z });
  const poly = (pts, fill, stroke, bias) => prims.push({ k: 'poly', pts, fill, stroke, bias: bias || 0 });
  const dot3 = (p, r, color) => prims.push({ k: 'dot', p, r: r * px, color });

  // Ground grid (always behind: drawn first).
  const gs = extent * 1.6, step = gs / 6;
  ctx.strokeStyle = COLOR.grid;
  ctx.lineWidth = px;
  ctx.beginPath();
  for (let i = -6; i <= 6; i++) {
    for (const [a, b] of [[[i * step, -gs, 0], [i * step, gs, 0]], [[-gs, i * step, 0], [gs, i * step, 0]]]) {
      const pa = project(a), pb = project(b);
      ctx.moveTo(pa[0], pa[1]);
      ctx.lineTo(pb[0], pb[1]);
    }
  }
  ctx.stroke();

  // Base: the polygon through the base joints, sorted by angle.
  const byAngle = (pts, c) => pts.slice().sort((p, q) => Math.atan2(p[1] - c[1], p[0] - c[0]) - Math.atan2(q[1] - c[1], q[0] - c[0]));
  const base = byAngle(scene.legs.map((l) => [l.base[0], l.base[1], 0]), [0, 0]);
  poly(base, COLOR.base, COLOR.baseEdge, 1e3); // the base is under everything

  // Plate: the polygon through the anchors (ordered in the plate frame).
  const order = scene.legs.map((l, i) => i).sort((i, j) =>
    Math.atan2(scene.legs[i].anchor[1], scene.legs[i].anchor[0]) - Math.atan2(scene.legs[j].anchor[1], scene.legs[j].anchor[0]));
  const plate = order.map((i) => g.legs[i].anchor);
  if (plate.length >= 3) {
    poly(plate, COLOR.plate, COLOR.plateEdge, 0);
  } else {
    // Two anchors (a 2-DoF seat mover): a plate spanning them and the pivot.
    const a = sub(plate[0], g.t), b = sub(plate[1], g.t);
    poly([add(g.t, a), add(g.t, b), add(g.t, scale(a, -1)), add(g.t, scale(b, -1))], COLOR.plate, COLOR.plateEdge, 0);
  }

  // Legs.
  const strokeLen = scene.end_stops[0] * 0.62;
  g.legs.forEach((leg) => {
    const hot = flagColor(leg.flags);
    if (scene.kind === 'rotary') {
      dot3(leg.base, 5, hot || COLOR.leg);
      if (leg.tip) {
        line(leg.base, leg.tip, 7, hot || COLOR.leg);
        line(leg.tip, leg.anchor, 3, COLOR.rod);
        dot3(leg.tip, 3.5, COLOR.rod);
      }
    } else {
      const axis = unit(sub(leg.anchor, leg.base));
      const end = add(leg.base, scale(axis, strokeLen));
      line(leg.base, end, 9, hot || COLOR.leg);
      line(end, leg.anchor, 4, COLOR.rod);
      dot3(leg.base, 4.5, hot || COLOR.leg);
    }
    dot3(leg.anchor, 3.5, COLOR.plateEdge);
  });

  // Guide.
  if (scene.guide === 'heave-pitch-roll') {
    line([0, 0, 0], [0, 0, scene.home_height * 0.55], 10, COLOR.guide);
    line([0, 0, scene.home_height * 0.55], g.t, 5, COLOR.guide);
    dot3(g.t, 5, COLOR.guide);
  } else if (scene.guide === 'pitch-roll') {
    line([0, 0, 0], [0, 0, scene.home_height], 9, COLOR.guide);
    dot3([0, 0, scene.home_height], 5, COLOR.guide);
  }

  // Plate axes and the sensing point.
  const al = extent * 0.45;
  for (let k = 0; k < 3; k++) {
    const e = [0, 0, 0]; e[k] = al;
    line(g.t, add(g.t, mul(g.R, e)), 2.5, AXIS_COLORS[k], -1);
  }
  dot3(g.sensor, 3, COLOR.sensor);

  // Depth of each primitive.
  for (const p of prims) {
    if (p.k === 'line') {
      p.sa = project(p.a); p.sb = project(p.b);
      p.depth = (p.sa[2] + p.sb[2]) / 2 + (p.z || 0) * 1e-3;
    } else if (p.k === 'dot') {
      p.s = project(p.p);
      p.depth = p.s[2] - 1e-4;
    } else {
      p.s = p.pts.map(project);
      p.depth = p.s.reduce((m, q) => m + q[2], 0) / p.s.length + p.bias;
    }
  }
  prims.sort((a, b) => b.depth - a.depth);
  ctx.lineCap = 'round';
  for (const p of prims) {
    if (p.k === 'line') {
      ctx.strokeStyle = p.color;
      ctx.lineWidth = p.width;
      ctx.beginPath();
      ctx.moveTo(p.sa[0], p.sa[1]);
      ctx.lineTo(p.sb[0], p.sb[1]);
      ctx.stroke();
    } else if (p.k === 'dot') {
      ctx.fillStyle = p.color;
      ctx.beginPath();
      ctx.arc(p.s[0], p.s[1], p.r, 0, 2 * Math.PI);
      ctx.fill();
    } else {
      ctx.fillStyle = p.fill;
      ctx.strokeStyle = p.stroke;
      ctx.lineWidth = 1.5 * px;
      ctx.beginPath();
      p.s.forEach((q, i) => (i ? ctx.lineTo(q[0], q[1]) : ctx.moveTo(q[0], q[1])));
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
    }
  }
  // Axis labels.
  ctx.font = `${11 * px}px system-ui, sans-serif`;
  for (let k = 0; k < 3; k++) {
    const e = [0, 0, 0]; e[k] = al * 1.12;
    const s = project(add(g.t, mul(g.R, e)));
    ctx.fillStyle = AXIS_COLORS[k];
    ctx.fillText('xyz'[k], s[0] - 3 * px, s[1] + 4 * px);
  }
}

// What the 3D view draws from, when not from the file's own positions and pose.
function drawnFrom() {
  const { scene, channels } = page;
  const parts = [];
  if (channels.pose !== 'file') parts.push(`plate by forward kinematics of ${FROM[channels.pose]}`);
  else if (channels.theta !== 'file') parts.push('plate at the recorded pose');
  if (channels.theta === 'pose') {
    if (scene && scene.kind === 'rotary') parts.push('cranks by inverse kinematics of the pose');
  } else if (channels.theta !== 'file') {
    parts.push(`${scene && scene.kind === 'rotary' ? 'cranks' : 'actuators'} at ${FROM[channels.theta]}`);
  }
  return parts.length ? 'drawn from the file: ' + parts.join('; ') : '';
}
export function legend() {
  const channels = page.channels;
  // Classes, not inline styles: the page's Content-Security-Policy allows no inline style.
  const items = [['torque-saturated', 'torque'], ['speed-limited', 'speed'], ['at an end stop', 'stop']];
  const flags = channels.flags === 'file'
    ? 'actuators:' + items.map(([t, c]) => `<span class="swatch ${c}"></span>${t}`).join('')
    : `actuator flags (saturated, speed-limited, at a stop): ${NOT_IN_FILE}`;
  const from = drawnFrom();
  $('legend').innerHTML = flags + (from ? `<br>${esc(from)}` : '');
}
