//! The sweep file and the variants it stands for.
//!
//! ```toml
//! base = "../config/t1r2.toml"        # platform file, relative to the sweep file
//! inputs = ["t1r2_demanding.csv"]      # command files (target or pose form), same
//! mode = "grid"                        # or "one-at-a-time" (default "grid")
//! duration = 10.0                      # optional, s (default: each input's last row)
//! unreachable = "refuse"               # or "hold" (default "refuse"), see below
//! unset = ["geometry.home_height"]     # optional: keys removed from the base (re-derived)
//!
//! [set]                                # optional: fixed values, by config path
//! "controller.kd" = 120.0
//!
//! [[vary]]
//! path = "actuators.torque_peak"
//! from = 100
//! to = 400
//! step = 25                            # or count = 13; or values = [100, 200, 300]
//! ```
//!
//! Paths are dotted keys of the platform file, with `[i]` for an array element
//! (`plate.inertia[2]`, `geometry.legs[0].pivot`). A path must name a key the base config has
//! once its defaults are filled in (optional sections absent from the base — `[guide]`,
//! `geometry.home_height` — are not there).
//!
//! Variants: in `grid` mode every combination, the first `[[vary]]` varying slowest; in
//! `one-at-a-time` mode each parameter's values in turn (in file order) with every other
//! parameter at the base value — Σ nᵢ variants, no extra baseline row (put the base value in a
//! list to get one). Variant indices count from 0 in that order.
//!
//! Ranges: `from + k·step` for k = 0, 1, … while ≤ `to` (with a tolerance of 1e-9 steps, so
//! `to` is included when it lies on the grid), or `count` points from `from` to `to`
//! inclusive. Integers stay integers when `from`, `to` and `step` are integers (or the `count`
//! points fall on integers). Every value is rounded to 12 significant digits, so `0.1` steps
//! give `0.3`, not `0.30000000000000004`.
//!
//! `unreachable`: what a pose row the variant's inverse kinematics refuses does. `refuse`
//! (default): the variant is invalid, and the sweep does not start. `hold`: the row is
//! skipped — the previous target stays in force, as a controller that refuses a command does —
//! and counted in the summary's `unreachable` column; its pose is still the commanded pose the
//! pose error is measured against.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;

pub use super::path::{get, remove, set, PathError};
use crate::config::{self, ConfigError, Platform};

/// Why a sweep file was refused.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("{path}: cannot read")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{origin}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        origin: String,
        line: Option<usize>,
        message: String,
    },
    #[error("{origin}: `{key}`: {message}")]
    Invalid {
        origin: String,
        key: String,
        message: String,
    },
    #[error("{origin}: unknown parameter path `{path}`: {reason}")]
    UnknownPath {
        origin: String,
        path: String,
        reason: PathError,
    },
    #[error("the base platform")]
    Base(#[source] ConfigError),
}

/// `grid` or `one-at-a-time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    #[default]
    Grid,
    OneAtATime,
}

/// What an unreachable pose row does (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Unreachable {
    #[default]
    Refuse,
    Hold,
}

/// The sweep file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Base platform file, relative to the sweep file.
    pub base: PathBuf,
    /// Command files, relative to the sweep file.
    pub inputs: Vec<PathBuf>,
    #[serde(default)]
    pub mode: Mode,
    /// Simulated duration of every run, s (default: each input's last row).
    #[serde(default)]
    pub duration: Option<f64>,
    #[serde(default)]
    pub unreachable: Unreachable,
    /// Keys removed from the base before anything is set.
    #[serde(default)]
    pub unset: Vec<String>,
    /// Fixed values, by config path.
    #[serde(default)]
    pub set: toml::Table,
    /// The parameters varied.
    #[serde(default)]
    pub vary: Vec<VarySection>,
}

