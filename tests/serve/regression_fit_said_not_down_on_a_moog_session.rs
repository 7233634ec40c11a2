//! Issue 27: `vmp fit` on a shadowed Moog session that mixed motion with a fault, a reset,
//! pauses and a park said "converged …, but the misfit did not go down: nothing written", with
//! the payload 5 % off and a 1-σ of 0.04 %: it compared the misfits of different alignments,
//! scored the rows where the real base parked on its own, and took a misfit far above the
//! recording's noise for convergence.
//!
//! Made the same way, shorter: a `vmp serve` on the shipped Moog file with a heavier payload
//! stands in for the real base; a Moog host runs a session through `vmp shadow --record`: DOF
//! mode, engage, motion on every axis, an out-of-range command (FAULT 1, the base parks on its
//! own), RESET, a silent pause while idle, engage, motion, a silent pause while engaged (the
//! watchdog: FAULT 2), RESET, engage, motion, PARK. `vmp fit --free plate.mass` from the
//! shipped file scores only the engaged, settled rows, says how many and why, and brings the
//! payload back within 5 % with a 1-σ that covers its error; scored on every row instead, the
//! fault's spans do not reproduce, and it says so with their times.

use std::path::Path;
use std::time::{Duration, Instant};

use vmp::client::moog::MoogHost;
use vmp_protocol::moog::frame::vmp_to_moog;
use vmp_protocol::moog::{MachineState, Mcw};

use crate::common::vmp_fit_of;
use crate::fit_live::{changed, excitation, live_test, overruns, shadow, towards, write_pair};
use crate::serve_common::*;

/// The stand-in's payload (the shipped file says 600 kg).
const HEAVY_MASS: f64 = 690.0;

/// The test's Moog base: quick ramps, a 1 s watchdog, and a refused command parks it (FAULT 1).
const SERVER: &str = "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\n\
    tcp = []\nhttp = \"off\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\nrt_priority = 20\nnet_rt_priority = 10\n\
    [server.moog]\npower_up_s = 0.3\nengage_s = 0.5\npark_s = 0.5\nwatchdog_s = 1.0\n\
    range_fault_action = \"park\"\n";

/// A Moog host at 60 Hz that keeps the states it saw.
struct Session {
    host: MoogHost,
    t0: Instant,
    k: u64,
    states: Vec<MachineState>,
    sent: [f64; 6],
}

impl Session {
    fn frame(&mut self, mcw: Mcw, pose: [f64; 6]) -> Option<MachineState> {
        let wire =
            vmp_to_moog(&pose, f64::from(vmp::client::moog::NEUTRAL_HEAVE)).map(|v| v as f32);
        let fb = self.host.exchange(mcw, wire).expect("the shadow relays");
        pace(self.t0, self.k, 60.0);
        self.k += 1;
        let state = fb.map(|(fb, _)| MachineState::from_code(fb.status))?;
        if self.states.last() != Some(&state) {
            self.states.push(state);
        }
        Some(state)
    }

