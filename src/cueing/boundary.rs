//! OMCT boundaries the user gives (`vmp omct --boundaries F.csv`): per pair, the gain and phase
//! a design must stay between, at frequencies of the user's choosing (docs/cueing.md).
//!
//! ```text
//! pair,omega_rad_s,gain_min,gain_max,phase_min_deg,phase_max_deg
//! pitch->pitch,0.1,0.2,1.2,,
//! pitch->pitch,1.0,0.6,1.2,-20,40
//! ```
//!
//! A pair is named as in the OMCT table (`pitch→pitch`, or `pitch->pitch`); an empty cell is no
//! bound; `#` starts a comment line. Between a pair's rows (ω increasing) a bound is
//! interpolated linearly in log ω (the gain's in log gain too); a test frequency outside a
//! pair's rows is not checked. The phase is taken (± 360°) nearest the middle of its bounds.

use std::path::Path;

use super::omct::{self, Point, AXES};

/// Why a boundaries file was refused.
#[derive(Debug, thiserror::Error)]
pub enum BoundaryError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: expected the header `{HEADER}`")]
    Header { path: String, line: usize },
    #[error("{path}:{line}: expected 6 cells, got {got}")]
    Cells {
        path: String,
        line: usize,
        got: usize,
    },
    #[error("{path}:{line}: `{name}` is not an OMCT pair (e.g. `pitch->pitch`, `surge->pitch`)")]
    Pair {
        path: String,
        line: usize,
        name: String,
    },
    #[error("{path}:{line}: column `{column}`: `{cell}` is not a finite number")]
    Number {
        path: String,
        line: usize,
        column: &'static str,
        cell: String,
    },
    #[error("{path}:{line}: omega_rad_s = {omega} is not above the pair's previous row's {prev} (and > 0)")]
    Order {
        path: String,
        line: usize,
        omega: f64,
        prev: f64,
    },
    #[error("{path}:{line}: {what}_min is above {what}_max")]
    MinAboveMax {
        path: String,
        line: usize,
        what: &'static str,
    },
    #[error("{path}:{line}: gain bounds must be > 0 (they are interpolated in log gain)")]
    GainNotPositive { path: String, line: usize },
    #[error("{path}: no boundary rows")]
    NoRows { path: String },
}

/// The header a boundaries file starts with.
pub const HEADER: &str = "pair,omega_rad_s,gain_min,gain_max,phase_min_deg,phase_max_deg";

/// One row: a pair's bounds at ω.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub pair: (usize, usize),
    pub omega: f64,
    /// [gain_min, gain_max, phase_min_deg, phase_max_deg], None = no bound.
    pub bounds: [Option<f64>; 4],
}

/// A boundaries file.
#[derive(Debug, Clone, PartialEq)]
pub struct Boundaries {
    pub rows: Vec<Row>,
}

/// A test outside a bound.
#[derive(Debug, Clone, PartialEq)]
pub struct Outside {
    pub pair: (usize, usize),
    pub omega: f64,
    /// `gain` or `phase`.
    pub quantity: &'static str,
    pub value: f64,
    pub min: Option<f64>,
    pub max: Option<f64>,
}

impl std::fmt::Display for Outside {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let unit = if self.quantity == "phase" { "°" } else { "" };
        let bound = |b: Option<f64>| b.map_or("–".to_string(), |b| format!("{b:.4}{unit}"));
        write!(
            f,
            "{} at {:.3} rad/s: {} {:.4}{unit} outside [{}, {}]",
            omct::pair_name(self.pair),
            self.omega,
            self.quantity,
            self.value,
            bound(self.min),
            bound(self.max)
        )
    }
}

/// `surge->pitch` or `surge→pitch` as a pair of [`omct::PAIRS`].
pub fn parse_pair(name: &str) -> Option<(usize, usize)> {
    let (i, o) = name.split_once("->").or_else(|| name.split_once('→'))?;
    let axis = |a: &str| AXES.iter().position(|x| *x == a.trim());
    let pair = (axis(i)?, axis(o)?);
    omct::PAIRS.contains(&pair).then_some(pair)
}

/// Read a boundaries file.
pub fn read(path: &Path) -> Result<Boundaries, BoundaryError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| BoundaryError::Read {
        path: origin.clone(),
        source,
    })?;
    parse(&text, &origin)
}

const COLUMNS: [&str; 6] = [
    "pair",
    "omega_rad_s",
    "gain_min",
    "gain_max",
    "phase_min_deg",
    "phase_max_deg",
];

