// The vmp page: the platform in 3D, strip charts and the controller's state, live from a
// running daemon (GET /api/stream, server-sent events) or replayed from a recording
// (GET /api/recording, `vmp view`). Plain JavaScript on the 2D canvas; nothing is fetched
// from anywhere but this server. This module is the state panel, the live stream, the replay
// and the loop; the 3D view is scene.js, the charts charts.js.
import { $, ALL_CHANNELS, FROM, NOT_IN_FILE, esc, fmt, num, page } from './common.js';
import { drawScene, legend, resetView } from './scene.js';
import { History, buildCharts, drawCharts, loadCue, showCollecting } from './charts.js';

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
  const rot = page.scene && page.scene.kind === 'rotary';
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
    if (latest && m.frame.t < latest.t) { hist = new History(page.scene.legs.length); clockOffset = null; } // restarted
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
  page.channels = Object.assign({}, ALL_CHANNELS, rec.channels);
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
  loadCue(hist, rec.cue);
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
    measured: page.scene.kind === 'rotary' ? 'measured angles' : 'measured lengths',
    effort: 'efforts', speed: 'speeds', flags: 'actuator flags', imu: 'IMU', host: 'host commands',
    state: 'controller state',
  };
  // What the file lacks, and what is derived from what it has (the state panel).
  const lacking = Object.keys(names).filter((k) => page.channels[k] === 'absent').map((k) => names[k]);
  $('absent').textContent = lacking.length ? `${NOT_IN_FILE}: ${lacking.join(', ')}` : '';
  $('absent-row').hidden = !lacking.length;
  const derived = [];
  if (page.channels.pose !== 'file') derived.push(`pose by forward kinematics of ${FROM[page.channels.pose]}`);
  if (page.channels.theta === 'pose') derived.push(`actuator positions by inverse kinematics of the recorded pose ("from pose")`);
  else if (page.channels.theta !== 'file') derived.push(`actuators drawn at ${FROM[page.channels.theta]}`);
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
  if (page.scene && page.scene.mode === 'replay' && e.code === 'Space' && e.target.tagName !== 'SELECT') {
    e.preventDefault();
    setPlaying(!player.playing);
  }
});

// ---------------------------------------------------------------- the loop
let lastStatusIndex = -1;
function loop(now) {
  let frame = null;
  if (page.scene && page.scene.mode === 'replay' && hist) {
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
  } else if (page.scene && hist) {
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
    page.scene = await r.json();
  } catch (e) {
    setPill($('conn'), 'cannot read /api/describe', 'bad');
    return;
  }
  document.title = `vmp · ${page.scene.name}`;
  $('name').textContent = page.scene.name;
  $('source').textContent = page.scene.mode === 'replay' ? page.scene.source : `${page.scene.source} dialect · ${page.scene.rate_hz} Hz physics`;
  page.extent = Math.max(0.3, ...page.scene.legs.map((l) => Math.hypot(l.base[0], l.base[1])), page.scene.home_height * 0.8);
  resetView();
  legend();
  if (page.scene.mode === 'replay') {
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
    for (const c of page.scene.counters || []) words[c.key] = c;
    hist = new History(page.scene.legs.length);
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
