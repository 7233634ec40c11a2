//! The simulated 6-UPS electric platform (config/moog-6dof2000e.toml): holding neutral,
//! following a trajectory, end stops, force and speed limits, determinism.

use crate::common;
use common::*;

use vmp::batch::run::{parse_commands, parse_commands_past_travel, simulate, RunOptions};
use vmp::config::{self, Platform};
use vmp::sim::{flags, Sim, Snapshot};

fn moog() -> Platform {
    config::load(&root().join("config/moog-6dof2000e.toml")).unwrap()
}

fn assert_sane(s: &Snapshot) {
    assert_sane_within(s, 0.1e-3);
}

/// Finite, and the joints hold together to within `joint` m.
fn assert_sane_within(s: &Snapshot, joint: f64) {
    let all = s
        .theta()
        .iter()
        .chain(s.measured())
        .chain(s.speed())
        .chain(s.torque())
        .chain(&s.pose)
        .chain(&s.twist)
        .chain(&s.specific_force)
        .chain(&s.angular_velocity);
    for x in all {
        assert!(
            x.is_finite(),
            "non-finite value in snapshot at t = {}",
            s.time
        );
    }
    assert!(
        s.rod_error < joint,
        "joint error {} m at t = {}",
        s.rod_error,
        s.time
    );
}

/// The published envelope (protocol/moog-6dof2000e.md §15 `envelope`), per axis (m, rad).
const ENVELOPE: [f64; 6] = [0.381, 0.381, 0.2286, 0.50605, 0.57585, 0.50605];

#[test]
fn holds_neutral_for_two_seconds_with_the_pose_the_fk_of_the_measured_lengths() {
    let p = moog();
    let mid = 0.5 * (p.drive().end_stops.0 + p.drive().end_stops.1);
    let mut sim = Sim::new(&p);
    assert!(
        sim.targets().iter().all(|&t| t == mid),
        "targets start at mid-stroke"
    );
    let mut last = None;
    let mut worst_sag: f64 = 0.0;
    for _ in 0..=2000 {
        let s = sim.tick().unwrap();
        assert_sane(&s);
        worst_sag = worst_sag.min(s.pose[2]);
        last = Some(s);
    }
    let s = last.unwrap();
    assert!((s.time - 2.0).abs() < 1e-12);
    let fk = p.kinematics.forward(s.measured(), &[0.0; 6]).unwrap();
    for k in 0..3 {
        let d = (fk[k] - s.pose[k]).abs();
        assert!(
            d < 0.05e-3,
            "axis {k}: pose vs FK of the measured lengths differ by {d} m"
        );
    }
    for k in 3..6 {
        let d = (fk[k] - s.pose[k]).abs().to_degrees();
        assert!(d < 0.005, "axis {k}: pose vs FK differ by {d}°");
    }
    for e in p.kinematics.rod_length_errors(s.theta(), &s.pose) {
        assert!(e.abs() < 0.05e-3, "leg length vs pose: {e} m");
    }
    // It sagged under 600 kg when the drives came on, and the integrators brought it back.
    assert!(
        worst_sag < -0.5e-3 && worst_sag > -5e-3,
        "sag {worst_sag} m"
    );
    for k in 0..3 {
        assert!(s.pose[k].abs() < 0.05e-3, "pose {:?}", s.pose);
    }
    for &l in s.theta() {
        assert!((l - mid).abs() < 0.05e-3, "actuator at {l} m");
    }
    // Holding the plate up: about 1.3 kN per actuator, the same on all six.
    for &f in s.torque() {
        assert!(f > 1000.0 && f < 1700.0, "holding force {f} N");
    }
    // The actuators do not spin about their own axes.
    for w in sim.strut_twists() {
        assert!(w.abs() < 1e-4, "twist {w} rad");
    }
    println!(
        "moog: after 2 s pose {:?}, joint error {:.2e} m, force {:.1} N, sag {:.3} mm",
        s.pose,
        s.rod_error,
        s.torque()[0],
        worst_sag * 1e3
    );
}

