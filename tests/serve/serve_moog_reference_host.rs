//! A reference Moog host against the real binary over UDP, as existing host programs behave:
//! DOF mode, NEW POSITION at 60 Hz with neutral values, START, position words held until
//! ENGAGED, a gentle ramp into a motion, a trajectory, PARK, wait for IDLE. The state sequence
//! must be exactly IDLE → STANDBY → ENGAGED → PARKING → IDLE; then a silent host trips the
//! watchdog (FAULT 2) and RESET brings the base back to IDLE.

use crate::serve_common;

use serve_common::*;
use std::time::{Duration, Instant};

const START: u32 = 175;
const ST_FAULT_2: u32 = 9;

#[test]
fn start_ramp_follow_park_wait_for_idle_then_watchdog_and_reset() {
    let dir = tmpdir("refhost");
    let d = Daemon::start(&write_config(&dir, &moog_server("")), &[]);
    let host = Host::new(d.udp);
    let mut states: Vec<u32> = Vec::new();
    let mut note = |s: u32| {
        if states.last() != Some(&s) {
            states.push(s);
        }
    };
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut frame = |mcw: u32, v: [f32; 6]| {
        let fb = host.send(mcw, v);
        pace(t0, k, 60.0);
        k += 1;
        fb
    };

    // Power-up → IDLE, streaming neutral.
    let mut fb = frame(NEW_POSITION, NEUTRAL);
    while fb.state() != ST_IDLE {
        assert!(t0.elapsed() < Duration::from_secs(10), "no IDLE: {fb:?}");
        fb = frame(NEW_POSITION, NEUTRAL);
    }
    note(fb.state());
    frame(DOF_MODE, NEUTRAL);
    // START, then the position words stay at neutral until ENGAGED.
    note(frame(START, NEUTRAL).state());
    while fb.state() != ST_ENGAGED {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "not ENGAGED in 20 s: {fb:?}"
        );
        fb = frame(NEW_POSITION, NEUTRAL);
        note(fb.state());
    }

    // Ramp gently (20 mm/s in heave, 1°/s in roll) to 30 mm up and 3° of roll, then follow a
    // 0.5 Hz heave sine; the feedback (from the physics) follows with a lag, never jumps.
    let ramp_frames = 90; // 1.5 s
    let mut prev = fb.heave();
    // Between two feedbacks the heave moves by at most what the motion can in the time between
    // them (≤ 63 mm/s here, bounded at 100 mm/s) plus 2 mm: a frame delayed by a busy machine
    // is no jump, a platform that leaps is.
    let mut prev_at = Instant::now();
    let mut no_jump = |fb: &Fb, prev: f32| {
        let dt = prev_at.elapsed().as_secs_f32();
        prev_at = Instant::now();
        let step = (fb.heave() - prev).abs();
        assert!(
            step < 0.002 + 0.1 * dt,
            "feedback jumped {step} m in {dt} s: {fb:?}"
        );
    };
    let mut worst_lag: f32 = 0.0;
    for i in 0..=ramp_frames {
        let u = i as f32 / ramp_frames as f32;
        let mut v = NEUTRAL;
        v[2] = NEUTRAL_HEAVE - 0.03 * u;
        v[0] = 3f32.to_radians() * u;
        let fb = frame(NEW_POSITION, v);
        note(fb.state());
        no_jump(&fb, prev);
        prev = fb.heave();
        worst_lag = worst_lag.max((fb.heave() - v[2]).abs());
    }
    for i in 0..120 {
        let t = i as f32 / 60.0;
        let mut v = NEUTRAL;
        v[2] = NEUTRAL_HEAVE - 0.03 + 0.02 * (std::f32::consts::TAU * 0.5 * t).sin();
        v[0] = 3f32.to_radians();
        let fb = frame(NEW_POSITION, v);
        note(fb.state());
        no_jump(&fb, prev);
        prev = fb.heave();
        worst_lag = worst_lag.max((fb.heave() - v[2]).abs());
        assert!(
            (fb.values[0] - v[0]).abs() < 0.01,
            "roll {:?} vs {}",
            fb.values[0],
            v[0]
        );
    }
    assert!(
        worst_lag < 0.01,
        "feedback lags the command by {worst_lag} m"
    );
    assert!(worst_lag > 0.0, "the feedback is the physics', not an echo");

    // PARK and wait for IDLE, streaming the last position.
    let mut v = NEUTRAL;
    v[2] = NEUTRAL_HEAVE - 0.03;
    fb = frame(PARK, v);
    note(fb.state());
    while fb.state() != ST_IDLE {
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "not IDLE after PARK: {fb:?}"
        );
        fb = frame(NEW_POSITION, NEUTRAL);
        note(fb.state());
    }
    assert_eq!(
        fb.io & IO_BASE_AT_HOME,
        IO_BASE_AT_HOME,
        "BASE AT HOME when parked: {fb:?}"
    );
    assert_eq!(
        states,
        vec![ST_IDLE, ST_STANDBY, ST_ENGAGED, ST_PARKING, ST_IDLE],
        "state sequence"
    );

    // Engage again, then fall silent: the watchdog trips, FAULT 2, the base parks.
    host.engage();
    std::thread::sleep(Duration::from_millis(400));
    let t1 = Instant::now();
    let mut fb = host.send(NEW_POSITION, NEUTRAL);
    while fb.state() != ST_FAULT_2 {
        assert!(t1.elapsed() < Duration::from_secs(10), "no FAULT 2: {fb:?}");
        std::thread::sleep(Duration::from_millis(200));
        fb = host.send(NEW_POSITION, NEUTRAL);
    }
    assert_ne!(fb.faults & F_WATCHDOG, 0, "{fb:?}");
    // RESET recovers from FAULT 2 (once parked) back to IDLE.
    let t2 = Instant::now();
    loop {
        let fb = host.send(RESET, NEUTRAL);
        if fb.state() == ST_IDLE {
            assert_eq!(
                fb.faults & F_WATCHDOG,
                0,
                "RESET clears the watchdog bit: {fb:?}"
            );
            break;
        }
        assert!(
            t2.elapsed() < Duration::from_secs(10),
            "RESET did not recover: {fb:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait(Duration::from_secs(10));
    assert!(status.success(), "{err}");
}

/// The shipped Moog base (config/moog-6dof2000e.toml) with its `[server]` table made
/// test-unique: loopback port 0, no metrics line, a 1 s power-up and park, and the heave
/// convention `convention`.
fn shipped_moog(dir: &std::path::Path, convention: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join("config/moog-6dof2000e.toml")).expect("moog");
    let at = text.find("\n[server]\n").expect("a [server] table");
    let path = dir.join("moog.toml");
    let server = format!(
        "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\ntcp = []\n\
         metrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\n\n[server.moog]\n\
         heave_convention = \"{convention}\"\npower_up_s = 1.0\nengage_s = 1.0\npark_s = 1.0\n"
    );
    std::fs::write(&path, format!("{}\n{server}", &text[..at])).expect("write config");
    path
}

