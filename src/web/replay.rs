//! `vmp view`: a `vmp run` output, a `vmp serve --record` file or a `vmp shadow --record`
//! recording, read into frames for the page (`GET /api/recording`).
//!
//! The file is read row by row and kept at most [`MAX_FRAME_RATE`] frames per second and
//! [`MAX_FRAMES`] frames in all (a long session is thinned evenly): the page plays it at its
//! own frame rate and nothing finer is drawn. The actuator flags of the rows left out are
//! OR-ed into the next kept row, so a saturation shorter than a frame still shows. A
//! recording's host columns (`host_kind`, `host_count`) and a shadow recording's `state` (the
//! real controller's state code, named in the dialect of the platform's `[server]` table) come
//! along when present, and so does
//! the virtual IMU (`accel_x..z`, `gyro_x..z`: the filtered specific force and angular rate,
//! as the live view shows them).
//!
//! A file has only `t` and the targets for certain: a shadow recording has what the real
//! controller reports (vmp: measured positions, speeds, efforts and the pose; Moog: the pose;
//! SMC3: measured positions), a file written before vmp had the IMU has no IMU. A channel the
//! file lacks is absent (`null`), never zeros or the targets; what the 3-D view needs is
//! derived by the platform's kinematics and [`Channels`] says from what (the positions drawn
//! from the measured ones or from the pose, the pose from the positions).

use std::path::Path;

use serde::Serialize;

use crate::config::Platform;
use crate::recording::{col, RecordingError, Rows};
use crate::telemetry::Scene;

/// Frames per second kept at most.
pub const MAX_FRAME_RATE: f64 = 200.0;
/// Frames kept at most (an hour at about 55 Hz).
pub const MAX_FRAMES: usize = 200_000;

/// Why a file cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{file}: cannot read")]
    Io {
        file: String,
        source: std::io::Error,
    },
    /// The file is not a recording ([`crate::recording`] says where and why).
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{file}: not a `vmp run` output or a `--record` file: no column `{column}`")]
    Column { file: String, column: String },
    #[error("{file}: the file has {file_n} actuators, the platform {platform} ({origin}) {platform_n}: give its platform file with --config")]
    Actuators {
        file: String,
        file_n: usize,
        platform: String,
        origin: String,
        platform_n: usize,
    },
    #[error(
        "{file}:{line}: column `{column}`: {} is not {expected}",
        crate::error::cell(value)
    )]
    Number {
        file: String,
        line: u64,
        column: String,
        value: String,
        /// What the cell must be: a state code.
        expected: &'static str,
    },
}

/// Where a channel of a replay comes from: the file's own columns, derived from others (by
/// the platform's kinematics), or absent. The page shows an absent channel as "not in this
/// file" and names what a derived one was derived from; it never shows a number for one that
/// is absent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The file's own columns.
    File,
    /// Not in the file: its arrays are `null`.
    Absent,
    /// From the true positions (`theta*`): the pose by forward kinematics.
    Theta,
    /// From the measured positions (`thetam*`): the positions drawn are the measured ones (a
    /// `vmp shadow` recording has no true positions), the pose by forward kinematics.
    Measured,
    /// From the file's pose by inverse kinematics (a Moog shadow recording: the pose only).
    Pose,
    /// From the targets: a file with neither positions nor a pose (nothing measured).
    Targets,
}

/// What the replay has of each channel (`channels` in `GET /api/recording`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Channels {
    /// The positions the 3-D view draws (`theta`): `file`, `measured`, `pose` or `targets`.
    pub theta: Source,
    /// The measured positions (`thetam*`): `file` or `absent`.
    pub measured: Source,
    /// Torques or forces (`tau*`), speeds (`omega*`), actuator flags (`flags*`): `file` or
    /// `absent`.
    pub effort: Source,
    pub speed: Source,
    pub flags: Source,
    /// The plate's pose: `file`, or by forward kinematics of `theta`, `measured` or
    /// `targets`.
    pub pose: Source,
    /// The virtual IMU (`accel_*`, `gyro_*`, all six): `file` or `absent`.
    pub imu: Source,
    /// The host columns (`host_kind`, `host_count`): `file` or `absent`.
    pub host: Source,
    /// The controller's state (`state`, a shadow recording's): `file` or `absent`.
    pub state: Source,
}

impl Channels {
    /// The channels the file lacks, by name (`vmp view` says so on stderr, the page in its
    /// panel).
    pub fn absent(&self) -> Vec<&'static str> {
        [
            ("measured positions", self.measured),
            ("efforts", self.effort),
            ("speeds", self.speed),
            ("actuator flags", self.flags),
            ("IMU", self.imu),
            ("host commands", self.host),
            ("controller state", self.state),
        ]
        .into_iter()
        .filter(|(_, s)| *s == Source::Absent)
        .map(|(name, _)| name)
        .collect()
    }
}

fn present<T>(c: &Option<T>) -> Source {
    if c.is_some() {
        Source::File
    } else {
        Source::Absent
    }
}