/// One `[[vary]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VarySection {
    pub path: String,
    #[serde(default)]
    pub values: Option<Vec<toml::Value>>,
    #[serde(default)]
    pub from: Option<toml::Value>,
    #[serde(default)]
    pub to: Option<toml::Value>,
    #[serde(default)]
    pub step: Option<toml::Value>,
    #[serde(default)]
    pub count: Option<u64>,
}

/// The largest number of variants a sweep may have.
pub const MAX_VARIANTS: usize = 1_000_000;

/// A parameter and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    pub path: String,
    pub values: Vec<toml::Value>,
    /// The value in the base config.
    pub base: toml::Value,
}

/// An input file.
#[derive(Debug, Clone, PartialEq)]
pub struct Input {
    /// As written in the sweep file (the summary's `input` column).
    pub name: String,
    pub path: PathBuf,
    pub text: String,
}

/// A loaded sweep: the base tree, the parameters, the inputs.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file's path (for messages).
    pub origin: String,
    /// The base platform's path (the `origin` of every variant's config errors).
    pub base_origin: String,
    /// The base config with its defaults, after `unset` and `set`.
    pub base: toml::Value,
    pub mode: Mode,
    pub duration: Option<f64>,
    pub unreachable: Unreachable,
    pub parameters: Vec<Parameter>,
    pub inputs: Vec<Input>,
    /// The sweep file's text (for the fingerprint).
    pub text: String,
}

/// One variant: the value index of every parameter (`None` = the base value, one-at-a-time).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Variant {
    pub index: usize,
    pub choice: Vec<Option<usize>>,
}

