//! The model side of a fit: a platform with the free parameters set, the recorded commands
//! replayed through it, and its channels scored against the recording.
//!
//! The replay is `vmp run`'s: the run starts as every run does (home, integrators 0, gravity
//! from t = 0), each recorded row's command holds from the first tick at or after its time plus
//! the command delay ([`Problem::delay`]), and the run lasts until the last row. The delay is 0
//! for a per-tick file (`vmp run`, `vmp serve --record`: a row's target is the one its tick
//! used) and two ticks for the replies of a vmp controller (a reply reports the tick k of its
//! snapshot and the setpoint it has just taken, which the drive applies from tick k + 2 on:
//! `DEMAND_DELAY_TICKS`); a recording timed by its arrival
//! (Moog, SMC3) has its own, estimated by [`super::fit`]. Only the rows in [`Problem::rows`] are
//! scored, the others replayed ([`super::rows`]: before `--from`, the controller in a state the
//! replay does not model). The model's channels are taken at every tick and
//! interpolated linearly onto the recording's times (exact when a row is on a tick). Effort
//! channels (`tau*`) get the moving average `vmp compare` gives them (10 ms), the same operator
//! on both sides: over the recording's rows, of the recording and of the model sampled at those
//! rows (a recording of every K-th tick, or a live one at the network's pace, is compared with
//! the model seen through the same sampling and the same smoothing).
//!
//! The residuals: for channel c with peak-to-peak range R_c over n_c samples, (model − recorded)
//! / (R_c·√n_c), so that their sum of squares is Σ_c NRMSE_c², the quantity the fit
//! minimises.

use crate::batch::compare::analysis::{default_smooth_width_s, interpolate, moving_average};
use crate::batch::run::{self, Commands as RunCommands, InputKind, RunOptions};
use crate::batch::sweep::spec;
use crate::config::{self, ConfigError, Platform};

use super::recording::{Commands, FitRecording, Signal};

/// A channel narrower than this peak to peak (in its unit) is flat and not scored.
pub const FLAT_BELOW: f64 = 1e-6;

/// One free parameter: its path, its start value and the scale the solver moves it on.
#[derive(Debug, Clone, PartialEq)]
pub struct Free {
    pub path: String,
    pub start: f64,
    /// The solver's unit: value = start + scale·u (|start|, or 1 for a start of 0).
    pub scale: f64,
}

impl Free {
    pub fn value(&self, u: f64) -> f64 {
        self.start + self.scale * u
    }
}

/// Why a free parameter was refused.
#[derive(Debug, thiserror::Error)]
pub enum FreeError {
    #[error("--free `{path}`: {reason}")]
    Path { path: String, reason: String },
    #[error("--free `{path}`: the value there is {found}; vmp fit fits real numbers (name an element, e.g. `{path}[0]`, for an array)")]
    NotReal { path: String, found: String },
    #[error("--free `{0}` is named twice")]
    Twice(String),
    #[error("--free: no parameter named")]
    None,
}

/// A channel the fit scores: which recorded channel, its reference samples (smoothed for
/// efforts) and range.
#[derive(Debug, Clone)]
pub struct Scored {
    /// Index into [`FitRecording::channels`].
    pub channel: usize,
    pub name: String,
    pub reference: Vec<f64>,
    pub range: f64,
    /// Moving-average width applied to both sides, s (0: none).
    pub smoothing_s: f64,
}

/// Why one evaluation of the model failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum EvalError {
    #[error("{0}")]
    Config(String),
    #[error("{origin}:{line} (t = {t} s): the commanded pose is out of reach: {reason}")]
    Unreachable {
        origin: String,
        line: u64,
        t: f64,
        reason: String,
    },
    #[error("the run stopped: {0}")]
    Run(String),
    /// A window's start (multiple shooting): the recorded state is not one this platform
    /// can be in (its pose is not the one the platform's geometry gives the recorded actuator
    /// positions). The model cannot be the machine, whatever the free parameters.
    #[error("the window from t = {t:.3} s cannot start from the recorded state: {reason}")]
    NotThisMachine { t: f64, reason: String },
}