/// A recording as the page plays it: one array per channel (columns, not rows). A channel the
/// file does not have is `None` (`null` in the JSON), never zeros or another channel's values;
/// [`Channels`] says what each is.
#[derive(Clone, Debug, Serialize)]
pub struct Recording {
    #[serde(skip)]
    pub scene: Scene,
    pub file: String,
    /// Rows in the file, and frames kept.
    pub rows: u64,
    pub frames: usize,
    pub n: usize,
    pub channels: Channels,
    pub t: Vec<f64>,
    /// The positions drawn ([`Channels::theta`] says which); NaN (`null`) in a frame whose
    /// pose the inverse kinematics cannot reach.
    pub theta: Vec<Vec<f32>>,
    pub measured: Option<Vec<Vec<f32>>>,
    pub target: Vec<Vec<f32>>,
    pub effort: Option<Vec<Vec<f32>>>,
    pub speed: Option<Vec<Vec<f32>>>,
    pub flags: Option<Vec<Vec<u8>>>,
    /// x, y, z, roll, pitch, yaw ([`Channels::pose`] says from what).
    pub pose: Vec<Vec<f32>>,
    /// A recording's host columns: the last command's code and the commands since the
    /// previous kept frame.
    pub host_kind: Option<Vec<f64>>,
    pub host_count: Option<Vec<u64>>,
    /// A shadow recording's state codes (the real controller's, in its dialect's codes), and
    /// each code's name in that dialect ([`state_name`]).
    pub state: Option<Vec<u32>>,
    pub state_names: std::collections::BTreeMap<u32, String>,
    /// The virtual IMU, sensor frame, when the file has it: specific force (m/s²) and angular
    /// rate (rad/s), x, y, z each.
    pub specific_force: Option<Vec<Vec<f32>>>,
    pub angular_velocity: Option<Vec<Vec<f32>>>,
    /// A `vmp cue` output's vehicle, delivered and perceived motion per axis.
    pub cue: Option<super::cue_replay::CueChannels>,
}

/// Where each channel is in the file. Only `t` and the targets are required; the rest is
/// `None` when the file lacks it (all of a group or none).
struct Columns {
    t: usize,
    theta: Option<Vec<usize>>,
    measured: Option<Vec<usize>>,
    effort: Option<Vec<usize>>,
    pose: Option<Vec<usize>>,
    target: Vec<usize>,
    speed: Option<Vec<usize>>,
    flags: Option<Vec<usize>>,
    host_kind: Option<usize>,
    host_count: Option<usize>,
    state: Option<usize>,
    /// `accel_x..z` then `gyro_x..z`, when the file has all six.
    imu: Option<Vec<usize>>,
}

impl Columns {
    /// Where each channel is in a file of these `headers` (`t` first), and its actuator
    /// count, which must be `platform`'s.
    fn find(
        headers: &[String],
        file: &str,
        platform: &Platform,
    ) -> Result<(usize, Columns), ReplayError> {
        let find = |name: &str| headers.iter().position(|h| h == name);
        let need = |name: String| {
            find(&name).ok_or(ReplayError::Column {
                file: file.to_string(),
                column: name,
            })
        };
        // The actuator count: the true angles' columns, or where a file has none (a `vmp
        // shadow` recording: what the real controller reports) the measured ones, or the
        // targets.
        let count = |p: &str| {
            (1..)
                .take_while(|i| find(&format!("{p}{i}")).is_some())
                .count()
        };
        let n = [count(col::THETA), count(col::MEASURED), count(col::TARGET)]
            .into_iter()
            .find(|&k| k > 0)
            .unwrap_or(0);
        if n == 0 {
            return Err(ReplayError::Column {
                file: file.to_string(),
                column: "theta1".into(),
            });
        }
        let platform_n = platform.actuator_count();
        if n != platform_n {
            return Err(ReplayError::Actuators {
                file: file.to_string(),
                file_n: n,
                platform: platform.name().to_string(),
                origin: platform.origin.clone(),
                platform_n,
            });
        }
        let per = |prefix: &str| -> Result<Vec<usize>, ReplayError> {
            (1..=n).map(|i| need(format!("{prefix}{i}"))).collect()
        };
        // Columns a file may lack (a shadow recording has what its dialect reports): all of
        // the group or none.
        let maybe = |prefix: &str| -> Option<Vec<usize>> {
            (1..=n).map(|i| find(&format!("{prefix}{i}"))).collect()
        };
        let cols = Columns {
            t: need(col::TIME.into())?,
            theta: maybe(col::THETA),
            measured: maybe(col::MEASURED),
            effort: maybe(col::EFFORT),
            pose: col::POSE.iter().map(|a| find(a)).collect(),
            target: per(col::TARGET)?,
            speed: maybe(col::SPEED),
            flags: maybe(col::FLAGS),
            host_kind: find("host_kind"),
            host_count: find("host_count"),
            state: find("state"),
            imu: ["accel", "gyro"]
                .iter()
                .flat_map(|p| ["x", "y", "z"].map(|a| format!("{p}_{a}")))
                .map(|name| find(&name))
                .collect(),
        };
        Ok((n, cols))
    }

    fn channels(&self) -> Channels {
        let theta = if self.theta.is_some() {
            Source::File
        } else if self.measured.is_some() {
            Source::Measured
        } else if self.pose.is_some() {
            Source::Pose
        } else {
            Source::Targets
        };
        let pose = match (&self.pose, theta) {
            (Some(_), _) => Source::File,
            (None, Source::File) => Source::Theta,
            (None, other) => other,
        };
        Channels {
            theta,
            measured: present(&self.measured),
            effort: present(&self.effort),
            speed: present(&self.speed),
            flags: present(&self.flags),
            pose,
            imu: present(&self.imu),
            host: present(&self.host_kind.zip(self.host_count)),
            state: present(&self.state),
        }
    }
}

