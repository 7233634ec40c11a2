//! `vmp cue`: a vehicle log through the washout, the machine and the perception models, one
//! row per controller tick, and the scores.
//!
//! Each tick: the vehicle row in force goes into the washout, whose pose drives the simulated
//! machine through IK exactly as a host's poses do (a pose out of reach is refused and the last
//! reachable targets stay, as a controller does; counted), then `Sim::tick`; beside it the ideal
//! machine follows the commanded pose exactly. The head's specific force and angular velocity
//! are read at the `[sensor]` point of both (the simulated one's virtual IMU before its filter;
//! the ideal one's by the same definition: the change of the point's velocity over the last
//! tick), and the perception models turn the vehicle's and each machine's into what a rider
//! would perceive.
//!
//! Output columns: `t`; the vehicle's `veh_fx, veh_fy, veh_fz, veh_p, veh_q, veh_r`; the
//! commanded pose `cmd_x … cmd_yaw`; the pose reached `x, y, z, roll, pitch, yaw`; delivered
//! at the head `head_fx … head_r` (simulated) and `ideal_fx … ideal_r`; perceived
//! `perc_veh_*`, `perc_head_*`, `perc_ideal_*` (specific force less rest, and rate); `limits`
//! (bits: 1 a washout limit, 2 the pose out of reach, 4 an actuator limited); `theta1..N`,
//! `target1..N` (what `vmp view` draws the machine from).

use std::io::{self, Write};

use nalgebra::Vector3;

use super::filter::FilterError;
use super::perception::{self, Perceiver};
use super::score::{Scorer, Scores};
use super::vehicle::Vehicle;
use super::washout::{self, Command, Washout};
use crate::batch::run::tick_of;
use crate::config::Platform;
use crate::kinematics::Kinematics;
use crate::recording::number;
use crate::sim::{flags, Sim, SimError, Snapshot};

/// Bits of the `limits` column.
pub mod limits {
    /// A washout limit acted (a scaled signal clipped, the tilt's rate or angle).
    pub const WASHOUT: u8 = 1;
    /// The commanded pose was out of the machine's reach: the last reachable targets stayed.
    pub const UNREACHABLE: u8 = 2;
    /// An actuator was torque-saturated, speed-limited or at an end stop.
    pub const MACHINE: u8 = 4;
}

