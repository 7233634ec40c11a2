//! `vmp run`: a command file in, one snapshot per controller tick out, as fast as it goes.
//!
//! Input CSV, header `t,m1,...,mN` (s; target crank angles, rad) or `t,x,y,z,roll,pitch,yaw`
//! (a pose relative to home, m and rad, turned into targets by IK). Each row holds until the
//! next; a row with time t applies from the first tick with k·Δt ≥ t.
//!
//! Output CSV: one row per tick in the columns of a recording ([`crate::recording`], which
//! writes it).
//!
//! `--from-state REC --at T` ([`state`]): the run starts from the state the recording `REC`
//! shows at `T` instead of from home, and replays the commands from there on.

pub mod state;

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::config::Platform;
use crate::kinematics::Pose;
use crate::recording::{header, write_row};
use crate::sim::{flags, Sim, SimError, Snapshot, State, StateError};

/// What a command file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    Targets,
    Poses,
}

/// A parsed command file: per row, the tick it applies from and its targets.
#[derive(Debug, Clone, PartialEq)]
pub struct Commands {
    pub kind: InputKind,
    pub times: Vec<f64>,
    /// Tick index each row applies from.
    pub ticks: Vec<u64>,
    pub targets: Vec<Vec<f64>>,
    /// The commanded poses (pose input only).
    pub poses: Vec<Pose>,
}

impl Commands {
    pub fn last_time(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }
}

/// Why a command file was refused.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{path}: cannot read")]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error(
        "{path}: the file is empty (expected a header `t,m1..mN` or `t,x,y,z,roll,pitch,yaw`)"
    )]
    Empty { path: String },
    #[error("{path}:1: header `{header}` is neither `{targets}` nor `t,x,y,z,roll,pitch,yaw`")]
    Header {
        path: String,
        header: String,
        targets: String,
    },
    #[error("{path}:{line}: expected {expected} values, got {got}")]
    Width {
        path: String,
        line: usize,
        expected: usize,
        got: usize,
    },
    #[error(
        "{path}:{line}: column `{column}`: {} is not a finite number",
        crate::error::cell(cell)
    )]
    Number {
        path: String,
        line: usize,
        column: String,
        cell: String,
    },
    #[error("{path}:{line}: t = {t} is not after the previous row's {prev}")]
    Time {
        path: String,
        line: usize,
        t: f64,
        prev: f64,
    },
    #[error("{path}:{line}: t = {t} is negative")]
    NegativeTime { path: String, line: usize, t: f64 },
    #[error("{path}:{line} (row {row}, t = {t} s): pose unreachable")]
    Unreachable {
        path: String,
        line: usize,
        row: usize,
        t: f64,
        #[source]
        source: crate::kinematics::IkError,
    },
    #[error("{path}:{line} (row {row}, t = {t} s): target outside the travel")]
    OutOfTravel {
        path: String,
        line: usize,
        row: usize,
        t: f64,
        #[source]
        source: crate::kinematics::IkError,
    },
    #[error("{path}: no data rows")]
    NoRows { path: String },
}

/// Parse a command file for a platform.
pub fn read_commands(path: &Path, platform: &Platform) -> Result<Commands, InputError> {
    let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_commands(&text, &path.display().to_string(), platform)
}

/// Parse command CSV text; `origin` names it in errors.
pub fn parse_commands(
    text: &str,
    origin: &str,
    platform: &Platform,
) -> Result<Commands, InputError> {
    parse(text, origin, platform, Travel::Checked)
}

/// As [`parse_commands`], but target rows may lie outside the travel, into the end stops: for
/// tests of the stops themselves. No command of the binary takes this path.
pub fn parse_commands_past_travel(
    text: &str,
    origin: &str,
    platform: &Platform,
) -> Result<Commands, InputError> {
    parse(text, origin, platform, Travel::Unchecked)
}

/// Whether target rows are checked against the travel.
#[derive(Clone, Copy, PartialEq)]
enum Travel {
    Checked,
    Unchecked,
}