impl Recording {
    /// Read `path` for `platform` (its actuator count must be the file's).
    pub fn read(path: &Path, platform: &Platform) -> Result<Recording, ReplayError> {
        let file = path.display().to_string();
        let f = std::fs::File::open(path).map_err(|source| ReplayError::Io {
            file: file.clone(),
            source,
        })?;
        let mut rec = Recording::from_reader(f, &file, platform)?;
        let g = nalgebra::Vector3::from(platform.file.simulation.gravity).norm();
        rec.cue = super::cue_replay::read(path, &rec.t, g)?;
        Ok(rec)
    }

    /// A recording of `n` actuators with no frame yet, with an array for each channel the
    /// file has.
    fn empty(platform: &Platform, file: &str, n: usize, channels: Channels) -> Recording {
        let per_actuator = |s: Source| (s == Source::File).then(|| vec![Vec::new(); n]);
        let host = channels.host == Source::File;
        let imu = channels.imu == Source::File;
        Recording {
            scene: Scene::new(platform, "replay", file),
            file: file.to_string(),
            rows: 0,
            frames: 0,
            n,
            channels,
            t: Vec::new(),
            theta: vec![Vec::new(); n],
            measured: per_actuator(channels.measured),
            target: vec![Vec::new(); n],
            effort: per_actuator(channels.effort),
            speed: per_actuator(channels.speed),
            flags: (channels.flags == Source::File).then(|| vec![Vec::new(); n]),
            pose: vec![Vec::new(); 6],
            host_kind: host.then(Vec::new),
            host_count: host.then(Vec::new),
            state: (channels.state == Source::File).then(Vec::new),
            state_names: Default::default(),
            specific_force: imu.then(|| vec![Vec::new(); 3]),
            angular_velocity: imu.then(|| vec![Vec::new(); 3]),
            cue: None,
        }
    }

    /// Read CSV text from `r`; `file` names it in errors.
    pub fn from_reader<R: std::io::Read>(
        r: R,
        file: &str,
        platform: &Platform,
    ) -> Result<Recording, ReplayError> {
        let mut rows = Rows::new(r, file)?;
        let headers = rows.header().to_vec();
        let (n, cols) = Columns::find(&headers, file, platform)?;
        let channels = cols.channels();
        let mut rec = Recording::empty(platform, file, n, channels);

        // First pass over the rows is the only one: the duration is not known before the end,
        // so thin at MAX_FRAME_RATE and, past MAX_FRAMES, halve what is kept.
        let mut step = 1.0 / MAX_FRAME_RATE;
        let mut next_t = f64::NEG_INFINITY;
        let mut flags_since = vec![0u8; n];
        let mut host_since = 0u64;
        let mut pending: Option<Row> = None;
        let mut last_pose: Vec<f64> = vec![0.0; 6];
        while let Some((line, values)) = rows.next_row()? {
            rec.rows += 1;
            let bad = |i: usize, value: String| ReplayError::Number {
                file: file.to_string(),
                line,
                column: headers.get(i).map_or("?", String::as_str).to_string(),
                value,
                expected: "a state code (a whole number from 0 to 2³²−1)",
            };
            let num = |i: usize| values.get(i).copied().unwrap_or(f64::NAN);
            let t = num(cols.t);
            let mut row = Row::read(&cols, &num, &bad)?;
            match &cols.pose {
                None => {
                    // No pose in the file: where the positions put the plate (the last pose
                    // the guess; home where the kinematics do not converge).
                    let guess: [f64; 6] =
                        std::array::from_fn(|a| last_pose.get(a).copied().unwrap_or(0.0));
                    let p = platform
                        .kinematics
                        .forward(&row.theta, &guess)
                        .unwrap_or([0.0; 6]);
                    row.pose = p.to_vec();
                    last_pose = row.pose.clone();
                }
                Some(_) if channels.theta == Source::Pose => {
                    // The pose only (a Moog shadow recording): the positions that put the
                    // plate there; none (NaN) where no position reaches it.
                    let pose: [f64; 6] =
                        std::array::from_fn(|a| row.pose.get(a).copied().unwrap_or(f64::NAN));
                    row.theta = platform
                        .kinematics
                        .inverse_unchecked(&pose)
                        .unwrap_or_else(|_| vec![f64::NAN; n]);
                }
                Some(_) => {}
            }
            for (acc, f) in flags_since.iter_mut().zip(&row.flags) {
                *acc |= f;
            }
            host_since += row.host_count;
            if let Some(code) = row.state {
                rec.state_names
                    .entry(code)
                    .or_insert_with(|| state_name(platform.server.dialect, code));
            }
            // (a tolerance: t = k/rate is not exactly the sum of the steps)
            if t >= next_t - step * 1e-6 {
                rec.push(&row, &flags_since, host_since);
                flags_since.iter_mut().for_each(|f| *f = 0);
                host_since = 0;
                next_t = t + step;
                pending = None;
                if rec.frames >= MAX_FRAMES {
                    rec.halve();
                    step *= 2.0;
                }
            } else {
                pending = Some(row);
            }
        }
        // The last row always shows (with what was left out before it).
        if let Some(row) = pending {
            rec.push(&row, &flags_since, host_since);
        }
        if rec.frames == 0 {
            return Err(RecordingError::NoRows {
                file: file.to_string(),
            }
            .into());
        }
        Ok(rec)
    }

