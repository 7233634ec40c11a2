//! The simulated reference platforms: holding home, following trajectories, end stops,
//! determinism.

use crate::common;
use common::*;

use vmp::batch::run::{
    parse_commands, parse_commands_past_travel, read_commands, simulate, RunOptions,
};
use vmp::config::{self, Platform};
use vmp::sim::{flags, Sim, Snapshot};

fn platform(name: &str) -> Platform {
    config::load(&root().join(format!("config/{name}.toml"))).unwrap()
}

fn assert_finite(s: &Snapshot) {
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
}

#[test]
fn after_two_seconds_at_home_pose_matches_fk_and_rods_keep_their_length() {
    for name in ["t1r2", "t3r3"] {
        let p = platform(name);
        let mut sim = Sim::new(&p);
        let mut last = None;
        for _ in 0..=2000 {
            let s = sim.tick().unwrap();
            assert_finite(&s);
            last = Some(s);
        }
        let s = last.unwrap();
        assert!((s.time - 2.0).abs() < 1e-12);
        let fk = p.kinematics.forward(s.theta(), &[0.0; 6]).unwrap();
        for k in 0..3 {
            let d = (fk[k] - s.pose[k]).abs();
            assert!(d < 0.05e-3, "{name} axis {k}: pose vs FK differ by {d} m");
        }
        for k in 3..6 {
            let d = (fk[k] - s.pose[k]).abs().to_degrees();
            assert!(d < 0.005, "{name} axis {k}: pose vs FK differ by {d}°");
        }
        assert!(s.rod_error < 0.05e-3, "{name}: rod error {} m", s.rod_error);
        for e in p.kinematics.rod_length_errors(s.theta(), &s.pose) {
            assert!(e.abs() < 0.05e-3, "{name}: rod length error {e} m");
        }
        // The integrators are pulling the platform back from its sag (the independent model
        // has the cranks at −2.8 mrad (T1R2) and −2.3 mrad (T3R3) at t = 2 s).
        for &q in s.theta() {
            assert!(q < 0.0 && q > -3.5e-3, "{name}: crank at {q} rad after 2 s");
        }
        println!(
            "{name}: rod error after 2 s {:.2e} m, pose {:?}",
            s.rod_error, s.pose
        );
    }
}

#[test]
fn rods_keep_their_length_along_the_example_trajectories() {
    for name in ["t1r2", "t3r3"] {
        let p = platform(name);
        for form in ["targets", "poses"] {
            let cmds =
                read_commands(&root().join(format!("examples/{name}_{form}.csv")), &p).unwrap();
            let mut worst: f64 = 0.0;
            let summary = simulate(&p, &cmds, &RunOptions::default(), |s, _| {
                assert_finite(s);
                worst = worst.max(s.rod_error);
                Ok(())
            })
            .unwrap();
            assert!(worst < 0.1e-3, "{name} {form}: rod error {worst} m");
            assert_eq!(summary.worst_rod_error, worst);
            assert_eq!(summary.ticks, 22001);
        }
    }
}

#[test]
fn pose_input_is_followed() {
    // Two seconds after the fade-in, the plate follows the commanded poses to within the lag of
    // the servo loop (about 1 cm on this motion), and on average much closer.
    let p = platform("t3r3");
    let cmds = read_commands(&root().join("examples/t3r3_poses.csv"), &p).unwrap();
    let mut worst: f64 = 0.0;
    let (mut sum, mut count) = (0.0, 0);
    simulate(&p, &cmds, &RunOptions::default(), |s, row| {
        if let (Some(r), true) = (row, s.time > 5.0) {
            let want = cmds.poses[r];
            for k in 0..3 {
                let e = (s.pose[k] - want[k]).abs();
                worst = worst.max(e);
                sum += e;
                count += 1;
            }
        }
        Ok(())
    })
    .unwrap();
    let mean = sum / count as f64;
    assert!(worst < 20e-3, "tracking error {worst} m");
    assert!(mean < 5e-3, "mean tracking error {mean} m");
}

#[test]
fn a_crank_driven_into_its_end_stop_shows_the_flag_and_stays_sane() {
    let p = platform("t3r3");
    // Motor 1 commanded to 100°: the stop at 80° holds it; the others stay at home.
    let text = "t,m1,m2,m3,m4,m5,m6\n0,0,0,0,0,0,0\n0.5,1.745,0,0,0,0,0\n3,0,0,0,0,0,0\n";
    let cmds = parse_commands_past_travel(text, "inline", &p).unwrap();
    let mut flagged = 0;
    let mut max_angle: f64 = 0.0;
    let summary = simulate(
        &p,
        &cmds,
        &RunOptions {
            duration: Some(5.0),
            every: 1,
        },
        |s, _| {
            assert_finite(s);
            if s.flags()[0] & flags::AT_END_STOP != 0 {
                flagged += 1;
            }
            max_angle = max_angle.max(s.theta()[0]);
            for (i, &f) in s.flags().iter().enumerate().skip(1) {
                assert_eq!(f & flags::AT_END_STOP, 0, "motor {} flagged", i + 1);
            }
            Ok(())
        },
    )
    .unwrap();
    assert!(flagged > 100, "end-stop flag shown on {flagged} ticks");
    assert!(
        max_angle.to_degrees() < 81.0,
        "crank went to {}°",
        max_angle.to_degrees()
    );
    assert!(
        max_angle.to_degrees() > 79.0,
        "crank reached only {}°",
        max_angle.to_degrees()
    );
    assert!(
        summary.saturated_ticks > 0,
        "pushing into the stop saturates the motor"
    );
    assert_eq!(summary.end_stop_ticks, flagged);
}

