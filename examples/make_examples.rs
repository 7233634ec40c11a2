//! Writes the example command files in `examples/`:
//! `cargo run --example make_examples`.
//!
//! For each reference platform: a 22 s target file (`<p>_targets.csv`: 2 s at home, then a 1 s
//! fade-in into a motion in several axes at once, crank targets by IK) and a pose-form file
//! (`<p>_poses.csv`) with another multi-axis motion, and a demanding one for sweeps
//! (`t1r2_demanding.csv`). 100 Hz rows.

use std::f64::consts::TAU;
use std::fmt::Write as _;

use vmp::config;

/// A multi-sine in each axis: (amplitude, frequency Hz, phase) per axis.
type Motion = [(f64, f64, f64); 6];

fn pose_at(m: &Motion, t: f64) -> [f64; 6] {
    let fade = if t < 2.0 {
        0.0
    } else if t < 3.0 {
        let u = t - 2.0;
        u * u * (3.0 - 2.0 * u)
    } else {
        1.0
    };
    let mut p = [0.0; 6];
    for k in 0..6 {
        let (a, f, ph) = m[k];
        let tt = (t - 2.0).max(0.0);
        p[k] = fade * a * ((TAU * f * tt + ph).sin() - ph.sin());
    }
    p
}

fn write(path: &str, text: &str) {
    if let Err(e) = std::fs::write(path, text) {
        eprintln!("cannot write {path}: {e}");
        std::process::exit(1);
    }
    println!("wrote {path}");
}

fn main() {
    let plats = [
        ("t1r2", config::builtin::T1R2),
        ("t3r3", config::builtin::T3R3),
    ];
    for (name, text) in plats {
        let p = match config::parse(text, name) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let free = p.kinematics.free_axes();
        // The T1R2 reaches about half as far as the T3R3.
        let scale = if name == "t1r2" { 0.5 } else { 0.55 };
        let mask = |m: Motion| -> Motion {
            let mut m = m;
            for k in 0..6 {
                m[k].0 *= scale;
                if !free[k] {
                    m[k] = (0.0, 0.0, 0.0);
                }
            }
            m
        };
        // Targets: heave, roll, pitch (and on the 6-DoF also surge, sway, yaw) at once.
        let targets_motion = mask([
            (0.05, 0.31, 0.3),
            (0.05, 0.23, 1.1),
            (0.04, 0.5, 0.0),
            (0.10, 0.41, 0.7),
            (0.09, 0.29, 2.1),
            (0.12, 0.19, 1.4),
        ]);
        let poses_motion = mask([
            (0.06, 0.17, 0.0),
            (0.06, 0.37, 0.5),
            (0.05, 0.7, 1.0),
            (0.08, 0.6, 0.2),
            (0.08, 0.45, 1.7),
            (0.10, 0.27, 0.9),
        ]);
        let n = p.actuator_count();
        let mut tgt = String::from("t");
        for i in 1..=n {
            let _ = write!(tgt, ",m{i}");
        }
        tgt.push('\n');
        let mut pos = String::from("t,x,y,z,roll,pitch,yaw\n");
        for k in 0..=2200 {
            let t = k as f64 / 100.0;
            let q = match p.kinematics.inverse(&pose_at(&targets_motion, t)) {
                Ok(q) => q,
                Err(e) => {
                    eprintln!("{name} t={t}: {e}");
                    std::process::exit(1);
                }
            };
            let _ = write!(tgt, "{t:.2}");
            for a in q {
                let _ = write!(tgt, ",{a:.12}");
            }
            tgt.push('\n');
            let pp = pose_at(&poses_motion, t);
            let _ = write!(pos, "{t:.2}");
            for a in pp {
                let _ = write!(pos, ",{a:.9}");
            }
            pos.push('\n');
        }
        write(&format!("examples/{name}_targets.csv"), &tgt);
        write(&format!("examples/{name}_poses.csv"), &pos);
    }
    // A demanding T1R2 input for the torque sweep: fast heave and pitch at once.
    let mut d = String::from("t,x,y,z,roll,pitch,yaw\n");
    let m: Motion = [
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (0.04, 1.2, 0.0),
        (0.07, 0.9, 0.4),
        (0.06, 1.1, 1.3),
        (0.0, 0.0, 0.0),
    ];
    for k in 0..=1000 {
        let t = k as f64 / 100.0;
        let pp = pose_at(&m, t);
        let _ = write!(d, "{t:.2}");
        for a in pp {
            let _ = write!(d, ",{a:.9}");
        }
        d.push('\n');
    }
    write("examples/t1r2_demanding.csv", &d);
}