    fn push(&mut self, row: &Row, flags: &[u8], host: u64) {
        fn put<T: Copy>(to: &mut Option<Vec<Vec<T>>>, from: &[T]) {
            for (col, v) in to.iter_mut().flatten().zip(from) {
                col.push(*v);
            }
        }
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        self.t.push(row.t);
        for i in 0..self.n {
            let at = |v: &[f64]| v.get(i).map_or(f32::NAN, |&x| x as f32);
            self.theta[i].push(at(&row.theta));
            self.target[i].push(at(&row.target));
        }
        put(&mut self.measured, &f32s(&row.measured));
        put(&mut self.effort, &f32s(&row.effort));
        put(&mut self.speed, &f32s(&row.speed));
        put(&mut self.flags, flags);
        for (a, col) in self.pose.iter_mut().enumerate() {
            col.push(row.pose.get(a).map_or(f32::NAN, |&x| x as f32));
        }
        if let Some(k) = &mut self.host_kind {
            k.push(row.host_kind);
        }
        if let Some(c) = &mut self.host_count {
            c.push(host);
        }
        if let (Some(s), Some(code)) = (&mut self.state, row.state) {
            s.push(code);
        }
        let (force, rate) = row.imu.split_at(row.imu.len().min(3));
        put(&mut self.specific_force, &f32s(force));
        put(&mut self.angular_velocity, &f32s(rate));
        self.frames += 1;
    }