impl Sweep {
    /// Read a sweep file and everything it names.
    pub fn load(path: &Path) -> Result<Sweep, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Sweep::parse(&text, &path.display().to_string(), dir)
    }

    /// Parse sweep TOML; relative paths are taken from `dir`.
    pub fn parse(text: &str, origin: &str, dir: &Path) -> Result<Sweep, SpecError> {
        let file: SweepFile = toml::from_str(text).map_err(|e| {
            let (line, message) = config::toml_error_at(&e, text);
            SpecError::Parse {
                origin: origin.to_string(),
                line,
                message,
            }
        })?;
        let invalid = |key: &str, message: String| SpecError::Invalid {
            origin: origin.to_string(),
            key: key.to_string(),
            message,
        };
        if file.inputs.is_empty() {
            return Err(invalid(
                "inputs",
                "expected at least one command file".into(),
            ));
        }
        if let Some(d) = file.duration {
            if !(d.is_finite() && d >= 0.0) {
                return Err(invalid(
                    "duration",
                    format!("expected a finite number ≥ 0 s, got {d}"),
                ));
            }
        }
        let base_path = dir.join(&file.base);
        let base_origin = base_path.display().to_string();
        let (base, fixed) = base_tree(&file, origin, &base_path)?;
        let parameters = parameters(&file, &base, &fixed, origin)?;
        let mut inputs = Vec::new();
        for p in &file.inputs {
            let path = dir.join(p);
            let text = std::fs::read_to_string(&path).map_err(|source| SpecError::Read {
                path: path.clone(),
                source,
            })?;
            inputs.push(Input {
                name: p.display().to_string(),
                path,
                text,
            });
        }
        let sweep = Sweep {
            origin: origin.to_string(),
            base_origin,
            base,
            mode: file.mode,
            duration: file.duration,
            unreachable: file.unreachable,
            parameters,
            inputs,
            text: text.to_string(),
        };
        let n = sweep.count();
        if n > MAX_VARIANTS {
            return Err(invalid(
                "vary",
                format!("{n} variants; at most {MAX_VARIANTS} (split the sweep)"),
            ));
        }
        Ok(sweep)
    }

    /// Number of variants (saturating).
    pub fn count(&self) -> usize {
        if self.parameters.is_empty() {
            return 1;
        }
        match self.mode {
            Mode::Grid => self
                .parameters
                .iter()
                .try_fold(1usize, |acc, p| acc.checked_mul(p.values.len()))
                .unwrap_or(usize::MAX),
            Mode::OneAtATime => self.parameters.iter().map(|p| p.values.len()).sum(),
        }
    }

    /// The variants, in index order.
    pub fn variants(&self) -> Vec<Variant> {
        let n = self.count();
        let k = self.parameters.len();
        let mut out = Vec::with_capacity(n);
        if k == 0 {
            out.push(Variant {
                index: 0,
                choice: Vec::new(),
            });
            return out;
        }
        match self.mode {
            Mode::Grid => {
                for index in 0..n {
                    // Mixed radix, the first parameter most significant.
                    let mut rest = index;
                    let mut choice = vec![None; k];
                    for j in (0..k).rev() {
                        let len = self.parameters[j].values.len();
                        choice[j] = Some(rest % len);
                        rest /= len;
                    }
                    out.push(Variant { index, choice });
                }
            }
            Mode::OneAtATime => {
                for (j, p) in self.parameters.iter().enumerate() {
                    for v in 0..p.values.len() {
                        let mut choice = vec![None; k];
                        choice[j] = Some(v);
                        out.push(Variant {
                            index: out.len(),
                            choice,
                        });
                    }
                }
            }
        }
        out
    }

    /// The value of parameter `j` in a variant.
    pub fn value<'a>(&'a self, v: &Variant, j: usize) -> &'a toml::Value {
        let p = &self.parameters[j];
        match v.choice[j] {
            Some(i) => &p.values[i],
            None => &p.base,
        }
    }

    /// A variant's name: `path=value` of what it changes (all parameters in a grid, the varied
    /// one in one-at-a-time mode; `base` when nothing is varied).
    pub fn name(&self, v: &Variant) -> String {
        let parts: Vec<String> = self
            .parameters
            .iter()
            .enumerate()
            .filter(|(j, _)| v.choice[*j].is_some())
            .map(|(j, p)| format!("{}={}", p.path, fmt_value(self.value(v, j))))
            .collect();
        if parts.is_empty() {
            "base".to_string()
        } else {
            parts.join(", ")
        }
    }

    /// The variant's platform file as a tree.
    pub fn tree(&self, v: &Variant) -> Result<toml::Value, PathError> {
        let mut t = self.base.clone();
        for (j, p) in self.parameters.iter().enumerate() {
            if v.choice[j].is_some() {
                set(&mut t, &p.path, self.value(v, j).clone())?;
            }
        }
        Ok(t)
    }

    /// The variant's validated platform.
    pub fn platform(&self, v: &Variant) -> Result<Platform, ConfigError> {
        let t = self.tree(v).map_err(|e| ConfigError::Parse {
            origin: self.base_origin.clone(),
            line: None,
            message: e.to_string(),
        })?;
        config::from_value(t, &self.base_origin)
    }

    /// A fingerprint of the sweep definition (the sweep file, the base tree, the inputs):
    /// FNV-1a 64, hex. Shards of one sweep share it; `merge` checks it.
    pub fn fingerprint(&self) -> String {
        let mut h = Fnv::new();
        h.write(self.text.as_bytes());
        h.write(self.base.to_string().as_bytes());
        for i in &self.inputs {
            h.write(i.name.as_bytes());
            h.write(i.text.as_bytes());
        }
        format!("{:016x}", h.0)
    }
}

