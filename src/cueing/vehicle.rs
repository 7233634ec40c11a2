//! A vehicle log: `t, fx, fy, fz, p, q, r` — specific force (m/s²) and angular velocity
//! (rad/s) at the driver's or pilot's head, vehicle body axes (x forward, y left, z up; at rest
//! fz = +9.81), any rate at least `[cueing] min_vehicle_rate_hz`, the columns in any order.
//! Each row holds until the next (a row at t applies from the first tick with k·Δt ≥ t).

use std::path::Path;

/// The columns a vehicle log must have.
pub const COLUMNS: [&str; 7] = ["t", "fx", "fy", "fz", "p", "q", "r"];

/// Why a vehicle log was refused: every one names the file, and the line where there is one.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: the file is empty (expected a header `t,fx,fy,fz,p,q,r`)")]
    Empty { path: String },
    #[error(
        "{path}:1: the header has no column `{column}` (expected `t,fx,fy,fz,p,q,r`, in any order)"
    )]
    MissingColumn { path: String, column: String },
    #[error("{path}:1: column `{column}` is not one of `t,fx,fy,fz,p,q,r` (or is there twice)")]
    UnknownColumn { path: String, column: String },
    #[error("{path}:{line}: expected {expected} values, got {got}")]
    Width {
        path: String,
        line: usize,
        expected: usize,
        got: usize,
    },
    #[error("{path}:{line}: column `{column}`: `{cell}` is not a finite number")]
    Number {
        path: String,
        line: usize,
        column: String,
        cell: String,
    },
    #[error(
        "{path}:{line}: t = {t} s is not after the previous row's {prev} s (time must go forward)"
    )]
    Backwards {
        path: String,
        line: usize,
        t: f64,
        prev: f64,
    },
    #[error("{path}:{line}: t = {t} s is negative")]
    Negative { path: String, line: usize, t: f64 },
    #[error("{path}:{line}: {gap} s after the previous row: a rate of {rate:.3} Hz, below the {min} Hz the cueing needs at the controller's {controller} Hz (`[cueing] min_vehicle_rate_hz`)")]
    RateTooLow {
        path: String,
        line: usize,
        gap: f64,
        rate: f64,
        min: f64,
        controller: f64,
    },
    #[error("{path}: no data rows")]
    NoRows { path: String },
}

/// A vehicle log, parsed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Vehicle {
    pub times: Vec<f64>,
    /// Per row: fx, fy, fz.
    pub force: Vec<[f64; 3]>,
    /// Per row: p, q, r.
    pub rate: Vec<[f64; 3]>,
}

impl Vehicle {
    pub fn last_time(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }
}

/// True if the text's header (its first non-empty line) is a vehicle log's.
pub fn is_vehicle_log(text: &str) -> bool {
    let Some(header) = text.lines().find(|l| !l.trim().is_empty()) else {
        return false;
    };
    let mut names: Vec<&str> = header.split(',').map(str::trim).collect();
    names.sort_unstable();
    let mut want = COLUMNS.to_vec();
    want.sort_unstable();
    names == want
}

/// Read a vehicle log; rows must be no further apart than 1 / `min_rate` s.
pub fn read(path: &Path, min_rate: f64, controller_rate: f64) -> Result<Vehicle, VehicleError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| VehicleError::Read {
        path: origin.clone(),
        source,
    })?;
    parse(&text, &origin, min_rate, controller_rate)
}

/// Parse vehicle-log text; `origin` names it in errors.
pub fn parse(
    text: &str,
    origin: &str,
    min_rate: f64,
    controller_rate: f64,
) -> Result<Vehicle, VehicleError> {
    let path = || origin.to_string();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(VehicleError::Empty { path: path() });
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    // order[c] = which of COLUMNS column c of the file is.
    let mut order = Vec::with_capacity(names.len());
    for name in &names {
        match COLUMNS.iter().position(|c| c == name) {
            Some(i) if !order.contains(&i) => order.push(i),
            _ => {
                return Err(VehicleError::UnknownColumn {
                    path: path(),
                    column: name.to_string(),
                })
            }
        }
    }
    if let Some(missing) = (0..COLUMNS.len()).find(|i| !order.contains(i)) {
        return Err(VehicleError::MissingColumn {
            path: path(),
            column: COLUMNS[missing].to_string(),
        });
    }
    let max_gap = 1.0 / min_rate;
    let mut v = Vehicle::default();
    for (idx, line) in lines {
        let lineno = idx + 1;
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != names.len() {
            return Err(VehicleError::Width {
                path: path(),
                line: lineno,
                expected: names.len(),
                got: cells.len(),
            });
        }
        let mut row = [0.0; 7];
        for (c, cell) in cells.iter().enumerate() {
            let x = cell
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| VehicleError::Number {
                    path: path(),
                    line: lineno,
                    column: names[c].to_string(),
                    cell: cell.to_string(),
                })?;
            row[order[c]] = x;
        }
        let t = row[0];
        if t < 0.0 {
            return Err(VehicleError::Negative {
                path: path(),
                line: lineno,
                t,
            });
        }
        if let Some(&prev) = v.times.last() {
            if t <= prev {
                return Err(VehicleError::Backwards {
                    path: path(),
                    line: lineno,
                    t,
                    prev,
                });
            }
            let gap = t - prev;
            if gap > max_gap * (1.0 + 1e-9) {
                return Err(VehicleError::RateTooLow {
                    path: path(),
                    line: lineno,
                    gap,
                    rate: 1.0 / gap,
                    min: min_rate,
                    controller: controller_rate,
                });
            }
        }
        v.times.push(t);
        v.force.push([row[1], row[2], row[3]]);
        v.rate.push([row[4], row[5], row[6]]);
    }
    if v.times.is_empty() {
        return Err(VehicleError::NoRows { path: path() });
    }
    Ok(v)
}
