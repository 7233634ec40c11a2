//! `vmp fit` against a live machine (issue 14, item 3): a second `vmp serve` daemon whose
//! platform has the friction, the rotor inertia and the payload mass changed from the shipped
//! file plays the real controller; a host drives it over loopback in real time (its jitter, its
//! late ticks, the dialect's own ramps) with an excitation that tells the three apart (speed for
//! the friction, acceleration for the inertia, the static load for the mass); `vmp fit`, given
//! only the shipped file and the recording, recovers the three within 5 %.
//!
//! The recording has the columns of `vmp shadow --record` (docs/fit.md, "Recordings of a live
//! machine"): one row per decoded feedback, `t`, `target1..N`, what the dialect reports in the
//! vmp frame and SI units, `state`. Here the host writes it from each reply it decodes.
//!
//! - vmp's own dialect: `t` is the controller's simulated time from the feedback (its own
//!   clock), the targets are the ones the feedback reports, the measured channels are the
//!   encoder positions, speeds, efforts and the pose. The rows are on the controller's ticks
//!   and a reply reports the setpoint it has just taken, which the drive gets from the next
//!   tick: with the real machine's own parameters the misfit must be at the encoder's level
//!   (the off-by-one check), and it is.
//! - Moog 6DOF2000E: `t` is the host's clock when the reply arrived, the targets those of the
//!   pose it commanded (what the base's dialect demands in ENGAGED), the measured channels the
//!   pose only (the base reports nothing else).

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vmp_protocol::moog::{Command, Mcw};
use vmp_protocol::vmp::wire::{self as vw, Frame, Message, WireState};

use crate::common::{fit_worst_channel, vmp_fit_of};
use crate::serve_common::*;

/// A recording in the shadow's columns, rows kept strictly increasing in `t` (a later row at the
/// same `t` replaces the earlier: its setpoint is the later one), rows with a value that is not
/// finite skipped (a vmp controller reports NaN targets before its first demand).
struct LiveRecording {
    header: Vec<String>,
    rows: Vec<(f64, Vec<f64>)>,
    skipped: usize,
}

impl LiveRecording {
    fn new(header: Vec<String>) -> LiveRecording {
        LiveRecording {
            header,
            rows: Vec::new(),
            skipped: 0,
        }
    }

    fn push(&mut self, t: f64, cells: Vec<f64>) {
        assert_eq!(cells.len() + 1, self.header.len());
        if !t.is_finite() || cells.iter().any(|c| !c.is_finite()) {
            self.skipped += 1;
            return;
        }
        match self.rows.last() {
            Some((last, _)) if t < *last => self.skipped += 1,
            Some((last, _)) if t == *last => {
                if let Some(r) = self.rows.last_mut() {
                    r.1 = cells;
                }
            }
            _ => self.rows.push((t, cells)),
        }
    }

    fn write(&self, path: &Path) {
        use std::fmt::Write as _;
        let mut s = self.header.join(",");
        s.push('\n');
        for (t, cells) in &self.rows {
            let _ = write!(s, "{t}");
            for c in cells {
                let _ = write!(s, ",{c}");
            }
            s.push('\n');
        }
        std::fs::write(path, s).expect("write the recording");
    }
}

