//! The state a recording shows at a row, as [`Sim::from_state`](crate::sim::Sim::from_state)
//! takes it: `vmp run --from-state REC --at T`, and the windows of `vmp fit`'s multiple
//! shooting.
//!
//! From the recording (any `vmp fit` reads: [`FitRecording`]):
//!
//! - the positions: `theta1..N` (true), else `thetam1..N` (the encoder's, within a count),
//!   else the inverse kinematics of the pose;
//! - the speeds: `omega1..N`, else the positions' central difference over the rows either
//!   side;
//! - the positions of the two ticks before (for the first tick's speed) when the rows before
//!   are one tick apart and the positions true ones, the encoder's reading a tick before when
//!   that row has one; else both extrapolated back at the speed;
//! - the pose `x..yaw`, when there, as the forward kinematics' first guess and its check;
//! - the controller's integrators, **estimated from the recorded efforts**: at the latest row at
//!   or before the start whose effort is within the drive's limits (not saturated, not cut by
//!   the torque–speed curve), the PID's output equation gives the integral, I = τ − Kp·e +
//!   Kd·ω_m (e = target − encoder, ω_m the encoder's speed over the tick before); from there it
//!   is carried to the start row with the recorded errors, I += Ki·e·Δt clamped to the peak, as
//!   the controller does (with `anti_windup = "conditional"` held on the rows whose error
//!   pushes the demand further into the limit: every row after the one within the limits is
//!   limited). A recording of every tick (a `vmp run`
//!   output, `vmp serve --record`) gives it exactly, to rounding. Without efforts (a Moog
//!   shadow recording: the pose only) the integrators start at 0, and what that leaves (the
//!   integral term is slow: Ki·e·Δt a tick) settles over the first tenths of a second;
//! - the plate's poses a tick before and after (rows one tick apart), whose difference is its
//!   velocity;
//! - the IMU's readings before its filter (`accel_raw_*`, `gyro_raw_*`) of up to
//!   [`IMU_HISTORY`] ticks before the start and at it, rows one tick apart: its filter is run
//!   over them (a filtered reading alone does not give a filter's state).

use crate::batch::fit::recording::{Commands, FitInputError, FitRecording, Signal};
use crate::config::{AntiWindup, Platform};
use crate::kinematics::{IkError, Pose};
use crate::sim::actuator::{Actuator, ActuatorParams};
use crate::sim::{controller_params, State, StateError};

/// How far back (rows) the integrators' estimate looks for a row within the drive's limits.
const LOOK_BACK: usize = 2_000;
/// How many ticks before the start the IMU's filter is run over (at most): its memory, for
/// an order-4 filter at 5 Hz on a 1 kHz tick, has fallen below 1e-5 by then.
const IMU_HISTORY: usize = 1_000;

/// Why a recording gives no state to start from.
#[derive(Debug, thiserror::Error)]
pub enum FromStateError {
    #[error(transparent)]
    Input(#[from] FitInputError),
    #[error("{file}: --at {at} s is outside the recording ({first} … {last} s)")]
    At {
        file: String,
        at: f64,
        first: f64,
        last: f64,
    },
    #[error("{file}: no positions to start from (expected `theta1..N`, `thetam1..N` or the pose `x,y,z,roll,pitch,yaw`)")]
    NoPositions { file: String },
    #[error("{file}:{line} (t = {t} s): the recorded pose is out of reach")]
    Unreachable {
        file: String,
        line: u64,
        t: f64,
        #[source]
        source: IkError,
    },
    #[error("{file}:{line} (t = {t} s): not a state of this platform")]
    State {
        file: String,
        line: u64,
        t: f64,
        #[source]
        source: StateError,
    },
}

/// The row a run started `at` (s) begins from: the one at `at` (to a millionth of a second),
/// else the latest before it.
pub fn row_at(rec: &FitRecording, at: f64) -> Result<usize, FromStateError> {
    let (first, last) = (rec.t.first().copied(), rec.t.last().copied());
    let err = || FromStateError::At {
        file: rec.origin.clone(),
        at,
        first: first.unwrap_or(0.0),
        last: last.unwrap_or(0.0),
    };
    if !at.is_finite() || first.is_none_or(|f| at < f - 1e-6) || last.is_none_or(|l| at > l + 1e-6)
    {
        return Err(err());
    }
    Ok(rec.t.partition_point(|&t| t <= at + 1e-6).saturating_sub(1))
}

/// One per-actuator family of the recording, if it has every actuator's.
fn family(rec: &FitRecording, signal: Signal, n: usize) -> Option<Vec<&[f64]>> {
    let mut out: Vec<Option<&[f64]>> = vec![None; n];
    for c in rec.channels.iter().filter(|c| c.signal == signal) {
        if let Some(slot) = out.get_mut(c.index) {
            *slot = Some(&c.values);
        }
    }
    out.into_iter().collect()
}

/// The recorded pose of row `r`, when the recording has every axis.
fn pose_of(rec: &FitRecording, r: usize) -> Option<Pose> {
    let mut p = [0.0; 6];
    for k in 0..6 {
        let c = rec
            .channels
            .iter()
            .find(|c| c.signal == Signal::Pose && c.index == k)?;
        p[k] = *c.values.get(r)?;
    }
    Some(p)
}

/// The recording's channels as the state reads them, row by row.
struct Source<'a> {
    rec: &'a FitRecording,
    platform: &'a Platform,
    theta: Option<Vec<&'a [f64]>>,
    encoder: Option<Vec<&'a [f64]>>,
    speed: Option<Vec<&'a [f64]>>,
    effort: Option<Vec<&'a [f64]>>,
    rate: f64,
}