/// The fit problem: the base tree, the free parameters, the recording and the scored channels.
pub struct Problem<'a> {
    pub base: toml::Value,
    pub origin: String,
    pub free: Vec<Free>,
    pub rec: &'a FitRecording,
    pub scored: Vec<Scored>,
    /// The command delay, s: a row's command takes effect at the first tick at or after its
    /// time plus this.
    pub delay: f64,
    /// The scored rows, increasing (the others are replayed, not scored: `super::rows`).
    pub rows: Vec<usize>,
    /// The base platform's controller rate, Hz.
    rate: f64,
    /// The rows put on the controller's ticks ([`Problem::set_phase`]): each row at the latest
    /// tick at least this long before its time (s, within one tick). `None`: at their times.
    phase: Option<f64>,
    /// The times the rows are replayed and sampled at: the recording's, or on the ticks.
    times: Vec<f64>,
    /// Model runs so far.
    runs: std::sync::atomic::AtomicUsize,
    /// Multiple shooting (`super::shooting`): the scored rows cut into windows, each replayed
    /// from the recording's state at its first row. `None`: one free run from home.
    pub windows: Option<Vec<std::ops::Range<usize>>>,
}

impl<'a> Problem<'a> {
    /// Set up a fit of `paths` in `platform` to the recording's channels that `channels`
    /// selects (when `None`: the positions and the pose, `theta*` left out when `thetam*` is
    /// there, the pose axes the platform's kind holds fixed left out; efforts and speeds only
    /// when the recording has neither).
    ///
    /// Only the rows `rows` (increasing indices) are scored; the others are replayed. The
    /// command delay starts at 0.
    pub fn new(
        platform: &Platform,
        paths: &[String],
        rec: &'a FitRecording,
        channels: Option<&[String]>,
        rows: Vec<usize>,
    ) -> Result<(Problem<'a>, Vec<String>), FreeError> {
        let base = platform.file.to_value().map_err(|e| FreeError::Path {
            path: String::new(),
            reason: e.to_string(),
        })?;
        let free = free_parameters(&base, paths)?;
        let rate = platform.file.controller.rate_hz;
        let rows: Vec<usize> = rows.into_iter().filter(|&k| k < rec.t.len()).collect();
        let held = held_axes(platform);
        let (scored, notes) = scored_channels(rec, channels, &rows, &held);
        Ok((
            Problem {
                base,
                origin: platform.origin.clone(),
                free,
                rec,
                scored,
                delay: 0.0,
                rows,
                rate,
                phase: None,
                times: rec.t.clone(),
                runs: Default::default(),
                windows: None,
            },
            notes,
        ))
    }

    /// The model runs made so far (every replay of the recording, the delay and phase scans'
    /// included).
    pub fn runs(&self) -> usize {
        self.runs.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The controller rate of the base platform, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate
    }

    /// The scored rows' times (as replayed: on the ticks when the rows are put there).
    pub fn scored_times(&self) -> Vec<f64> {
        self.rows.iter().map(|&k| self.times[k]).collect()
    }

    /// The times the rows are replayed and sampled at.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The phase the rows are put on the ticks with, if they are.
    pub fn phase(&self) -> Option<f64> {
        self.phase
    }

    /// Put each row on the controller's latest tick at least `phase` (s, in [0, one tick))
    /// before its time, or (`None`) back at its own time. A row timed by the command it
    /// answers (a Moog shadow recording) was sampled at the controller's latest tick before it
    /// took the command: with the right phase that tick, and the command in force a whole
    /// number of ticks later, with none of the network's jitter left in either.
    pub fn set_phase(&mut self, phase: Option<f64>) {
        self.phase = phase;
        self.times = match phase {
            None => self.rec.t.clone(),
            Some(ph) => self
                .rec
                .t
                .iter()
                .map(|&t| ((t - ph) * self.rate + 1e-9).floor().max(0.0) / self.rate)
                .collect(),
        };
    }

    /// What the encoder's rounding alone puts into the misfit (‖r‖², Σ_c NRMSE_c²) with the
    /// parameters at `values`: Σ over the scored, unsmoothed encoder channels of
    /// (q/R_c)²/12, q the encoder's quantum (rad or m) and R_c the channel's range. A recorded
    /// count is the position rounded to q, off it by an error spread evenly over ±q/2 (variance
    /// q²/12); a change of the misfit smaller than that is one the recording's resolution cannot
    /// show (`super::solve::minimise` stops there). 0 without an encoder channel.
    pub fn rounding_floor(&self, values: &[f64]) -> Result<f64, ConfigError> {
        Ok(self.rounding(values)?.iter().map(|x| x * x).sum())
    }

