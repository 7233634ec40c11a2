//! The recording: the one CSV schema that `vmp run` writes, `vmp serve --record` and `vmp shadow
//! --record` write too, and `vmp compare`, `vmp fit` and `vmp view` read.
//!
//! - The column names ([`col`]): `t`, then per actuator `theta1..N` (true position),
//!   `thetam1..N` (measured, the encoder), `tau1..N` (torque or force), the pose `x, y, z,
//!   roll, pitch, yaw`, then `target1..N`, `omega1..N` (speed), `flags1..N` (1 torque
//!   saturated, 2 speed-limited, 4 at end stop), `rod_err`, then the virtual IMU: `accel_x..z`
//!   (specific force, m/s²) and `gyro_x..z` (angular velocity, rad/s) in the sensor frame as
//!   the `[sensor]` filter reports them, and `accel_raw_x..z`, `gyro_raw_x..z` before the
//!   filter ([`header`]).
//! - The writer: [`header`] and [`write_row`], one row per snapshot, every number in its
//!   shortest round-trip form (a byte-identical file for the same run).
//! - The reader: [`Recording`], a time column and named channels, its checks naming the file,
//!   the line and the column ([`RecordingError`]); [`Rows`], the same reader row by row (for
//!   `vmp view`, which keeps only part of a long file).

pub mod number;
mod read;

use std::io::{self, Write};

pub use read::{Recording, RecordingError, Rows};

use crate::sim::Snapshot;

/// The names of a recording's columns.
pub mod col {
    /// Time, s.
    pub const TIME: &str = "t";
    /// True position per actuator (rad or m): `theta1..N`.
    pub const THETA: &str = "theta";
    /// Measured (encoder) position per actuator: `thetam1..N`.
    pub const MEASURED: &str = "thetam";
    /// Torque (N·m) or force (N) per actuator: `tau1..N`.
    pub const EFFORT: &str = "tau";
    /// Target in force per actuator: `target1..N`.
    pub const TARGET: &str = "target";
    /// Speed per actuator (rad/s or m/s): `omega1..N`.
    pub const SPEED: &str = "omega";
    /// Flags per actuator (`crate::sim::flags`): `flags1..N`.
    pub const FLAGS: &str = "flags";
    /// The worst rod-length (or joint) error of the tick, m.
    pub const ROD_ERR: &str = "rod_err";
    /// The plate's pose relative to home (m, rad).
    pub const POSE: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
    /// The virtual IMU's channels, each with `_x`, `_y`, `_z`: filtered, then raw.
    pub const IMU: [&str; 4] = ["accel", "gyro", "accel_raw", "gyro_raw"];
    /// The axes of an IMU channel.
    pub const AXES: [&str; 3] = ["x", "y", "z"];

    /// The unit of a column, by its name (`None`: flags, or a column of no recording). A
    /// per-actuator column's is the rotary's or the linear actuator's: the recording does not
    /// say which.
    pub fn unit(column: &str) -> Option<&'static str> {
        let prefix = column.trim_end_matches(|c: char| c.is_ascii_digit());
        let per_actuator = prefix.len() < column.len();
        match prefix {
            TIME => Some("s"),
            THETA | MEASURED | TARGET if per_actuator => Some("rad or m"),
            EFFORT if per_actuator => Some("N·m or N"),
            SPEED if per_actuator => Some("rad/s or m/s"),
            ROD_ERR | "x" | "y" | "z" => Some("m"),
            "roll" | "pitch" | "yaw" => Some("rad"),
            _ if column.starts_with("accel") => Some("m/s²"),
            _ if column.starts_with("gyro") => Some("rad/s"),
            _ => None,
        }
    }

    /// `prefix1..prefixN`: a per-actuator column for `n` actuators.
    pub fn per_actuator(prefix: &str, n: usize) -> impl Iterator<Item = String> + '_ {
        (1..=n).map(move |i| format!("{prefix}{i}"))
    }
}

/// The header of a recording of `n` actuators.
pub fn header(n: usize) -> String {
    let mut h = vec![col::TIME.to_string()];
    for p in [col::THETA, col::MEASURED, col::EFFORT] {
        h.extend(col::per_actuator(p, n));
    }
    h.extend(col::POSE.iter().map(|s| s.to_string()));
    for p in [col::TARGET, col::SPEED, col::FLAGS] {
        h.extend(col::per_actuator(p, n));
    }
    h.push(col::ROD_ERR.to_string());
    for p in col::IMU {
        h.extend(col::AXES.iter().map(|a| format!("{p}_{a}")));
    }
    h.join(",")
}

/// Write one snapshot as a row (the columns of [`header`]). Numbers are written in their
/// shortest round-trip form, so the file is deterministic and lossless.
pub fn write_row<W: Write>(w: &mut W, s: &Snapshot, rate: f64) -> io::Result<()> {
    let mut row = Vec::with_capacity(2048);
    number::push_f64(&mut row, s.tick as f64 / rate);
    number::push_cells(
        &mut row,
        s.theta()
            .iter()
            .chain(s.measured())
            .chain(s.torque())
            .chain(&s.pose)
            .chain(s.target())
            .chain(s.speed()),
    );
    for f in s.flags() {
        write!(row, ",{f}")?;
    }
    number::push_cells(
        &mut row,
        std::iter::once(&s.rod_error)
            .chain(&s.specific_force)
            .chain(&s.angular_velocity)
            .chain(&s.specific_force_raw)
            .chain(&s.angular_velocity_raw),
    );
    row.push(b'\n');
    w.write_all(&row)
}