    /// Keep every other frame (OR-ing flags and adding host counts into the kept one).
    fn halve(&mut self) {
        fn keep<T: Copy>(v: &mut Vec<T>, merge: impl Fn(T, T) -> T) {
            let merged: Vec<T> = v
                .chunks(2)
                .map(|c| {
                    if c.len() == 2 {
                        merge(c[0], c[1])
                    } else {
                        c[0]
                    }
                })
                .collect();
            *v = merged;
        }
        let last = |_: f32, b: f32| b;
        keep(&mut self.t, |_, b| b);
        for col in self
            .theta
            .iter_mut()
            .chain(&mut self.target)
            .chain(&mut self.pose)
        {
            keep(col, last);
        }
        for col in [
            &mut self.measured,
            &mut self.effort,
            &mut self.speed,
            &mut self.specific_force,
            &mut self.angular_velocity,
        ]
        .into_iter()
        .flatten()
        .flatten()
        {
            keep(col, last);
        }
        for col in self.flags.iter_mut().flatten() {
            keep(col, |a, b| a | b);
        }
        if let Some(k) = &mut self.host_kind {
            keep(k, |_, b| b);
        }
        if let Some(c) = &mut self.host_count {
            keep(c, |a, b| a + b);
        }
        if let Some(s) = &mut self.state {
            keep(s, |_, b| b);
        }
        self.frames = self.t.len();
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    /// Duration from the first kept frame to the last, s.
    pub fn duration(&self) -> f64 {
        match (self.t.first(), self.t.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }
}

/// One row of the file; a channel the file lacks is empty (`theta` and `pose` are filled in
/// by the kinematics where the file lacks them).
struct Row {
    t: f64,
    theta: Vec<f64>,
    measured: Vec<f64>,
    target: Vec<f64>,
    effort: Vec<f64>,
    speed: Vec<f64>,
    flags: Vec<u8>,
    pose: Vec<f64>,
    host_kind: f64,
    host_count: u64,
    /// The state code (`None` without the column).
    state: Option<u32>,
    /// Specific force x, y, z then angular rate x, y, z (empty without the IMU columns).
    imu: Vec<f64>,
}

impl Row {
    /// Row values by column (`num`; [`Rows`] has checked every one finite); a state that is
    /// not a code is refused by `bad`.
    fn read(
        c: &Columns,
        num: &dyn Fn(usize) -> f64,
        bad: &dyn Fn(usize, String) -> ReplayError,
    ) -> Result<Row, ReplayError> {
        let all = |idx: &[usize]| idx.iter().map(|&i| num(i)).collect::<Vec<_>>();
        let or_empty = |idx: &Option<Vec<usize>>| idx.as_deref().map(all).unwrap_or_default();
        let target = all(&c.target);
        let measured = or_empty(&c.measured);
        let pose = or_empty(&c.pose);
        // What is drawn: the true positions, else the measured ones, else (filled in from the
        // pose by the caller) nothing yet, else the targets.
        let theta = match (&c.theta, &c.measured, &c.pose) {
            (Some(idx), _, _) => all(idx),
            (None, Some(_), _) => measured.clone(),
            (None, None, Some(_)) => Vec::new(),
            (None, None, None) => target.clone(),
        };
        Ok(Row {
            t: num(c.t),
            theta,
            measured,
            target,
            effort: or_empty(&c.effort),
            speed: or_empty(&c.speed),
            // Flags are small integers; anything else is cut to the three known bits.
            flags: or_empty(&c.flags)
                .iter()
                .map(|f| (f.clamp(0.0, 255.0) as u8) & 0x07)
                .collect(),
            pose,
            host_kind: c.host_kind.map_or(0.0, num),
            host_count: c
                .host_count
                .map_or(0, |i| num(i).clamp(0.0, u32::MAX as f64) as u64),
            state: c.state.map(|i| code(i, num(i), bad)).transpose()?,
            imu: c.imu.as_deref().map(all).unwrap_or_default(),
        })
    }
}

/// Column `i`'s value `v` as a state code: a whole number from 0 to 2³²−1 (the recorder
/// writes the code as it came off the wire); anything else is refused, by `bad`, naming it.
fn code(i: usize, v: f64, bad: &dyn Fn(usize, String) -> ReplayError) -> Result<u32, ReplayError> {
    if v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&v) {
        Ok(v as u32)
    } else {
        Err(bad(i, v.to_string()))
    }
}

/// The name of state `code` in `dialect`'s codes, as its controller reports it (vmp: the
/// feedback's state byte; Moog: bits 0–3 of the status word); a code the dialect does not
/// define is "unknown state N".
pub fn state_name(dialect: crate::config::DialectKind, code: u32) -> String {
    use crate::config::DialectKind;
    use vmp_protocol::moog::wire::{status, MachineState};
    use vmp_protocol::vmp::wire::WireState;
    let known: Option<&str> = match dialect {
        DialectKind::Vmp => match u8::try_from(code).map(WireState::from) {
            Ok(WireState::Parked) => Some("parked"),
            Ok(WireState::Engaging) => Some("engaging"),
            Ok(WireState::Engaged) => Some("engaged"),
            Ok(WireState::Parking) => Some("parking"),
            Ok(WireState::Fault) => Some("fault"),
            Ok(WireState::Unknown(_)) | Err(_) => None,
        },
        DialectKind::Moog6dof2000e if code & !status::STATE_MASK == 0 => {
            match MachineState::from_code(code) {
                MachineState::Unknown(_) => None,
                m => Some(m.name()),
            }
        }
        DialectKind::Moog6dof2000e | DialectKind::Smc3 | DialectKind::OutputString => None,
    };
    known.map_or_else(|| format!("unknown state {code}"), str::to_string)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::header;

    fn t1r2() -> Platform {
        let p = format!("{}/config/t1r2.toml", env!("CARGO_MANIFEST_DIR"));
        crate::config::load(Path::new(&p)).expect("t1r2")
    }

    /// A run-output CSV of `rows` rows at `rate` Hz, actuator 2 saturated on row `sat`; the
    /// IMU's channel i (accel x, y, z, gyro x, y, z, then the raw ones) is t + i.
    fn csv(rows: usize, rate: f64, sat: usize) -> String {
        let mut s = header(3) + "\n";
        for k in 0..rows {
            let t = k as f64 / rate;
            let mut v = vec![t.to_string()];
            v.extend((0..9).map(|i| (t + i as f64).to_string())); // theta, thetam, tau
            v.extend((0..6).map(|a| (a as f64 * 0.01).to_string())); // pose
            v.extend((0..6).map(|_| "0.5".to_string())); // target, omega
            v.extend((0..3).map(|i| if i == 1 && k == sat { "1" } else { "0" }.to_string()));
            v.push("0".into());
            v.extend((0..12).map(|i| (t + i as f64).to_string())); // accel, gyro, raw
            s += &(v.join(",") + "\n");
        }
        s
    }

    #[test]
    fn a_run_output_is_thinned_and_keeps_short_flags() {
        // 2 s at 1 kHz → 200 Hz frames; the saturation on one row between frames is kept.
        let text = csv(2001, 1000.0, 3);
        let rec = Recording::from_reader(text.as_bytes(), "a.csv", &t1r2()).expect("read");
        assert_eq!(rec.rows, 2001);
        assert_eq!(rec.n, 3);
        assert_eq!(rec.frames, 401, "one frame per 5 ms, plus the last row");
        assert_eq!(rec.t[1], 0.005);
        assert_eq!(rec.t.last().copied(), Some(2.0));
        // Row 3 (t = 3 ms) lies between the frames at 0 and 5 ms: it shows in the second.
        let flags = rec.flags.as_ref().expect("a run output has the flags");
        assert_eq!(flags[1][1], 1);
        assert_eq!(flags[1].iter().filter(|f| **f != 0).count(), 1);
        assert_eq!(rec.pose[2][0], 0.02);
        assert!(rec.host_kind.is_none());
        // The IMU of the kept rows (filtered, not raw): accel z of frame 0, gyro x of frame 1.
        let sf = rec.specific_force.as_ref().expect("the IMU");
        let av = rec.angular_velocity.as_ref().expect("the IMU");
        assert_eq!(sf[2][0], 2.0);
        assert_eq!(av[0][1], (0.005 + 3.0) as f32);
        assert_eq!((sf[0].len(), av[2].len()), (401, 401));
        let json: serde_json::Value = serde_json::from_str(&rec.to_json()).expect("json");
        assert_eq!(json["t"].as_array().map(Vec::len), Some(401));
        assert_eq!(json["specific_force"].as_array().map(Vec::len), Some(3));
        assert!(json["host_kind"].is_null());
        // Everything else is the file's own.
        let all = serde_json::json!({
            "theta": "file", "measured": "file", "effort": "file", "speed": "file",
            "flags": "file", "pose": "file", "imu": "file", "host": "absent", "state": "absent"
        });
        assert_eq!(json["channels"], all);
        for k in ["measured", "effort", "speed", "flags"] {
            assert_eq!(json[k].as_array().map(Vec::len), Some(3), "{k}");
        }
    }

    /// A file from before the IMU columns (or one that lost some) replays without the IMU.
    #[test]
    fn a_file_without_the_imu_columns_replays_without_it() {
        let full = csv(20, 1000.0, 99);
        let cut = |line: &str| line.split(',').take(26).collect::<Vec<_>>().join(",");
        let old: String = full.lines().map(|l| cut(l) + "\n").collect();
        assert!(old.lines().next().is_some_and(|h| h.ends_with(",rod_err")));
        let rec = Recording::from_reader(old.as_bytes(), "old.csv", &t1r2()).expect("read");
        assert!(rec.specific_force.is_none() && rec.angular_velocity.is_none());
        assert_eq!(rec.frames, 5);
        let json: serde_json::Value = serde_json::from_str(&rec.to_json()).expect("json");
        assert!(json["specific_force"].is_null() && json["angular_velocity"].is_null());
        assert_eq!(json["channels"]["imu"], "absent");
        // Half of the IMU is none of it.
        let half: String = full.lines().map(|l| cut(l) + ",0,0,0\n").collect();
        let half = half.replacen(",rod_err,0,0,0", ",rod_err,accel_x,accel_y,accel_z", 1);
        let rec = Recording::from_reader(half.as_bytes(), "half.csv", &t1r2()).expect("read");
        assert!(rec.specific_force.is_none());
    }

    #[test]
    fn a_long_file_stays_within_the_frame_budget() {
        // 1200 s at 200 Hz would be 240 000 frames: halved once.
        let mut s = header(3) + "\n";
        let tail: String = ",0".repeat(9 + 6 + 9 + 1 + 12);
        for k in 0..240_000u64 {
            s += &format!("{}{tail}\n", k as f64 / 200.0);
        }
        let rec = Recording::from_reader(s.as_bytes(), "long.csv", &t1r2()).expect("read");
        assert!(rec.frames <= MAX_FRAMES, "{}", rec.frames);
        assert!(rec.frames > MAX_FRAMES / 2);
        assert_eq!(rec.t.last().copied(), Some(239_999.0 / 200.0));
        assert!(rec.t.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn bad_files_are_refused_with_the_line_and_column() {
        let p = t1r2();
        let e = |text: &str| {
            Recording::from_reader(text.as_bytes(), "x.csv", &p)
                .unwrap_err()
                .to_string()
        };
        assert!(e("t,x,y\n0,0,0\n").contains("no column `theta1`"));
        assert!(e(&header(6)).contains("the file has 6 actuators, the platform T1R2"));
        let mut lines: Vec<String> = csv(3, 100.0, 9).lines().map(String::from).collect();
        lines[2] = lines[2].replacen(',', ",abc", 1);
        let msg = e(&(lines.join("\n") + "\n"));
        assert!(
            msg.starts_with("x.csv:3: column `theta1`: `abc")
                && msg.ends_with("is not a finite number"),
            "{msg}"
        );
        let back = csv(3, 100.0, 9).replacen("\n0.02,", "\n0.001,", 1);
        assert!(e(&back).contains("does not increase"), "{}", e(&back));
        assert!(e(&(header(3) + "\n")).contains("no data rows"));
        let missing = Recording::read(Path::new("/nonexistent/r.csv"), &p).unwrap_err();
        assert!(missing
            .to_string()
            .contains("/nonexistent/r.csv: cannot read"));
    }

    fn shipped(name: &str) -> Platform {
        let p = format!("{}/config/{name}", env!("CARGO_MANIFEST_DIR"));
        crate::config::load(Path::new(&p)).expect("shipped config")
    }

    /// A `vmp shadow --record` file of `kind`, written by the shadow's own recorder from
    /// `obs(k)` (feedback k at 100 Hz, the model's demand in force `target(k)`); its text.
    fn shadow_file(
        kind: crate::config::DialectKind,
        n: usize,
        rows: usize,
        obs: impl Fn(usize) -> crate::shadow::decode::Observation,
        target: impl Fn(usize) -> Vec<f64>,
    ) -> String {
        use crate::shadow::record::{Layout, Recorder};
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("r.csv");
        let mut r = Recorder::new(Layout::new(kind, n), Some(&path)).expect("recorder");
        for k in 0..rows {
            let snap = crate::sim::Snapshot::blank(k as u64, n, k as f64 / 100.0);
            let demand = target(k);
            let row = r.row(&obs(k), k as f64 / 100.0, Some((&snap, &demand[..], 2)));
            assert!(row.is_some(), "row {k} recorded");
        }
        r.finish();
        std::fs::read_to_string(&path).expect("the recording")
    }

    fn json_of(rec: &Recording) -> serde_json::Value {
        serde_json::from_str(&rec.to_json()).expect("json")
    }

    /// The arrays of a channel the file lacks are null, not zeros.
    fn assert_absent(json: &serde_json::Value, keys: &[&str], what: &str) {
        for k in keys {
            assert!(json[k].is_null(), "{what}: `{k}` is {}", json[k]);
        }
    }

    /// A Moog shadow recording has the pose only: the measured lengths, efforts, speeds,
    /// flags, IMU and host are absent (null), and the lengths drawn are the inverse kinematics
    /// of the recorded pose, not the targets.
    #[test]
    fn a_moog_shadow_recording_has_the_pose_only_and_nothing_is_made_up() {
        use crate::shadow::decode::Observation;
        let p = shipped("moog-6dof2000e.toml");
        let pose = |k: usize| -> [f64; 6] {
            let t = k as f64 / 100.0;
            [
                0.0,
                0.01 * t,
                0.05 * (3.0 * t).sin(),
                0.02 * t,
                0.0,
                -0.01 * t,
            ]
        };
        let ik = |k: usize| p.kinematics.inverse_unchecked(&pose(k)).expect("reachable");
        // The demand in force leads the pose by 10 mm on every actuator: a replay that shows
        // the targets as the lengths is told apart from one that shows the pose's.
        let text = shadow_file(
            crate::config::DialectKind::Moog6dof2000e,
            6,
            50,
            |k| Observation {
                pose: Some(pose(k)),
                state: Some(2),
                ..Observation::default()
            },
            |k| ik(k).iter().map(|q| q + 0.01).collect(),
        );
        assert!(
            text.starts_with(
                "t,target1,target2,target3,target4,target5,target6,x,y,z,roll,pitch,yaw,state\n"
            ),
            "{text}"
        );
        let rec = Recording::from_reader(text.as_bytes(), "moog.csv", &p).expect("read");
        let c = rec.channels;
        assert_eq!((c.theta, c.pose), (Source::Pose, Source::File));
        for (name, s) in [
            ("measured", c.measured),
            ("effort", c.effort),
            ("speed", c.speed),
            ("flags", c.flags),
            ("imu", c.imu),
            ("host", c.host),
        ] {
            assert_eq!(s, Source::Absent, "{name}");
        }
        let json = json_of(&rec);
        assert_absent(
            &json,
            &[
                "measured",
                "effort",
                "speed",
                "flags",
                "specific_force",
                "angular_velocity",
                "host_kind",
                "host_count",
            ],
            "moog",
        );
        assert_eq!(json["channels"]["theta"], "pose");
        assert_eq!(
            c.absent(),
            [
                "measured positions",
                "efforts",
                "speeds",
                "actuator flags",
                "IMU",
                "host commands"
            ]
        );
        assert_eq!(json["channels"]["measured"], "absent");
        assert_eq!(rec.frames, 50);
        for k in [0, 17, 49] {
            let q = ik(k);
            for i in 0..6 {
                let drawn = f64::from(rec.theta[i][k]);
                assert!(
                    (drawn - q[i]).abs() < 1e-5,
                    "frame {k} leg {i}: {drawn} vs {}",
                    q[i]
                );
                let target = f64::from(rec.target[i][k]);
                assert!((target - q[i] - 0.01).abs() < 1e-5, "the file's targets");
            }
            for a in 0..6 {
                assert!((f64::from(rec.pose[a][k]) - pose(k)[a]).abs() < 1e-6);
            }
        }
    }

    /// A vmp shadow recording has the measured positions, speeds, efforts and pose: those are
    /// the file's, the positions drawn are the measured ones, and the flags, IMU and host are
    /// absent.
    #[test]
    fn a_vmp_shadow_recording_keeps_what_it_has_and_lacks_the_rest() {
        use crate::shadow::decode::Observation;
        let p = shipped("t3r3.toml");
        let text = shadow_file(
            crate::config::DialectKind::Vmp,
            6,
            30,
            |k| {
                let t = k as f64 / 100.0;
                Observation {
                    sim_time: Some(t),
                    targets: Some(vec![0.2; 6]),
                    measured: Some((0..6).map(|i| 0.1 + 0.01 * i as f64 + t).collect()),
                    speed: Some(vec![1.5; 6]),
                    effort: Some((0..6).map(|i| 40.0 + i as f64).collect()),
                    pose: Some([0.0, 0.0, 0.01 * t, 0.0, 0.0, 0.0]),
                    state: Some(2),
                    faults: 0,
                }
            },
            |_| vec![0.0; 6],
        );
        let rec = Recording::from_reader(text.as_bytes(), "vmp.csv", &p).expect("read");
        let c = rec.channels;
        assert_eq!(
            (c.theta, c.measured, c.effort, c.speed, c.pose),
            (
                Source::Measured,
                Source::File,
                Source::File,
                Source::File,
                Source::File
            )
        );
        assert_eq!(
            (c.flags, c.imu, c.host),
            (Source::Absent, Source::Absent, Source::Absent)
        );
        assert_eq!(c.absent(), ["actuator flags", "IMU", "host commands"]);
        let json = json_of(&rec);
        assert_absent(
            &json,
            &[
                "flags",
                "specific_force",
                "angular_velocity",
                "host_kind",
                "host_count",
            ],
            "vmp",
        );
        let measured = rec.measured.as_ref().expect("measured");
        let effort = rec.effort.as_ref().expect("effort");
        let speed = rec.speed.as_ref().expect("speed");
        for k in [0, 29] {
            let t = k as f32 / 100.0;
            for i in 0..6 {
                assert!((measured[i][k] - (0.1 + 0.01 * i as f32 + t)).abs() < 1e-6);
                assert_eq!(rec.theta[i][k], measured[i][k], "drawn at the measured");
                assert_eq!(effort[i][k], 40.0 + i as f32);
                assert_eq!(speed[i][k], 1.5);
                assert_eq!(rec.target[i][k], 0.2);
            }
        }
    }

    /// An SMC3 shadow recording has the measured positions only: the pose is theirs by
    /// forward kinematics (and says so), the rest absent.
    #[test]
    fn an_smc3_shadow_recording_gets_its_pose_from_the_measured_positions() {
        use crate::shadow::decode::Observation;
        let p = shipped("t1r2-smc3.toml");
        let n = p.actuator_count();
        let home = p.kinematics.inverse(&[0.0; 6]).expect("home");
        let text = shadow_file(
            crate::config::DialectKind::Smc3,
            n,
            10,
            |_| Observation {
                measured: Some(home.clone()),
                ..Observation::default()
            },
            |_| vec![0.3; n],
        );
        let rec = Recording::from_reader(text.as_bytes(), "smc3.csv", &p).expect("read");
        let c = rec.channels;
        assert_eq!(
            (c.theta, c.measured, c.pose),
            (Source::Measured, Source::File, Source::Measured)
        );
        assert_eq!(
            (c.effort, c.speed, c.flags),
            (Source::Absent, Source::Absent, Source::Absent)
        );
        assert!(rec.effort.is_none() && rec.speed.is_none() && rec.flags.is_none());
        // At the home angles the plate is at home.
        assert!(rec.pose.iter().all(|a| a[0].abs() < 1e-6), "{:?}", rec.pose);
    }

    /// Targets only: nothing measured; what is drawn is the demand, and says so.
    #[test]
    fn a_file_of_targets_only_is_drawn_from_the_targets_and_says_so() {
        let text = "t,target1,target2,target3\n0,0.1,0.1,0.1\n0.01,0.2,0.2,0.2\n";
        let rec = Recording::from_reader(text.as_bytes(), "d.csv", &t1r2()).expect("read");
        let c = rec.channels;
        assert_eq!(
            (c.theta, c.pose, c.measured),
            (Source::Targets, Source::Targets, Source::Absent)
        );
        assert!(rec.measured.is_none());
        assert_eq!(rec.theta[0], [0.1, 0.2]);
    }

    #[test]
    fn a_recording_brings_its_host_columns() {
        let mut s = header(3) + ",host_kind,host_count,host_nonfinite\n";
        let tail: String = ",0".repeat(9 + 6 + 9 + 1 + 12);
        for k in 0..10 {
            s += &format!("{}{tail},1,1,0\n", k as f64 / 1000.0);
        }
        let rec = Recording::from_reader(s.as_bytes(), "r.csv", &t1r2()).expect("read");
        // Frames at 0 and 5 ms, then the last row: the host counts of all ten rows add up.
        assert_eq!(
            rec.host_count.as_ref().map(|c| c.iter().sum::<u64>()),
            Some(10)
        );
        assert_eq!(rec.host_kind.as_ref().map(Vec::len), Some(rec.frames));
        // A `vmp serve --record` file has every channel but the controller's state (its
        // recorder writes none): nothing else absent, nothing derived.
        let c = rec.channels;
        assert!(
            [c.theta, c.measured, c.effort, c.speed, c.flags, c.pose, c.imu, c.host]
                .iter()
                .all(|s| *s == Source::File),
            "{c:?}"
        );
        assert_eq!(c.absent(), ["controller state"]);
    }

    /// A shadow recording's `state` column comes along, each code named in the dialect of
    /// the platform's `[server]` table; a file without it has none (not "replay" dressed up as
    /// a state); a code that is not a whole number is refused with its line.
    #[test]
    fn a_shadow_recordings_state_is_named_in_its_dialect() {
        use crate::config::DialectKind;
        use crate::shadow::decode::Observation;
        let vmp = shipped("t3r3.toml");
        assert_eq!(vmp.server.dialect, DialectKind::Vmp);
        let code = |k: usize| match k {
            0..=4 => 0,
            5..=9 => 1,
            10..=24 => 2,
            _ => 4,
        };
        let text = shadow_file(
            DialectKind::Vmp,
            6,
            30,
            |k| Observation {
                sim_time: Some(k as f64 / 100.0),
                targets: Some(vec![0.2; 6]),
                measured: Some(vec![0.1; 6]),
                speed: Some(vec![0.0; 6]),
                effort: Some(vec![1.0; 6]),
                pose: Some([0.0; 6]),
                state: Some(code(k)),
                faults: 0,
            },
            |_| vec![0.0; 6],
        );
        let rec = Recording::from_reader(text.as_bytes(), "vmp.csv", &vmp).expect("read");
        assert_eq!(rec.channels.state, Source::File);
        assert_eq!(rec.state, Some((0..30).map(code).collect::<Vec<u32>>()));
        let names: Vec<(u32, &str)> = rec
            .state_names
            .iter()
            .map(|(k, v)| (*k, v.as_str()))
            .collect();
        assert_eq!(
            names,
            [(0, "parked"), (1, "engaging"), (2, "engaged"), (4, "fault")]
        );
        let json = json_of(&rec);
        assert_eq!(json["state"][12], 2);
        assert_eq!(json["state_names"]["4"], "fault");

        // Moog: the status word's machine state codes; one it does not define is said so.
        let moog = shipped("moog-6dof2000e.toml");
        assert_eq!(moog.server.dialect, DialectKind::Moog6dof2000e);
        let text = shadow_file(
            DialectKind::Moog6dof2000e,
            6,
            20,
            |k| Observation {
                pose: Some([0.0; 6]),
                state: Some(if k < 15 { 3 } else { 5 }),
                ..Observation::default()
            },
            |_| vec![0.0; 6],
        );
        let rec = Recording::from_reader(text.as_bytes(), "moog.csv", &moog).expect("read");
        let names: Vec<(u32, &str)> = rec
            .state_names
            .iter()
            .map(|(k, v)| (*k, v.as_str()))
            .collect();
        assert_eq!(names, [(3, "engaged"), (5, "unknown state 5")]);
        assert_eq!(
            state_name(DialectKind::Moog6dof2000e, 0x13),
            "unknown state 19"
        );
        assert_eq!(state_name(DialectKind::Vmp, 300), "unknown state 300");

        // A run output has no state: absent, and listed as such.
        let rec =
            Recording::from_reader(csv(20, 100.0, 0).as_bytes(), "run.csv", &t1r2()).expect("read");
        assert_eq!(rec.channels.state, Source::Absent);
        assert!(rec.channels.absent().contains(&"controller state"));
        assert!(json_of(&rec)["state"].is_null());

        // A state that is not a code: refused with the line and the column.
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        lines[4] = format!("{},2.5", lines[4].rsplit_once(',').expect("cells").0);
        let bad = lines.join("\n");
        let err = Recording::from_reader(bad.as_bytes(), "moog.csv", &moog).expect_err("refused");
        let msg = err.to_string();
        assert!(
            msg.starts_with("moog.csv:5: column `state`: `2.5` is not a state code"),
            "{msg}"
        );
    }
}