impl Source<'_> {
    fn column(cols: &[&[f64]], r: usize) -> Vec<f64> {
        cols.iter()
            .map(|c| c.get(r).copied().unwrap_or(0.0))
            .collect()
    }

    /// The positions of row `r`.
    fn position(&self, r: usize) -> Result<Vec<f64>, FromStateError> {
        if let Some(c) = self.theta.as_ref().or(self.encoder.as_ref()) {
            return Ok(Self::column(c, r));
        }
        let pose = pose_of(self.rec, r).ok_or_else(|| FromStateError::NoPositions {
            file: self.rec.origin.clone(),
        })?;
        self.inverse(r, &pose)
    }

    /// The positions that put the plate at `pose`, the recording's at row `r`.
    fn inverse(&self, r: usize, pose: &Pose) -> Result<Vec<f64>, FromStateError> {
        self.platform
            .kinematics
            .inverse_unchecked(pose)
            .map_err(|source| FromStateError::Unreachable {
                file: self.rec.origin.clone(),
                line: self.rec.lines.get(r).copied().unwrap_or(0),
                t: self.rec.t.get(r).copied().unwrap_or(0.0),
                source,
            })
    }

    /// The speeds of row `r`.
    fn speed(&self, r: usize) -> Result<Vec<f64>, FromStateError> {
        if let Some(c) = &self.speed {
            return Ok(Self::column(c, r));
        }
        let last = self.rec.t.len().saturating_sub(1);
        let (a, b) = (r.saturating_sub(1), (r + 1).min(last));
        if a == b {
            return Ok(vec![0.0; self.platform.actuator_count()]);
        }
        let (pa, pb) = (self.position(a)?, self.position(b)?);
        let dt = self.rec.t[b] - self.rec.t[a];
        Ok(pa.iter().zip(&pb).map(|(x, y)| (y - x) / dt).collect())
    }

    /// Row `a` is one controller tick before row `b`.
    fn one_tick(&self, a: usize, b: usize) -> bool {
        ((self.rec.t[b] - self.rec.t[a]) * self.rate - 1.0).abs() < 1e-6
    }

    /// The targets in force at row `r`.
    fn targets(&self, r: usize) -> Result<Vec<f64>, FromStateError> {
        match &self.rec.commands {
            Commands::Targets(rows) => Ok(rows.get(r).cloned().unwrap_or_default()),
            Commands::Poses(poses) => {
                let pose = poses.get(r).copied().unwrap_or([0.0; 6]);
                self.inverse(r, &pose)
            }
        }
    }

    /// The encoder's reading of actuator `i` at row `r`.
    fn measured(&self, p: &ActuatorParams, r: usize, i: usize) -> f64 {
        match (&self.encoder, &self.theta) {
            (Some(m), _) => m[i][r],
            (None, Some(th)) => Actuator::quantise(p, th[i][r]),
            (None, None) => 0.0,
        }
    }

    /// The integrators before the update of row `r`'s tick (module documentation), or `None`
    /// without recorded efforts.
    fn integrals(&self, r: usize) -> Result<Option<Vec<f64>>, FromStateError> {
        let Some(effort) = &self.effort else {
            return Ok(None);
        };
        if self.encoder.is_none() && self.theta.is_none() {
            return Ok(None);
        }
        let p = controller_params(self.platform);
        let n = self.platform.actuator_count();
        let from = r.saturating_sub(LOOK_BACK);
        let mut out = vec![0.0; n];
        for (i, slot) in out.iter_mut().enumerate() {
            let speed = |j: usize| -> Result<f64, FromStateError> { Ok(self.speed(j)?[i]) };
            let mut start = None;
            for j in (from..=r).rev() {
                let (tau, w) = (effort[i][j], speed(j)?);
                let bound = if tau * w > 0.0 {
                    p.torque_peak * (1.0 - w.abs() / p.no_load_speed).max(0.0)
                } else {
                    p.torque_peak
                };
                if tau.abs() < bound * (1.0 - 1e-9) {
                    start = Some(j);
                    break;
                }
            }
            let Some(j) = start else { continue };
            let e = |j: usize| -> Result<f64, FromStateError> {
                let q = self.targets(j)?;
                Ok(q.get(i).copied().unwrap_or(0.0) - self.measured(&p, j, i))
            };
            // The encoder's speed over the tick before row `k`, as the derivative term had it.
            let wm = |k: usize| -> Result<f64, FromStateError> {
                Ok(if k > 0 && self.one_tick(k - 1, k) {
                    (self.measured(&p, k, i) - self.measured(&p, k - 1, i)) / p.dt
                } else if k == 0 && self.rec.t[0] * self.rate < 0.5 {
                    0.0
                } else {
                    speed(k)?
                })
            };
            let mut integral = effort[i][j] - p.kp * e(j)? + p.kd * wm(j)?;
            if j == r {
                integral -= p.ki * e(r)? * p.dt;
            }
            // The rows after `j` are all limited: with conditional anti-windup the integral
            // holds on those whose error pushes the demand further into the limit.
            for k in (j + 1)..r {
                let ticks = ((self.rec.t[k] - self.rec.t[k - 1]) * self.rate).round();
                let ek = e(k)?;
                let next = (integral + p.ki * ek * p.dt * ticks.max(1.0))
                    .clamp(-p.torque_peak, p.torque_peak);
                let demand = p.kp * ek + next - p.kd * wm(k)?;
                let hold = p.anti_windup == AntiWindup::Conditional && ek * demand > 0.0;
                if !hold {
                    integral = next;
                }
            }
            *slot = integral;
        }
        Ok(Some(out))
    }
}