/// Parse boundaries text; `origin` names it in errors.
pub fn parse(text: &str, origin: &str) -> Result<Boundaries, BoundaryError> {
    let path = || origin.to_string();
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    match lines.next() {
        Some((_, h)) if h.split(',').map(str::trim).eq(COLUMNS) => {}
        Some((line, _)) => return Err(BoundaryError::Header { path: path(), line }),
        None => return Err(BoundaryError::NoRows { path: path() }),
    }
    let mut rows: Vec<Row> = Vec::new();
    for (line, l) in lines {
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        if cells.len() != 6 {
            return Err(BoundaryError::Cells {
                path: path(),
                line,
                got: cells.len(),
            });
        }
        let pair = parse_pair(cells[0]).ok_or_else(|| BoundaryError::Pair {
            path: path(),
            line,
            name: cells[0].to_string(),
        })?;
        let number = |k: usize| -> Result<Option<f64>, BoundaryError> {
            if cells[k].is_empty() && k > 1 {
                return Ok(None);
            }
            match cells[k].parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(BoundaryError::Number {
                    path: path(),
                    line,
                    column: COLUMNS[k],
                    cell: cells[k].to_string(),
                }),
            }
        };
        let omega = number(1)?.unwrap_or(0.0);
        let bounds = [number(2)?, number(3)?, number(4)?, number(5)?];
        let prev = rows
            .iter()
            .rev()
            .find(|r| r.pair == pair)
            .map_or(0.0, |r| r.omega);
        if omega <= prev {
            return Err(BoundaryError::Order {
                path: path(),
                line,
                omega,
                prev,
            });
        }
        for (what, k) in [("gain", 0), ("phase", 2)] {
            if let (Some(lo), Some(hi)) = (bounds[k], bounds[k + 1]) {
                if lo > hi {
                    return Err(BoundaryError::MinAboveMax {
                        path: path(),
                        line,
                        what,
                    });
                }
            }
        }
        if bounds[..2].iter().flatten().any(|&g| g <= 0.0) {
            return Err(BoundaryError::GainNotPositive { path: path(), line });
        }
        rows.push(Row {
            pair,
            omega,
            bounds,
        });
    }
    if rows.is_empty() {
        return Err(BoundaryError::NoRows { path: path() });
    }
    Ok(Boundaries { rows })
}

impl Boundaries {
    /// The bounds of `pair` at ω (interpolated between its rows; None outside them), bound
    /// `k` of [`Row::bounds`] where both neighbouring rows have it.
    pub fn at(&self, pair: (usize, usize), omega: f64) -> Option<[Option<f64>; 4]> {
        let of: Vec<&Row> = self.rows.iter().filter(|r| r.pair == pair).collect();
        let hi = of.iter().position(|r| r.omega >= omega)?;
        let b = of[hi];
        if b.omega == omega || hi == 0 {
            return (b.omega == omega).then_some(b.bounds);
        }
        let a = of[hi - 1];
        let u = (omega.ln() - a.omega.ln()) / (b.omega.ln() - a.omega.ln());
        Some(std::array::from_fn(|k| match (a.bounds[k], b.bounds[k]) {
            (Some(x), Some(y)) if k < 2 => Some((x.ln() + u * (y.ln() - x.ln())).exp()),
            (Some(x), Some(y)) => Some(x + u * (y - x)),
            _ => None,
        }))
    }

    /// Every test of `points` outside its bounds (the simulated machine's response where it
    /// was run, else the ideal one's).
    pub fn check(&self, points: &[Point]) -> Vec<Outside> {
        let mut out = Vec::new();
        for p in points {
            let Some(b) = self.at(p.pair, p.omega) else {
                continue;
            };
            let (gain, phase) = omct::gain_phase(p.machine.unwrap_or(p.ideal));
            let phase = match (b[2], b[3]) {
                (Some(lo), Some(hi)) => near(phase, 0.5 * (lo + hi)),
                (Some(m), None) | (None, Some(m)) => near(phase, m),
                (None, None) => phase,
            };
            for (quantity, value, min, max) in
                [("gain", gain, b[0], b[1]), ("phase", phase, b[2], b[3])]
            {
                if min.is_some_and(|m| value < m) || max.is_some_and(|m| value > m) {
                    out.push(Outside {
                        pair: p.pair,
                        omega: p.omega,
                        quantity,
                        value,
                        min,
                        max,
                    });
                }
            }
        }
        out
    }
}

/// `phase` ± 360° k nearest `to`, degrees.
fn near(phase: f64, to: f64) -> f64 {
    phase + 360.0 * ((to - phase) / 360.0).round()
}