/// The base platform as a tree with its defaults, after `unset` and `set` (still a valid
/// platform), and the `set` values by path.
fn base_tree(
    file: &SweepFile,
    origin: &str,
    base_path: &Path,
) -> Result<(toml::Value, Vec<(String, toml::Value)>), SpecError> {
    let base_origin = base_path.display().to_string();
    let base_platform = config::load(base_path).map_err(SpecError::Base)?;
    let mut base = base_platform.file.to_value().map_err(|e| {
        SpecError::Base(ConfigError::Parse {
            origin: base_origin.clone(),
            line: None,
            message: e.to_string(),
        })
    })?;
    let unknown = |path: &str, reason: PathError| SpecError::UnknownPath {
        origin: origin.to_string(),
        path: path.to_string(),
        reason,
    };
    for p in &file.unset {
        remove(&mut base, p).map_err(|r| unknown(p, r))?;
    }
    let mut fixed = Vec::new();
    flatten("", &file.set, &mut fixed);
    for (p, v) in &fixed {
        set(&mut base, p, v.clone()).map_err(|r| unknown(p, r))?;
    }
    // The base after unset/set must still be a valid platform.
    config::from_value(base.clone(), &base_origin).map_err(SpecError::Base)?;
    Ok((base, fixed))
}

/// The `[[vary]]` parameters with their values and their value in `base`; none varied twice,
/// none both set (`fixed`) and varied.
fn parameters(
    file: &SweepFile,
    base: &toml::Value,
    fixed: &[(String, toml::Value)],
    origin: &str,
) -> Result<Vec<Parameter>, SpecError> {
    let invalid = |key: &str, message: String| SpecError::Invalid {
        origin: origin.to_string(),
        key: key.to_string(),
        message,
    };
    let mut parameters = Vec::new();
    let mut seen = HashSet::new();
    for (i, v) in file.vary.iter().enumerate() {
        let key = format!("vary[{i}]");
        if !seen.insert(v.path.clone()) {
            return Err(invalid(&key, format!("`{}` is varied twice", v.path)));
        }
        if fixed.iter().any(|(p, _)| *p == v.path) {
            return Err(invalid(
                &key,
                format!("`{}` is both set and varied", v.path),
            ));
        }
        let base_value = get(base, &v.path)
            .map_err(|reason| SpecError::UnknownPath {
                origin: origin.to_string(),
                path: v.path.clone(),
                reason,
            })?
            .clone();
        let values =
            values_of(v).map_err(|m| invalid(&format!("{key} ({})", v.path), m.to_string()))?;
        parameters.push(Parameter {
            path: v.path.clone(),
            values,
            base: base_value,
        });
    }
    Ok(parameters)
}

/// `[set]` entries as (path, value): `"a.b" = 1`, `a.b = 1` and `[set.a] b = 1` all give
/// `("a.b", 1)`.
fn flatten(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(inner) => flatten(&path, inner, out),
            other => out.push((path, other.clone())),
        }
    }
}

struct Fnv(u64);
impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
        // A separator, so that ("ab", "c") and ("a", "bc") differ.
        self.0 ^= 0xff;
        self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
    }
}

