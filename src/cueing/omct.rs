//! `vmp omct`: the Objective Motion Cueing Test (ICAO 9625, 4th ed.; Advani & Hosman 2006) —
//! the frequency response of the whole motion system (washout, IK, actuators, machine) measured
//! at the head.
//!
//! Ten input → output pairs ([`PAIRS`]) at twelve frequencies ([`frequencies`]: 0.1 to 15.85
//! rad/s, spaced by 10^0.2). A rotational input is the vehicle's angle θ(t) = A sin ωt (its
//! rate fed, the specific force at rest); a translational one is the specific force
//! f₀ + A sin ωt on that axis. The output is the head's specific force less rest, or its
//! rotation angle (the angular velocity's phasor over jω), fitted by least squares over whole
//! periods after the transient; gain and phase are its phasor over the input's. The amplitude
//! of each test is the largest (up to [`NOMINAL`]) whose predicted motion keeps every axis
//! within [`REACH_FRACTION`] of the machine's reach and every scaled signal and tilt rate within
//! [`LIMIT_FRACTION`] of its limit; what acted anyway is counted per test.
//!
//! On the ideal machine (the commanded pose followed exactly) the result is the washout's own
//! transfer function, [`expected`] (linearised at rest); the simulated machine's difference is
//! what the machine adds.

use nalgebra::Complex;
use rayon::prelude::*;

use super::cue::{self, IdealHead};
use super::filter::{self, sine_fit, FilterError};
use super::washout::Washout;
use crate::config::cueing::CueingSection;
use crate::config::Platform;
use crate::sim::{flags, Sim, SimError};

/// The axes, in the order of inputs and outputs: surge, sway, heave (specific force), roll,
/// pitch, yaw (rotation).
pub const AXES: [&str; 6] = ["surge", "sway", "heave", "roll", "pitch", "yaw"];

/// The ten pairs (input axis, output axis).
pub const PAIRS: [(usize, usize); 10] = [
    (4, 4),
    (3, 3),
    (5, 5),
    (0, 0),
    (1, 1),
    (2, 2),
    (4, 0),
    (3, 1),
    (0, 4),
    (1, 3),
];

/// The largest input: 1 m/s² of specific force, 0.1 rad of vehicle angle.
pub const NOMINAL: [f64; 2] = [1.0, 0.1];
/// The share of the machine's reach along an axis a test's predicted motion may use.
pub const REACH_FRACTION: f64 = 0.25;
/// The share of a washout limit a test's predicted signal may reach.
pub const LIMIT_FRACTION: f64 = 0.8;

/// The test's frequencies, rad/s: 0.1 · 10^(0.2 i), i = 0..12.
pub fn frequencies() -> [f64; 12] {
    std::array::from_fn(|i| 0.1 * 10f64.powf(0.2 * i as f64))
}

/// The name of a pair: `pitch→surge`.
pub fn pair_name((i, o): (usize, usize)) -> String {
    format!("{}→{}", AXES[i], AXES[o])
}

/// The washout's own response of a pair at ω (linearised at rest, no limit acting), with the
/// head at `sensor` (plate frame) and gravity `g`: output per unit input (m/s² per m/s², m/s²
/// per rad, rad per m/s² or rad per rad).
pub fn expected(
    c: &CueingSection,
    (i, o): (usize, usize),
    sensor: [f64; 3],
    g: f64,
    omega: f64,
) -> Complex<f64> {
    let s = Complex::new(0.0, omega);
    let tr = |a: usize| {
        let t = c.translational()[a];
        filter::translational(t.frequency, t.damping, t.return_frequency).at(omega)
    };
    let rot = |a: usize| {
        let r = c.rotational()[a];
        filter::rotational(r.order, r.frequency, r.damping).at(omega) * r.gain
    };
    let lp = filter::low_pass_2(c.tilt.frequency, c.tilt.damping).at(omega);
    let rz = sensor[2];
    // The tilt per unit specific force on a channel (pitch = −T f_x, roll = +T f_y).
    let tilt = |a: usize| lp * c.tilt.gain * c.translational()[a].gain;
    let one = Complex::new(1.0, 0.0);
    match (i, o) {
        (0, 0) => {
            let t = tilt(0);
            tr(0) * (c.surge.gain - g * t) + t * g - s * s * t * rz
        }
        (1, 1) => {
            let t = tilt(1);
            tr(1) * (c.sway.gain - g * t) + t * g - s * s * t * rz
        }
        (2, 2) => tr(2) * c.heave.gain,
        (a, b) if a == b => rot(a - 3),
        (4, 0) => rot(1) * ((tr(0) - one) * g + s * s * rz),
        (3, 1) => rot(0) * ((one - tr(1)) * g - s * s * rz),
        (0, 4) => -tilt(0),
        (1, 3) => tilt(1),
        _ => Complex::new(f64::NAN, f64::NAN),
    }
}