/// Why a cue run stopped.
#[derive(Debug, thiserror::Error)]
pub enum CueError {
    #[error("the cueing filters cannot be built: {0}")]
    Filter(#[from] FilterError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("cannot write the output: {0}")]
    Write(#[from] io::Error),
}

/// The ideal machine's head: the commanded motion followed exactly, read at the sensor point
/// as the simulated IMU reads it.
#[derive(Debug, Clone)]
pub struct IdealHead {
    sensor: Vector3<f64>,
    gravity: Vector3<f64>,
    dt: f64,
    prev: Option<Vector3<f64>>,
}

impl IdealHead {
    pub fn new(platform: &Platform) -> IdealHead {
        IdealHead {
            sensor: Vector3::from(platform.file.sensor.position),
            gravity: Vector3::from(platform.file.simulation.gravity),
            dt: platform.dt(),
            prev: None,
        }
    }

    /// The head's specific force and angular velocity (plate axes) at this tick.
    pub fn step(&mut self, c: &Command) -> ([f64; 3], [f64; 3]) {
        let r = washout::rotation(&c.pose);
        let w = washout::world_rate(c.euler_rates, c.pose[4], c.pose[5]);
        let v = Vector3::from(c.velocity) + w.cross(&(r * self.sensor));
        let a = match self.prev {
            Some(p) => (v - p) / self.dt,
            None => Vector3::zeros(),
        };
        self.prev = Some(v);
        let f = r.transpose() * (a - self.gravity);
        let w = r.transpose() * w;
        ([f.x, f.y, f.z], [w.x, w.y, w.z])
    }
}

/// How far from home the actuators are at `q`: the largest excursion over the travel on its
/// side (1 = at the edge of the travel).
pub fn workspace(kin: &Kinematics, home: &[f64], q: &[f64]) -> f64 {
    q.iter()
        .zip(home)
        .zip(kin.limits())
        .map(|((&q, &h), &(lo, hi))| {
            if q >= h {
                (q - h) / (hi - h)
            } else {
                (h - q) / (h - lo)
            }
        })
        .fold(0.0, f64::max)
}

/// Figures of a finished cue run.
#[derive(Debug, Clone, PartialEq)]
pub struct CueReport {
    pub ticks: u64,
    pub simulated_s: f64,
    /// The simulated machine's scores.
    pub machine: Scores,
    /// The washout alone on the ideal machine.
    pub ideal: Scores,
    /// Ticks a washout limit acted.
    pub washout_limited_ticks: u64,
    /// % of ticks the tilt coordination's roll or pitch rate was above that axis's rotation
    /// threshold.
    pub tilt_rate_above_pct: f64,
}

impl CueReport {
    /// Every score as a named column: the washout's, then the simulated machine's (`cue_`),
    /// then the ideal one's (`ideal_`).
    /// `None`: no value (a delay not found), whose cell is `none` ([`super::score::cell`]).
    pub fn columns(&self) -> Vec<(String, Option<f64>)> {
        let mut out = vec![
            (
                "cue_washout_limited_ticks".to_string(),
                Some(self.washout_limited_ticks as f64),
            ),
            (
                "cue_tilt_rate_pct".to_string(),
                Some(self.tilt_rate_above_pct),
            ),
            (
                "cue_machine_limited_ticks".to_string(),
                Some(self.machine.machine_limited_ticks as f64),
            ),
        ];
        out.extend(self.machine.columns("cue_"));
        out.extend(self.ideal.columns("ideal_"));
        out
    }
}

/// The names of [`CueReport::columns`] (what a cue sweep's summary has).
pub fn column_names() -> Vec<String> {
    let none = Scorer::new([0.0; 6], 1.0).finish();
    CueReport {
        ticks: 0,
        simulated_s: 0.0,
        machine: none.clone(),
        ideal: none,
        washout_limited_ticks: 0,
        tilt_rate_above_pct: 0.0,
    }
    .columns()
    .into_iter()
    .map(|(name, _)| name)
    .collect()
}

impl std::fmt::Display for CueReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} ticks ({:.3} s); washout limits acted on {} ticks; tilt rate above threshold {:.2} % of ticks",
            self.ticks, self.simulated_s, self.washout_limited_ticks, self.tilt_rate_above_pct
        )?;
        for (name, s) in [("simulated", &self.machine), ("ideal", &self.ideal)] {
            writeln!(
                f,
                "{name:>9} machine: false cues {:.2} % of ticks, missing {:.2} %, workspace used {:.1} %, {} ticks out of reach, {} ticks an actuator limited",
                s.false_pct, s.missing_pct, s.workspace_pct, s.unreachable_ticks, s.machine_limited_ticks
            )?;
            writeln!(
                f,
                "{:>9}   axis       rms      corr   delay s   false %  missing %",
                ""
            )?;
            for (axis, a) in super::score::AXES.iter().zip(&s.axes) {
                let delay = a
                    .delay_s
                    .map_or_else(|| super::score::NONE.to_string(), |d| format!("{d:.3}"));
                writeln!(
                    f,
                    "{:>9}   {axis:<5} {:>9.4} {:>9.3} {delay:>9} {:>9.2} {:>10.2}",
                    "", a.rms, a.corr, a.false_pct, a.missing_pct
                )?;
            }
        }
        Ok(())
    }
}