/// A value as written in names and in the summary (TOML syntax: `300`, `300.0`, `[1.0, 2.0]`).
pub fn fmt_value(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Round to 12 significant digits.
fn round12(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    format!("{x:.11e}").parse().unwrap_or(x)
}

/// Why a `[[vary]]` section gives no values.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VaryError {
    #[error("`{key}`: expected a finite number, got {value}")]
    NotANumber { key: &'static str, value: String },
    #[error("expected either `values` or a range (`from`, `to`, `step` or `count`), not both")]
    ValuesAndRange,
    #[error("`values` is empty")]
    NoValues,
    #[error("expected `values = [...]` or a range with `from` and `to`")]
    NoRange,
    #[error("expected `step` or `count`, not both")]
    StepAndCount,
    #[error("a range needs `step` or `count`")]
    NoStep,
    #[error("`step`: expected a number > 0, got {0}")]
    Step(f64),
    #[error("`to` ({to}) is below `from` ({from})")]
    Reversed { from: f64, to: f64 },
    #[error("{0} values; at most {MAX_VARIANTS}")]
    TooMany(f64),
    #[error("`count`: expected 1..={MAX_VARIANTS}, got {0}")]
    Count(u64),
    #[error("`count = 1` needs `from` = `to`")]
    OneCount,
}

fn number(v: &Option<toml::Value>, key: &'static str) -> Result<Option<(f64, bool)>, VaryError> {
    match v {
        None => Ok(None),
        Some(toml::Value::Integer(i)) => Ok(Some((*i as f64, true))),
        Some(toml::Value::Float(f)) if f.is_finite() => Ok(Some((*f, false))),
        Some(other) => Err(VaryError::NotANumber {
            key,
            value: other.to_string(),
        }),
    }
}

fn values_of(v: &VarySection) -> Result<Vec<toml::Value>, VaryError> {
    let range = v.from.is_some() || v.to.is_some() || v.step.is_some() || v.count.is_some();
    if let Some(values) = &v.values {
        if range {
            return Err(VaryError::ValuesAndRange);
        }
        if values.is_empty() {
            return Err(VaryError::NoValues);
        }
        return Ok(values.clone());
    }
    let (Some((from, fi)), Some((to, ti))) = (number(&v.from, "from")?, number(&v.to, "to")?)
    else {
        return Err(VaryError::NoRange);
    };
    match (number(&v.step, "step")?, v.count) {
        (Some(_), Some(_)) => Err(VaryError::StepAndCount),
        (None, None) => Err(VaryError::NoStep),
        (Some((step, si)), None) => {
            if step <= 0.0 {
                return Err(VaryError::Step(step));
            }
            if to < from {
                return Err(VaryError::Reversed { from, to });
            }
            let n = ((to - from) / step + 1e-9).floor();
            if n + 1.0 > MAX_VARIANTS as f64 {
                return Err(VaryError::TooMany(n + 1.0));
            }
            let ints = fi && ti && si;
            Ok((0..=n as u64)
                .map(|k| {
                    let x = from + k as f64 * step;
                    if ints {
                        toml::Value::Integer(x.round() as i64)
                    } else {
                        toml::Value::Float(round12(x))
                    }
                })
                .collect())
        }
        (None, Some(count)) => {
            if count == 0 || count as usize > MAX_VARIANTS {
                return Err(VaryError::Count(count));
            }
            if count == 1 && from != to {
                return Err(VaryError::OneCount);
            }
            if to < from {
                return Err(VaryError::Reversed { from, to });
            }
            let steps = (count - 1).max(1) as f64;
            let xs: Vec<f64> = (0..count)
                .map(|k| round12(from + (to - from) * k as f64 / steps))
                .collect();
            let ints = fi && ti && xs.iter().all(|x| x.fract() == 0.0);
            Ok(xs
                .into_iter()
                .map(|x| {
                    if ints {
                        toml::Value::Integer(x as i64)
                    } else {
                        toml::Value::Float(x)
                    }
                })
                .collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges() {
        let r = |from: f64, to: f64, step: f64| VarySection {
            path: "p".into(),
            values: None,
            from: Some(toml::Value::Float(from)),
            to: Some(toml::Value::Float(to)),
            step: Some(toml::Value::Float(step)),
            count: None,
        };
        let v = values_of(&r(0.1, 0.5, 0.1)).unwrap();
        assert_eq!(v.len(), 5);
        assert_eq!(v[2], toml::Value::Float(0.3));
        assert_eq!(v[4], toml::Value::Float(0.5));
        assert!(values_of(&r(1.0, 0.0, 0.1)).is_err());
        assert!(values_of(&r(0.0, 1.0, 0.0)).is_err());
        let c = VarySection {
            count: Some(3),
            step: None,
            from: Some(toml::Value::Integer(100)),
            to: Some(toml::Value::Integer(300)),
            ..r(0.0, 0.0, 1.0)
        };
        assert_eq!(
            values_of(&c).unwrap(),
            vec![
                toml::Value::Integer(100),
                toml::Value::Integer(200),
                toml::Value::Integer(300)
            ]
        );
    }
}
