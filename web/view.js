// The vmp page: the platform in 3D, strip charts and the controller's state, live from a
// running daemon (GET /api/stream, server-sent events) or replayed from a recording
// (GET /api/recording, `vmp view`). Plain JavaScript on the 2D canvas; nothing is fetched
// from anywhere but this server.
'use strict';
(function () {
  const $ = (id) => document.getElementById(id);

  // Flag bits of an actuator (the same as the daemon's).
  const TORQUE_SATURATED = 1, SPEED_LIMITED = 2, AT_END_STOP = 4;
  const COLOR = {
    leg: '#7d8b99', rod: '#aab4bf', torque: '#e53935', speed: '#fb8c00', stop: '#b04ad6',
    plate: '#3d7fd9', plateEdge: '#8fb8f0', base: '#39434d', baseEdge: '#56626e',
    grid: '#232a31', x: '#e5534b', y: '#57ab5a', z: '#539bf5', guide: '#c9a227', sensor: '#f0f0f0',
  };
  const SERIES = ['#4fc3f7', '#ffb74d', '#81c784', '#f06292', '#ba68c8', '#e0e0e0'];
  const AXIS_COLORS = [COLOR.x, COLOR.y, COLOR.z];
  // Where each channel comes from (GET /api/recording's `channels`; a live frame has them
  // all): 'file', 'absent', or what it was derived from ('theta', 'measured', 'pose',
  // 'targets'). An absent channel is shown as "not in this file", never as a number.
  const ALL_CHANNELS = {
    theta: 'file', measured: 'file', effort: 'file', speed: 'file', flags: 'file', pose: 'file', imu: 'file', host: 'file',
  };
  let channels = ALL_CHANNELS;
  const NOT_IN_FILE = 'not in this file';
  const FROM = {
    theta: 'the true positions', measured: 'the measured positions', pose: 'the recorded pose',
    targets: 'the targets (nothing measured in this file)',
  };

  function flagColor(f) {
    if (f & AT_END_STOP) return COLOR.stop;
    if (f & TORQUE_SATURATED) return COLOR.torque;
    if (f & SPEED_LIMITED) return COLOR.speed;
    return null;
  }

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
  const num = (x, d) => (typeof x === 'number' && isFinite(x) ? x : d);

  // ---------------------------------------------------------------- the platform's geometry
  let scene = null;       // GET /api/describe
  let extent = 1;         // the platform's size, m

  // World positions of every part for one frame.
  function geometry(frame) {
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
  function resetView() {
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
    camera.dist = Math.min(20 * extent, Math.max(0.6 * extent, camera.dist * Math.exp(e.deltaY * 0.001)));
  }, { passive: false });
  canvas.addEventListener('dblclick', resetView);
  $('reset').addEventListener('click', resetView);

  // ---------------------------------------------------------------- the 3D view
  // Painter's algorithm: every primitive gets the depth of its middle and is drawn far to near.
  let sceneKey = '';
  function drawScene(frame) {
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
  function legend() {
    // Classes, not inline styles: the page's Content-Security-Policy allows no inline style.
    const items = [['torque-saturated', 'torque'], ['speed-limited', 'speed'], ['at an end stop', 'stop']];
    const flags = channels.flags === 'file'
      ? 'actuators:' + items.map(([t, c]) => `<span class="swatch ${c}"></span>${t}`).join('')
      : `actuator flags (saturated, speed-limited, at a stop): ${NOT_IN_FILE}`;
    const from = drawnFrom();
    $('legend').innerHTML = flags + (from ? `<br>${esc(from)}` : '');
  }

  // ---------------------------------------------------------------- history (columns)
  // One array per channel; live frames are appended, a recording is loaded whole.
  class History {
    constructor(n) {
      this.n = n;
      this.t = [];
      this.c = {};
      for (const k of ['theta', 'measured', 'target', 'effort', 'speed', 'flags']) {
        for (let i = 0; i < n; i++) this.c[k + i] = [];
      }
      for (let a = 0; a < 6; a++) this.c['pose' + a] = [];
      for (let a = 0; a < 3; a++) { this.c['sf' + a] = []; this.c['av' + a] = []; }
    }
    push(f) {
      this.t.push(f.t);
      for (let i = 0; i < this.n; i++) {
        this.c['theta' + i].push(num(f.theta[i], NaN));
        this.c['measured' + i].push(num(f.measured[i], NaN));
        this.c['target' + i].push(num(f.target[i], NaN));
        this.c['effort' + i].push(num(f.effort[i], NaN));
        this.c['speed' + i].push(num(f.speed[i], NaN));
        this.c['flags' + i].push(f.flags[i] | 0);
      }
      for (let a = 0; a < 6; a++) this.c['pose' + a].push(num(f.pose[a], NaN));
      for (let a = 0; a < 3; a++) {
        this.c['sf' + a].push(num(f.specific_force[a], NaN));
        this.c['av' + a].push(num(f.angular_velocity[a], NaN));
      }
    }
    // Drop what is older than `keep` seconds before the newest (in batches).
    trim(keep) {
      const n = this.t.length;
      if (n < 2 || this.t[n - 1] - this.t[0] < keep * 1.5) return;
      const cut = this.index(this.t[n - 1] - keep);
      this.t.splice(0, cut);
      for (const k in this.c) this.c[k].splice(0, cut);
    }
    get length() { return this.t.length; }
    // First index with t >= time.
    index(time) {
      let lo = 0, hi = this.t.length;
      while (lo < hi) { const m = (lo + hi) >> 1; if (this.t[m] < time) lo = m + 1; else hi = m; }
      return lo;
    }
    // The frame at `time`, interpolated (flags of the later sample).
    at(time) {
      const n = this.t.length;
      if (!n) return null;
      let j = this.index(time);
      if (j <= 0) return this.frame(0, 0, 0);
      if (j >= n) return this.frame(n - 1, n - 1, 0);
      const i = j - 1, span = this.t[j] - this.t[i];
      return this.frame(i, j, span > 0 ? (time - this.t[i]) / span : 1);
    }
    frame(i, j, w) {
      const lerp = (k) => { const a = this.c[k][i], b = this.c[k][j]; return a + (b - a) * w; };
      const per = (k) => Array.from({ length: this.n }, (_, m) => lerp(k + m));
      return {
        t: this.t[i] + (this.t[j] - this.t[i]) * w,
        theta: per('theta'), measured: per('measured'), target: per('target'), effort: per('effort'),
        flags: Array.from({ length: this.n }, (_, m) => this.c['flags' + m][j]),
        pose: [0, 1, 2, 3, 4, 5].map((a) => lerp('pose' + a)),
        index: j,
        // The frame in force at this time (the last at or before it): what a state shows.
        before: w >= 1 ? j : i,
      };
    }
  }

  // ---------------------------------------------------------------- strip charts
  const charts = [];
  class Strip {
    constructor(title, unit, series, opts) {
      this.title = title;
      this.unit = unit;
      this.series = series; // {label, color, key, k (scale), dash}
      this.opts = opts || {};
      const div = document.createElement('div');
      div.className = 'chart ' + (this.opts.large ? 'large wide' : 'small');
      this.canvas = document.createElement('canvas');
      div.appendChild(this.canvas);
      // note: the chart has nothing to draw (the channel is not in the file); caption: what
      // of it is missing or derived.
      for (const k of ['note', 'caption']) {
        if (!this.opts[k]) continue;
        const el = document.createElement('div');
        el.className = k;
        el.textContent = this.opts[k];
        div.appendChild(el);
      }
      $('charts').appendChild(div);
      this.ctx = this.canvas.getContext('2d');
    }
    draw(hist, t1, span, cursor) {
      const c = this.canvas, dpr = window.devicePixelRatio || 1;
      const w = Math.max(1, Math.round(c.clientWidth * dpr)), h = Math.max(1, Math.round(c.clientHeight * dpr));
      if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
      const g = this.ctx;
      g.setTransform(1, 0, 0, 1, 0, 0);
      g.fillStyle = '#171c21';
      g.fillRect(0, 0, w, h);
      const left = 46 * dpr, right = 6 * dpr, top = 15 * dpr, bottom = ((this.opts.flags !== undefined ? 9 : 4) + (this.opts.caption ? 12 : 0)) * dpr;
      const pw = w - left - right, ph = h - top - bottom;
      g.font = `${10.5 * dpr}px system-ui, sans-serif`;
      g.fillStyle = '#b8c2cc';
      const title = `${this.title} (${this.unit})`;
      g.fillText(title, left, 11 * dpr);
      const titleEnd = left + g.measureText(title).width + 10 * dpr;
      if (this.opts.note || !hist || pw < 10 || ph < 10) return;
      const t0 = t1 - span;
      const i0 = Math.max(0, hist.index(t0) - 1), i1 = Math.min(hist.length, hist.index(t1) + 1);
      // Range over the window (and the limits, if any).
      let lo = Infinity, hi = -Infinity;
      for (const s of this.series) {
        const col = hist.c[s.key];
        for (let i = i0; i < i1; i++) { const v = col[i] * s.k; if (v < lo) lo = v; if (v > hi) hi = v; }
      }
      for (const l of this.opts.limits || []) { lo = Math.min(lo, l); hi = Math.max(hi, l); }
      if (!isFinite(lo) || !isFinite(hi)) { lo = -1; hi = 1; }
      if (hi - lo < (this.opts.minSpan || 1e-9)) { const m = (hi + lo) / 2, d = (this.opts.minSpan || 1e-9) / 2; lo = m - d; hi = m + d; }
      const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
      const X = (t) => left + (t - t0) / span * pw;
      const Y = (v) => top + (hi - v) / (hi - lo) * ph;
      // Frame, zero line, labels.
      g.strokeStyle = '#2a333c'; g.lineWidth = dpr;
      g.strokeRect(left, top, pw, ph);
      if (lo < 0 && hi > 0) { g.beginPath(); g.moveTo(left, Y(0)); g.lineTo(left + pw, Y(0)); g.stroke(); }
      g.fillStyle = '#8a96a3';
      g.textAlign = 'right';
      g.fillText(fmt(hi), left - 4 * dpr, top + 8 * dpr);
      g.fillText(fmt(lo), left - 4 * dpr, top + ph);
      g.textAlign = 'left';
      for (const l of this.opts.limits || []) {
        g.strokeStyle = COLOR.torque; g.setLineDash([4 * dpr, 3 * dpr]);
        g.beginPath(); g.moveTo(left, Y(l)); g.lineTo(left + pw, Y(l)); g.stroke();
        g.setLineDash([]);
      }
      g.save();
      g.beginPath(); g.rect(left, top, pw, ph); g.clip();
      // Each series: min/max per pixel column where there are more samples than pixels.
      for (const s of this.series) {
        const col = hist.c[s.key];
        g.strokeStyle = s.color; g.lineWidth = (s.width || 1.3) * dpr;
        g.setLineDash(s.dash ? [5 * dpr, 3 * dpr] : []);
        g.beginPath();
        let px = -1, mn = 0, mx = 0, started = false;
        const flush = () => {
          if (px < 0) return;
          if (!started) { g.moveTo(px, Y(mn)); started = true; } else g.lineTo(px, Y(mn));
          if (mx !== mn) g.lineTo(px, Y(mx));
        };
        for (let i = i0; i < i1; i++) {
          const v = col[i] * s.k;
          if (!isFinite(v)) continue;
          const x = Math.round(X(hist.t[i]));
          if (x !== px) { flush(); px = x; mn = mx = v; } else { if (v < mn) mn = v; if (v > mx) mx = v; }
        }
        flush();
        g.stroke();
      }
      g.setLineDash([]);
      if (cursor !== null && cursor !== undefined) {
        g.strokeStyle = '#d8dee6'; g.lineWidth = dpr;
        g.beginPath(); g.moveTo(X(cursor), top); g.lineTo(X(cursor), top + ph); g.stroke();
      }
      g.restore();
      // Flag band under the plot: when this actuator was saturated, speed-limited, at a stop.
      if (this.opts.flags !== undefined) {
        const col = hist.c['flags' + this.opts.flags];
        for (let i = Math.max(i0, 1); i < i1; i++) {
          const fc = flagColor(col[i]);
          if (!fc) continue;
          g.fillStyle = fc;
          const xa = X(hist.t[i - 1]), xb = X(hist.t[i]);
          g.fillRect(Math.max(left, xa), top + ph + 2 * dpr, Math.max(dpr, xb - xa), 5 * dpr);
        }
      }
      // Latest values, right-aligned after the title (values alone where names do not fit).
      const last = cursor !== null && cursor !== undefined
        ? Math.max(0, Math.min(hist.length, hist.index(cursor)) - 1)
        : Math.min(i1, hist.length) - 1;
      if (last >= 0) {
        const texts = (named) => this.series.map((s) => (named ? `${s.label} ` : '') + fmt(hist.c[s.key][last] * s.k));
        const width = (ts) => ts.reduce((m, t) => m + g.measureText(t).width + 10 * dpr, 0);
        let ts = texts(true);
        if (w - right - width(ts) < titleEnd) ts = texts(false);
        g.textAlign = 'right';
        let x = w - right;
        for (let k = this.series.length - 1; k >= 0; k--) {
          g.fillStyle = this.series[k].color;
          g.fillText(ts[k], x, 11 * dpr);
          x -= g.measureText(ts[k]).width + 10 * dpr;
        }
        g.textAlign = 'left';
      }
    }
  }
  function fmt(v) {
    if (!isFinite(v)) return '—';
    const a = Math.abs(v);
    return a >= 1000 ? v.toFixed(0) : a >= 100 ? v.toFixed(1) : a >= 1 ? v.toFixed(2) : v.toFixed(3);
  }

  function buildCharts() {
    chartKey = '';
    $('charts').textContent = '';
    charts.length = 0;
    const ch = channels;
    const rot = scene.kind === 'rotary';
    const pk = rot ? 180 / Math.PI : 1000, pu = rot ? 'deg' : 'mm';
    // The actuators: target against measured; a file without the measured positions but
    // with the pose (a Moog shadow recording) shows the positions its pose puts them at,
    // named so; never the targets as if measured.
    const missing = [];
    if (ch.measured !== 'file') missing.push(rot ? 'measured angle' : 'measured length');
    if (ch.flags !== 'file') missing.push('flags');
    const derived = ch.measured !== 'file' && ch.theta === 'pose';
    const caption = missing.length ? `${NOT_IN_FILE}: ${missing.join(', ')}` : null;
    for (let i = 0; i < scene.legs.length; i++) {
      const series = [{ label: 'target', color: '#ffb74d', key: 'target' + i, k: pk, dash: true }];
      if (ch.measured === 'file') series.push({ label: 'measured', color: '#4fc3f7', key: 'measured' + i, k: pk });
      else if (derived) series.push({ label: 'from pose', color: '#81c784', key: 'theta' + i, k: pk });
      charts.push(new Strip(`actuator ${i + 1}`, pu, series, {
        flags: ch.flags === 'file' ? i : undefined, minSpan: rot ? 0.5 : 1, caption,
      }));
    }
    const ek = 1, eu = rot ? 'N·m' : 'N';
    charts.push(new Strip('effort, with the limit', eu,
      scene.legs.map((_, i) => ({ label: `${i + 1}`, color: SERIES[i % 6], key: 'effort' + i, k: ek })),
      { large: true, limits: [scene.effort_limit, -scene.effort_limit], note: ch.effort === 'file' ? null : NOT_IN_FILE }));
    const poseCaption = ch.pose === 'file' ? null : `by forward kinematics of ${FROM[ch.pose]}`;
    charts.push(new Strip('pose: translation', 'mm',
      ['x', 'y', 'z'].map((l, a) => ({ label: l, color: AXIS_COLORS[a], key: 'pose' + a, k: 1000 })), { minSpan: 1, caption: poseCaption }));
    charts.push(new Strip('pose: rotation', 'deg',
      ['roll', 'pitch', 'yaw'].map((l, a) => ({ label: l, color: AXIS_COLORS[a], key: 'pose' + (a + 3), k: 180 / Math.PI })), { minSpan: 0.5, caption: poseCaption }));
    const note = ch.imu === 'file' ? null : NOT_IN_FILE;
    charts.push(new Strip('IMU specific force', 'm/s²',
      ['x', 'y', 'z'].map((l, a) => ({ label: l, color: AXIS_COLORS[a], key: 'sf' + a, k: 1 })), { note, minSpan: 0.5 }));
    charts.push(new Strip('IMU angular rate', 'deg/s',
      ['x', 'y', 'z'].map((l, a) => ({ label: l, color: AXIS_COLORS[a], key: 'av' + a, k: 180 / Math.PI })), { note, minSpan: 1 }));
    if (cueAxes) buildCueCharts();
  }

  // A `vmp cue` output (GET /api/recording's `cue`): per axis, the vehicle's motion, what the
  // machine delivered at the head, and what a rider perceives of each, side by side.
  let cueAxes = false;
  const CUE_AXES = ['surge', 'sway', 'heave', 'roll', 'pitch', 'yaw'];
  const CUE_SERIES = [
    ['vehicle', '#e0e0e0', 'cue_vehicle', true],
    ['delivered', '#4fc3f7', 'cue_delivered', false],
    ['perceived (vehicle)', '#ffb74d', 'cue_perceived_vehicle', true],
    ['perceived (delivered)', '#f06292', 'cue_perceived_delivered', false],
  ];
  function buildCueCharts() {
    CUE_AXES.forEach((axis, a) => {
      const rot = a >= 3;
      charts.push(new Strip(`cue ${axis}: vehicle, delivered, perceived`, rot ? 'deg/s' : 'm/s² less rest',
        CUE_SERIES.map(([label, color, key, dash]) => ({ label, color, key: key + a, k: rot ? 180 / Math.PI : 1, dash })),
        { minSpan: rot ? 1 : 0.2 }));
    });
  }
  function loadCue(cue) {
    cueAxes = !!cue;
    if (!cue) return;
    for (let a = 0; a < 6; a++) {
      for (const [, , key] of CUE_SERIES) {
        const col = cue[key.slice(4)][a];
        hist.c[key + a] = col.map((v) => (v === null ? NaN : v));
      }
    }
  }

  let chartsPaused = false, pausedAt = 0, windowS = 10;
  $('pause').addEventListener('click', () => {
    chartsPaused = !chartsPaused;
    $('pause').textContent = chartsPaused ? 'Resume charts' : 'Pause charts';
    pausedAt = chartEnd;
  });
  $('window').addEventListener('change', (e) => { windowS = Number(e.target.value) || 10; });
  let chartEnd = 0, chartKey = '';
  // Redrawn only when something they show changed (new data, time, window, size). `first`:
  // the first time there is (a replay): until a window has played, the first window is
  // shown whole, with the time as a cursor.
  function drawCharts(hist, tEnd, first) {
    chartEnd = tEnd;
    let end = chartsPaused ? pausedAt : tEnd;
    let cursor = null;
    if (first !== undefined && end < first + windowS) {
      cursor = end;
      end = Math.min(first + windowS, hist.t[hist.length - 1]);
    }
    const key = `${hist.length}|${end}|${cursor}|${windowS}|${$('charts').clientWidth}|${$('charts').clientHeight}`;
    if (key === chartKey) return;
    chartKey = key;
    for (const c of charts) c.draw(hist, end, windowS, cursor);
  }
  // Live: how much of the window the history holds yet.
  function showCollecting(hist) {
    const n = hist ? hist.length : 0;
    const span = n > 1 ? hist.t[n - 1] - hist.t[0] : 0;
    const el = $('collecting');
    const collecting = span < windowS - 0.25;
    el.hidden = !collecting;
    if (collecting) {
      const text = n ? `collecting: ${span.toFixed(1)} of ${windowS} s` : 'collecting: waiting for the first frame';
      if (el.textContent !== text) el.textContent = text;
    }
  }

  // ---------------------------------------------------------------- the state panel
  // A table of name → value rows; `titles`: a row's tooltip by its name.
  function table(id, map, hot, titles) {
    const body = $(id).tBodies[0];
    const keys = Object.keys(map || {});
    const title = (k) => (titles && titles[k] ? ` title="${esc(titles[k])}"` : '');
    const rows = keys.length ? keys.map((k) => `<tr class="${hot && map[k] ? 'hot' : ''}"${title(k)}><td>${esc(k)}</td><td class="n">${map[k]}</td></tr>`).join('')
      : '<tr><td class="muted">none</td></tr>';
    if (body.innerHTML !== rows) body.innerHTML = rows;
  }
  // The daemon's counters in words (GET /api/describe's `counters`: the same names and help
  // as /metrics'); a counter it does not name keeps its key, without the underscores.
  const words = {};
  function counterLabel(k) {
    const w = words[k];
    return w ? w.label : k.replace(/_/g, ' ');
  }
  function esc(s) {
    return String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
  }
  function setPill(el, text, cls) {
    el.textContent = text;
    el.className = 'pill' + (cls ? ' ' + cls : '');
  }
  function stateClass(s) {
    const l = (s || '').toLowerCase();
    if (/fault|error|disabled|estop/.test(l)) return 'bad';
    if (/engaged|running|active/.test(l) && !/dis/.test(l)) return 'ok';
    if (/engaging|parking|homing|settl/.test(l)) return 'warn';
    return '';
  }
  function showStatus(st) {
    setPill($('state'), st.state || '—', stateClass(st.state));
    $('faults').textContent = st.faults && st.faults.length ? st.faults.join(', ') : 'none';
    $('faults').className = st.faults && st.faults.length ? 'hot' : '';
    $('host').textContent = st.host || 'none';
    const counters = {};
    for (const [name, c] of Object.entries(st.transports || {})) {
      counters[`${name} in / out`] = `${c.messages_in} / ${c.messages_out}`;
      counters[`${name} bytes in / out`] = `${c.bytes_in} / ${c.bytes_out}`;
    }
    const titles = {};
    const named = (k, label) => { if (words[k]) titles[label] = words[k].help; return label; };
    for (const [k, v] of Object.entries(st.counters || {})) counters[named(k, counterLabel(k))] = v;
    for (const [k, v] of Object.entries(st.timing_us || {})) counters[named(k, counterLabel(k) + ' (µs)')] = fmt(v);
    table('counters', counters, false, titles);
    table('refusals', st.refusals, true);
    table('violations', st.violations, true);
    showDecoded(st.decoded);
  }
  // An output-string session: the host's latest frame axis by axis, its rate against the
  // configured period, and the string's own counters.
  function showDecoded(d) {
    $('input').hidden = !d;
    $('input-counters').hidden = !d;
    if (!d) return;
    const period = d.period_ms > 0 ? ` · configured ${fmt(d.period_ms)} ms (${fmt(1000 / d.period_ms)} /s)` : '';
    $('framerate').textContent = d.intervals > 0
      ? `${fmt(d.rate_hz)} frames/s measured${period} · jitter ${fmt(d.jitter_ms)} ms, longest ${fmt(d.max_interval_ms)} ms`
      : `no frames yet${period}`;
    const rot = scene && scene.kind === 'rotary';
    const means = (a) => {
      if (!isFinite(num(a.target, NaN))) return `${esc(a.name)}: —`;
      const pct = `${(100 * a.fraction).toFixed(1)} % of its ${a.meaning === 'actuator' ? 'travel' : 'range'}`;
      const angle = a.meaning === 'actuator' ? rot : a.index >= 3;
      const pos = angle ? `${fmt(a.target * 180 / Math.PI)}°` : `${fmt(a.target * 1000)} mm`;
      return `${esc(a.name)} at ${pos} (${pct})`;
    };
    const rows = d.axes.map((a) => `<tr><td class="mono">${esc(a.channel)}</td><td class="n">${fmt(num(a.raw, NaN))}</td>`
      + `<td class="n">${isFinite(num(a.value, NaN)) ? num(a.value, 0).toFixed(4) : '—'}</td><td>${means(a)}</td></tr>`).join('');
    const body = $('axes').tBodies[0];
    if (body.innerHTML !== rows) body.innerHTML = rows;
    table('input-counters', Object.fromEntries(d.counters), false);
  }
  function addEvents(events) {
    if (!events || !events.length) return;
    const ol = $('events');
    for (const e of events) {
      const li = document.createElement('li');
      li.className = e.kind;
      li.textContent = `${e.t.toFixed(3)} s  ${e.kind}  ${e.name}${e.detail ? ': ' + e.detail : ''}`;
      li.title = li.textContent;
      ol.insertBefore(li, ol.firstChild);
    }
    while (ol.children.length > 200) ol.removeChild(ol.lastChild);
  }

  // ---------------------------------------------------------------- live
  let hist = null;
  let latest = null;          // newest frame received
  let clockOffset = null;     // wall − simulated time, s (smallest seen: least delayed)
  let rate = 30;
  let abort = null;
  let lastSeq = 0;

  async function streamLoop() {
    for (;;) {
      abort = new AbortController();
      try {
        const r = await fetch(`/api/stream?hz=${rate}`, { signal: abort.signal, cache: 'no-store' });
        if (!r.ok) {
          setPill($('conn'), (await r.text()).trim() || `HTTP ${r.status}`, 'bad');
          await sleep(5000);
          continue;
        }
        setPill($('conn'), `live · ${rate} Hz`, 'ok');
        const reader = r.body.getReader();
        const dec = new TextDecoder();
        let buf = '';
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buf += dec.decode(value, { stream: true });
          let k;
          while ((k = buf.indexOf('\n\n')) >= 0) {
            const block = buf.slice(0, k);
            buf = buf.slice(k + 2);
            for (const line of block.split('\n')) {
              if (line.startsWith('data: ')) onMessage(JSON.parse(line.slice(6)));
            }
          }
        }
        setPill($('conn'), 'disconnected: reconnecting', 'bad');
      } catch (e) {
        if (e.name !== 'AbortError') setPill($('conn'), 'disconnected: reconnecting', 'bad');
      }
      await sleep(1000);
    }
  }
  const sleep = (ms) => new Promise((res) => setTimeout(res, ms));

  function onMessage(m) {
    if (m.frame && (!latest || m.frame.tick !== latest.tick)) {
      if (latest && m.frame.t < latest.t) { hist = new History(scene.legs.length); clockOffset = null; } // restarted
      latest = m.frame;
      hist.push(m.frame);
      hist.trim(90);
      const off = performance.now() / 1000 - m.frame.t;
      clockOffset = clockOffset === null ? off : Math.min(off, clockOffset + 0.002);
    }
    if (m.status) showStatus(m.status);
    if (m.events) {
      addEvents(m.events.filter((e) => e.seq > lastSeq));
      for (const e of m.events) lastSeq = Math.max(lastSeq, e.seq);
    }
  }

  $('rate').addEventListener('change', (e) => {
    rate = Number(e.target.value) || 30;
    if (abort) abort.abort();
  });

  function liveFrame() {
    if (!latest) return null;
    // Draw a little behind the newest frame, interpolating: smooth at any frame rate.
    const t = performance.now() / 1000 - clockOffset - 1.5 / rate;
    return hist.at(Math.min(t, latest.t));
  }

  // ---------------------------------------------------------------- replay
  const player = { playing: false, time: 0, t0: 0, t1: 0, speed: 1, last: 0, rec: null };

  function loadRecording(rec) {
    channels = Object.assign({}, ALL_CHANNELS, rec.channels);
    hist = new History(rec.n);
    hist.t = rec.t;
    // A channel the file lacks is null: its columns stay empty (nothing is drawn or shown).
    // A position the kinematics could not derive is null in the JSON: NaN here, not 0.
    const nan = (col) => col.map((v) => (v === null ? NaN : v));
    for (let i = 0; i < rec.n; i++) {
      hist.c['theta' + i] = nan(rec.theta[i]);
      hist.c['target' + i] = rec.target[i];
      for (const k of ['measured', 'effort', 'speed', 'flags']) hist.c[k + i] = rec[k] ? rec[k][i] : [];
    }
    for (let a = 0; a < 6; a++) hist.c['pose' + a] = nan(rec.pose[a]);
    for (let a = 0; a < 3; a++) {
      hist.c['sf' + a] = rec.specific_force ? rec.specific_force[a] : [];
      hist.c['av' + a] = rec.angular_velocity ? rec.angular_velocity[a] : [];
    }
    loadCue(rec.cue);
    buildCharts();
    legend();
    player.rec = rec;
    player.t0 = rec.t[0];
    player.t1 = rec.t[rec.t.length - 1];
    player.time = player.t0;
    const scrub = $('scrub');
    scrub.min = player.t0; scrub.max = player.t1; scrub.value = player.t0;
    // A summary of the flags per actuator.
    const counters = {};
    counters.rows = rec.rows;
    counters.frames = rec.frames;
    const names = {
      measured: scene.kind === 'rotary' ? 'measured angles' : 'measured lengths',
      effort: 'efforts', speed: 'speeds', flags: 'actuator flags', imu: 'IMU', host: 'host commands',
      state: 'controller state',
    };
    // What the file lacks, and what is derived from what it has (the state panel).
    const lacking = Object.keys(names).filter((k) => channels[k] === 'absent').map((k) => names[k]);
    $('absent').textContent = lacking.length ? `${NOT_IN_FILE}: ${lacking.join(', ')}` : '';
    $('absent-row').hidden = !lacking.length;
    const derived = [];
    if (channels.pose !== 'file') derived.push(`pose by forward kinematics of ${FROM[channels.pose]}`);
    if (channels.theta === 'pose') derived.push(`actuator positions by inverse kinematics of the recorded pose ("from pose")`);
    else if (channels.theta !== 'file') derived.push(`actuators drawn at ${FROM[channels.theta]}`);
    $('derived').textContent = derived.join('; ');
    $('derived-row').hidden = !derived.length;
    if (rec.flags) {
      for (let i = 0; i < rec.n; i++) {
        let sat = 0, spd = 0, stop = 0;
        for (const f of rec.flags[i]) { if (f & 1) sat++; if (f & 2) spd++; if (f & 4) stop++; }
        const pct = (x) => (100 * x / rec.frames).toFixed(1) + ' %';
        counters[`actuator ${i + 1} saturated / speed-limited / at stop`] = `${pct(sat)} / ${pct(spd)} / ${pct(stop)}`;
      }
    } else {
      counters['actuators saturated / speed-limited / at stop'] = NOT_IN_FILE;
    }
    replayCounters = counters;
    setPill($('conn'), `replay · ${(player.t1 - player.t0).toFixed(1)} s`, 'ok');
    setPill($('state'), 'replay', '');
    $('faults').textContent = NOT_IN_FILE;
    // What only a live daemon knows.
    for (const id of ['refusals', 'violations', 'events', 'events-title']) $(id).hidden = true;
    // Open playing, the first window on the charts at once.
    setPlaying(true);
  }
  let replayCounters = {};

  function replayStatus(j, before) {
    const c = Object.assign({}, replayCounters);
    const rec = player.rec;
    // The real controller's state as recorded (a shadow recording), named in its dialect;
    // a file without it says "replay", never a state it does not have.
    if (rec.state && before < rec.state.length) {
      const code = rec.state[before];
      const name = (rec.state_names && rec.state_names[String(code)]) || `state ${code}`;
      setPill($('state'), `${name} (recorded)`, stateClass(name));
    } else {
      setPill($('state'), 'replay', '');
    }
    if (rec.host_count) {
      let n = 0;
      for (let i = 0; i <= j && i < rec.host_count.length; i++) n += rec.host_count[i];
      c['host commands so far'] = n;
      c['last host command code'] = rec.host_kind[j];
      $('host').textContent = n ? 'recorded' : 'none yet';
    } else {
      $('host').textContent = NOT_IN_FILE;
    }
    table('counters', c, false);
  }

  function setPlaying(p) {
    player.playing = p;
    if (p && player.time >= player.t1) player.time = player.t0;
    $('play').textContent = p ? 'Pause' : 'Play';
  }
  $('play').addEventListener('click', () => setPlaying(!player.playing));
  $('scrub').addEventListener('input', (e) => { player.time = Number(e.target.value); });
  $('speed').addEventListener('change', (e) => { player.speed = Number(e.target.value) || 1; });
  document.addEventListener('keydown', (e) => {
    if (scene && scene.mode === 'replay' && e.code === 'Space' && e.target.tagName !== 'SELECT') {
      e.preventDefault();
      setPlaying(!player.playing);
    }
  });

  // ---------------------------------------------------------------- the loop
  let lastStatusIndex = -1;
  function loop(now) {
    let frame = null;
    if (scene && scene.mode === 'replay' && hist) {
      const dt = player.last ? (now - player.last) / 1000 : 0;
      player.last = now;
      if (player.playing) {
        player.time = Math.min(player.t1, player.time + dt * player.speed);
        if (player.time >= player.t1) setPlaying(false);
        $('scrub').value = player.time;
      }
      frame = hist.at(player.time);
      $('clock').textContent = `${player.time.toFixed(3)} / ${player.t1.toFixed(3)} s`;
      if (frame && frame.index !== lastStatusIndex) { replayStatus(frame.index, frame.before); lastStatusIndex = frame.index; }
      drawCharts(hist, player.time, player.t0);
    } else if (scene && hist) {
      frame = liveFrame();
      if (latest) drawCharts(hist, latest.t);
      showCollecting(hist);
    }
    if (frame) $('simtime').textContent = `${frame.t.toFixed(3)} s`;
    drawScene(frame);
    requestAnimationFrame(loop);
  }

  // ---------------------------------------------------------------- start
  async function start() {
    try {
      const r = await fetch('/api/describe', { cache: 'no-store' });
      scene = await r.json();
    } catch (e) {
      setPill($('conn'), 'cannot read /api/describe', 'bad');
      return;
    }
    document.title = `vmp · ${scene.name}`;
    $('name').textContent = scene.name;
    $('source').textContent = scene.mode === 'replay' ? scene.source : `${scene.source} dialect · ${scene.rate_hz} Hz physics`;
    extent = Math.max(0.3, ...scene.legs.map((l) => Math.hypot(l.base[0], l.base[1])), scene.home_height * 0.8);
    resetView();
    legend();
    if (scene.mode === 'replay') {
      $('replay-controls').hidden = false;
      buildCharts();
      setPill($('conn'), 'loading the recording', 'warn');
      try {
        const r = await fetch('/api/recording', { cache: 'no-store' });
        loadRecording(await r.json());
      } catch (e) {
        setPill($('conn'), 'cannot read /api/recording', 'bad');
      }
    } else {
      $('live-controls').hidden = false;
      for (const c of scene.counters || []) words[c.key] = c;
      hist = new History(scene.legs.length);
      buildCharts();
      // What the daemon sampled before this page opened: drawn at once, the stream adds on.
      try {
        const r = await fetch('/api/history', { cache: 'no-store' });
        if (r.ok) for (const f of await r.json()) hist.push(f);
      } catch (e) {
        // None: the window fills from the stream ("collecting").
      }
      streamLoop();
    }
    requestAnimationFrame(loop);
  }
  start();
})();