/// Sum of sines in all six axes at `scale` of the envelope, faded in over 1 s, 100 Hz rows.
fn trajectory(seconds: f64, scale: f64) -> String {
    let mut text = String::from("t,x,y,z,roll,pitch,yaw\n");
    let freqs = [0.31, 0.23, 0.41, 0.37, 0.29, 0.19];
    let rows = (seconds * 100.0) as usize;
    for r in 0..=rows {
        let t = r as f64 * 0.01;
        let fade = (t / 1.0).min(1.0);
        let v: Vec<String> = (0..6)
            .map(|k| {
                let w = std::f64::consts::TAU * freqs[k];
                format!("{}", scale * fade * ENVELOPE[k] * (w * t + k as f64).sin())
            })
            .collect();
        text.push_str(&format!("{t},{}\n", v.join(",")));
    }
    text
}

#[test]
fn follows_a_trajectory_inside_its_envelope() {
    let p = moog();
    let cmds = parse_commands(&trajectory(10.0, 0.25), "inline", &p).unwrap();
    let mut worst_lin: f64 = 0.0;
    let mut worst_ang: f64 = 0.0;
    let mut worst_joint: f64 = 0.0;
    let mut peak_force: f64 = 0.0;
    let summary = simulate(&p, &cmds, &RunOptions::default(), |s, row| {
        assert_sane(s);
        worst_joint = worst_joint.max(s.rod_error);
        for &f in s.torque() {
            peak_force = peak_force.max(f.abs());
        }
        if let (Some(r), true) = (row, s.time > 2.0) {
            let want = cmds.poses[r];
            for k in 0..3 {
                worst_lin = worst_lin.max((s.pose[k] - want[k]).abs());
            }
            for k in 3..6 {
                worst_ang = worst_ang.max((s.pose[k] - want[k]).abs());
            }
        }
        Ok(())
    })
    .unwrap();
    assert_eq!(summary.end_stop_ticks, 0);
    assert_eq!(
        summary.saturated_ticks, 0,
        "25 % of the envelope in all axes at once is within the drives"
    );
    assert!(worst_lin < 5e-3, "tracking error {worst_lin} m");
    assert!(
        worst_ang.to_degrees() < 0.5,
        "tracking error {}°",
        worst_ang.to_degrees()
    );
    println!(
        "moog trajectory: worst tracking {:.3} mm, {:.4}°, joint error {:.2e} m, peak force {:.0} N",
        worst_lin * 1e3,
        worst_ang.to_degrees(),
        worst_joint,
        peak_force
    );
}

#[test]
fn an_actuator_driven_into_its_end_stop_shows_the_flag_and_stays_sane() {
    let p = moog();
    let (lo, hi) = p.drive().end_stops;
    let mid = 0.5 * (lo + hi);
    // Actuator 1 commanded 5 cm beyond its extended stop, the others held at mid-stroke; then
    // back to mid-stroke.
    let text = format!(
        "t,m1,m2,m3,m4,m5,m6\n0,{mid},{mid},{mid},{mid},{mid},{mid}\n0.2,{},{mid},{mid},{mid},{mid},{mid}\n2.5,{mid},{mid},{mid},{mid},{mid},{mid}\n",
        hi + 0.05
    );
    let cmds = parse_commands_past_travel(&text, "inline", &p).unwrap();
    let mut flagged = 0;
    let mut longest: f64 = 0.0;
    let mut last = None;
    let mut worst_joint: f64 = 0.0;
    let mut impact_speed: f64 = 0.0;
    let summary = simulate(
        &p,
        &cmds,
        &RunOptions {
            duration: Some(4.5),
            every: 1,
        },
        |s, _| {
            // Hitting the stop at speed opens the joints by a fraction of a millimetre for a few
            // ticks (the solver's compliance under the impact), no more.
            assert_sane_within(s, 0.5e-3);
            worst_joint = worst_joint.max(s.rod_error);
            if s.flags()[0] & flags::AT_END_STOP != 0 {
                flagged += 1;
            }
            longest = longest.max(s.theta()[0]);
            if s.theta()[0] > hi - 0.01 {
                impact_speed = impact_speed.max(s.speed()[0]);
            }
            for (i, &f) in s.flags().iter().enumerate().skip(1) {
                assert_eq!(f & flags::AT_END_STOP, 0, "actuator {} flagged", i + 1);
            }
            last = Some(*s);
            Ok(())
        },
    )
    .unwrap();
    assert!(flagged > 500, "end-stop flag shown on {flagged} ticks");
    assert_eq!(summary.end_stop_ticks, flagged);
    // The stop holds: rapier enables a limit row once the limit is reached, so the actuator may
    // pass it by one tick's travel at the impact speed, and is pushed back from there.
    let dt = p.dt();
    assert!(
        longest < hi + impact_speed * dt + 0.2e-3,
        "actuator went to {longest} m, the stop is at {hi} m (impact at {impact_speed} m/s)"
    );
    assert!(impact_speed > 0.1, "it hit the stop at {impact_speed} m/s");
    assert!(longest > hi - 0.5e-3, "actuator reached only {longest} m");
    assert!(
        summary.saturated_ticks > 100,
        "pushing into the stop saturates the motor"
    );
    println!(
        "moog end stop: impact at {impact_speed:.3} m/s, longest {longest:.5} m (stop {hi} m), {flagged} ticks flagged, worst joint error {:.3} mm",
        worst_joint * 1e3
    );
    // Back at mid-stroke after the stop, and the plate level again.
    let s = last.unwrap();
    assert!((s.theta()[0] - mid).abs() < 0.5e-3, "{:?}", s.theta());
    for k in 0..6 {
        assert!(s.pose[k].abs() < 1e-3, "pose {:?}", s.pose);
    }
}