#[test]
fn a_large_step_saturates_and_speed_limits() {
    let p = platform("t1r2");
    let text = "t,m1,m2,m3\n0,0,0,0\n0.2,0.8,0.8,0.8\n";
    let cmds = parse_commands(text, "inline", &p).unwrap();
    let mut peak_speed: f64 = 0.0;
    let summary = simulate(
        &p,
        &cmds,
        &RunOptions {
            duration: Some(1.5),
            every: 1,
        },
        |s, _| {
            for (&w, &tau) in s.speed().iter().zip(s.torque()) {
                peak_speed = peak_speed.max(w.abs());
                assert!(tau.abs() <= 300.0 + 1e-9);
            }
            Ok(())
        },
    )
    .unwrap();
    assert!(summary.saturated_ticks > 10);
    assert!(summary.speed_limited_ticks > 10);
    assert!(
        peak_speed < 8.0,
        "no faster than the no-load speed: {peak_speed}"
    );
}

#[test]
fn the_same_input_twice_gives_byte_identical_output() {
    let a = tmp("det_a.csv");
    let b = tmp("det_b.csv");
    for out in [&a, &b] {
        run_ok(&[
            "run",
            "--config",
            root().join("config/t3r3.toml").to_str().unwrap(),
            "--input",
            root().join("examples/t3r3_poses.csv").to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--duration",
            "6",
        ]);
    }
    let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(a.len() > 1_000_000);
    assert!(a == b, "outputs differ");
}

#[test]
fn the_seat_mover_rolls_and_pitches_on_its_universal_joint() {
    let p = platform("smc3-2dof");
    assert_eq!(
        p.kinematics.free_axes(),
        [false, false, false, true, true, false]
    );
    let text = "t,x,y,z,roll,pitch,yaw\n0,0,0,0,0,0,0\n0.5,0,0,0,0.05,0.04,0\n";
    let cmds = parse_commands(text, "inline", &p).unwrap();
    let mut last = None;
    simulate(
        &p,
        &cmds,
        &RunOptions {
            duration: Some(3.0),
            every: 1,
        },
        |s, _| {
            assert_finite(s);
            // The universal joint holds the seat origin in place (to its compliance, a
            // fraction of a mm under the seat's weight) and yaw at 0.
            for k in [0, 1, 2, 5] {
                assert!(
                    s.pose[k].abs() < 5e-4,
                    "axis {k} moved to {} at t = {}",
                    s.pose[k],
                    s.time
                );
            }
            last = Some(*s);
            Ok(())
        },
    )
    .unwrap();
    let s = last.unwrap();
    assert!((s.pose[3] - 0.05).abs() < 2e-3, "roll {}", s.pose[3]);
    assert!((s.pose[4] - 0.04).abs() < 2e-3, "pitch {}", s.pose[4]);
    let fk = p.kinematics.forward(s.theta(), &[0.0; 6]).unwrap();
    // FK assumes the joint holds the seat origin exactly; its sag (< 0.05 mm over a 0.38 m
    // lever) is the difference.
    assert!(
        (fk[3] - s.pose[3]).abs() < 2e-4 && (fk[4] - s.pose[4]).abs() < 2e-4,
        "{fk:?} vs {:?}",
        s.pose
    );
}

/// Regression: a vmp host read the twist's z as +1.6 mm/s with the T3R3 at rest (the seat
/// mover's pitch rate as 0.86 mrad/s): the twist was the plate body's velocity after the step,
/// which carries the solver's position corrections against the sag under gravity, not motion.
/// Now the twist is the pose's own rate: at rest it averages what the pose moves by (the sag
/// recovering, ~0.04 mm/s), and in motion it is the pose's derivative.
#[test]
fn the_twist_at_rest_is_the_poses_rate_not_the_solvers_correction() {
    for name in ["t3r3", "t1r2", "smc3-2dof", "moog-6dof2000e"] {
        let p = platform(name);
        let mut sim = Sim::new(&p);
        let dt = sim.dt();
        let snaps: Vec<Snapshot> = (0..4000).map(|_| sim.tick().unwrap()).collect();
        let rest = &snaps[2000..];
        let n = rest.len() as f64;
        let first = &rest[0].pose;
        let last = &rest[rest.len() - 1].pose;
        let span = (rest.len() - 1) as f64 * dt;
        for k in 0..6 {
            let mean = rest.iter().map(|s| s.twist[k]).sum::<f64>() / n;
            // The pose's own mean rate over the same ticks (linear axes; small angles).
            let rate = (last[k] - first[k]) / span;
            assert!(
                (mean - rate).abs() < 1e-4,
                "{name}: twist[{k}] averages {mean:e} at rest, the pose moves at {rate:e}"
            );
        }
    }
    // In motion (the T3R3 example trajectory, several axes at once), the twist's linear part
    // is the derivative of the position: against the central difference of the pose.
    let p = platform("t3r3");
    let cmds = read_commands(&root().join("examples/t3r3_targets.csv"), &p).unwrap();
    let mut out = Vec::new();
    simulate(&p, &cmds, &RunOptions::default(), |s, _| {
        out.push(*s);
        Ok(())
    })
    .unwrap();
    // (RMS over the run: at a target step the acceleration jumps, and a backward difference
    // and a central one differ there for a tick or two.)
    let dt = p.dt();
    let (mut err2, mut v2) = (0.0f64, 0.0f64);
    for w in out.windows(3) {
        for k in 0..3 {
            let central = (w[2].pose[k] - w[0].pose[k]) / (2.0 * dt);
            err2 += (w[1].twist[k] - central).powi(2);
            v2 += central.powi(2);
        }
    }
    let (err, v) = (err2.sqrt(), v2.sqrt());
    assert!(v > 0.0, "the trajectory moves");
    assert!(
        err < 0.01 * v,
        "twist vs the pose's rate: RMS {err:e} of {v:e}"
    );
}
