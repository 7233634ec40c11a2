//! Writes the vehicle logs of `vmp cue` in `examples/`:
//! `cargo run --example make_vehicle_logs`.
//!
//! Each log is `t,fx,fy,fz,p,q,r` at 100 Hz: the specific force (m/s²) and angular velocity
//! (rad/s) at the driver's or pilot's head, vehicle axes (x forward, y left, z up; at rest
//! fz = +9.81), from a simple vehicle model with every manoeuvre eased in and out (smoothstep):
//!
//! - `car.vehicle.csv` (32 s): 2 s at rest, accelerating at 3 m/s² from 2 s, braking at 7 m/s²
//!   from 8 s, a lane change (one period of a 3 m/s² sine over 3 s) at 20 m/s from 13 s,
//!   a 5 m/s² left-hand corner at 20 m/s (yaw rate a / v) from 19 s, a kerb strike (a 60 ms
//!   heave and roll pulse) at 29 s; body roll 0.6° per m/s² of lateral acceleration and pitch
//!   0.4° per m/s² of longitudinal, with the gravity component they put in fx and fy.
//! - `aircraft.vehicle.csv` (40 s): 2 s at rest, the take-off roll at 2.5 m/s² with runway
//!   rumble, rotation at 3 °/s nose up from 25 s to 9°, lift-off at 1.15 g, then a climb through
//!   light turbulence (sums of incommensurate sines in fz, p, q, r: deterministic).

use std::f64::consts::TAU;
use std::fmt::Write as _;

const G: f64 = 9.81;
const RATE: f64 = 100.0;

/// 0 before `a`, 1 after `b`, the smoothstep between.
fn ease(t: f64, a: f64, b: f64) -> f64 {
    let u = ((t - a) / (b - a)).clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// A plateau from `a` to `b`, eased in and out over `ramp` seconds.
fn plateau(t: f64, a: f64, b: f64, ramp: f64) -> f64 {
    ease(t, a, a + ramp) - ease(t, b, b + ramp)
}

/// A deterministic noise: a sum of incommensurate sines, RMS about `amp`.
fn noise(t: f64, amp: f64, seed: f64) -> f64 {
    let freqs = [0.7, 1.3, 2.9, 4.1, 6.7];
    let s: f64 = freqs
        .iter()
        .enumerate()
        .map(|(i, f)| (TAU * f * t + seed * (i as f64 + 1.0) * 1.7).sin())
        .sum();
    amp * s * (2.0 / freqs.len() as f64).sqrt()
}

/// A sampled signal's derivative by central differences.
fn derivative(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            (x[b] - x[a]) * RATE / (b - a).max(1) as f64
        })
        .collect()
}

type Row = [f64; 7];

fn car() -> Vec<Row> {
    let n = (32.0 * RATE) as usize + 1;
    let t: Vec<f64> = (0..n).map(|i| i as f64 / RATE).collect();
    let speed = 20.0;
    let ax: Vec<f64> = t
        .iter()
        .map(|&t| 3.0 * plateau(t, 2.0, 5.0, 0.5) - 7.0 * plateau(t, 8.0, 10.0, 0.4))
        .collect();
    let ay: Vec<f64> = t
        .iter()
        .map(|&t| {
            let lane = if (13.0..16.0).contains(&t) {
                3.0 * (TAU * (t - 13.0) / 3.0).sin()
            } else {
                0.0
            };
            lane + 5.0 * plateau(t, 19.0, 25.0, 1.0)
        })
        .collect();
    // Body attitude (roll toward the outside of the turn, pitch nose down under braking).
    let roll: Vec<f64> = ay.iter().map(|a| -0.6_f64.to_radians() * a).collect();
    let pitch: Vec<f64> = ax.iter().map(|a| -0.4_f64.to_radians() * a).collect();
    let kerb: Vec<f64> = t
        .iter()
        .map(|&t| {
            let u = (t - 29.0) / 0.06;
            if (0.0..1.0).contains(&u) {
                (std::f64::consts::PI * u).sin()
            } else {
                0.0
            }
        })
        .collect();
    let (p, q) = (derivative(&roll), derivative(&pitch));
    (0..n)
        .map(|i| {
            // f = a + Rᵀ(0, 0, g), R = Ry(pitch)·Rx(roll).
            let (sr, cr) = roll[i].sin_cos();
            let (sp, cp) = pitch[i].sin_cos();
            [
                t[i],
                ax[i] - G * sp,
                ay[i] + G * cp * sr,
                G * cp * cr + 12.0 * kerb[i],
                p[i] + 0.8 * kerb[i],
                q[i],
                ay[i] / speed,
            ]
        })
        .collect()
}

fn aircraft() -> Vec<Row> {
    let n = (40.0 * RATE) as usize + 1;
    let t: Vec<f64> = (0..n).map(|i| i as f64 / RATE).collect();
    // Nose up is negative pitch (y points left).
    let pitch: Vec<f64> = t
        .iter()
        .map(|&t| -9.0_f64.to_radians() * ease(t, 25.0, 28.0))
        .collect();
    let q = derivative(&pitch);
    (0..n)
        .map(|i| {
            let t = t[i];
            let roll_on = ease(t, 2.0, 3.0) * (1.0 - ease(t, 26.0, 27.0));
            let air = ease(t, 27.0, 29.0);
            let ax = 2.5 * plateau(t, 2.0, 30.0, 2.0);
            let lift = 0.15 * G * plateau(t, 26.5, 29.0, 1.0);
            let rumble = roll_on * noise(t * 3.0, 0.4, 1.0);
            let turb = air * noise(t, 0.8, 2.0);
            let sp = pitch[i].sin();
            let cp = pitch[i].cos();
            [
                t,
                ax - G * sp,
                air * noise(t, 0.25, 3.0),
                G * cp + lift + rumble + turb,
                air * noise(t, 0.03, 4.0),
                q[i] + air * noise(t, 0.02, 5.0),
                air * noise(t, 0.015, 6.0),
            ]
        })
        .collect()
}

fn write(path: &str, rows: &[Row]) {
    let mut s = String::from("t,fx,fy,fz,p,q,r\n");
    for r in rows {
        let cells: Vec<String> = r.iter().map(|x| format!("{x:.6}")).collect();
        let _ = writeln!(s, "{}", cells.join(","));
    }
    if let Err(e) = std::fs::write(path, s) {
        eprintln!("cannot write {path}: {e}");
        std::process::exit(1);
    }
    println!("wrote {path}");
}

fn main() {
    write("examples/car.vehicle.csv", &car());
    write("examples/aircraft.vehicle.csv", &aircraft());
}
