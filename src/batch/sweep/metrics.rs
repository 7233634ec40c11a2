//! The figures of one run, accumulated tick by tick, and the summary columns they fill.
//!
//! Per actuator i (1-based) and overall, over every tick of the run (t = 0 to the duration):
//!
//! | column | unit | meaning |
//! |---|---|---|
//! | `track_rms{i}`, `track_max{i}` | rad | RMS and max of \|target − measured\| (encoder angle) |
//! | `tau_peak{i}`, `tau_rms{i}` | N·m | peak \|torque\| and RMS torque |
//! | `sat_pct{i}` | % | ticks with the torque saturated (PID demand above the peak) |
//! | `speed_pct{i}` | % | ticks with the torque cut by the torque–speed curve |
//! | `endstop_ticks{i}` | ticks | ticks within 0.2° of an end stop |
//! | `endstop_hits{i}` | entries | times the crank came to an end stop (entries into that state) |
//! | `omega_peak{i}` | rad/s | peak \|crank speed\| |
//!
//! Overall: `track_rms` (over all actuators and ticks), `track_max`, `tau_peak`, `tau_rms`,
//! `saturated_pct` and `speed_limited_pct` (ticks with *any* actuator so — the figure
//! `vmp run` prints), `endstop_ticks` (ticks with any actuator at a stop), `endstop_hits` (sum
//! of the actuators' entries), `omega_peak`; then
//!
//! - `pose_pos_rms`, `pose_pos_max` (m): distance of the plate origin from the commanded
//!   position; `pose_ang_rms`, `pose_ang_max` (rad): angle of the rotation between the
//!   commanded and the actual orientation. The commanded pose is the input row in force (a
//!   step function; before the first row, home), so these include the platform's lag. Pose
//!   inputs only (empty for target inputs).
//! - `unreachable`: pose rows the variant's IK refused (0 unless `unreachable = "hold"`).
//! - `lin_acc_peak` (m/s²), `ang_acc_peak` (rad/s²): peak plate acceleration at the plate
//!   origin, from the twist by differences over one tick.
//! - `rod_err_max` (m): the largest rod-length error (the model's own accuracy).

use nalgebra::UnitQuaternion;

use crate::kinematics::Pose;
use crate::sim::{flags, Snapshot, MAX_ACTUATORS};

/// Running sums of one run.
#[derive(Debug, Clone)]
pub struct Metrics {
    n: usize,
    dt: f64,
    pub ticks: u64,
    track_sq: [f64; MAX_ACTUATORS],
    track_max: [f64; MAX_ACTUATORS],
    tau_sq: [f64; MAX_ACTUATORS],
    tau_max: [f64; MAX_ACTUATORS],
    sat: [u64; MAX_ACTUATORS],
    speed: [u64; MAX_ACTUATORS],
    stop: [u64; MAX_ACTUATORS],
    hits: [u64; MAX_ACTUATORS],
    omega_max: [f64; MAX_ACTUATORS],
    sat_any: u64,
    speed_any: u64,
    stop_any: u64,
    prev_stop: [bool; MAX_ACTUATORS],
    pose_ticks: u64,
    pos_sq: f64,
    pos_max: f64,
    ang_sq: f64,
    ang_max: f64,
    prev_twist: Option<[f64; 6]>,
    lin_acc_max: f64,
    ang_acc_max: f64,
    rod_max: f64,
    pub unreachable: u64,
}

impl Metrics {
    pub fn new(n: usize, dt: f64) -> Metrics {
        Metrics {
            n,
            dt,
            ticks: 0,
            track_sq: [0.0; MAX_ACTUATORS],
            track_max: [0.0; MAX_ACTUATORS],
            tau_sq: [0.0; MAX_ACTUATORS],
            tau_max: [0.0; MAX_ACTUATORS],
            sat: [0; MAX_ACTUATORS],
            speed: [0; MAX_ACTUATORS],
            stop: [0; MAX_ACTUATORS],
            hits: [0; MAX_ACTUATORS],
            omega_max: [0.0; MAX_ACTUATORS],
            sat_any: 0,
            speed_any: 0,
            stop_any: 0,
            prev_stop: [false; MAX_ACTUATORS],
            pose_ticks: 0,
            pos_sq: 0.0,
            pos_max: 0.0,
            ang_sq: 0.0,
            ang_max: 0.0,
            prev_twist: None,
            lin_acc_max: 0.0,
            ang_acc_max: 0.0,
            rod_max: 0.0,
            unreachable: 0,
        }
    }