#[test]
fn a_large_step_saturates_the_force_and_meets_the_speed_limit() {
    let p = moog();
    let d = p.drive();
    let (lo, hi) = d.end_stops;
    let mid = 0.5 * (lo + hi);
    // All six extend by 0.25 m at once: a heave step of ≈ 0.3 m.
    let up = mid + 0.25;
    let text =
        format!("t,m1,m2,m3,m4,m5,m6\n0,{mid},{mid},{mid},{mid},{mid},{mid}\n0.2,{up},{up},{up},{up},{up},{up}\n");
    let cmds = parse_commands(&text, "inline", &p).unwrap();
    let mut peak_speed: f64 = 0.0;
    let mut last = None;
    let summary = simulate(
        &p,
        &cmds,
        &RunOptions {
            duration: Some(2.0),
            every: 1,
        },
        |s, _| {
            assert_sane(s);
            for (&v, &f) in s.speed().iter().zip(s.torque()) {
                peak_speed = peak_speed.max(v.abs());
                assert!(f.abs() <= d.effort_peak + 1e-9, "force {f} N");
                // The torque–speed curve: motoring force within F_peak·(1 − |v|/v_nl).
                if f * v > 0.0 {
                    assert!(
                        f.abs()
                            <= d.effort_peak * (1.0 - v.abs() / d.no_load_speed).max(0.0) + 1e-6
                    );
                }
            }
            last = Some(*s);
            Ok(())
        },
    )
    .unwrap();
    assert!(summary.saturated_ticks > 10, "{summary}");
    assert!(summary.speed_limited_ticks > 10, "{summary}");
    assert!(
        peak_speed < d.no_load_speed,
        "no faster than the no-load speed: {peak_speed} m/s"
    );
    assert!(
        peak_speed > 0.5 * d.no_load_speed,
        "the step is fast: {peak_speed} m/s"
    );
    let s = last.unwrap();
    for &l in s.theta() {
        assert!((l - up).abs() < 1e-3, "settled at {l} m, commanded {up} m");
    }
    println!(
        "moog step: peak speed {peak_speed:.3} m/s (no-load {:.3}), {summary}",
        d.no_load_speed
    );
}

#[test]
fn the_same_input_twice_gives_bit_identical_snapshots() {
    let p = moog();
    let cmds = parse_commands(&trajectory(3.0, 0.3), "inline", &p).unwrap();
    let run = || {
        let mut out: Vec<u64> = Vec::new();
        simulate(&p, &cmds, &RunOptions::default(), |s, _| {
            for x in s
                .theta()
                .iter()
                .chain(s.measured())
                .chain(s.torque())
                .chain(&s.pose)
            {
                out.push(x.to_bits());
            }
            out.extend(s.flags().iter().map(|&f| f as u64));
            Ok(())
        })
        .unwrap();
        out
    };
    let (a, b) = (run(), run());
    assert!(a.len() > 3000 * 24);
    assert!(a == b, "two runs differ");
}

#[test]
fn the_cli_run_is_byte_identical_twice() {
    let input = tmp("moog_traj.csv");
    std::fs::write(&input, trajectory(2.0, 0.3)).unwrap();
    let a = tmp("moog_det_a.csv");
    let b = tmp("moog_det_b.csv");
    for out in [&a, &b] {
        run_ok(&[
            "run",
            "--config",
            root().join("config/moog-6dof2000e.toml").to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ]);
    }
    let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(a.len() > 100_000);
    assert!(a == b, "outputs differ");
}