    /// Per scored channel, the encoder's rounding over its range, q/(√12·R_c) (0 for a
    /// channel that is not an unsmoothed encoder position): its share of the floor.
    pub fn rounding(&self, values: &[f64]) -> Result<Vec<f64>, ConfigError> {
        let is_encoder = |sc: &Scored| {
            self.rec.channels[sc.channel].signal == Signal::Encoder && sc.smoothing_s == 0.0
        };
        if !self.scored.iter().any(is_encoder) {
            return Ok(vec![0.0; self.scored.len()]);
        }
        let q = crate::sim::Sim::new(&self.platform(values)?)
            .params()
            .quantum;
        Ok(self
            .scored
            .iter()
            .map(|sc| {
                if is_encoder(sc) {
                    q / (sc.range * 12f64.sqrt())
                } else {
                    0.0
                }
            })
            .collect())
    }

    /// The platform with the free parameters at `values`.
    pub fn platform(&self, values: &[f64]) -> Result<Platform, ConfigError> {
        config::from_value(self.tree(values), &self.origin)
    }

    /// The base tree with the free parameters at `values`.
    pub fn tree(&self, values: &[f64]) -> toml::Value {
        let mut t = self.base.clone();
        for (f, &v) in self.free.iter().zip(values) {
            // The paths were checked against this tree in `free_parameters`.
            let _ = spec::set(&mut t, &f.path, toml::Value::Float(v));
        }
        t
    }

    /// The model's scored channels at the recording's times, with the parameters at `values`.
    pub fn model(&self, values: &[f64]) -> Result<Vec<Vec<f64>>, EvalError> {
        self.model_with(values, self.delay)
    }

    /// [`Problem::model`] with the command delay `delay` (s).
    pub fn model_with(&self, values: &[f64], delay: f64) -> Result<Vec<Vec<f64>>, EvalError> {
        self.runs.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let platform = self
            .platform(values)
            .map_err(|e| EvalError::Config(e.to_string()))?;
        let rate = platform.file.controller.rate_hz;
        let commands = match &self.rec.commands {
            Commands::Targets(rows) => replay(&self.times, rows, rate, delay),
            Commands::Poses(_) => self.pose_replay(&platform, delay)?,
        };
        if let Some(windows) = &self.windows {
            return self.windows_model(&platform, &commands, windows);
        }
        let at = self.scored_times();
        self.sampled(&platform, &commands, (0, self.rec.t.len()), None, &at)
    }

    /// The model's scored channels over each window (indices into [`Problem::rows`]), each
    /// replayed from the recording's state at its first scored row, the windows side by side
    /// on the rayon pool, joined in the rows' order.
    fn windows_model(
        &self,
        platform: &Platform,
        commands: &RunCommands,
        windows: &[std::ops::Range<usize>],
    ) -> Result<Vec<Vec<f64>>, EvalError> {
        use rayon::prelude::*;
        let rate = platform.file.controller.rate_hz;
        let parts: Vec<Result<Vec<Vec<f64>>, EvalError>> = windows
            .par_iter()
            .map(|w| {
                let first = self.rows[w.start];
                let last = self.rows[w.end - 1];
                let tick = run::tick_of(self.times[first], rate);
                let (state, _) = run::state::state_at(self.rec, first, tick, platform)
                    .map_err(|e| EvalError::Run(crate::error::chain(&e)))?;
                let at: Vec<f64> = self.rows[w.clone()]
                    .iter()
                    .map(|&k| self.times[k])
                    .collect();
                self.sampled(platform, commands, (first, last + 1), Some(&state), &at)
            })
            .collect();
        let mut out: Vec<Vec<f64>> = vec![Vec::with_capacity(self.rows.len()); self.scored.len()];
        for part in parts {
            for (o, p) in out.iter_mut().zip(part?) {
                o.extend(p);
            }
        }
        Ok(out)
    }