fn parse(
    text: &str,
    origin: &str,
    platform: &Platform,
    travel: Travel,
) -> Result<Commands, InputError> {
    let rate = platform.file.controller.rate_hz;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(InputError::Empty {
            path: origin.to_string(),
        });
    };
    let (kind, cols) = input_kind(header, platform.actuator_count(), origin)?;
    let mut out = Commands {
        kind,
        times: Vec::new(),
        ticks: Vec::new(),
        targets: Vec::new(),
        poses: Vec::new(),
    };
    let mut values = Vec::with_capacity(cols.len());
    for (idx, line) in lines {
        let lineno = idx + 1;
        let t = row_values(
            line,
            lineno,
            &cols,
            out.times.last().copied(),
            origin,
            &mut values,
        )?;
        let targets = match kind {
            InputKind::Targets => {
                let q = values[1..].to_vec();
                let checked = match travel {
                    Travel::Checked => platform.kinematics.check_travel(&q),
                    Travel::Unchecked => Ok(()),
                };
                checked.map_err(|source| InputError::OutOfTravel {
                    path: origin.to_string(),
                    line: lineno,
                    row: out.times.len() + 1,
                    t,
                    source,
                })?;
                q
            }
            InputKind::Poses => {
                let pose: Pose = [
                    values[1], values[2], values[3], values[4], values[5], values[6],
                ];
                let q = platform.kinematics.inverse(&pose).map_err(|source| {
                    InputError::Unreachable {
                        path: origin.to_string(),
                        line: lineno,
                        row: out.times.len() + 1,
                        t,
                        source,
                    }
                })?;
                out.poses.push(pose);
                q
            }
        };
        out.times.push(t);
        out.ticks.push(tick_of(t, rate));
        out.targets.push(targets);
    }
    if out.times.is_empty() {
        return Err(InputError::NoRows {
            path: origin.to_string(),
        });
    }
    Ok(out)
}

/// What the header says the file holds, for `n` actuators, and its columns.
fn input_kind(
    header: &str,
    n: usize,
    origin: &str,
) -> Result<(InputKind, Vec<String>), InputError> {
    let cols: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    let target_cols: Vec<String> = std::iter::once("t".to_string())
        .chain((1..=n).map(|i| format!("m{i}")))
        .collect();
    let pose_cols: Vec<String> = ["t", "x", "y", "z", "roll", "pitch", "yaw"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    if cols == target_cols {
        Ok((InputKind::Targets, cols))
    } else if cols == pose_cols {
        Ok((InputKind::Poses, cols))
    } else {
        Err(InputError::Header {
            path: origin.to_string(),
            header: header.trim().to_string(),
            targets: target_cols.join(","),
        })
    }
}

/// The numbers of data line `lineno` into `values`, one per column; returns its time, which
/// must be ≥ 0 and after `prev`, the previous row's.
fn row_values(
    line: &str,
    lineno: usize,
    cols: &[String],
    prev: Option<f64>,
    origin: &str,
    values: &mut Vec<f64>,
) -> Result<f64, InputError> {
    values.clear();
    for (c, cell) in line.split(',').enumerate() {
        let cell = cell.trim();
        let x: f64 = cell
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite())
            .ok_or_else(|| InputError::Number {
                path: origin.to_string(),
                line: lineno,
                column: cols
                    .get(c)
                    .cloned()
                    .unwrap_or_else(|| format!("#{}", c + 1)),
                cell: cell.to_string(),
            })?;
        values.push(x);
    }
    if values.len() != cols.len() {
        return Err(InputError::Width {
            path: origin.to_string(),
            line: lineno,
            expected: cols.len(),
            got: values.len(),
        });
    }
    let t = values[0];
    if t < 0.0 {
        return Err(InputError::NegativeTime {
            path: origin.to_string(),
            line: lineno,
            t,
        });
    }
    if let Some(prev) = prev {
        if t <= prev {
            return Err(InputError::Time {
                path: origin.to_string(),
                line: lineno,
                t,
                prev,
            });
        }
    }
    Ok(t)
}

/// The first tick k with k / rate ≥ t (with a tolerance of 1e-9 ticks for decimal input).
pub fn tick_of(t: f64, rate: f64) -> u64 {
    let k = t * rate;
    let r = k.round();
    if (k - r).abs() < 1e-6 {
        r.max(0.0) as u64
    } else {
        k.ceil().max(0.0) as u64
    }
}

/// Options of a run.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Simulated duration, s (default: the last row's time).
    pub duration: Option<f64>,
    /// Write every K-th tick.
    pub every: u64,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            duration: None,
            every: 1,
        }
    }
}

