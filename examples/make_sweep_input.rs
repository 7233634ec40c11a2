//! Writes `examples/t1r2_harsh.csv`, the input of the torque sweep
//! (`examples/t1r2_torque.sweep.toml`): `cargo run --release --example make_sweep_input`.
//!
//! `t1r2_demanding.csv` no longer saturates the reference 300 N·m motors at all, so a sweep for
//! the smallest torque that keeps up needs a harder input. This one is a 12 s pose file at
//! 100 Hz rows: 2 s at home, a 1 s fade-in, then heave, roll and pitch at once at 1.1–1.9 Hz
//! (a rough-road drive), with raised-cosine heave bumps (20 mm, 120 ms) at 5, 7.5 and 10 s.
//! It stays inside the T1R2's reach (IK checked for every row; the program fails otherwise).

use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;

use vmp::config;

/// (amplitude, frequency Hz, phase) per term.
const HEAVE: [(f64, f64, f64); 2] = [(0.025, 1.6, 0.0), (0.010, 1.9, 0.8)];
const ROLL: [(f64, f64, f64); 2] = [(0.055, 1.3, 0.4), (0.015, 1.7, 2.0)];
const PITCH: [(f64, f64, f64); 2] = [(0.055, 1.1, 1.3), (0.015, 1.5, 0.3)];
const BUMPS: [f64; 3] = [5.0, 7.5, 10.0];
const BUMP_HEIGHT: f64 = 0.020;
const BUMP_WIDTH: f64 = 0.12;

fn fade(t: f64) -> f64 {
    if t < 2.0 {
        0.0
    } else if t < 3.0 {
        let u = t - 2.0;
        u * u * (3.0 - 2.0 * u)
    } else {
        1.0
    }
}

fn sines(terms: &[(f64, f64, f64)], t: f64) -> f64 {
    let tt = (t - 2.0).max(0.0);
    terms
        .iter()
        .map(|&(a, f, ph)| a * ((TAU * f * tt + ph).sin() - ph.sin()))
        .sum()
}

fn bump(t: f64) -> f64 {
    BUMPS
        .iter()
        .map(|&t0| {
            let u = (t - t0) / BUMP_WIDTH;
            if (0.0..=1.0).contains(&u) {
                BUMP_HEIGHT * 0.5 * (1.0 - (2.0 * PI * u).cos())
            } else {
                0.0
            }
        })
        .sum()
}

fn main() {
    let p = match config::parse(config::builtin::T1R2, "t1r2") {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let mut out = String::from("t,x,y,z,roll,pitch,yaw\n");
    for k in 0..=1200 {
        let t = k as f64 / 100.0;
        let f = fade(t);
        let pose = [
            0.0,
            0.0,
            f * sines(&HEAVE, t) + bump(t),
            f * sines(&ROLL, t),
            f * sines(&PITCH, t),
            0.0,
        ];
        if let Err(e) = p.kinematics.inverse(&pose) {
            eprintln!("t = {t}: {e}");
            std::process::exit(1);
        }
        let _ = write!(out, "{t:.2}");
        for a in pose {
            let _ = write!(out, ",{a:.9}");
        }
        out.push('\n');
    }
    let path = "examples/t1r2_harsh.csv";
    if let Err(e) = std::fs::write(path, out) {
        eprintln!("cannot write {path}: {e}");
        std::process::exit(1);
    }
    println!("wrote {path}");
}