    /// The scored channels of a replay from `start` (home when `None`) to the row before
    /// `rows.1`, sampled at `at` (the scored rows' times in `rows`), efforts smoothed over
    /// the rows `rows.0..rows.1`.
    fn sampled(
        &self,
        platform: &Platform,
        commands: &RunCommands,
        rows: (usize, usize),
        start: Option<&crate::sim::State>,
        at: &[f64],
    ) -> Result<Vec<Vec<f64>>, EvalError> {
        let rate = platform.file.controller.rate_hz;
        let span = &self.times[rows.0..rows.1];
        let end = match start {
            None if rows.1 == self.times.len() => self.rec.duration(),
            _ => span.last().copied().unwrap_or(0.0),
        };
        let opts = RunOptions {
            duration: Some(end),
            every: 1,
        };
        let channels = &self.rec.channels;
        let mut times = Vec::new();
        let mut series: Vec<Vec<f64>> = vec![Vec::new(); self.scored.len()];
        run::simulate_from(platform, commands, &opts, start, |s, _| {
            times.push(s.tick as f64 / rate);
            for (out, sc) in series.iter_mut().zip(&self.scored) {
                let c = &channels[sc.channel];
                let i = c.index;
                out.push(match c.signal {
                    Signal::Position => s.theta()[i],
                    Signal::Encoder => s.measured()[i],
                    Signal::Effort => s.torque()[i],
                    Signal::Speed => s.speed()[i],
                    Signal::Pose => s.pose[i],
                });
            }
            Ok(())
        })
        .map_err(|e| match e {
            run::RunError::State(state) => EvalError::NotThisMachine {
                t: self.times[rows.0],
                reason: crate::error::chain(&state),
            },
            e => EvalError::Run(crate::error::chain(&e)),
        })?;
        Ok(series
            .iter()
            .zip(&self.scored)
            .map(|(v, sc)| {
                if sc.smoothing_s > 0.0 {
                    let sampled = interpolate(&times, v, span);
                    let smooth = moving_average(span, &sampled, sc.smoothing_s);
                    self.rows
                        .iter()
                        .filter(|&&k| k >= rows.0 && k < rows.1)
                        .map(|&k| smooth[k - rows.0])
                        .collect()
                } else {
                    interpolate(&times, v, at)
                }
            })
            .collect())
    }

    /// The residual vector (see the module's documentation) at `values`.
    pub fn residuals(&self, values: &[f64]) -> Result<Vec<f64>, EvalError> {
        self.residuals_with(values, self.delay)
    }

    /// [`Problem::residuals`] with the command delay `delay` (s).
    pub fn residuals_with(&self, values: &[f64], delay: f64) -> Result<Vec<f64>, EvalError> {
        let errors = self.errors_with(values, delay)?;
        let mut r = Vec::with_capacity(self.scored.len() * self.rows.len());
        for e in errors {
            let w = 1.0 / (e.len().max(1) as f64).sqrt();
            r.extend(e.iter().map(|x| x * w));
        }
        Ok(r)
    }

    /// Per scored channel, (model − recorded) / R_c at the scored rows, with the parameters
    /// at `values` and the command delay `delay` (s).
    pub fn errors_with(&self, values: &[f64], delay: f64) -> Result<Vec<Vec<f64>>, EvalError> {
        let model = self.model_with(values, delay)?;
        Ok(model
            .iter()
            .zip(&self.scored)
            .map(|(m, sc)| {
                m.iter()
                    .zip(&sc.reference)
                    .map(|(a, b)| (a - b) / sc.range)
                    .collect()
            })
            .collect())
    }

    /// The values of the free parameters at solver coordinates `u`.
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        self.free.iter().zip(u).map(|(f, &x)| f.value(x)).collect()
    }

    /// Pose commands turned into targets by this platform's inverse kinematics.
    fn pose_replay(&self, platform: &Platform, delay: f64) -> Result<RunCommands, EvalError> {
        let Commands::Poses(poses) = &self.rec.commands else {
            return Err(EvalError::Run("no pose commands".into()));
        };
        let mut targets = Vec::with_capacity(poses.len());
        for (k, pose) in poses.iter().enumerate() {
            let q = platform
                .kinematics
                .inverse(pose)
                .map_err(|e| EvalError::Unreachable {
                    origin: self.rec.origin.clone(),
                    line: self.rec.lines.get(k).copied().unwrap_or(0),
                    t: self.rec.t[k],
                    reason: e.to_string(),
                })?;
            targets.push(q);
        }
        Ok(replay(
            &self.times,
            &targets,
            platform.file.controller.rate_hz,
            delay,
        ))
    }
}