/// The state `rec` shows at row `r`, for `platform`, to be simulated from tick `tick`; and what
/// it was taken from (one note per part).
pub fn state_at(
    rec: &FitRecording,
    r: usize,
    tick: u64,
    platform: &Platform,
) -> Result<(State, Vec<String>), FromStateError> {
    let n = platform.actuator_count();
    let src = Source {
        rec,
        platform,
        theta: family(rec, Signal::Position, n),
        encoder: family(rec, Signal::Encoder, n),
        speed: family(rec, Signal::Speed, n),
        effort: family(rec, Signal::Effort, n),
        rate: platform.file.controller.rate_hz,
    };
    let mut notes = Vec::new();
    notes.push(
        match (&src.theta, &src.encoder) {
            (Some(_), _) => "positions from `theta*`",
            (None, Some(_)) => "positions from the encoder's `thetam*`",
            (None, None) => "positions from the pose by the inverse kinematics",
        }
        .to_string(),
    );
    let position = src.position(r)?;
    let speed = src.speed(r)?;
    notes.push(
        if src.speed.is_some() {
            "speeds from `omega*`"
        } else {
            "speeds from the positions' differences"
        }
        .to_string(),
    );
    let previous =
        if src.theta.is_some() && r >= 2 && src.one_tick(r - 1, r) && src.one_tick(r - 2, r - 1) {
            Some([src.position(r - 1)?, src.position(r - 2)?])
        } else {
            None
        };
    let previous_measured = match &src.encoder {
        Some(m) if r >= 1 && src.one_tick(r - 1, r) => Some(Source::column(m, r - 1)),
        _ => None,
    };
    let integral = src.integrals(r)?;
    notes.push(
        if integral.is_some() {
            "integrators estimated from the recorded efforts"
        } else {
            "integrators at 0 (no efforts recorded)"
        }
        .to_string(),
    );
    let imu_raw = rec.imu_raw.as_ref().map(|raw| {
        let mut j = r;
        while j > 0 && r - j < IMU_HISTORY && src.one_tick(j - 1, j) {
            j -= 1;
        }
        raw[j..=r.min(raw.len().saturating_sub(1))].to_vec()
    });
    notes.push(match &imu_raw {
        Some(h) if h.len() > 1 => format!(
            "the IMU's filter run over the readings before it of the {} ticks before",
            h.len() - 1
        ),
        Some(_) => "the IMU's filter settled on the recorded reading before it".to_string(),
        None => "the IMU's filter from rest (no `accel_raw_*`, `gyro_raw_*` recorded)".to_string(),
    });
    let state = State {
        tick,
        position,
        speed,
        previous,
        previous_measured,
        pose: pose_of(rec, r),
        pose_around: match (r.checked_sub(1), r + 1 < rec.t.len()) {
            (Some(a), true) if src.one_tick(a, r) && src.one_tick(r, r + 1) => pose_of(rec, a)
                .zip(pose_of(rec, r + 1))
                .map(|(b, f)| [b, f]),
            _ => None,
        },
        integral,
        imu_raw,
        targets: src.targets(r)?,
    };
    Ok((state, notes))
}

/// The simulation of `platform` from `state`, the state of `rec`'s row `r`: its refusal names
/// the file and the line.
pub fn sim_at(
    rec: &FitRecording,
    r: usize,
    platform: &Platform,
    state: &State,
) -> Result<crate::sim::Sim, FromStateError> {
    crate::sim::Sim::from_state(platform, state).map_err(|source| FromStateError::State {
        file: rec.origin.clone(),
        line: rec.lines.get(r).copied().unwrap_or(0),
        t: rec.t.get(r).copied().unwrap_or(0.0),
        source,
    })
}