/// Stream `frame` at 60 Hz for `secs` s; every reply.
fn stream(host: &Host, mcw: u32, v: [f32; 6], secs: f64) -> Vec<Fb> {
    let t0 = Instant::now();
    (0..(secs * 60.0) as u64)
        .map(|k| {
            let fb = host.send(mcw, v);
            pace(t0, k, 60.0);
            fb
        })
        .collect()
}

/// Until `state` (with BASE AT HOME when `home`), streaming NEW POSITION `v`, within 20 s.
fn until(host: &Host, state: u32, home: bool, v: [f32; 6]) -> Fb {
    let t0 = Instant::now();
    let mut k = 0;
    loop {
        let fb = host.send(NEW_POSITION, v);
        if fb.state() == state && (!home || fb.io & IO_BASE_AT_HOME != 0) {
            return fb;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "not {state}: {fb:?}"
        );
        pace(t0, k, 60.0);
        k += 1;
    }
}

/// At rest with BASE AT HOME for 0.5 s, the heave reads `expect` within ±5 mm, the other DOFs
/// near 0.
fn assert_parked_at(host: &Host, v: [f32; 6], expect: f32, when: &str) {
    until(host, ST_IDLE, true, v);
    // Let the plate come to rest on its servo (the sag after the ramp goes in ~1 s).
    stream(host, NEW_POSITION, v, 1.5);
    for fb in stream(host, NEW_POSITION, v, 0.5) {
        assert_eq!(fb.state(), ST_IDLE, "{when}: {fb:?}");
        assert_ne!(fb.io & IO_BASE_AT_HOME, 0, "{when}: BASE AT HOME: {fb:?}");
        assert!(
            (fb.heave() - expect).abs() < 0.005,
            "{when}: parked heave {} m, expected {expect} ± 0.005: {fb:?}",
            fb.heave()
        );
        for (i, x) in fb.values.iter().enumerate().filter(|(i, _)| *i != 2) {
            assert!(
                x.abs() < 0.005,
                "{when}: DOF {i} = {x} while parked: {fb:?}"
            );
        }
    }
}

