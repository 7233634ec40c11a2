// The strip charts: the history as columns, one chart per actuator, effort, pose, IMU and
// (a `vmp cue` output) the cueing axes.
import { $, AXIS_COLORS, COLOR, FROM, NOT_IN_FILE, SERIES, flagColor, fmt, num, page } from './common.js';

// ---------------------------------------------------------------- history (columns)
// One array per channel; live frames are appended, a recording is loaded whole.
export class History {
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

export function buildCharts() {
  chartKey = '';
  $('charts').textContent = '';
  charts.length = 0;
  const ch = page.channels, scene = page.scene;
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
export function loadCue(hist, cue) {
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
export function drawCharts(hist, tEnd, first) {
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
export function showCollecting(hist) {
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
