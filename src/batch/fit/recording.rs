//! The recording `vmp fit` reads, and what it takes from it: the commands to replay and the
//! channels the model must reproduce.
//!
//! Any CSV `vmp compare` reads ([`Recording`]: a header whose first column is `t`, every cell a
//! finite number, `t` increasing) with, for a platform of N actuators:
//!
//! - the commands, one of: `target1..targetN` (the targets in force, as `vmp run` and
//!   `vmp serve --record` write them), `m1..mN` (targets, as a `vmp run` input), or
//!   `cmd_x, cmd_y, cmd_z, cmd_roll, cmd_pitch, cmd_yaw` (the poses sent, m and rad, turned
//!   into targets by the inverse kinematics of the platform being fitted);
//! - what was measured, any of: `thetam1..N` (encoder positions), `theta1..N` (positions),
//!   `tau1..N` (efforts), `omega1..N` (speeds), `x, y, z, roll, pitch, yaw` (the plate pose
//!   relative to home).
//!
//! Other columns (`flags*`, `rod_err`, a shadow's `host_*`, …) are ignored. Refused, with the
//! file and the line: a column family with another count than the platform's actuators (or
//! with a hole), no command columns, no measured channel, a pose command missing a column, a
//! gap in time (a step more than [`GAP_FACTOR`] times the median step, or longer than the
//! `--max-gap` given: a live recording's rows come at the network's pace), and (checked against
//! the platform, [`FitRecording::check_travel`]) a target outside an actuator's travel.

use std::path::Path;

use crate::kinematics::Pose;
use crate::recording::{col, Recording, RecordingError};

/// A step in `t` longer than this many median steps is a gap.
pub const GAP_FACTOR: f64 = 3.0;

/// The pose columns, in [`Pose`] order.
pub const POSE_COLUMNS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// The commanded pose columns, in [`Pose`] order.
pub const POSE_COMMAND_COLUMNS: [&str; 6] = [
    "cmd_x",
    "cmd_y",
    "cmd_z",
    "cmd_roll",
    "cmd_pitch",
    "cmd_yaw",
];

/// Per-actuator column families: (prefix, what it is).
const FAMILIES: [(&str, Family); 6] = [
    (col::THETA, Family::Measured(Signal::Position)),
    (col::MEASURED, Family::Measured(Signal::Encoder)),
    (col::EFFORT, Family::Measured(Signal::Effort)),
    (col::SPEED, Family::Measured(Signal::Speed)),
    (col::TARGET, Family::Command),
    ("m", Family::Command),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Family {
    Measured(Signal),
    Command,
}

/// What a measured channel is, and of which actuator or pose axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// True position (`theta`).
    Position,
    /// Encoder position (`thetam`).
    Encoder,
    /// Torque or force (`tau`).
    Effort,
    /// Speed (`omega`).
    Speed,
    /// The plate pose.
    Pose,
}

/// A measured channel: its name, what it is (with the actuator or pose index), its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub name: String,
    pub signal: Signal,
    pub index: usize,
    pub values: Vec<f64>,
}

/// The commands of a recording, one per row.
#[derive(Debug, Clone, PartialEq)]
pub enum Commands {
    /// Actuator targets (rad or m).
    Targets(Vec<Vec<f64>>),
    /// Poses from home, turned into targets by each variant's inverse kinematics.
    Poses(Vec<Pose>),
}

/// A recording checked for a platform of `n` actuators.
#[derive(Debug, Clone, PartialEq)]
pub struct FitRecording {
    /// The file, as given.
    pub origin: String,
    pub t: Vec<f64>,
    /// The 1-based line of the file each row is on.
    pub lines: Vec<u64>,
    pub commands: Commands,
    /// The prefix of the command columns (`target`, `m`, `cmd_`).
    pub command_prefix: String,
    /// Every measured channel the file has, in file order.
    pub channels: Vec<Channel>,
    /// The controller's state code on each row (the `state` column of a shadow recording:
    /// vmp's wire state, Moog's machine state), when the file has one.
    pub state: Option<Vec<f64>>,
    /// The virtual IMU's readings before its filter on each row, specific force then angular
    /// velocity (`accel_raw_x..z`, `gyro_raw_x..z` of a `vmp run` output), when the file has
    /// all six: what a run resumed at a row warms its filter on (`crate::batch::run::state`).
    pub imu_raw: Option<Vec<[f64; 6]>>,
}

