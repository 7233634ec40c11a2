// What the page's modules share: the colours, the channels' provenance, the formats and the
// page's state (what GET /api/describe said, what the recording holds).
export const $ = (id) => document.getElementById(id);

// Flag bits of an actuator (the same as the daemon's).
export const TORQUE_SATURATED = 1, SPEED_LIMITED = 2, AT_END_STOP = 4;
export const COLOR = {
  leg: '#7d8b99', rod: '#aab4bf', torque: '#e53935', speed: '#fb8c00', stop: '#b04ad6',
  plate: '#3d7fd9', plateEdge: '#8fb8f0', base: '#39434d', baseEdge: '#56626e',
  grid: '#232a31', x: '#e5534b', y: '#57ab5a', z: '#539bf5', guide: '#c9a227', sensor: '#f0f0f0',
};
export const SERIES = ['#4fc3f7', '#ffb74d', '#81c784', '#f06292', '#ba68c8', '#e0e0e0'];
export const AXIS_COLORS = [COLOR.x, COLOR.y, COLOR.z];
// Where each channel comes from (GET /api/recording's `channels`; a live frame has them
// all): 'file', 'absent', or what it was derived from ('theta', 'measured', 'pose',
// 'targets'). An absent channel is shown as "not in this file", never as a number.
export const ALL_CHANNELS = {
  theta: 'file', measured: 'file', effort: 'file', speed: 'file', flags: 'file', pose: 'file', imu: 'file', host: 'file',
};
export const NOT_IN_FILE = 'not in this file';
export const FROM = {
  theta: 'the true positions', measured: 'the measured positions', pose: 'the recorded pose',
  targets: 'the targets (nothing measured in this file)',
};

export function flagColor(f) {
  if (f & AT_END_STOP) return COLOR.stop;
  if (f & TORQUE_SATURATED) return COLOR.torque;
  if (f & SPEED_LIMITED) return COLOR.speed;
  return null;
}

export const num = (x, d) => (typeof x === 'number' && isFinite(x) ? x : d);

export function fmt(v) {
  if (!isFinite(v)) return '—';
  const a = Math.abs(v);
  return a >= 1000 ? v.toFixed(0) : a >= 100 ? v.toFixed(1) : a >= 1 ? v.toFixed(2) : v.toFixed(3);
}
export function esc(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
}

// The page's state: the platform (GET /api/describe), its size (m), and where each channel
// comes from (a live daemon has them all).
export const page = { scene: null, extent: 1, channels: ALL_CHANNELS };
