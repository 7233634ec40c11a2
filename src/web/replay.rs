//! `vmp view`: a `vmp run` output or a `vmp serve --record` file, read into frames for the page
//! (`GET /api/recording`).
//!
//! The file is read row by row and kept at most [`MAX_FRAME_RATE`] frames per second and
//! [`MAX_FRAMES`] frames in all (a long session is thinned evenly): the page plays it at its
//! own frame rate and nothing finer is drawn. The actuator flags of the rows left out are
//! OR-ed into the next kept row, so a saturation shorter than a frame still shows. A
//! recording's host columns (`host_kind`, `host_count`) come along when present, and so does
//! the virtual IMU (`accel_x..z`, `gyro_x..z`: the filtered specific force and angular rate,
//! as the live view shows them); a file written before vmp had the IMU has none, and the page
//! says so.

use std::path::Path;

use serde::Serialize;

use super::Scene;
use crate::config::Platform;

/// Frames per second kept at most.
pub const MAX_FRAME_RATE: f64 = 200.0;
/// Frames kept at most (an hour at about 55 Hz).
pub const MAX_FRAMES: usize = 200_000;

/// Why a file cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {file}: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {source}")]
    Csv { file: String, source: csv::Error },
    #[error("{file}: not a `vmp run` output or `vmp serve --record` file: no column `{column}`")]
    Column { file: String, column: String },
    #[error("{file}: the file has {file_n} actuators, the platform {platform} ({origin}) {platform_n}: give its platform file with --config")]
    Actuators {
        file: String,
        file_n: usize,
        platform: String,
        origin: String,
        platform_n: usize,
    },
    #[error("{file}: line {line}: column `{column}`: {value:?} is not a number")]
    Number {
        file: String,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{file}: line {line}: time {t} is not finite or goes back (previous {previous})")]
    Time {
        file: String,
        line: u64,
        t: f64,
        previous: f64,
    },
    #[error("{file}: no rows")]
    Empty { file: String },
}

/// A recording as the page plays it: one array per channel (columns, not rows).
#[derive(Clone, Debug, Serialize)]
pub struct Recording {
    #[serde(skip)]
    pub scene: Scene,
    pub file: String,
    /// Rows in the file, and frames kept.
    pub rows: u64,
    pub frames: usize,
    pub n: usize,
    pub t: Vec<f64>,
    pub theta: Vec<Vec<f32>>,
    pub measured: Vec<Vec<f32>>,
    pub target: Vec<Vec<f32>>,
    pub effort: Vec<Vec<f32>>,
    pub speed: Vec<Vec<f32>>,
    pub flags: Vec<Vec<u8>>,
    /// x, y, z, roll, pitch, yaw.
    pub pose: Vec<Vec<f32>>,
    /// A recording's host columns: the last command's code and the commands since the
    /// previous kept frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub host_kind: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub host_count: Option<Vec<u64>>,
    /// The virtual IMU, sensor frame, when the file has it: specific force (m/s²) and angular
    /// rate (rad/s), x, y, z each.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub specific_force: Option<Vec<Vec<f32>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angular_velocity: Option<Vec<Vec<f32>>>,
}

/// Where each channel is in the file. Only `t` and the targets are required: without
/// `theta*` the drawing uses `thetam*` (or the targets), without a pose the forward kinematics
/// of the angles, and missing efforts, speeds and flags read as 0.
struct Columns {
    t: usize,
    theta: Vec<usize>,
    measured: Vec<usize>,
    effort: Option<Vec<usize>>,
    pose: Option<Vec<usize>>,
    target: Vec<usize>,
    speed: Option<Vec<usize>>,
    flags: Option<Vec<usize>>,
    host_kind: Option<usize>,
    host_count: Option<usize>,
    /// `accel_x..z` then `gyro_x..z`, when the file has all six.
    imu: Option<Vec<usize>>,
}

impl Recording {
    /// Read `path` for `platform` (its actuator count must be the file's).
    pub fn read(path: &Path, platform: &Platform) -> Result<Recording, ReplayError> {
        let file = path.display().to_string();
        let f = std::fs::File::open(path).map_err(|source| ReplayError::Io {
            file: file.clone(),
            source,
        })?;
        Recording::from_reader(f, &file, platform)
    }