/// The output header for `n` actuators.
pub fn header(n: usize) -> String {
    let mut h = vec!["t".to_string()];
    let six = |p: &str, names: [&str; 6]| names.map(|a| format!("{p}{a}"));
    let fw = ["fx", "fy", "fz", "p", "q", "r"];
    let pose = ["x", "y", "z", "roll", "pitch", "yaw"];
    h.extend(six("veh_", fw));
    h.extend(six("cmd_", pose));
    h.extend(six("", pose));
    h.extend(six("head_", fw));
    h.extend(six("ideal_", fw));
    h.extend(six("perc_veh_", fw));
    h.extend(six("perc_head_", fw));
    h.extend(six("perc_ideal_", fw));
    h.push("limits".to_string());
    for p in ["theta", "target"] {
        h.extend((1..=n).map(|i| format!("{p}{i}")));
    }
    h.join(",")
}

/// One tick of a cue run, as the sink sees it.
#[derive(Debug, Clone, Copy)]
pub struct Tick<'a> {
    pub vehicle: ([f64; 3], [f64; 3]),
    pub command: &'a Command,
    pub snapshot: &'a Snapshot,
    pub ideal: ([f64; 3], [f64; 3]),
    pub perceived_vehicle: [f64; 6],
    pub perceived_head: [f64; 6],
    pub perceived_ideal: [f64; 6],
    pub limits: u8,
}

/// Write one tick as a CSV row (the columns of [`header`]), numbers in their shortest
/// round-trip form; `row` is the buffer the row is made in (kept from tick to tick, so that
/// a run allocates none).
pub fn write_row<W: Write>(
    w: &mut W,
    row: &mut Vec<u8>,
    rate: f64,
    t: &Tick<'_>,
) -> io::Result<()> {
    let s = t.snapshot;
    row.clear();
    number::push_f64(row, s.tick as f64 / rate);
    let (vf, vw) = t.vehicle;
    let (idf, idw) = t.ideal;
    number::push_cells(
        row,
        vf.iter()
            .chain(&vw)
            .chain(&t.command.pose)
            .chain(&s.pose)
            .chain(&s.specific_force_raw)
            .chain(&s.angular_velocity_raw)
            .chain(&idf)
            .chain(&idw)
            .chain(&t.perceived_vehicle)
            .chain(&t.perceived_head)
            .chain(&t.perceived_ideal),
    );
    write!(row, ",{}", t.limits)?;
    number::push_cells(row, s.theta().iter().chain(s.target()));
    row.push(b'\n');
    w.write_all(row)
}

/// The commanded pose with the axes the machine cannot move held at 0 (a guide's), and its
/// rates likewise.
pub fn mask(c: &mut Command, free: &[bool; 6]) {
    for i in 0..6 {
        if !free[i] {
            c.pose[i] = 0.0;
            if i < 3 {
                c.velocity[i] = 0.0;
            } else {
                c.euler_rates[i - 3] = 0.0;
            }
        }
    }
}