    /// Neutral frames of `mcw` then NEW POSITION until the base reports `want` (within 10 s).
    fn until(&mut self, want: MachineState, mcw: Mcw) {
        let t = Instant::now();
        let mut cmd = mcw;
        while self.frame(cmd, [0.0; 6]) != Some(want) {
            cmd = Mcw::NewPosition;
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "no {want:?}: {:?}",
                self.states
            );
        }
        self.sent = [0.0; 6];
    }

    /// Silence for `seconds`, then the pace again from now.
    fn pause(&mut self, seconds: f64) {
        std::thread::sleep(Duration::from_secs_f64(seconds));
        self.t0 = Instant::now();
        self.k = 0;
    }

    /// Engaged from IDLE (DOF mode, ENGAGE, the rise).
    fn engage(&mut self) {
        self.host.engage(60.0).expect("ENGAGED");
        self.t0 = Instant::now();
        self.k = 0;
        self.until(MachineState::Engaged, Mcw::NewPosition);
    }

    /// `seconds` of motion on every axis (the excitation from `offset` s on), then back to
    /// neutral over 0.4 s.
    fn motion(&mut self, seconds: f64, offset: f64) {
        let amplitude = [0.025, 0.02, 0.015, 0.025, 0.025, 0.02];
        let frames = (seconds * 60.0) as u64;
        for f in 0..frames + 24 {
            let tau = f as f64 / 60.0;
            let want: Vec<f64> = (0..6)
                .map(|i| {
                    let fade = ((seconds - tau) / 0.5).clamp(0.0, 1.0);
                    fade * excitation(tau + offset, i, amplitude[i])
                })
                .collect();
            let next = towards(&self.sent, &want, 0.015);
            self.sent.copy_from_slice(&next);
            let state = self.frame(Mcw::NewPosition, self.sent);
            assert_eq!(state, Some(MachineState::Engaged), "{:?}", self.states);
        }
    }
}

/// The session of the module's documentation through the shadow at `addr`.
fn session(addr: std::net::SocketAddr) -> Vec<MachineState> {
    let host = MoogHost::with_timeout(addr, Duration::from_millis(500)).expect("a host");
    let mut s = Session {
        host,
        t0: Instant::now(),
        k: 0,
        states: Vec::new(),
        sent: [0.0; 6],
    };
    s.engage();
    s.motion(2.0, 0.0);
    // Out of the envelope: refused, FAULT 1, parked by the base itself, then IDLE.
    s.frame(Mcw::NewPosition, [0.0, 0.0, 0.5, 0.0, 0.0, 0.0]);
    s.until(MachineState::Idle, Mcw::NewPosition);
    s.until(MachineState::Idle, Mcw::Reset);
    s.pause(1.2);
    s.engage();
    s.motion(2.0, 4.0);
    // Silent while engaged: the watchdog's FAULT 2 and its park; RESET when it is over.
    s.pause(1.4);
    s.until(MachineState::Fault2, Mcw::NewPosition);
    s.until(MachineState::Idle, Mcw::Reset);
    s.engage();
    s.motion(2.0, 8.0);
    s.until(MachineState::Idle, Mcw::Park);
    for _ in 0..20 {
        s.frame(Mcw::NewPosition, [0.0; 6]);
    }
    s.states
}

