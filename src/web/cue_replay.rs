//! `vmp view` of a `vmp cue` output: beside the machine (the replay's positions and pose, read
//! as for any recording), per axis the vehicle's motion, what the simulated machine delivered
//! at the head, and what a rider perceives of each (docs/cueing.md, "Output of `vmp cue`").
//!
//! Specific force is shown less rest (fz − g), as the perceived values are, so that the four
//! lines of an axis share one scale. The values are those of the file's rows at the replay's
//! kept frame times.

use std::path::Path;

use serde::Serialize;

use super::replay::ReplayError;
use crate::recording::Rows;

/// A cue output's motion per axis (surge, sway, heave in m/s² less rest; roll, pitch, yaw rate
/// in rad/s), one array per axis at the replay's frames.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CueChannels {
    pub vehicle: Vec<Vec<f32>>,
    pub delivered: Vec<Vec<f32>>,
    pub perceived_vehicle: Vec<Vec<f32>>,
    pub perceived_delivered: Vec<Vec<f32>>,
}

impl CueChannels {
    /// The fields, in the order of [`GROUPS`].
    fn groups(&mut self) -> [&mut Vec<Vec<f32>>; 4] {
        [
            &mut self.vehicle,
            &mut self.delivered,
            &mut self.perceived_vehicle,
            &mut self.perceived_delivered,
        ]
    }
}

const AXES: [&str; 6] = ["fx", "fy", "fz", "p", "q", "r"];

/// The column groups read, in the order of [`CueChannels`]' fields.
const GROUPS: [&str; 4] = ["veh_", "head_", "perc_veh_", "perc_head_"];

fn columns(header: &[String]) -> Option<Vec<usize>> {
    let find = |name: String| header.iter().position(|h| *h == name);
    let mut out = Vec::with_capacity(1 + 24);
    out.push(find("t".to_string())?);
    for g in GROUPS {
        for a in AXES {
            out.push(find(format!("{g}{a}"))?);
        }
    }
    Some(out)
}

/// The cue channels of the file at `path` at the frame times `t` (increasing), with gravity
/// `g`; None when the file is not a cue output. The file is read as a recording
/// ([`crate::recording::Rows`]: its errors name file, line and column).
pub fn read(path: &Path, t: &[f64], g: f64) -> Result<Option<CueChannels>, ReplayError> {
    let file = path.display().to_string();
    let f = std::fs::File::open(path).map_err(|source| ReplayError::Io {
        file: file.clone(),
        source,
    })?;
    let mut rows = Rows::new(f, &file)?;
    let Some(cols) = columns(rows.header()) else {
        return Ok(None);
    };
    let axes = || (0..6).map(|_| Vec::with_capacity(t.len())).collect();
    let mut out = CueChannels {
        vehicle: axes(),
        delivered: axes(),
        perceived_vehicle: axes(),
        perceived_delivered: axes(),
    };
    let mut next = 0usize;
    while next < t.len() {
        let Some((_, values)) = rows.next_row()? else {
            break;
        };
        let value = |k: usize| values.get(cols[k]).copied().unwrap_or(f64::NAN);
        // The row of each kept frame: the first at or after its time.
        if value(0) + 1e-9 < t[next] {
            continue;
        }
        for (gi, group) in out.groups().into_iter().enumerate() {
            for (a, axis) in group.iter_mut().enumerate() {
                let mut v = value(1 + 6 * gi + a);
                if gi < 2 && a == 2 {
                    v -= g;
                }
                axis.push(v as f32);
            }
        }
        next += 1;
    }
    // Frames past the file's last row (none when it is the file the frames came from).
    for group in out.groups() {
        for axis in group.iter_mut() {
            axis.resize(t.len(), f32::NAN);
        }
    }
    Ok(Some(out))
}