/// Run a vehicle log through the washout and the machine, calling `sink` with every tick.
pub fn simulate<F>(
    platform: &Platform,
    vehicle: &Vehicle,
    mut sink: F,
) -> Result<CueReport, CueError>
where
    F: FnMut(&Tick<'_>) -> Result<(), CueError>,
{
    let cfg = &platform.file.cueing;
    let rate = platform.file.controller.rate_hz;
    let dt = platform.dt();
    let gravity = Vector3::from(platform.file.simulation.gravity);
    let g = gravity.norm();
    let f0 = [0.0, 0.0, g];
    let kin = &platform.kinematics;
    let free = kin.free_axes();
    let home = kin.inverse_unchecked(&[0.0; 6]).unwrap_or_default();
    let mut wash = Washout::new(cfg, g, dt)?;
    let mut sim = Sim::new(platform);
    let mut ideal = IdealHead::new(platform);
    let th = perception::thresholds(&cfg.perception);
    let new_perceiver = || Perceiver::new(&cfg.perception, dt);
    let (mut pv, mut pd, mut pi) = (new_perceiver()?, new_perceiver()?, new_perceiver()?);
    let mut machine = Scorer::new(th, rate);
    let mut ideal_scores = Scorer::new(th, rate);
    let ticks: Vec<u64> = vehicle.times.iter().map(|&t| tick_of(t, rate)).collect();
    let last_tick = tick_of(vehicle.last_time(), rate);
    let (mut washout_limited, mut tilt_above) = (0u64, 0u64);
    let mut input = (f0, [0.0; 3]);
    let mut next = 0usize;
    for k in 0..=last_tick {
        while next < ticks.len() && ticks[next] <= k {
            input = (vehicle.force[next], vehicle.rate[next]);
            next += 1;
        }
        let (vf, vw) = input;
        let mut cmd = wash.step(vf, vw);
        mask(&mut cmd, &free);
        let mut lim = 0u8;
        if cmd.limited {
            lim |= limits::WASHOUT;
            washout_limited += 1;
        }
        if cmd.tilt_rate[0].abs() > th[3] || cmd.tilt_rate[1].abs() > th[4] {
            tilt_above += 1;
        }
        // One IK serves both machines: the ideal one takes it whatever the travel, the
        // simulated one only within it (`Kinematics::inverse` is exactly this check).
        let ideal_q = kin.inverse_unchecked(&cmd.pose);
        let reachable = match &ideal_q {
            Ok(q) if kin.check_travel(q).is_ok() => {
                sim.set_targets(q)?;
                true
            }
            _ => {
                lim |= limits::UNREACHABLE;
                false
            }
        };
        let s = sim.tick()?;
        let machine_limited =
            s.any(flags::TORQUE_SATURATED | flags::SPEED_LIMITED | flags::AT_END_STOP);
        if machine_limited {
            lim |= limits::MACHINE;
        }
        let (idf, idw) = ideal.step(&cmd);
        let less_rest = |f: [f64; 3]| [f[0] - f0[0], f[1] - f0[1], f[2] - f0[2]];
        let perceived_vehicle = pv.step(less_rest(vf), vw);
        let perceived_head = pd.step(less_rest(s.specific_force_raw), s.angular_velocity_raw);
        let perceived_ideal = pi.step(less_rest(idf), idw);
        machine.add(&perceived_vehicle, &perceived_head);
        machine.machine(
            workspace(kin, &home, s.theta()),
            !reachable,
            machine_limited,
        );
        ideal_scores.add(&perceived_vehicle, &perceived_ideal);
        ideal_scores.machine(
            ideal_q
                .as_ref()
                .map(|q| workspace(kin, &home, q))
                .unwrap_or(f64::INFINITY),
            ideal_q.is_err(),
            false,
        );
        sink(&Tick {
            vehicle: input,
            command: &cmd,
            snapshot: &s,
            ideal: (idf, idw),
            perceived_vehicle,
            perceived_head,
            perceived_ideal,
            limits: lim,
        })?;
    }
    let n = last_tick + 1;
    Ok(CueReport {
        ticks: n,
        simulated_s: last_tick as f64 / rate,
        machine: machine.finish(),
        ideal: ideal_scores.finish(),
        washout_limited_ticks: washout_limited,
        tilt_rate_above_pct: 100.0 * tilt_above as f64 / n as f64,
    })
}

/// `vmp cue` as a library call: simulate and write every `every`-th tick to `out`.
pub fn cue_to_writer<W: Write>(
    platform: &Platform,
    vehicle: &Vehicle,
    every: u64,
    out: &mut W,
) -> Result<CueReport, CueError> {
    cue_to_writer_and(platform, vehicle, (every, out), |_| {})
}

/// [`cue_to_writer`], `also` seeing every tick too (what `--plot` draws).
pub fn cue_to_writer_and<W: Write>(
    platform: &Platform,
    vehicle: &Vehicle,
    (every, out): (u64, &mut W),
    mut also: impl FnMut(&Tick<'_>),
) -> Result<CueReport, CueError> {
    let rate = platform.file.controller.rate_hz;
    writeln!(out, "{}", header(platform.actuator_count()))?;
    let every = every.max(1);
    let mut row = Vec::with_capacity(4096);
    simulate(platform, vehicle, |t| {
        if t.snapshot.tick % every == 0 {
            write_row(out, &mut row, rate, t)?;
        }
        also(t);
        Ok(())
    })
}