/// The columns of [`FitRecording::imu_raw`], in its order.
pub const IMU_RAW_COLUMNS: [&str; 6] = [
    "accel_raw_x",
    "accel_raw_y",
    "accel_raw_z",
    "gyro_raw_x",
    "gyro_raw_y",
    "gyro_raw_z",
];

/// Why a recording does not fit the platform.
#[derive(Debug, thiserror::Error)]
pub enum FitInputError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(
        "{file}:{line}: columns `{prefix}1..{prefix}{found}`: the platform has {expected} \
         actuators"
    )]
    ActuatorCount {
        file: String,
        line: u64,
        prefix: String,
        found: usize,
        expected: usize,
    },
    #[error("{file}:{line}: column `{missing}` is missing (the file has `{have}`)")]
    MissingColumn {
        file: String,
        line: u64,
        missing: String,
        have: String,
    },
    #[error(
        "{file}:{line}: no command columns (expected `target1..targetN`, `m1..mN` or \
         `cmd_x,cmd_y,cmd_z,cmd_roll,cmd_pitch,cmd_yaw`)"
    )]
    NoCommands { file: String, line: u64 },
    #[error("{file}:{line}: more than one kind of command columns ({kinds}); expected one")]
    TwoCommands {
        file: String,
        line: u64,
        kinds: String,
    },
    #[error(
        "{file}:{line}: no measured channel (expected any of `thetam1..N`, `theta1..N`, \
         `tau1..N`, `omega1..N`, `x,y,z,roll,pitch,yaw`)"
    )]
    NoChannels { file: String, line: u64 },
    #[error(
        "{file}:{line}: a gap in time: t = {t} s follows {previous} s, {factor:.1} times \
         the median step of {step} s (--max-gap S accepts steps up to S s)"
    )]
    Gap {
        file: String,
        line: u64,
        t: f64,
        previous: f64,
        step: f64,
        factor: f64,
    },
    #[error(
        "{file}:{line}: a gap in time: t = {t} s follows {previous} s, longer than \
         --max-gap {max} s"
    )]
    GapOverMax {
        file: String,
        line: u64,
        t: f64,
        previous: f64,
        max: f64,
    },
    #[error(
        "{file}:{line}: `{column}` = {value} is outside actuator {actuator}'s travel \
         {min} … {max} of the platform: the recording is of another machine"
    )]
    OutOfTravel {
        file: String,
        line: u64,
        column: String,
        actuator: usize,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("{file}: {rows} data rows; a fit needs at least {min}")]
    TooShort {
        file: String,
        rows: usize,
        min: usize,
    },
}

/// The fewest rows a recording may have.
pub const MIN_ROWS: usize = 10;

impl FitRecording {
    /// Read and check a recording for a platform of `n` actuators.
    pub fn read(path: &Path, n: usize) -> Result<FitRecording, FitInputError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| RecordingError::Io {
            file: file.clone(),
            source,
        })?;
        Self::parse(&text, &file, n)
    }

    /// Read and check a recording, a step in `t` longer than `max_gap` s (when given) being a
    /// gap instead of `GAP_FACTOR` median steps.
    pub fn read_with(
        path: &Path,
        n: usize,
        max_gap: Option<f64>,
    ) -> Result<FitRecording, FitInputError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| RecordingError::Io {
            file: file.clone(),
            source,
        })?;
        Self::parse_with(&text, &file, n, max_gap)
    }

    /// Check CSV text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str, n: usize) -> Result<FitRecording, FitInputError> {
        Self::parse_with(text, origin, n, None)
    }

    /// [`FitRecording::parse`] with `--max-gap`.
    pub fn parse_with(
        text: &str,
        origin: &str,
        n: usize,
        max_gap: Option<f64>,
    ) -> Result<FitRecording, FitInputError> {
        let rec = Recording::from_reader(text.as_bytes(), origin)?;
        let mut lines = data_lines(text);
        let header_line = if lines.is_empty() { 1 } else { lines.remove(0) };
        if lines.len() != rec.t.len() {
            // A quoted cell spanning lines: number the rows from the header on instead.
            lines = (1..=rec.t.len() as u64).map(|i| header_line + i).collect();
        }
        let at = |row: usize| lines.get(row).copied().unwrap_or(header_line);
        let families = families(&rec, n, origin, header_line)?;
        let commands = commands(&rec, &families, origin, header_line)?;
        let command_prefix = match &commands {
            Commands::Poses(_) => "cmd_".to_string(),
            Commands::Targets(_) => families
                .iter()
                .find(|f| f.1 == Family::Command)
                .map(|f| f.0.to_string())
                .unwrap_or_default(),
        };
        let channels = channels(&rec, &families);
        if channels.is_empty() {
            return Err(FitInputError::NoChannels {
                file: origin.to_string(),
                line: header_line,
            });
        }
        if rec.t.len() < MIN_ROWS {
            return Err(FitInputError::TooShort {
                file: origin.to_string(),
                rows: rec.t.len(),
                min: MIN_ROWS,
            });
        }
        check_gaps(&rec.t, origin, at, max_gap)?;
        let state = rec.channel("state").map(<[f64]>::to_vec);
        let imu: Option<Vec<&[f64]>> = IMU_RAW_COLUMNS.iter().map(|c| rec.channel(c)).collect();
        let imu_raw = imu.map(|cols| {
            (0..rec.t.len())
                .map(|k| std::array::from_fn(|i| cols[i].get(k).copied().unwrap_or(0.0)))
                .collect()
        });
        Ok(FitRecording {
            origin: origin.to_string(),
            t: rec.t,
            lines,
            commands,
            command_prefix,
            channels,
            state,
            imu_raw,
        })
    }

    /// The last row's time, s.
    pub fn duration(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    /// Every target within its actuator's `[min, max]` travel (`limits`, the platform's).
    pub fn check_travel(&self, limits: &[(f64, f64)]) -> Result<(), FitInputError> {
        let Commands::Targets(rows) = &self.commands else {
            return Ok(());
        };
        // A target a hair outside (rounded by a controller's log) is still the travel's end.
        const SLACK: f64 = 1e-9;
        for (k, row) in rows.iter().enumerate() {
            for (i, (&q, &(lo, hi))) in row.iter().zip(limits).enumerate() {
                if q < lo - SLACK || q > hi + SLACK {
                    return Err(FitInputError::OutOfTravel {
                        file: self.origin.clone(),
                        line: self.lines.get(k).copied().unwrap_or(0),
                        column: format!("{}{}", self.command_prefix, i + 1),
                        actuator: i + 1,
                        value: q,
                        min: lo,
                        max: hi,
                    });
                }
            }
        }
        Ok(())
    }
}