/// The rows as `vmp run` commands, a row only where the targets change, each taking effect
/// at its time plus `delay`: at that tick when it falls on one, else blended in: at the tick
/// before, the previous target moved towards the new one by the fraction of the tick the change
/// comes early by, the new one from the tick after. A delay of 1.4 ticks is a drive that took 60 %
/// of the setpoints one tick after the row and 40 % two ticks after, on average; and the
/// misfit is a continuous function of the delay.
fn replay(t: &[f64], rows: &[Vec<f64>], rate: f64, delay: f64) -> RunCommands {
    let mut c = RunCommands {
        kind: InputKind::Targets,
        times: Vec::new(),
        ticks: Vec::new(),
        targets: Vec::new(),
        poses: Vec::new(),
    };
    let push = |c: &mut RunCommands, tick: u64, q: Vec<f64>| {
        // Two changes on one tick: the later one is in force there.
        while c.ticks.last().is_some_and(|&last| last >= tick) {
            c.times.pop();
            c.ticks.pop();
            c.targets.pop();
        }
        c.times.push(tick as f64 / rate);
        c.ticks.push(tick);
        c.targets.push(q);
    };
    let mut previous: Option<&Vec<f64>> = None;
    for (&t, q) in t.iter().zip(rows) {
        if previous == Some(q) {
            continue;
        }
        let x = (t + delay).max(0.0) * rate;
        let on_tick = (x - x.round()).abs() < 1e-6;
        match previous {
            Some(p) if !on_tick => {
                let lo = x.floor();
                let w = 1.0 - (x - lo);
                let blend = p.iter().zip(q).map(|(a, b)| a + w * (b - a)).collect();
                push(&mut c, lo as u64, blend);
                push(&mut c, lo as u64 + 1, q.clone());
            }
            _ => push(&mut c, run::tick_of(x / rate, rate), q.clone()),
        }
        previous = Some(q);
    }
    c
}

/// The free parameters, each a real number in `base`.
fn free_parameters(base: &toml::Value, paths: &[String]) -> Result<Vec<Free>, FreeError> {
    if paths.is_empty() {
        return Err(FreeError::None);
    }
    let mut out: Vec<Free> = Vec::new();
    for p in paths {
        if out.iter().any(|f| f.path == *p) {
            return Err(FreeError::Twice(p.clone()));
        }
        let v = spec::get(base, p).map_err(|reason| FreeError::Path {
            path: p.clone(),
            reason: reason.to_string(),
        })?;
        let start = match v {
            toml::Value::Float(x) => *x,
            other => {
                return Err(FreeError::NotReal {
                    path: p.clone(),
                    found: spec::fmt_value(other),
                })
            }
        };
        out.push(Free {
            path: p.clone(),
            start,
            scale: if start == 0.0 { 1.0 } else { start.abs() },
        });
    }
    Ok(out)
}

/// The pose axes `platform`'s kind holds fixed (a centre guide's: the T1R2's holds x, y and
/// yaw at 0), with what holds them: by default not scored, for what they show is the
/// solver's slop (a few µm or µrad), whose NRMSE over so small a range is noise that would
/// dominate the misfit.
fn held_axes(platform: &Platform) -> Vec<(usize, String)> {
    let Some(guide) = platform.kinematics.guide() else {
        return Vec::new();
    };
    platform
        .kinematics
        .free_axes()
        .iter()
        .enumerate()
        .filter(|(_, free)| !**free)
        .map(|(i, _)| (i, format!("this platform's {} guide", guide.name())))
        .collect()
}