    /// Read CSV text from `r`; `file` names it in errors.
    pub fn from_reader<R: std::io::Read>(
        r: R,
        file: &str,
        platform: &Platform,
    ) -> Result<Recording, ReplayError> {
        let csv_err = |source| ReplayError::Csv {
            file: file.to_string(),
            source,
        };
        let mut reader = csv::ReaderBuilder::new().has_headers(true).from_reader(r);
        let headers = reader.headers().map_err(csv_err)?.clone();
        let find = |name: &str| headers.iter().position(|h| h.trim() == name);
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
        let n = [count("theta"), count("thetam"), count("target")]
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
        let target = per("target")?;
        let measured = maybe("thetam");
        let theta = maybe("theta")
            .or_else(|| measured.clone())
            .unwrap_or_else(|| target.clone());
        let pose: Option<Vec<usize>> = ["x", "y", "z", "roll", "pitch", "yaw"]
            .iter()
            .map(|a| find(a))
            .collect();
        let cols = Columns {
            t: need("t".into())?,
            measured: measured.unwrap_or_else(|| theta.clone()),
            theta,
            effort: maybe("tau"),
            pose,
            target,
            speed: maybe("omega"),
            flags: maybe("flags"),
            host_kind: find("host_kind"),
            host_count: find("host_count"),
            imu: ["accel", "gyro"]
                .iter()
                .flat_map(|p| ["x", "y", "z"].map(|a| format!("{p}_{a}")))
                .map(|name| find(&name))
                .collect(),
        };
        let mut rec = Recording {
            scene: Scene::new(platform, "replay", file),
            file: file.to_string(),
            rows: 0,
            frames: 0,
            n,
            t: Vec::new(),
            theta: vec![Vec::new(); n],
            measured: vec![Vec::new(); n],
            target: vec![Vec::new(); n],
            effort: vec![Vec::new(); n],
            speed: vec![Vec::new(); n],
            flags: vec![Vec::new(); n],
            pose: vec![Vec::new(); 6],
            host_kind: cols.host_kind.map(|_| Vec::new()),
            host_count: cols.host_count.map(|_| Vec::new()),
            specific_force: cols.imu.as_ref().map(|_| vec![Vec::new(); 3]),
            angular_velocity: cols.imu.as_ref().map(|_| vec![Vec::new(); 3]),
        };

        // First pass over the rows is the only one: the duration is not known before the end,
        // so thin at MAX_FRAME_RATE and, past MAX_FRAMES, halve what is kept.
        let mut step = 1.0 / MAX_FRAME_RATE;
        let mut next_t = f64::NEG_INFINITY;
        let mut previous = f64::NEG_INFINITY;
        let mut flags_since = vec![0u8; n];
        let mut host_since = 0u64;
        let mut pending: Option<Row> = None;
        let mut last_pose: Vec<f64> = vec![0.0; 6];
        let mut record = csv::StringRecord::new();
        while reader.read_record(&mut record).map_err(csv_err)? {
            rec.rows += 1;
            let line = record.position().map_or(rec.rows + 1, |p| p.line());
            let num = |i: usize| -> Result<f64, ReplayError> {
                let v = record.get(i).unwrap_or("").trim();
                v.parse::<f64>().map_err(|_| ReplayError::Number {
                    file: file.to_string(),
                    line,
                    column: headers.get(i).unwrap_or("?").to_string(),
                    value: v.to_string(),
                })
            };
            let t = num(cols.t)?;
            if !t.is_finite() || t < previous {
                return Err(ReplayError::Time {
                    file: file.to_string(),
                    line,
                    t,
                    previous,
                });
            }
            previous = t;
            let mut row = Row::read(&cols, &num)?;
            if cols.pose.is_none() {
                // No pose in the file: where the angles put the plate (the last pose the
                // guess; home where the kinematics do not converge).
                let guess: [f64; 6] =
                    std::array::from_fn(|a| last_pose.get(a).copied().unwrap_or(0.0));
                let p = platform
                    .kinematics
                    .forward(&row.theta, &guess)
                    .unwrap_or([0.0; 6]);
                row.pose = p.to_vec();
                last_pose = row.pose.clone();
            }
            for (acc, f) in flags_since.iter_mut().zip(&row.flags) {
                *acc |= f;
            }
            host_since += row.host_count;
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
            return Err(ReplayError::Empty {
                file: file.to_string(),
            });
        }
        Ok(rec)
    }