/// The 1-based numbers of the lines the CSV reader takes as records (not blank, not `#`).
fn data_lines(text: &str) -> Vec<u64> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| {
            let l = l.trim_start_matches('\u{feff}');
            !l.trim().is_empty() && !l.starts_with('#')
        })
        .map(|(i, _)| i as u64 + 1)
        .collect()
}

/// The per-actuator families present, each checked to be `prefix1..prefixN`: (prefix, family,
/// column index in `rec` of actuator 1..N).
type Families = Vec<(&'static str, Family, Vec<usize>)>;

fn families(rec: &Recording, n: usize, origin: &str, line: u64) -> Result<Families, FitInputError> {
    let mut out = Families::new();
    for (prefix, family) in FAMILIES {
        let mut found: Vec<(usize, usize)> = rec
            .names
            .iter()
            .enumerate()
            .filter_map(|(col, name)| {
                let digits = name.strip_prefix(prefix)?;
                let i: usize = digits.parse().ok()?;
                (digits.chars().all(|c| c.is_ascii_digit()) && i >= 1).then_some((i, col))
            })
            .collect();
        if found.is_empty() {
            continue;
        }
        found.sort_unstable();
        let max = found.last().map(|f| f.0).unwrap_or(0);
        if max != n {
            return Err(FitInputError::ActuatorCount {
                file: origin.to_string(),
                line,
                prefix: prefix.to_string(),
                found: max,
                expected: n,
            });
        }
        if let Some(missing) = (1..=n).find(|i| found.iter().all(|f| f.0 != *i)) {
            let have: Vec<String> = found.iter().map(|f| format!("{prefix}{}", f.0)).collect();
            return Err(FitInputError::MissingColumn {
                file: origin.to_string(),
                line,
                missing: format!("{prefix}{missing}"),
                have: have.join(","),
            });
        }
        out.push((prefix, family, found.into_iter().map(|f| f.1).collect()));
    }
    Ok(out)
}

fn commands(
    rec: &Recording,
    families: &Families,
    origin: &str,
    line: u64,
) -> Result<Commands, FitInputError> {
    let pose_cols: Vec<Option<&[f64]>> = POSE_COMMAND_COLUMNS
        .iter()
        .map(|c| rec.channel(c))
        .collect();
    let any_pose = pose_cols.iter().any(Option::is_some);
    if any_pose {
        if let Some(i) = pose_cols.iter().position(Option::is_none) {
            let have: Vec<&str> = POSE_COMMAND_COLUMNS
                .iter()
                .zip(&pose_cols)
                .filter(|(_, c)| c.is_some())
                .map(|(n, _)| *n)
                .collect();
            return Err(FitInputError::MissingColumn {
                file: origin.to_string(),
                line,
                missing: POSE_COMMAND_COLUMNS[i].to_string(),
                have: have.join(","),
            });
        }
    }
    let targets: Vec<&(&str, Family, Vec<usize>)> =
        families.iter().filter(|f| f.1 == Family::Command).collect();
    let mut kinds: Vec<String> = targets.iter().map(|f| format!("{}1..", f.0)).collect();
    if any_pose {
        kinds.push("cmd_x..".to_string());
    }
    if kinds.len() > 1 {
        return Err(FitInputError::TwoCommands {
            file: origin.to_string(),
            line,
            kinds: kinds.join(", "),
        });
    }
    if any_pose {
        let cols: Vec<&[f64]> = pose_cols.into_iter().flatten().collect();
        let poses = (0..rec.t.len())
            .map(|k| {
                [
                    cols[0][k], cols[1][k], cols[2][k], cols[3][k], cols[4][k], cols[5][k],
                ]
            })
            .collect();
        return Ok(Commands::Poses(poses));
    }
    let Some((_, _, cols)) = targets.first() else {
        return Err(FitInputError::NoCommands {
            file: origin.to_string(),
            line,
        });
    };
    let rows = (0..rec.t.len())
        .map(|k| cols.iter().map(|&c| rec.columns[c][k]).collect())
        .collect();
    Ok(Commands::Targets(rows))
}

fn channels(rec: &Recording, families: &Families) -> Vec<Channel> {
    let mut out = Vec::new();
    for (col, name) in rec.names.iter().enumerate() {
        let per_actuator = families.iter().find_map(|(_, family, cols)| {
            let i = cols.iter().position(|&c| c == col)?;
            match family {
                Family::Measured(signal) => Some((*signal, i)),
                Family::Command => None,
            }
        });
        let pose = POSE_COLUMNS
            .iter()
            .position(|p| p == name)
            .map(|i| (Signal::Pose, i));
        if let Some((signal, index)) = per_actuator.or(pose) {
            out.push(Channel {
                name: name.clone(),
                signal,
                index,
                values: rec.columns[col].clone(),
            });
        }
    }
    out
}

fn check_gaps(
    t: &[f64],
    origin: &str,
    line_of: impl Fn(usize) -> u64,
    max_gap: Option<f64>,
) -> Result<(), FitInputError> {
    if let Some(max) = max_gap {
        for (k, w) in t.windows(2).enumerate() {
            if w[1] - w[0] > max {
                return Err(FitInputError::GapOverMax {
                    file: origin.to_string(),
                    line: line_of(k + 1),
                    t: w[1],
                    previous: w[0],
                    max,
                });
            }
        }
        return Ok(());
    }
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if steps.is_empty() {
        return Ok(());
    }
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    for (k, w) in t.windows(2).enumerate() {
        let step = w[1] - w[0];
        if step > GAP_FACTOR * median {
            return Err(FitInputError::Gap {
                file: origin.to_string(),
                line: line_of(k + 1),
                t: w[1],
                previous: w[0],
                step: median,
                factor: step / median,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn targets_file(n: usize, rows: usize) -> String {
        let times: Vec<f64> = (0..rows).map(|k| k as f64 / 100.0).collect();
        file_at(n, &times)
    }

    fn file_at(n: usize, times: &[f64]) -> String {
        let mut s = String::from("t");
        for p in ["thetam", "tau", "target"] {
            for i in 1..=n {
                s.push_str(&format!(",{p}{i}"));
            }
        }
        s.push('\n');
        for (k, t) in times.iter().enumerate() {
            s.push_str(&format!("{t}"));
            for i in 0..3 * n {
                s.push_str(&format!(",{}", (k * i) as f64 * 1e-3));
            }
            s.push('\n');
        }
        s
    }

    #[test]
    fn a_run_output_gives_targets_and_measured_channels() {
        let r = FitRecording::parse(&targets_file(3, 20), "r.csv", 3).unwrap();
        assert_eq!(r.t.len(), 20);
        assert_eq!(r.lines[0], 2);
        let Commands::Targets(rows) = &r.commands else {
            panic!("expected targets");
        };
        assert_eq!(rows[2], vec![12.0 * 1e-3, 14.0 * 1e-3, 16.0 * 1e-3]);
        let names: Vec<&str> = r.channels.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            names,
            ["thetam1", "thetam2", "thetam3", "tau1", "tau2", "tau3"]
        );
        assert_eq!(r.channels[4].signal, Signal::Effort);
        assert_eq!(r.channels[4].index, 1);
    }

    #[test]
    fn the_wrong_actuator_count_is_refused_on_the_header_line() {
        let text = format!("# a comment\n{}", targets_file(3, 20));
        let e = FitRecording::parse(&text, "r.csv", 6)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "r.csv:2: columns `thetam1..thetam3`: the platform has 6 actuators"
        );
    }

    #[test]
    fn a_hole_in_a_family_is_a_missing_column() {
        let text = targets_file(3, 20).replacen("tau2", "torque2", 1);
        let e = FitRecording::parse(&text, "r.csv", 3)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("r.csv:1: column `tau2` is missing"), "{e}");
    }

    #[test]
    fn no_commands_or_no_channels_are_refused() {
        let text = targets_file(3, 20).replace("target", "goal");
        let e = FitRecording::parse(&text, "r.csv", 3)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("r.csv:1: no command columns"), "{e}");
        let text = targets_file(3, 20)
            .replace("thetam", "a")
            .replace("tau", "b");
        let e = FitRecording::parse(&text, "r.csv", 3)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("r.csv:1: no measured channel"), "{e}");
    }

    #[test]
    fn a_partial_pose_command_is_refused() {
        let mut s = String::from("t,cmd_x,cmd_y,cmd_z,cmd_roll,cmd_pitch,x\n");
        for k in 0..20 {
            s.push_str(&format!("{},0,0,0,0,0,{k}\n", k as f64 * 0.01));
        }
        let e = FitRecording::parse(&s, "p.csv", 6).unwrap_err().to_string();
        assert!(e.starts_with("p.csv:1: column `cmd_yaw` is missing"), "{e}");
    }

    #[test]
    fn a_gap_in_time_is_refused_with_its_line() {
        // Row 11 (line 12) jumps from 0.09 s to 0.5 s.
        let times: Vec<f64> = (0..20)
            .map(|k| {
                if k < 10 {
                    k as f64 / 100.0
                } else {
                    0.4 + k as f64 / 100.0
                }
            })
            .collect();
        let e = FitRecording::parse(&file_at(3, &times), "g.csv", 3)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("g.csv:12: a gap in time: t = 0.5 s follows 0.09 s"),
            "{e}"
        );
    }

    #[test]
    fn a_non_finite_value_is_refused_with_its_line() {
        let mut lines: Vec<String> = targets_file(3, 20).lines().map(String::from).collect();
        let mut cells: Vec<String> = lines[6].split(',').map(String::from).collect();
        cells[1] = "NaN".into();
        lines[6] = cells.join(",");
        let e = FitRecording::parse(&lines.join("\n"), "n.csv", 3)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("n.csv:7: column `thetam1`"), "{e}");
    }

    #[test]
    fn max_gap_replaces_the_median_rule() {
        // 0.01 s steps with one of 0.05 s (row 11, line 12).
        let times: Vec<f64> = (0..20)
            .map(|k| k as f64 / 100.0 + if k >= 10 { 0.04 } else { 0.0 })
            .collect();
        let text = file_at(3, &times);
        let e = FitRecording::parse(&text, "g.csv", 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("g.csv:12: a gap in time"), "{e}");
        assert!(e.contains("--max-gap"), "{e}");
        assert!(FitRecording::parse_with(&text, "g.csv", 3, Some(0.1)).is_ok());
        let e = FitRecording::parse_with(&text, "g.csv", 3, Some(0.02))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "g.csv:12: a gap in time: t = 0.14 s follows 0.09 s, longer than --max-gap 0.02 s"
            ),
            "{e}"
        );
    }

    #[test]
    fn a_target_outside_the_travel_is_refused_with_its_line() {
        let mut lines: Vec<String> = targets_file(3, 20).lines().map(String::from).collect();
        let mut cells: Vec<String> = lines[9].split(',').map(String::from).collect();
        cells[8] = "2.5".into();
        lines[9] = cells.join(",");
        let r = FitRecording::parse(&lines.join("\n"), "o.csv", 3).unwrap();
        let limits = [(-1.0, 1.0); 3];
        let e = r.check_travel(&limits).unwrap_err().to_string();
        assert_eq!(
            e,
            "o.csv:10: `target2` = 2.5 is outside actuator 2's travel -1 … 1 of the platform: the recording is of another machine"
        );
        let ok = FitRecording::parse(&targets_file(3, 20), "o.csv", 3).unwrap();
        assert!(ok.check_travel(&limits).is_ok());
    }
}