/// The washout's predicted motion per unit input of a pair at ω: the amplitude of each pose
/// axis and of the scaled signal and tilt rate against their limits (as a fraction of the
/// limit per unit input).
fn predicted(c: &CueingSection, (i, _): (usize, usize), g: f64, omega: f64) -> ([f64; 6], f64) {
    let s = Complex::new(0.0, omega);
    let mut pose = [0.0; 6];
    let mut of_limit: f64 = 0.0;
    let lp = filter::low_pass_2(c.tilt.frequency, c.tilt.damping).at(omega);
    let frac = |x: f64, limit: f64| if limit > 0.0 { x / limit } else { 0.0 };
    if i < 3 {
        let t = c.translational()[i];
        let g_tr = filter::translational(t.frequency, t.damping, t.return_frequency).at(omega);
        let tilt = if i < 2 {
            lp * c.tilt.gain * t.gain
        } else {
            Complex::new(0.0, 0.0)
        };
        pose[i] = (g_tr * (t.gain - g * tilt) / (s * s)).norm();
        if i < 2 {
            pose[if i == 0 { 4 } else { 3 }] = tilt.norm();
            of_limit = of_limit
                .max(frac((s * tilt).norm(), c.tilt.rate_limit))
                .max(frac(tilt.norm(), c.tilt.angle_limit));
        }
        of_limit = of_limit.max(frac(t.gain, t.limit));
    } else {
        let r = c.rotational()[i - 3];
        let h = filter::rotational(r.order, r.frequency, r.damping).at(omega) * r.gain;
        pose[i] = h.norm();
        if i < 5 {
            // The platform's angle tilts gravity into the translational channel.
            let a = if i == 3 { 1 } else { 0 };
            let t = c.translational()[a];
            let g_tr = filter::translational(t.frequency, t.damping, t.return_frequency).at(omega);
            pose[a] = (g_tr * g * h / (s * s)).norm();
        }
        of_limit = of_limit.max(frac(r.gain * omega, r.limit));
    }
    (pose, of_limit)
}

/// One test's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    pub pair: (usize, usize),
    pub omega: f64,
    pub amplitude: f64,
    /// The simulated machine's response (None when only the ideal one was run).
    pub machine: Option<Complex<f64>>,
    pub ideal: Complex<f64>,
    pub expected: Complex<f64>,
    /// Ticks of the measured window on which a washout limit acted, the pose was out of reach,
    /// an actuator was limited.
    pub washout_limited: u64,
    pub unreachable: u64,
    pub machine_limited: u64,
}