/// The channels to score (`patterns`: `vmp compare`'s), and a note for each left out.
/// Only the rows `rows` are scored; by default not the pose axes `held` (index, what holds
/// it) names.
fn scored_channels(
    rec: &FitRecording,
    patterns: Option<&[String]>,
    rows: &[usize],
    held: &[(usize, String)],
) -> (Vec<Scored>, Vec<String>) {
    let has_encoder = rec.channels.iter().any(|c| c.signal == Signal::Encoder);
    let has_position = rec
        .channels
        .iter()
        .any(|c| matches!(c.signal, Signal::Encoder | Signal::Position | Signal::Pose));
    let mut notes = Vec::new();
    let mut out = Vec::new();
    let mut left_out = Vec::new();
    let mut fixed: Vec<(&str, &str)> = Vec::new();
    for (i, c) in rec.channels.iter().enumerate() {
        let chosen = match patterns {
            Some(p) => p
                .iter()
                .any(|p| crate::batch::compare::matches_pattern(p, &c.name)),
            None => match c.signal {
                Signal::Position => !has_encoder,
                Signal::Effort | Signal::Speed if has_position => {
                    left_out.push(c.name.clone());
                    false
                }
                Signal::Pose => match held.iter().find(|(axis, _)| *axis == c.index) {
                    Some((_, by)) => {
                        fixed.push((&c.name, by));
                        false
                    }
                    None => true,
                },
                _ => true,
            },
        };
        if !chosen {
            continue;
        }
        let smoothing_s = if c.signal == Signal::Effort {
            default_smooth_width_s()
        } else {
            0.0
        };
        let all = if smoothing_s > 0.0 {
            moving_average(&rec.t, &c.values, smoothing_s)
        } else {
            c.values.clone()
        };
        let reference: Vec<f64> = rows.iter().map(|&k| all[k]).collect();
        let (lo, hi) = reference
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        let range = hi - lo;
        if range.is_nan() || range < FLAT_BELOW {
            notes.push(format!(
                "channel `{}` is flat in the recording (range {range:.3e}): not scored",
                c.name
            ));
            continue;
        }
        out.push(Scored {
            channel: i,
            name: c.name.clone(),
            reference,
            range,
            smoothing_s,
        });
    }
    if let Some((_, by)) = fixed.first() {
        let names: Vec<&str> = fixed.iter().map(|f| f.0).collect();
        notes.push(format!(
            "not scored by default: {} ({by} holds them: what they show is the solver's slop, not the machine's motion; --channels scores them)",
            names.join(", ")
        ));
    }
    if !left_out.is_empty() {
        notes.push(format!(
            "not scored by default: {} (efforts and speeds chatter with the encoder's counts through the gains, a pattern no smooth change of a parameter follows; --channels scores them)",
            left_out.join(", ")
        ));
    }
    (out, notes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rows_command_takes_effect_at_its_tick_plus_the_delay() {
        let t = [0.0, 0.003, 0.004, 0.0101];
        let rows = vec![vec![0.0], vec![1.0], vec![2.0], vec![3.0]];
        // Per-tick rows: each at its own tick.
        let c = replay(&t[..3], &rows[..3], 1000.0, 0.0);
        assert_eq!(c.ticks, [0, 3, 4]);
        // A vmp controller's replies: the tick after.
        let c = replay(&t[..3], &rows[..3], 1000.0, 0.001);
        assert_eq!(c.ticks, [1, 4, 5]);
        // Off the grid: blended in at the tick before (0.9 of the way at tick 10, 0.1 tick
        // early), in full at the tick after.
        let c = replay(&t, &rows, 1000.0, 0.0);
        assert_eq!(c.ticks, [0, 3, 4, 10, 11]);
        assert!((c.targets[3][0] - 2.9).abs() < 1e-9, "{:?}", c.targets);
        assert_eq!(c.targets[4], vec![3.0]);
        // 1.5 ticks late: half-way at the first tick, in full at the second (the first row,
        // with nothing before it, in full).
        let c = replay(&t[..2], &rows[..2], 1000.0, 0.0015);
        assert_eq!(c.ticks, [2, 4, 5]);
        assert!((c.targets[1][0] - 0.5).abs() < 1e-9, "{:?}", c.targets);
        assert_eq!(c.targets[2], vec![1.0]);
        // Two changes landing on one tick: the later one is in force there.
        let c = replay(
            &[0.0, 0.003, 0.003],
            &[vec![0.0], vec![1.0], vec![2.0]],
            1000.0,
            0.0,
        );
        assert_eq!(c.ticks, [0, 3]);
        assert_eq!(c.targets, [vec![0.0], vec![2.0]]);
        // A negative delay never goes before the start.
        let c = replay(&t[..3], &rows[..3], 1000.0, -0.002);
        assert_eq!(c.ticks, [0, 1, 2]);
    }

    #[test]
    fn the_pose_axes_a_guide_holds_are_not_scored_unless_named() {
        // A T1R2 recording with every pose axis moving a little (x, y and yaw by the solver's
        // slop), and a T3R3 one: the T1R2's guide holds x, y and yaw, the T3R3 holds none.
        let mut text = String::from(
            "t,thetam1,thetam2,thetam3,x,y,z,roll,pitch,yaw,target1,target2,target3\n",
        );
        for k in 0..50 {
            let s = (k % 2) as f64;
            let slop = 1e-5 * s;
            text.push_str(&format!(
                "{},{s},{s},{s},{slop},{slop},{},{},{},{slop},0,0,0\n",
                k as f64 / 100.0,
                0.01 * s,
                0.02 * s,
                0.03 * s
            ));
        }
        let rec = FitRecording::parse(&text, "r.csv", 3).unwrap();
        let t1r2 = config::load(std::path::Path::new("config/t1r2.toml")).unwrap();
        let names =
            |p: &Problem<'_>| -> Vec<String> { p.scored.iter().map(|s| s.name.clone()).collect() };
        let free = ["plate.mass".to_string()];
        let (p, notes) = Problem::new(&t1r2, &free, &rec, None, (0..50).collect()).unwrap();
        assert_eq!(
            names(&p),
            ["thetam1", "thetam2", "thetam3", "z", "roll", "pitch"]
        );
        assert!(
            notes.iter().any(|n| n.starts_with("not scored by default: x, y, yaw (this platform's heave-pitch-roll guide holds them")),
            "{notes:?}"
        );
        // Named, they are scored.
        let named: Vec<String> = vec!["x".into(), "yaw".into()];
        let (p, _) = Problem::new(&t1r2, &free, &rec, Some(&named), (0..50).collect()).unwrap();
        assert_eq!(names(&p), ["x", "yaw"]);
        // A platform without a guide scores every pose axis.
        let mut text6 = String::from(
            "t,x,y,z,roll,pitch,yaw,target1,target2,target3,target4,target5,target6\n",
        );
        for k in 0..50 {
            let s = 1e-3 * (k % 2) as f64;
            text6.push_str(&format!(
                "{},{s},{s},{s},{s},{s},{s},0,0,0,0,0,0\n",
                k as f64 / 100.0
            ));
        }
        let rec6 = FitRecording::parse(&text6, "r6.csv", 6).unwrap();
        let t3r3 = config::load(std::path::Path::new("config/t3r3.toml")).unwrap();
        let (p, notes) = Problem::new(&t3r3, &free, &rec6, None, (0..50).collect()).unwrap();
        assert_eq!(
            names(&p),
            ["x", "y", "z", "roll", "pitch", "yaw"],
            "{notes:?}"
        );
    }

    #[test]
    fn the_rounding_floor_is_each_scored_encoder_channels_count_over_its_range() {
        // Three encoder channels with ranges 0.1, 0.2 and 0.3 rad, three effort channels
        // (smoothed, so not counted), and targets.
        let mut text =
            String::from("t,thetam1,thetam2,thetam3,tau1,tau2,tau3,target1,target2,target3\n");
        for k in 0..50 {
            let s = (k % 2) as f64;
            text.push_str(&format!(
                "{},{},{},{},{s},{s},{s},0,0,0\n",
                k as f64 / 100.0,
                0.1 * s,
                0.2 * s,
                0.3 * s
            ));
        }
        let rec = FitRecording::parse(&text, "r.csv", 3).unwrap();
        let platform = config::load(std::path::Path::new("config/t1r2.toml")).unwrap();
        let q = crate::sim::Sim::new(&platform).params().quantum;
        let want: f64 = [0.1_f64, 0.2, 0.3]
            .iter()
            .map(|r| (q / r).powi(2) / 12.0)
            .sum();
        let all: Vec<String> = vec!["thetam*".into(), "tau*".into()];
        let (p, _) = Problem::new(
            &platform,
            &["plate.mass".into()],
            &rec,
            Some(&all),
            (0..50).collect(),
        )
        .unwrap();
        assert_eq!(p.scored.len(), 6);
        let got = p.rounding_floor(&p.values(&[0.0])).unwrap();
        assert!((got - want).abs() <= 1e-12 * want, "{got} against {want}");
        // Without an encoder channel there is none.
        let efforts: Vec<String> = vec!["tau*".into()];
        let (p, _) = Problem::new(
            &platform,
            &["plate.mass".into()],
            &rec,
            Some(&efforts),
            (0..50).collect(),
        )
        .unwrap();
        assert_eq!(p.rounding_floor(&p.values(&[0.0])).unwrap(), 0.0);
    }
}