/// Figures of a finished run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Summary {
    pub ticks: u64,
    pub simulated_s: f64,
    pub wall_s: f64,
    pub worst_rod_error: f64,
    pub saturated_ticks: u64,
    pub speed_limited_ticks: u64,
    pub end_stop_ticks: u64,
}

impl Summary {
    pub fn real_time_factor(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.simulated_s / self.wall_s
        } else {
            f64::INFINITY
        }
    }
    pub fn saturated_pct(&self) -> f64 {
        if self.ticks == 0 {
            0.0
        } else {
            100.0 * self.saturated_ticks as f64 / self.ticks as f64
        }
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "simulated {:.3} s in {:.3} s wall ({:.1}× real time), worst rod-length error {:.4} mm, {:.2} % of ticks torque-saturated, {:.2} % speed-limited, {} ticks at an end stop",
            self.simulated_s,
            self.wall_s,
            self.real_time_factor(),
            self.worst_rod_error * 1e3,
            self.saturated_pct(),
            if self.ticks == 0 { 0.0 } else { 100.0 * self.speed_limited_ticks as f64 / self.ticks as f64 },
            self.end_stop_ticks
        )
    }
}

/// Run a platform over commands, calling `sink` with every snapshot (and the index of the
/// command row in force, if any). Stops at the first error.
pub fn simulate<F>(
    platform: &Platform,
    commands: &Commands,
    opts: &RunOptions,
    sink: F,
) -> Result<Summary, RunError>
where
    F: FnMut(&Snapshot, Option<usize>) -> Result<(), RunError>,
{
    simulate_from(platform, commands, opts, None, sink)
}

/// [`simulate`] from `start` (a state in the middle of a run, [`Sim::from_state`]) instead of
/// from home: the first snapshot is of the state's tick, and the command rows due by then are
/// in force (the latest of them).
pub fn simulate_from<F>(
    platform: &Platform,
    commands: &Commands,
    opts: &RunOptions,
    start: Option<&State>,
    mut sink: F,
) -> Result<Summary, RunError>
where
    F: FnMut(&Snapshot, Option<usize>) -> Result<(), RunError>,
{
    let mut sim = match start {
        Some(state) => Sim::from_state(platform, state)?,
        None => Sim::new(platform),
    };
    let first_tick = sim.tick_index();
    let rate = platform.file.controller.rate_hz;
    let duration = opts.duration.unwrap_or_else(|| commands.last_time());
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(RunError::Duration(duration));
    }
    let last_tick = tick_of(duration, rate);
    let started = Instant::now();
    let mut summary = Summary::default();
    let mut row: Option<usize> = None;
    let mut next = 0usize;
    for k in first_tick..=last_tick {
        while next < commands.ticks.len() && commands.ticks[next] <= k {
            sim.set_targets(&commands.targets[next])?;
            row = Some(next);
            next += 1;
        }
        let s = sim.tick()?;
        summary.ticks += 1;
        summary.worst_rod_error = summary.worst_rod_error.max(s.rod_error);
        if s.any(flags::TORQUE_SATURATED) {
            summary.saturated_ticks += 1;
        }
        if s.any(flags::SPEED_LIMITED) {
            summary.speed_limited_ticks += 1;
        }
        if s.any(flags::AT_END_STOP) {
            summary.end_stop_ticks += 1;
        }
        sink(&s, row)?;
    }
    summary.simulated_s = last_tick.saturating_sub(first_tick) as f64 / rate;
    summary.wall_s = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("the start state is not one of this platform")]
    State(#[from] StateError),
    #[error("cannot write the output")]
    Write(#[from] io::Error),
    #[error("duration {0} is not a finite number ≥ 0")]
    Duration(f64),
}

/// `vmp run` as a library call: read, simulate (from home, or from `start`), write. Returns
/// the summary.
pub fn run_to_writer<W: Write>(
    platform: &Platform,
    commands: &Commands,
    (opts, start): (&RunOptions, Option<&State>),
    out: &mut W,
    mut progress: impl FnMut(u64),
) -> Result<Summary, RunError> {
    let rate = platform.file.controller.rate_hz;
    writeln!(out, "{}", header(platform.actuator_count()))?;
    let every = opts.every.max(1);
    simulate_from(platform, commands, opts, start, |s, _| {
        if s.tick % every == 0 {
            write_row(out, s, rate)?;
        }
        if s.tick % 1000 == 0 {
            progress(s.tick);
        }
        Ok(())
    })
}