fn names(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

const POSE: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// `text` with each `(from, to)` replaced once, checked to change exactly those lines.
pub(crate) fn changed(text: &str, edits: &[(&str, String)]) -> String {
    let mut out = text.to_string();
    for (from, to) in edits {
        assert!(out.contains(from), "`{from}` not in the shipped file");
        out = out.replacen(from, to, 1);
    }
    let differ = out
        .lines()
        .zip(text.lines())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(differ, edits.len(), "only the changed values differ");
    out
}

fn within(name: &str, got: f64, want: f64, report: &str) {
    let err = (got - want).abs() / want;
    assert!(
        err < 0.05,
        "{name}: fitted {got}, real {want} ({:.2} % off)\n{report}",
        100.0 * err
    );
    eprintln!(
        "{name}: fitted {got}, real {want} ({:+.2} %)",
        100.0 * (got - want) / want
    );
}

/// A smooth excitation: per channel, two sines (distinct frequencies across channels) faded in
/// over 0.5 s.
pub(crate) fn excitation(tau: f64, channel: usize, amplitude: f64) -> f64 {
    const F: [(f64, f64); 6] = [
        (0.55, 1.9),
        (0.7, 2.3),
        (0.85, 1.6),
        (0.6, 2.7),
        (0.95, 2.1),
        (0.75, 3.1),
    ];
    let (f1, f2) = F[channel % 6];
    let ramp = (tau / 0.5).clamp(0.0, 1.0);
    let w = std::f64::consts::TAU;
    let phase = channel as f64;
    ramp * amplitude
        * (0.65 * (w * f1 * tau + phase).sin() + 0.35 * (w * f2 * tau + 2.0 * phase).sin())
}

/// A static offset of `size` held from 45 % to 60 % of `seconds` (the load at another
/// height), eased in and out over 0.3 s (a step would saturate the drives).
fn hold(tau: f64, seconds: f64, size: f64) -> f64 {
    let ease = |x: f64| 0.5 - 0.5 * (std::f64::consts::PI * x.clamp(0.0, 1.0)).cos();
    size * (ease((tau - 0.45 * seconds) / 0.3) - ease((tau - 0.6 * seconds) / 0.3))
}

/// Move `from` towards `to` by at most `step` per channel (the dialects refuse a bigger step;
/// a host stalled by the load catches up over a few frames instead).
pub(crate) fn towards(from: &[f64], to: &[f64], step: f64) -> Vec<f64> {
    from.iter()
        .zip(to)
        .map(|(a, b)| a + (b - a).clamp(-step, step))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// vmp's own dialect

const T3R3_SERVER: &str = "[server]\ndialect = \"vmp\"\nudp = [\"127.0.0.1:0\"]\ntcp = []\n\
    http = \"off\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\nrt_priority = 20\nnet_rt_priority = 10\n\
    [server.vmp]\nengage_time_s = 0.5\npark_time_s = 0.5\nwatchdog_ms = 2000\n\
    validation_lifetime_ms = 600000\n";

/// The "real machine": the shipped T3R3 with these values.
const T3R3_REAL_MASS: f64 = 230.0;
const T3R3_REAL_INERTIA: f64 = 0.29;
const T3R3_REAL_FRICTION: f64 = 1.25;

/// (shipped + server table, real + the same server table).
fn t3r3_configs(dir: &Path) -> (PathBuf, PathBuf) {
    let text = std::fs::read_to_string(root().join("config/t3r3.toml")).expect("t3r3.toml");
    let real = changed(
        &text,
        &[
            ("mass = 200.0", format!("mass = {T3R3_REAL_MASS:?}")),
            (
                "reflected_inertia = 0.25",
                format!("reflected_inertia = {T3R3_REAL_INERTIA:?}"),
            ),
            (
                "viscous_friction = 1.0",
                format!("viscous_friction = {T3R3_REAL_FRICTION:?}"),
            ),
        ],
    );
    write_pair(dir, "t3r3", (&text, &real), &format!("\n{T3R3_SERVER}"))
}

/// `STEM.toml` (the shipped platform) and `STEM-real.toml` (the changed one), each followed
/// by `server`.
pub(crate) fn write_pair(
    dir: &Path,
    stem: &str,
    (shipped, real): (&str, &str),
    server: &str,
) -> (PathBuf, PathBuf) {
    let shipped_path = dir.join(format!("{stem}.toml"));
    let real_path = dir.join(format!("{stem}-real.toml"));
    std::fs::write(&shipped_path, format!("{shipped}{server}")).expect("write");
    std::fs::write(&real_path, format!("{real}{server}")).expect("write");
    (shipped_path, real_path)
}

/// A vmp host on a raw socket that logs every feedback it decodes as a row.
struct VmpLive {
    sock: UdpSocket,
    t0: Instant,
    seq: u32,
    n: usize,
    rec: LiveRecording,
    state: Option<WireState>,
    errors: Vec<String>,
    feedbacks: u64,
}

impl VmpLive {
    fn new(server: SocketAddr, n: usize) -> VmpLive {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sock.connect(server).expect("connect");
        let mut header = vec!["t".to_string()];
        for p in ["target", "thetam", "omega", "tau"] {
            header.extend(names(p, n));
        }
        header.extend(POSE.iter().map(|s| s.to_string()));
        header.push("state".into());
        VmpLive {
            sock,
            t0: Instant::now(),
            seq: 0,
            n,
            rec: LiveRecording::new(header),
            state: None,
            errors: Vec::new(),
            feedbacks: 0,
        }
    }

    fn send(&mut self, m: Message) {
        self.seq += 1;
        let stamp = self.t0.elapsed().as_nanos() as u64;
        self.sock
            .send(&Frame::new(self.seq, stamp, m).emit())
            .expect("send");
    }

    /// Read and log what arrives until `until`.
    fn drain(&mut self, until: Instant) {
        let mut buf = [0u8; vw::MAX_MESSAGE_LEN];
        loop {
            let now = Instant::now();
            if now >= until {
                return;
            }
            let wait = (until - now).max(Duration::from_micros(100));
            self.sock.set_read_timeout(Some(wait)).expect("timeout");
            let Ok(len) = self.sock.recv(&mut buf) else {
                return;
            };
            match vw::parse(&buf[..len]).map(|f| f.message) {
                Ok(Message::Feedback(fb)) => self.log(&fb),
                Ok(Message::Challenge { token, .. }) => self.send(Message::Validate { token }),
                Ok(Message::Error(e)) => self.errors.push(format!("{:?} arg {}", e.code, e.arg)),
                Ok(other) => self.errors.push(format!("unexpected {other:?}")),
                Err(e) => self.errors.push(format!("undecodable: {e}")),
            }
        }
    }

    fn log(&mut self, fb: &vw::Feedback) {
        self.feedbacks += 1;
        self.state = Some(fb.state);
        assert_eq!(fb.actuators.len(), self.n);
        let a = &fb.actuators;
        let mut cells: Vec<f64> = a.iter().map(|r| r.target).collect();
        cells.extend(a.iter().map(|r| r.position));
        cells.extend(a.iter().map(|r| r.speed));
        cells.extend(a.iter().map(|r| r.effort));
        cells.extend(fb.pose);
        cells.push(f64::from(u8::from(fb.state)));
        self.rec.push(fb.sim_time, cells);
    }
}

/// The motion of a vmp session, s. Each of a fit's model runs replays the whole recording:
/// its length is the fit's cost. 3.5 s (7 s until the fits took most of the serve tests'
/// time) brings the three back within 0.3 %.
const VMP_MOTION_S: f64 = 3.5;

/// The motion of a Moog session, s: the base reports only its pose, at 60 Hz, in rows timed by
/// their arrival. With 3.5 s the friction's 1-σ was 3.7 % and one fit of three came back
/// 10 % off.
const MOOG_MOTION_S: f64 = 7.0;

/// The neutral hold between engaged and the motion, s.
const NEUTRAL_S: f64 = 0.5;

/// Drive the controller at `addr`: validate, engage, hold neutral for [`NEUTRAL_S`], then
/// `seconds` of motion on every axis (pose commands, which the controller turns into targets)
/// and a 0.5 s hold. Commands at 100 Hz.
fn vmp_session(addr: SocketAddr, n: usize, seconds: f64) -> VmpLive {
    let mut h = VmpLive::new(addr, n);
    let frame = Duration::from_millis(10);
    let t_start = Instant::now();
    h.send(Message::Poll);
    h.drain(Instant::now() + Duration::from_millis(200));
    h.send(Message::Engage);
    let mut next_frame = Instant::now();
    while h.state != Some(WireState::Engaged) {
        assert!(
            t_start.elapsed() < Duration::from_secs(30),
            "not engaged: {:?}, errors {:?}",
            h.state,
            h.errors
        );
        h.send(Message::Poll);
        next_frame += frame;
        h.drain(next_frame);
    }
    let t_engaged = Instant::now();
    // Within the drives' torque and speed (0.00 % of the ticks saturated, 0.08 % speed-limited
    // in a `vmp run` of the same motion): saturation hides the inertia and the friction.
    let amplitude = [0.012, 0.012, 0.01, 0.018, 0.018, 0.024];
    let mut sent = [0.0; 6];
    loop {
        let since = t_engaged.elapsed().as_secs_f64();
        if since > NEUTRAL_S + seconds + 0.5 {
            break;
        }
        let tau = since - NEUTRAL_S;
        let want: Vec<f64> = (0..6)
            .map(|i| {
                if (0.0..=seconds).contains(&tau) {
                    let z = if i == 2 {
                        hold(tau, seconds, 0.01)
                    } else {
                        0.0
                    };
                    excitation(tau, i, amplitude[i]) + z
                } else {
                    0.0
                }
            })
            .collect();
        let next = towards(&sent, &want, 0.015);
        sent.copy_from_slice(&next);
        h.send(Message::Pose(sent));
        next_frame += frame;
        h.drain(next_frame);
    }
    h
}

/// `vmp shadow --config CONFIG --real REAL --listen 127.0.0.1:0 --record REC ARGS…`.
pub(crate) fn shadow(
    config: &Path,
    real: SocketAddr,
    rec: &Path,
    args: &[&str],
) -> crate::shadow::Proc {
    let mut all = vec!["--listen", "127.0.0.1:0", "--record", rec.to_str().unwrap()];
    all.extend_from_slice(args);
    crate::shadow::Proc::shadow(config, &real.to_string(), &all, &["udp"])
}

/// The rows of the host's own log and of the shadow's recording agree (same `t`, same values)
/// where both have them: the host through the shadow sees what it sees directly.
fn same_rows(host: &Path, shadow: &Path, channels: &[&str]) -> usize {
    let (a, b) = (Table::read(host), Table::read(shadow));
    let (ta, tb) = (a.col("t"), b.col("t"));
    let mut common = 0;
    for ch in channels {
        let (va, vb) = (a.col(ch), b.col(ch));
        let mut j = 0;
        common = 0;
        for (i, t) in ta.iter().enumerate() {
            while j < tb.len() && tb[j] < *t {
                j += 1;
            }
            if j < tb.len() && tb[j] == *t {
                assert_eq!(va[i], vb[j], "{ch} at t = {t}");
                common += 1;
            }
        }
    }
    common
}

/// What a vmp session leaves: (shipped config, real config, the shadow's recording, the
/// daemon's own `--record`).
type VmpSession = (PathBuf, PathBuf, PathBuf, PathBuf);

/// The one vmp session both vmp tests read, recorded by whichever runs first (with [`LIVE`]
/// held): a second session would only repeat the first's checks.
fn vmp_live() -> &'static VmpSession {
    static SESSION: std::sync::OnceLock<VmpSession> = std::sync::OnceLock::new();
    SESSION.get_or_init(|| vmp_live_session(&tmpdir("fit-live-vmp")))
}

/// A vmp session through the shadow against the "real" T3R3 daemon.
fn vmp_live_session(dir: &Path) -> VmpSession {
    let t_test = Instant::now();
    let (shipped, real) = t3r3_configs(dir);
    let truth = dir.join("truth.csv");
    let d = Daemon::start(&real, &["--record", truth.to_str().unwrap()]);
    let rec = dir.join("shadow.csv");
    let sh = shadow(&shipped, d.udp, &rec, &[]);
    let live = vmp_session(sh.udp.expect("the shadow's udp"), 6, VMP_MOTION_S);
    let (st, _, err) = sh.stop();
    assert!(st.success(), "{err}");
    d.signal(libc::SIGTERM);
    let (status, daemon_err) = d.wait(Duration::from_secs(30));
    assert!(status.success(), "{daemon_err}");
    assert!(live.errors.is_empty(), "refused: {:?}", live.errors);
    let host_log = dir.join("host.csv");
    live.rec.write(&host_log);
    // (Not the targets: of two feedbacks of one tick, the shadow keeps the first, the host's log
    // the last, whose setpoint is the newer.)
    let common = same_rows(&host_log, &rec, &["thetam1", "tau3", "x", "yaw"]);
    eprintln!(
        "session: {} feedbacks, {} rows in the host's log, {common} of them in the shadow's, {:.1} s",
        live.feedbacks,
        live.rec.rows.len(),
        t_test.elapsed().as_secs_f64()
    );
    assert!(
        common * 10 > live.rec.rows.len() * 9,
        "{common} rows in common"
    );
    // Every setpoint a reply reported took effect two ticks after that reply's tick, but those
    // the daemon counted as applied late (published after their tick had started).
    let late = late_demands(&daemon_err);
    let lags = target_lags(&rec, &truth);
    let (on_time, total) = (
        lags.get(&2).copied().unwrap_or(0),
        lags.values().sum::<usize>(),
    );
    eprintln!(
        "new target in force this many ticks after the first row reporting it: {lags:?}; \
         the daemon applied {late} demand(s) late"
    );
    assert!(total as f64 > 40.0 * VMP_MOTION_S, "{lags:?}");
    assert!(
        lags.range(..2).next().is_none() && total - on_time <= late as usize,
        "{lags:?}, {late} late"
    );
    (shipped, real, rec, truth)
}

#[test]
fn a_live_vmp_controller_through_the_shadow_is_reproduced_by_its_own_file_two_ticks_late() {
    let _live = live_test();
    let t_test = Instant::now();
    let (_, real, rec, _) = vmp_live();
    // The latency check: a reply reports the tick k of its snapshot and the setpoint it has just
    // taken, which the drive applies from tick k + 2 on (DEMAND_DELAY_TICKS); with the real
    // machine's own file the recording is reproduced best two ticks after its rows (nothing
    // fitted: the figures "before"), and better than one tick or three after.
    let (code, out, err) = fit_real_file(real, rec, &[]);
    assert_eq!(code, Some(1), "nothing fitted: {out}\n{err}");
    assert!(
        out.contains("commands take effect 2.0000 ms (2.000 ticks) after their rows"),
        "{out}\n{err}"
    );
    let scan = out
        .lines()
        .find(|l| l.starts_with("note: --delay auto:"))
        .unwrap_or_else(|| panic!("no delay scan in {out}"));
    let scan = &scan[scan.find("√ΣNRMSE²: ").unwrap_or_else(|| panic!("{scan}"))..];
    let misfit = |at: &str| -> f64 {
        let rest = &scan[scan.find(at).unwrap_or_else(|| panic!("{at} in {scan}")) + at.len()..];
        rest.split_whitespace()
            .next()
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{scan}"))
    };
    let at: Vec<f64> = ["0.0000 ms ", "1.0000 ms ", "2.0000 ms ", "3.0000 ms "]
        .iter()
        .map(|d| misfit(d))
        .collect();
    eprintln!(
        "√ΣNRMSE² with the real file, 0 1 2 3 ticks after the rows: {at:?} %; test {:.1} s",
        t_test.elapsed().as_secs_f64()
    );
    assert!(at[2] < 0.8 * at[1] && at[2] < 0.8 * at[3], "{scan}");
}

#[test]
fn fit_recovers_a_live_vmp_controllers_friction_rotor_inertia_and_payload_within_5_pct() {
    let _live = live_test();
    let t_test = Instant::now();
    let (shipped, real, rec, _) = vmp_live();
    let dir = rec.parent().expect("the session's directory");
    // Scored from 0.2 s after the engaging ramp (its setpoints come from the controller's own
    // timer: a reply reports each only after it took effect, so the replay has them late).
    let table = Table::read(rec);
    let (t, state) = (table.col("t"), table.col("state"));
    let engaged = (0..t.len())
        .find(|&k| state[k] == 2.0)
        .map(|k| t[k])
        .expect("engaged in the recording");
    let from = format!("{}", engaged + 0.2);
    // The floor: the real machine's own file on this recording.
    let at_truth = real_file_floor(real, rec, &from);
    let fitted = dir.join("fitted.toml");
    let t_fit = Instant::now();
    let stdout = fit_from_shipped(
        shipped,
        rec,
        "plate.mass,actuators.reflected_inertia,actuators.viscous_friction",
        &from,
        &fitted,
    );
    let p = vmp::config::load(&fitted).expect("the fitted file loads");
    let vmp::config::Machine::Rotary(m) = &p.file.machine else {
        panic!("a rotary machine");
    };
    within("plate.mass", p.file.plate.mass, T3R3_REAL_MASS, &stdout);
    within(
        "actuators.reflected_inertia",
        m.actuators.reflected_inertia.expect("written"),
        T3R3_REAL_INERTIA,
        &stdout,
    );
    within(
        "actuators.viscous_friction",
        m.actuators.viscous_friction,
        T3R3_REAL_FRICTION,
        &stdout,
    );
    let (before, after) = fit_worst_channel(&stdout);
    eprintln!(
        "worst channel: {before} % with the shipped values, {after} % fitted, {at_truth} % with the real ones; fit {:.1} s, test {:.1} s",
        t_fit.elapsed().as_secs_f64(),
        t_test.elapsed().as_secs_f64()
    );
    assert!(after < 0.1 * before, "{stdout}");
    // As close as the real machine's own file comes (the encoder's counts, the engaging ramp
    // whose setpoints no reply times).
    assert!(after <= 1.5 * at_truth.max(0.0104), "{stdout}");
}

/// `vmp fit` of the real machine's own file on `rec`, nothing fitted (the figures "before"),
/// with `extra` arguments; printed.
fn fit_real_file(real: &Path, rec: &Path, extra: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec!["--max-iterations", "0", "--max-gap", "0.25"];
    args.extend_from_slice(extra);
    let out = vmp_fit_of(real, rec, "plate.mass", &args);
    eprintln!("with the real parameters:\n{}", out.1);
    out
}

/// The worst channel's NRMSE (%) of the real machine's own file on `rec`, scored from `from`:
/// the floor a fit can reach.
fn real_file_floor(real: &Path, rec: &Path, from: &str) -> f64 {
    let (_, out, _) = fit_real_file(real, rec, &["--from", from, "--jobs", "1"]);
    fit_worst_channel(&out).1
}

/// Fit `free` from the shipped file to `rec` (scored from `from`), written to `fitted`; it
/// must converge. Returns the report.
fn fit_from_shipped(shipped: &Path, rec: &Path, free: &str, from: &str, fitted: &Path) -> String {
    let (code, stdout, stderr) = vmp_fit_of(
        shipped,
        rec,
        free,
        &[
            "--max-gap",
            "0.25",
            "--max-iterations",
            "60",
            "--from",
            from,
            "--output",
            fitted.to_str().unwrap(),
            // One core: the other test thread's test (a daemon keeping real time) has the other.
            "--jobs",
            "1",
        ],
    );
    eprintln!("{stdout}");
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    stdout
}

/// How many ticks after its row each new target the host sent (rows engaged: the engaging
/// ramp's setpoints come from the controller's own timer, not with a reply) took effect in the
/// real daemon (its own `--record` file, the truth): lag in ticks → how many targets.
fn target_lags(rec: &Path, truth: &Path) -> std::collections::BTreeMap<i64, usize> {
    let live = Table::read(rec);
    let replay = Table::read(&truth.with_file_name("truth.replay.csv"));
    let (lt, l1, state) = (live.col("t"), live.col("target1"), live.col("state"));
    let (rt, r1) = (replay.col("t"), replay.col("m1"));
    let mut lags = std::collections::BTreeMap::<i64, usize>::new();
    for k in 1..lt.len() {
        if l1[k] == l1[k - 1] || state[k] != 2.0 || state[k - 1] != 2.0 {
            continue;
        }
        // The first tick of the truth at or after the row with that target value.
        if let Some(j) = (0..rt.len()).find(|&j| r1[j] == l1[k] && rt[j] >= lt[k] - 0.05) {
            let lag = ((rt[j] - lt[k]) * 1000.0).round() as i64;
            *lags.entry(lag).or_default() += 1;
        }
    }
    lags
}

/// The demands a daemon applied late, from its exit summary (`demands N (L applied late)`).
fn late_demands(stderr: &str) -> u64 {
    summary_number(stderr, " applied late)")
}

/// The number just before `word` on the first line of a daemon's exit summary that has it
/// (after a space or an opening parenthesis).
fn summary_number(stderr: &str, word: &str) -> u64 {
    let line = stderr
        .lines()
        .find(|l| l.contains(word))
        .unwrap_or_else(|| panic!("no `{word}` in the summary:\n{stderr}"));
    let head = &line[..line.find(word).unwrap_or(0)];
    head.rsplit([' ', '('])
        .next()
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no number before `{word}` in {line}"))
}

// ---------------------------------------------------------------------------------------------
// Moog 6DOF2000E

const MOOG_SERVER: &str = "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\n\
    tcp = []\nhttp = \"off\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\nrt_priority = 20\nnet_rt_priority = 10\n\
    [server.moog]\npower_up_s = 0.3\nengage_s = 0.5\npark_s = 0.5\nwatchdog_s = 1.0\n";

const MOOG_REAL_MASS: f64 = 680.0;
const MOOG_REAL_ROTOR_INERTIA: f64 = 1.3e-3;
const MOOG_REAL_FRICTION: f64 = 2.1e-3;

/// (shipped + server table, real + the same server table): the shipped file's own `[server]`
/// table (port 991 on every interface) is replaced by a loopback one.
fn moog_configs(dir: &Path) -> (PathBuf, PathBuf) {
    let text =
        std::fs::read_to_string(root().join("config/moog-6dof2000e.toml")).expect("moog toml");
    let platform = &text[..text.find("\n[server]\n").expect("a [server] table") + 1];
    let real = changed(
        platform,
        &[
            ("mass = 600.0", format!("mass = {MOOG_REAL_MASS:?}")),
            (
                "rotor_inertia = 1.1e-3",
                format!("rotor_inertia = {MOOG_REAL_ROTOR_INERTIA:e}"),
            ),
            (
                "viscous_friction = 1.5e-3",
                format!("viscous_friction = {MOOG_REAL_FRICTION:e}"),
            ),
        ],
    );
    write_pair(dir, "moog", (platform, &real), MOOG_SERVER)
}

/// A Moog session at 60 Hz: engage, hold neutral [`NEUTRAL_S`], `seconds` of motion on every
/// axis, hold 0.5 s. Each feedback is a row at the host's clock of its arrival; the targets are
/// the commanded pose's (the f32 values on the wire, through the platform's inverse kinematics,
/// as the base's dialect demands them). Returns the recording and the excitation's start (s).
/// `t0` is the clock of the rows.
fn moog_session(
    addr: SocketAddr,
    config: &Path,
    seconds: f64,
    t0: Instant,
) -> (LiveRecording, f64) {
    use vmp_protocol::moog::frame::{moog_to_vmp, vmp_to_moog};
    let platform = vmp::config::load(config).expect("the config loads");
    let heave_neutral = f64::from(vmp::client::moog::NEUTRAL_HEAVE);
    let host = vmp::client::moog::MoogHost::with_timeout(addr, Duration::from_millis(500))
        .expect("a host");
    host.engage(60.0).expect("ENGAGED");
    let sock = host.socket();
    let mut header = vec!["t".to_string()];
    header.extend(names("target", 6));
    header.extend(POSE.iter().map(|s| s.to_string()));
    header.push("state".into());
    let mut rec = LiveRecording::new(header);
    // Within the drives (0.2 % of the ticks torque-saturated in a `vmp run` of the motion).
    let amplitude = [0.025, 0.02, 0.015, 0.025, 0.025, 0.02];
    let t_engaged = t0.elapsed().as_secs_f64();
    let start = t_engaged + NEUTRAL_S;
    let mut sent = [0.0; 6];
    let mut buf = [0u8; 128];
    let mut k = 0u64;
    let t_loop = Instant::now();
    loop {
        let now = t0.elapsed().as_secs_f64();
        if now > start + seconds + 0.5 {
            break;
        }
        let tau = now - start;
        let want: Vec<f64> = (0..6)
            .map(|i| {
                if (0.0..=seconds).contains(&tau) {
                    let z = if i == 2 {
                        hold(tau, seconds, 0.015)
                    } else {
                        0.0
                    };
                    excitation(tau, i, amplitude[i]) + z
                } else {
                    0.0
                }
            })
            .collect();
        let next = towards(&sent, &want, 0.015);
        sent.copy_from_slice(&next);
        let wire = vmp_to_moog(&sent, heave_neutral).map(|v| v as f32);
        let commanded = moog_to_vmp(&wire.map(f64::from), heave_neutral);
        let targets = platform
            .kinematics
            .inverse(&commanded)
            .expect("the excitation is in reach");
        sock.send(&Command::new(Mcw::NewPosition, wire).to_bytes())
            .expect("send");
        if let Ok(len) = sock.recv(&mut buf) {
            let t = t0.elapsed().as_secs_f64();
            let fb = vmp_protocol::moog::parse_feedback(&buf[..len]).expect("a feedback");
            let pose = moog_to_vmp(&fb.values.map(f64::from), heave_neutral);
            let mut cells = targets;
            cells.extend(pose);
            cells.push(f64::from(fb.status & 0x0f));
            rec.push(t, cells);
        }
        pace(t_loop, k, 60.0);
        k += 1;
    }
    (rec, start)
}

/// The live tests one at a time, each from its session to the end of its fits: a "real"
/// daemon keeps real time only with a core to spare, and another live test's fit (a core of
/// its own) or session (a daemon, a shadow and a host) beside it takes that core. Regression:
/// with the vmp live fit back in CI, its fit ran beside the Moog test's sessions and the Moog
/// stand-in overran 2153, 3724 and 3848 of ~12 000 ticks in three sessions in a row (`.ci/run`,
/// a loaded 2-vCPU machine): the test fitted a stalled recording and failed.
static LIVE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Hold [`LIVE`] for the rest of the test (one that panicked holding it does not stop the
/// others).
pub(crate) fn live_test() -> std::sync::MutexGuard<'static, ()> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// One Moog session through the shadow against the "real" daemon on `real`, recorded to `rec`:
/// (the excitation's start on the shadow's clock, s; the daemon's physics overruns; its ticks).
fn moog_live_session(
    dir: &Path,
    shipped: &Path,
    real: &Path,
    rec: &Path,
    t_test: Instant,
) -> (f64, u64, u64) {
    let d = Daemon::start(real, &[]);
    // The base powers up and settles parked; the shadow's model does the same first.
    std::thread::sleep(Duration::from_secs(2));
    let sh = shadow(shipped, d.udp, rec, &["--model-boot", "2"]);
    let t_shadow = Instant::now();
    // The host's rows on (about) the shadow's clock: from the moment it announced itself.
    let (live, start) = moog_session(
        sh.udp.expect("the shadow's udp"),
        shipped,
        MOOG_MOTION_S,
        t_shadow,
    );
    let (st, _, err) = sh.stop();
    assert!(st.success(), "{err}");
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait(Duration::from_secs(30));
    assert!(status.success(), "{err}");
    live.write(&dir.join("host.csv"));
    let rows = Table::read(rec).rows.len();
    let (overruns, ticks) = overruns(&err);
    eprintln!(
        "session: {} rows in the host's log, {rows} in the shadow's, excitation from {start:.3} s, the base overran {overruns} of {ticks} ticks, {:.1} s",
        live.rows.len(),
        t_test.elapsed().as_secs_f64()
    );
    assert!(rows * 10 > live.rows.len() * 9, "{rows} rows recorded");
    (start, overruns, ticks)
}

/// (physics overruns, ticks) from a daemon's exit summary (`served S s: T ticks, O overruns`).
pub(crate) fn overruns(stderr: &str) -> (u64, u64) {
    (
        summary_number(stderr, " overruns in "),
        summary_number(stderr, " ticks, "),
    )
}

#[test]
fn fit_recovers_a_live_moog_bases_friction_rotor_inertia_and_payload_from_its_pose_within_5_pct() {
    let _live = live_test();
    let t_test = Instant::now();
    let dir = tmpdir("fit-live-moog");
    let (shipped, real) = moog_configs(&dir);
    let rec = dir.join("shadow.csv");
    // A Moog feedback says nothing of the controller's tick: the rows are timed by the shadow's
    // clock, which matches the real base's ticks only while it keeps real time, as a real
    // base does. A stand-in the loaded test machine stalled (physics overruns) is recorded
    // again, at most three times.
    let mut start = 0.0;
    for attempt in 1..=3 {
        let (s, overruns, ticks) = moog_live_session(&dir, &shipped, &real, &rec, t_test);
        start = s;
        if overruns * 100 <= ticks {
            break;
        }
        eprintln!(
            "session {attempt}: the stand-in base overran {overruns} of {ticks} ticks (the machine is loaded): recorded again"
        );
    }
    let from = format!("{}", start + 0.5);
    let at_truth = real_file_floor(&real, &rec, &from);

    let fitted = dir.join("fitted.toml");
    let t_fit = Instant::now();
    let stdout = fit_from_shipped(
        &shipped,
        &rec,
        "plate.mass,actuators.rotor_inertia,actuators.viscous_friction",
        &from,
        &fitted,
    );
    let p = vmp::config::load(&fitted).expect("the fitted file loads");
    let vmp::config::Machine::Linear(m) = &p.file.machine else {
        panic!("a linear machine");
    };
    within("plate.mass", p.file.plate.mass, MOOG_REAL_MASS, &stdout);
    within(
        "actuators.rotor_inertia",
        m.actuators.rotor_inertia.expect("written"),
        MOOG_REAL_ROTOR_INERTIA,
        &stdout,
    );
    within(
        "actuators.viscous_friction",
        m.actuators.viscous_friction,
        MOOG_REAL_FRICTION,
        &stdout,
    );
    let (before, after) = fit_worst_channel(&stdout);
    eprintln!(
        "worst channel: {before} % with the shipped values, {after} % fitted, {at_truth} % with the real ones; fit {:.1} s, test {:.1} s",
        t_fit.elapsed().as_secs_f64(),
        t_test.elapsed().as_secs_f64()
    );
    assert!(after < 0.2 * before, "{stdout}");
    assert!(after <= 3.0 * at_truth.max(0.01), "{stdout}");
}