    /// Add one tick; `commanded` is the pose in force (pose inputs).
    pub fn add(&mut self, s: &Snapshot, commanded: Option<&Pose>) {
        self.ticks += 1;
        for i in 0..self.n {
            let e = (s.target[i] - s.measured[i]).abs();
            self.track_sq[i] += e * e;
            self.track_max[i] = self.track_max[i].max(e);
            let tau = s.torque[i].abs();
            self.tau_sq[i] += tau * tau;
            self.tau_max[i] = self.tau_max[i].max(tau);
            let f = s.flags[i];
            if f & flags::TORQUE_SATURATED != 0 {
                self.sat[i] += 1;
            }
            if f & flags::SPEED_LIMITED != 0 {
                self.speed[i] += 1;
            }
            let at_stop = f & flags::AT_END_STOP != 0;
            if at_stop {
                self.stop[i] += 1;
                if !self.prev_stop[i] {
                    self.hits[i] += 1;
                }
            }
            self.prev_stop[i] = at_stop;
            self.omega_max[i] = self.omega_max[i].max(s.speed[i].abs());
        }
        if s.any(flags::TORQUE_SATURATED) {
            self.sat_any += 1;
        }
        if s.any(flags::SPEED_LIMITED) {
            self.speed_any += 1;
        }
        if s.any(flags::AT_END_STOP) {
            self.stop_any += 1;
        }
        if let Some(c) = commanded {
            let d = ((s.pose[0] - c[0]).powi(2)
                + (s.pose[1] - c[1]).powi(2)
                + (s.pose[2] - c[2]).powi(2))
            .sqrt();
            let qc = UnitQuaternion::from_euler_angles(c[3], c[4], c[5]);
            let qa = UnitQuaternion::from_euler_angles(s.pose[3], s.pose[4], s.pose[5]);
            let q = (qc.inverse() * qa).into_inner();
            let a = 2.0 * q.imag().norm().atan2(q.w.abs());
            self.pose_ticks += 1;
            self.pos_sq += d * d;
            self.pos_max = self.pos_max.max(d);
            self.ang_sq += a * a;
            self.ang_max = self.ang_max.max(a);
        }
        if let Some(p) = self.prev_twist {
            let norm = |k: usize| {
                (((s.twist[k] - p[k]).powi(2)
                    + (s.twist[k + 1] - p[k + 1]).powi(2)
                    + (s.twist[k + 2] - p[k + 2]).powi(2))
                .sqrt())
                    / self.dt
            };
            self.lin_acc_max = self.lin_acc_max.max(norm(0));
            self.ang_acc_max = self.ang_acc_max.max(norm(3));
        }
        self.prev_twist = Some(s.twist);
        self.rod_max = self.rod_max.max(s.rod_error);
    }

    fn pct(&self, k: u64) -> f64 {
        if self.ticks == 0 {
            0.0
        } else {
            100.0 * k as f64 / self.ticks as f64
        }
    }

    fn rms(sum_sq: f64, count: u64) -> f64 {
        if count == 0 {
            0.0
        } else {
            (sum_sq / count as f64).sqrt()
        }
    }

    /// Overall `track_rms`.
    pub fn track_rms(&self) -> f64 {
        Self::rms(
            self.track_sq[..self.n].iter().sum(),
            self.ticks * self.n as u64,
        )
    }

    /// Append the metric cells, in [`columns`] order.
    pub fn write_cells(&self, out: &mut Vec<String>, pose_input: bool) {
        let n = self.n;
        let f = |x: f64| x.to_string();
        for i in 0..n {
            out.extend([
                f(Self::rms(self.track_sq[i], self.ticks)),
                f(self.track_max[i]),
                f(self.tau_max[i]),
                f(Self::rms(self.tau_sq[i], self.ticks)),
                f(self.pct(self.sat[i])),
                f(self.pct(self.speed[i])),
                self.stop[i].to_string(),
                self.hits[i].to_string(),
                f(self.omega_max[i]),
            ]);
        }
        let all = self.ticks * n as u64;
        let max = |a: &[f64]| a.iter().cloned().fold(0.0, f64::max);
        out.extend([
            f(self.track_rms()),
            f(max(&self.track_max[..n])),
            f(max(&self.tau_max[..n])),
            f(Self::rms(self.tau_sq[..n].iter().sum(), all)),
            f(self.pct(self.sat_any)),
            f(self.pct(self.speed_any)),
            self.stop_any.to_string(),
            self.hits[..n].iter().sum::<u64>().to_string(),
            f(max(&self.omega_max[..n])),
        ]);
        if pose_input {
            out.extend([
                f(Self::rms(self.pos_sq, self.pose_ticks)),
                f(self.pos_max),
                f(Self::rms(self.ang_sq, self.pose_ticks)),
                f(self.ang_max),
            ]);
        } else {
            out.extend(std::iter::repeat_n(String::new(), 4));
        }
        out.extend([
            self.unreachable.to_string(),
            f(self.lin_acc_max),
            f(self.ang_acc_max),
            f(self.rod_max),
        ]);
    }
}