/// Why the test stopped.
#[derive(Debug, thiserror::Error)]
pub enum OmctError {
    #[error("the cueing filters cannot be built: {0}")]
    Filter(#[from] FilterError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("{pair} at {omega} rad/s: the response could not be fitted")]
    Fit { pair: String, omega: f64 },
}

/// The slowest time constant of the washout's filters, s.
fn slowest(c: &CueingSection) -> f64 {
    let mut rates = vec![c.tilt.frequency * c.tilt.damping.min(1.0)];
    for t in c.translational() {
        rates.push(t.frequency * t.damping.min(1.0));
        if t.return_frequency > 0.0 {
            rates.push(t.return_frequency);
        }
    }
    for r in c.rotational() {
        rates.push(
            r.frequency
                * if r.order == 2 {
                    r.damping.min(1.0)
                } else {
                    1.0
                },
        );
    }
    1.0 / rates.into_iter().fold(f64::INFINITY, f64::min)
}

/// The amplitude of a test: the largest up to [`NOMINAL`] within the reach and limit shares.
fn amplitude(platform: &Platform, pair: (usize, usize), g: f64, omega: f64) -> f64 {
    let c = &platform.file.cueing;
    let (pose, of_limit) = predicted(c, pair, g, omega);
    let reach = platform.kinematics.reach();
    let free = platform.kinematics.free_axes();
    let mut a = NOMINAL[usize::from(pair.0 >= 3)];
    for k in 0..6 {
        if free[k] && pose[k] > 0.0 {
            let room = reach[k][0].abs().min(reach[k][1].abs());
            a = a.min(REACH_FRACTION * room / pose[k]);
        }
    }
    if of_limit > 0.0 {
        a = a.min(LIMIT_FRACTION / of_limit);
    }
    a
}

/// Run one test: the washout driving the ideal machine and, if `machine`, the simulated one.
pub fn point(
    platform: &Platform,
    pair: (usize, usize),
    omega: f64,
    machine: bool,
) -> Result<Point, OmctError> {
    let c = &platform.file.cueing;
    let rate = platform.file.controller.rate_hz;
    let dt = platform.dt();
    let g = nalgebra::Vector3::from(platform.file.simulation.gravity).norm();
    let amp = amplitude(platform, pair, g, omega);
    let period = std::f64::consts::TAU / omega;
    let settle = 5.0 * slowest(c) + 0.5 * period;
    let window = (2.0 * period).max(5.0);
    let ticks = ((settle + window) * rate).ceil() as u64;
    let start = (settle * rate).ceil() as u64;
    let mut wash = Washout::new(c, g, dt)?;
    let mut ideal = IdealHead::new(platform);
    let mut sim = machine.then(|| Sim::new(platform));
    let kin = &platform.kinematics;
    let free = kin.free_axes();
    let (i, o) = pair;
    let n = (ticks - start) as usize;
    let (mut ts, mut yi, mut ym) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let (mut washout_limited, mut unreachable, mut machine_limited) = (0, 0, 0);
    for k in 0..ticks {
        let t = k as f64 * dt;
        // The held value over [t, t + dt) is the signal at the tick's middle (no hold delay).
        let tm = t + 0.5 * dt;
        let mut f = [0.0, 0.0, g];
        let mut w = [0.0; 3];
        if i < 3 {
            f[i] += amp * (omega * tm).sin();
        } else {
            w[i - 3] = amp * omega * (omega * tm).cos();
        }
        let mut cmd = wash.step(f, w);
        cue::mask(&mut cmd, &free);
        let measuring = k >= start;
        let out_of = |force: [f64; 3], rate: [f64; 3]| {
            if o < 3 {
                force[o] - if o == 2 { g } else { 0.0 }
            } else {
                rate[o - 3]
            }
        };
        let (idf, idw) = ideal.step(&cmd);
        if let Some(sim) = &mut sim {
            match kin.inverse(&cmd.pose) {
                Ok(q) => sim.set_targets(&q)?,
                Err(_) => unreachable += u64::from(measuring),
            }
            let s = sim.tick()?;
            if measuring {
                ym.push(out_of(s.specific_force_raw, s.angular_velocity_raw));
                machine_limited += u64::from(
                    s.any(flags::TORQUE_SATURATED | flags::SPEED_LIMITED | flags::AT_END_STOP),
                );
            }
        }
        if measuring {
            ts.push(t);
            yi.push(out_of(idf, idw));
            washout_limited += u64::from(cmd.limited);
        }
    }
    // Rotation outputs as angles: the rate's phasor over jω.
    let scale = if o >= 3 {
        Complex::new(0.0, omega)
    } else {
        Complex::new(1.0, 0.0)
    };
    let fit = |y: &[f64]| {
        sine_fit(&ts, y, omega)
            .map(|p| p / scale / amp)
            .ok_or_else(|| OmctError::Fit {
                pair: pair_name(pair),
                omega,
            })
    };
    let machine = if machine { Some(fit(&ym)?) } else { None };
    Ok(Point {
        pair,
        omega,
        amplitude: amp,
        machine,
        ideal: fit(&yi)?,
        expected: expected(c, pair, platform.file.sensor.position, g, omega),
        washout_limited,
        unreachable,
        machine_limited,
    })
}

/// The whole test: every pair at every frequency, spread over every core (each test its own
/// machine on one thread; the result is the same whatever the thread count).
pub fn run(platform: &Platform, machine: bool) -> Result<Vec<Point>, OmctError> {
    let jobs: Vec<((usize, usize), f64)> = PAIRS
        .iter()
        .flat_map(|&p| frequencies().map(move |w| (p, w)))
        .collect();
    jobs.par_iter()
        .map(|&(p, w)| point(platform, p, w, machine))
        .collect()
}

/// Gain and phase (degrees) of a response.
pub fn gain_phase(h: Complex<f64>) -> (f64, f64) {
    (h.norm(), h.arg().to_degrees())
}

/// The unit of a pair's gain.
pub fn unit((i, o): (usize, usize)) -> &'static str {
    match (i < 3, o < 3) {
        (true, true) => "m/s² per m/s²",
        (false, true) => "m/s² per rad",
        (true, false) => "rad per m/s²",
        (false, false) => "rad per rad",
    }
}

/// The table's header.
pub const HEADER: &str = "pair,omega_rad_s,amplitude,gain,phase_deg,ideal_gain,ideal_phase_deg,expected_gain,expected_phase_deg,washout_limited_ticks,unreachable_ticks,machine_limited_ticks";

/// One row of the table (the simulated machine's columns empty when it was not run).
pub fn row(p: &Point) -> String {
    let (ig, ip) = gain_phase(p.ideal);
    let (eg, ep) = gain_phase(p.expected);
    let (mg, mp) = match p.machine {
        Some(h) => {
            let (g, ph) = gain_phase(h);
            (g.to_string(), ph.to_string())
        }
        None => (String::new(), String::new()),
    };
    format!(
        "{},{},{},{mg},{mp},{ig},{ip},{eg},{ep},{},{},{}",
        pair_name(p.pair),
        p.omega,
        p.amplitude,
        p.washout_limited,
        p.unreachable,
        p.machine_limited
    )
}