/// `key: value` of the fitted file's `[plate]` mass and the report's 1-σ of it.
fn mass_and_sigma(fitted: &Path, report: &str) -> (f64, f64) {
    let p = vmp::config::load(fitted).expect("the fitted file loads");
    let line = report
        .lines()
        .find(|l| l.starts_with("| plate.mass |"))
        .unwrap_or_else(|| panic!("no plate.mass row in\n{report}"));
    let sigma: f64 = line
        .split('|')
        .nth(4)
        .and_then(|c| c.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no 1-σ in `{line}`"));
    (p.file.plate.mass, sigma)
}

#[test]
fn a_moog_session_with_faults_pauses_and_a_park_fits_the_payload_on_its_engaged_rows() {
    let _live = live_test();
    let t_test = Instant::now();
    let dir = tmpdir("fit-moog-faults");
    let text =
        std::fs::read_to_string(root().join("config/moog-6dof2000e.toml")).expect("moog toml");
    let platform = &text[..text.find("\n[server]\n").expect("a [server] table") + 1];
    let real = changed(
        platform,
        &[("mass = 600.0", format!("mass = {HEAVY_MASS:?}"))],
    );
    let (shipped, real) = write_pair(&dir, "moog", (platform, &real), SERVER);
    let rec = dir.join("shadow.csv");
    // A stand-in the loaded machine stalled (over 1 % of its ticks overrun) is recorded again.
    for attempt in 1..=2 {
        let d = Daemon::start(&real, &[]);
        std::thread::sleep(Duration::from_secs(1));
        let sh = shadow(&shipped, d.udp, &rec, &["--model-boot", "1"]);
        let states = session(sh.udp.expect("the shadow's udp"));
        let (st, _, err) = sh.stop();
        assert!(st.success(), "{err}");
        d.signal(libc::SIGTERM);
        let (status, err) = d.wait(Duration::from_secs(30));
        assert!(status.success(), "{err}");
        for s in [
            MachineState::Fault1,
            MachineState::Fault2,
            MachineState::Parking,
        ] {
            assert!(states.contains(&s), "no {s:?} in {states:?}");
        }
        let (over, ticks) = overruns(&err);
        eprintln!(
            "session {attempt}: states {states:?}; the base overran {over} of {ticks} ticks; {:.1} s",
            t_test.elapsed().as_secs_f64()
        );
        if over * 100 <= ticks {
            break;
        }
    }
    let fitted = dir.join("fitted.toml");
    let t_fit = Instant::now();
    let (code, out, err) = vmp_fit_of(
        &shipped,
        &rec,
        "plate.mass",
        &[
            "--max-gap",
            "2",
            "--output",
            fitted.to_str().unwrap(),
            "--jobs",
            "1",
        ],
    );
    let fit_s = t_fit.elapsed().as_secs_f64();
    eprintln!("{out}\nfit {fit_s:.1} s");
    assert_eq!(code, Some(0), "{out}\n{err}");
    // The rows left out, counted by reason: the fault, idle and parking, their settling.
    let scored = out
        .lines()
        .find(|l| l.starts_with("note: scored "))
        .unwrap_or_else(|| panic!("no row count in\n{out}"));
    for why in ["`fault_1`", "`fault_2`", "`idle`", "`parking`", "settling"] {
        assert!(scored.contains(why), "{why} not in `{scored}`");
    }
    let (mass, sigma) = mass_and_sigma(&fitted, &out);
    let error = (mass - HEAVY_MASS).abs();
    eprintln!(
        "plate.mass fitted {mass} ± {sigma} kg, real {HEAVY_MASS} kg ({:+.2} %); test {:.1} s",
        100.0 * (mass - HEAVY_MASS) / HEAVY_MASS,
        t_test.elapsed().as_secs_f64()
    );
    assert!(error < 0.05 * HEAVY_MASS, "{out}");
    // The 1-σ does not claim a precision the error belies (issue 27: 0.32 kg, 36 kg off).
    assert!(error <= 4.0 * sigma + 0.005 * HEAVY_MASS, "{out}");

    // Every row scored, nothing fitted: the fault's and the parks' spans do not reproduce.
    let (code, out, err) = vmp_fit_of(
        &real,
        &rec,
        "plate.mass",
        &[
            "--max-gap",
            "2",
            "--all-states",
            "--max-iterations",
            "0",
            "--delay",
            "0.002",
            "--jobs",
            "1",
        ],
    );
    assert_eq!(code, Some(1), "{out}\n{err}");
    assert!(
        out.contains("does not reproduce the recording") && out.contains("what to try"),
        "{out}"
    );
    let table = Table::read(&rec);
    let (t, state) = (table.col("t"), table.col("state"));
    let named: Vec<(f64, f64)> = out
        .lines()
        .filter(|l| l.starts_with("  `"))
        .flat_map(|l| l.split("worst at ").nth(1).map(str::to_string))
        .flat_map(|spans| {
            spans
                .split(", ")
                .filter_map(|s| {
                    let (from, rest) = s.split_once('–')?;
                    let to = rest.split_whitespace().next()?;
                    Some((from.parse().ok()?, to.parse().ok()?))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(!named.is_empty(), "{out}");
    // Each span named has rows where the base was not engaged, or within a second of them.
    for (from, to) in &named {
        let near = (0..t.len()).any(|k| state[k] != 3.0 && t[k] >= from - 1.0 && t[k] <= to + 1.0);
        assert!(near, "{from}–{to} s: engaged throughout\n{out}");
    }
}