    fn push(&mut self, row: &Row, flags: &[u8], host: u64) {
        self.t.push(row.t);
        for i in 0..self.n {
            self.theta[i].push(row.theta[i] as f32);
            self.measured[i].push(row.measured[i] as f32);
            self.target[i].push(row.target[i] as f32);
            self.effort[i].push(row.effort[i] as f32);
            self.speed[i].push(row.speed[i] as f32);
            self.flags[i].push(flags[i]);
        }
        for a in 0..6 {
            self.pose[a].push(row.pose[a] as f32);
        }
        if let Some(k) = &mut self.host_kind {
            k.push(row.host_kind);
        }
        if let Some(c) = &mut self.host_count {
            c.push(host);
        }
        if let (Some(sf), Some(av)) = (&mut self.specific_force, &mut self.angular_velocity) {
            let (force, rate) = row.imu.split_at(row.imu.len().min(3));
            for (axes, values) in [(sf, force), (av, rate)] {
                for (axis, v) in axes.iter_mut().zip(values) {
                    axis.push(*v as f32);
                }
            }
        }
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
        for i in 0..self.n {
            keep(&mut self.theta[i], last);
            keep(&mut self.measured[i], last);
            keep(&mut self.target[i], last);
            keep(&mut self.effort[i], last);
            keep(&mut self.speed[i], last);
            keep(&mut self.flags[i], |a, b| a | b);
        }
        for a in 0..6 {
            keep(&mut self.pose[a], last);
        }
        if let Some(k) = &mut self.host_kind {
            keep(k, |_, b| b);
        }
        if let Some(c) = &mut self.host_count {
            keep(c, |a, b| a + b);
        }
        for axes in [&mut self.specific_force, &mut self.angular_velocity]
            .into_iter()
            .flatten()
        {
            for axis in axes {
                keep(axis, last);
            }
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
    /// Specific force x, y, z then angular rate x, y, z (empty without the IMU columns).
    imu: Vec<f64>,
}

impl Row {
    fn read(
        c: &Columns,
        num: &dyn Fn(usize) -> Result<f64, ReplayError>,
    ) -> Result<Row, ReplayError> {
        let all = |idx: &[usize]| idx.iter().map(|&i| num(i)).collect::<Result<Vec<_>, _>>();
        let n = c.target.len();
        let or_zero = |idx: &Option<Vec<usize>>, k: usize| match idx {
            Some(idx) => all(idx),
            None => Ok(vec![0.0; k]),
        };
        Ok(Row {
            t: num(c.t)?,
            theta: all(&c.theta)?,
            measured: all(&c.measured)?,
            target: all(&c.target)?,
            effort: or_zero(&c.effort, n)?,
            speed: or_zero(&c.speed, n)?,
            // Flags are small integers; anything else is cut to the three known bits.
            flags: or_zero(&c.flags, n)?
                .iter()
                .map(|f| (f.clamp(0.0, 255.0) as u8) & 0x07)
                .collect(),
            pose: or_zero(&c.pose, 6)?,
            host_kind: c.host_kind.map(num).transpose()?.unwrap_or(0.0),
            host_count: c
                .host_count
                .map(num)
                .transpose()?
                .map_or(0, |v| v.clamp(0.0, u32::MAX as f64) as u64),
            imu: c.imu.as_deref().map(all).transpose()?.unwrap_or_default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::run::header;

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
        assert_eq!(rec.flags[1][1], 1);
        assert_eq!(rec.flags[1].iter().filter(|f| **f != 0).count(), 1);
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
        assert!(json.get("host_kind").is_none());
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
        assert!(json.get("specific_force").is_none());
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
            msg.contains("line 3") && msg.contains("not a number"),
            "{msg}"
        );
        let back = csv(3, 100.0, 9).replacen("\n0.02,", "\n0.001,", 1);
        assert!(e(&back).contains("goes back"), "{}", e(&back));
        assert!(e(&(header(3) + "\n")).contains("no rows"));
        let missing = Recording::read(Path::new("/nonexistent/r.csv"), &p).unwrap_err();
        assert!(missing
            .to_string()
            .contains("cannot read /nonexistent/r.csv"));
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
    }
}