/// Regression: the parked Moog base read heave +0.1659 m (settled convention) / +0.3945 m
/// (neutral) because the model parked 0.39 m below neutral, near the actuators' retracted
/// stops. The fact sheet's settled position is the bottom of the heave stroke: a parked base
/// at rest reads 0 (settled) and +0.2286 m (neutral, z down), after the power-up homing and
/// after a PARK; and from there the published envelope is still reached (heave top and
/// bottom, pitch both ways).
#[test]
fn parked_moog_base_reads_the_bottom_of_the_heave_stroke_in_both_conventions() {
    for (convention, neutral_heave, parked_heave) in
        [("settled", -0.2286f32, 0.0f32), ("neutral", 0.0, 0.2286)]
    {
        let dir = tmpdir(&format!("parked-{convention}"));
        let d = Daemon::start(&shipped_moog(&dir, convention), &[]);
        let host = Host::new(d.udp);
        let mut neutral = [0.0f32; 6];
        neutral[2] = neutral_heave;
        assert_parked_at(&host, neutral, parked_heave, "after power-up");
        if convention == "neutral" {
            drop(d);
            continue;
        }
        // Engage at neutral, then walk (10 mm or 0.01 rad a frame, inside the step limit) to
        // each end of the heave stroke and of the pitch range, and back.
        host.send(DOF_MODE, neutral);
        let fb = host.send(ENGAGE, neutral);
        assert_eq!(fb.state(), ST_STANDBY, "ENGAGE from park: {fb:?}");
        until(&host, ST_ENGAGED, false, neutral);
        // (axis in the Moog order, the limit about neutral, the tolerance of the reading)
        for (axis, limit, tol) in [(2usize, 0.2286f32, 0.005f32), (1, 0.57585, 0.005)] {
            for sign in [-1.0f32, 1.0] {
                // (Just inside: the nearest f32 to 0.57585 is above the f64 limit the dialect
                // checks against.)
                let end = neutral[axis] + sign * (limit - 1e-6);
                let steps = (limit / 0.01).ceil() as usize;
                let mut v = neutral;
                let (mut t0, mut j) = (Instant::now(), 0);
                for k in 0..=2 * steps {
                    let f = if k <= steps { k } else { 2 * steps - k } as f32 / steps as f32;
                    v[axis] = neutral[axis] + f * (end - neutral[axis]);
                    if k == steps {
                        // Hold at the end of the range until the plate is there (under 1.5 s
                        // on an idle machine; a loaded one's debug physics takes longer: held
                        // on for up to 15 s), a quarter of a second at a time.
                        let hold = Instant::now();
                        let mut held = stream(&host, NEW_POSITION, v, 0.25);
                        while held
                            .last()
                            .is_some_and(|fb| (fb.values[axis] - end).abs() >= tol)
                            && hold.elapsed() < Duration::from_secs(15)
                        {
                            held = stream(&host, NEW_POSITION, v, 0.25);
                        }
                        let fb = held.last().expect("replies");
                        assert_eq!(fb.faults, 0, "at {axis} = {end}: {fb:?}");
                        assert_eq!(fb.state(), ST_ENGAGED, "at {axis} = {end}: {fb:?}");
                        assert!(
                            (fb.values[axis] - end).abs() < tol,
                            "DOF {axis} reached {} for {end}: {fb:?}",
                            fb.values[axis]
                        );
                        (t0, j) = (Instant::now(), 0);
                    }
                    let fb = host.send(NEW_POSITION, v);
                    assert_eq!(fb.faults, 0, "walking DOF {axis} at {v:?}: {fb:?}");
                    pace(t0, j, 60.0);
                    j += 1;
                }
            }
        }
        // PARK: back at the bottom of the stroke, at home.
        let fb = host.send(PARK, neutral);
        assert_eq!(fb.state(), ST_PARKING, "{fb:?}");
        assert_parked_at(&host, neutral, parked_heave, "after PARK");
        drop(d);
    }
}