/// The per-actuator metric names, in order.
pub const PER_ACTUATOR: [&str; 9] = [
    "track_rms",
    "track_max",
    "tau_peak",
    "tau_rms",
    "sat_pct",
    "speed_pct",
    "endstop_ticks",
    "endstop_hits",
    "omega_peak",
];

/// The overall metric names, in order.
pub const OVERALL: [&str; 17] = [
    "track_rms",
    "track_max",
    "tau_peak",
    "tau_rms",
    "saturated_pct",
    "speed_limited_pct",
    "endstop_ticks",
    "endstop_hits",
    "omega_peak",
    "pose_pos_rms",
    "pose_pos_max",
    "pose_ang_rms",
    "pose_ang_max",
    "unreachable",
    "lin_acc_peak",
    "ang_acc_peak",
    "rod_err_max",
];

/// The metric columns for `n` actuators.
pub fn columns(n: usize) -> Vec<String> {
    let mut c = Vec::new();
    for i in 1..=n {
        c.extend(PER_ACTUATOR.iter().map(|m| format!("{m}{i}")));
    }
    c.extend(OVERALL.iter().map(|m| m.to_string()));
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap(tick: u64, flag: u8, twist_z: f64) -> Snapshot {
        let mut s = Snapshot::blank(tick, 2, tick as f64 * 1e-3);
        s.flags[0] = flag;
        s.twist[2] = twist_z;
        s.target[1] = 0.01 * tick as f64;
        s.torque[1] = -(tick as f64);
        s
    }

    fn cell(m: &Metrics, pose: bool, name: &str) -> String {
        let mut c = Vec::new();
        m.write_cells(&mut c, pose);
        let cols = columns(2);
        assert_eq!(c.len(), cols.len());
        c[cols.iter().position(|x| x == name).unwrap()].clone()
    }

    #[test]
    fn end_stops_count_ticks_and_entries_and_the_rest_adds_up() {
        let stop = flags::AT_END_STOP;
        let sat = flags::TORQUE_SATURATED;
        let mut m = Metrics::new(2, 1e-3);
        // Flags of actuator 1 over 5 ticks; the plate's heave speed steps by 0.002 m/s at tick 3.
        for (k, f) in [0, stop, stop | sat, 0, stop].into_iter().enumerate() {
            let vz = if k >= 3 { 0.002 } else { 0.0 };
            m.add(
                &snap(k as u64, f, vz),
                Some(&[0.0, 0.0, 0.0, 0.1, 0.0, 0.0]),
            );
        }
        assert_eq!(cell(&m, true, "endstop_ticks1"), "3");
        assert_eq!(cell(&m, true, "endstop_hits1"), "2");
        assert_eq!(cell(&m, true, "endstop_hits"), "2");
        assert_eq!(cell(&m, true, "endstop_ticks2"), "0");
        assert_eq!(cell(&m, true, "sat_pct1"), "20");
        assert_eq!(cell(&m, true, "saturated_pct"), "20");
        // Actuator 2: errors 0, .01, .02, .03, .04; torque magnitudes 0..4.
        assert_eq!(cell(&m, true, "track_max2").parse::<f64>().unwrap(), 0.04);
        let rms: f64 = cell(&m, true, "track_rms2").parse().unwrap();
        assert!((rms - (0.003f64 / 5.0).sqrt()).abs() < 1e-15, "{rms}");
        assert_eq!(cell(&m, true, "tau_peak"), "4");
        // 0.002 m/s in one 1 ms tick: 2 m/s².
        let acc: f64 = cell(&m, true, "lin_acc_peak").parse().unwrap();
        assert!((acc - 2.0).abs() < 1e-12, "{acc}");
        // Commanded roll 0.1 rad, plate level: 0.1 rad of angle error, no position error.
        let ang: f64 = cell(&m, true, "pose_ang_max").parse().unwrap();
        assert!((ang - 0.1).abs() < 1e-12, "{ang}");
        assert_eq!(cell(&m, true, "pose_pos_max"), "0");
        // Target inputs: the pose cells are empty.
        assert_eq!(cell(&m, false, "pose_ang_max"), "");
    }
}
