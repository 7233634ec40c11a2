//! Helpers shared by the black-box tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn vmp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vmp"))
}

pub fn run_ok(args: &[&str]) -> Output {
    let out = vmp().args(args).output().expect("the vmp binary runs");
    assert!(
        out.status.success(),
        "vmp {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A CSV with a header and numeric rows.
pub struct Table {
    pub names: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    pub fn read(path: &Path) -> Table {
        let text = std::fs::read_to_string(path).expect("readable CSV");
        let mut lines = text.lines();
        let names = lines
            .next()
            .expect("header")
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .filter(|l| !l.is_empty())
            .map(|l| {
                l.split(',')
                    .map(|c| {
                        c.parse::<f64>()
                            .unwrap_or_else(|_| panic!("not a number: {c}"))
                    })
                    .collect()
            })
            .collect();
        Table { names, rows }
    }
    pub fn col(&self, name: &str) -> Vec<f64> {
        let i = self
            .names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        self.rows.iter().map(|r| r[i]).collect()
    }
}

/// NRMSE (%) of `b` against `a`: RMS of the difference over the peak-to-peak of `a`. Both on
/// the same time base.
pub fn nrmse(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let max = a.iter().cloned().fold(f64::MIN, f64::max);
    let min = a.iter().cloned().fold(f64::MAX, f64::min);
    let ms = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() / a.len() as f64;
    100.0 * ms.sqrt() / (max - min)
}

/// `vmp fit ARGS…`: exit code, stdout, stderr.
pub fn vmp_fit(args: &[&str]) -> (Option<i32>, String, String) {
    let out = vmp().arg("fit").args(args).output().expect("vmp fit runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `vmp fit --config CONFIG --recording RECORDING --free FREE EXTRA…`: exit code, stdout,
/// stderr. Every fit test names these three; `extra` holds the rest.
pub fn vmp_fit_of(
    config: &Path,
    recording: &Path,
    free: &str,
    extra: &[&str],
) -> (Option<i32>, String, String) {
    let mut args = vec![
        "--config",
        config.to_str().expect("a UTF-8 path"),
        "--recording",
        recording.to_str().expect("a UTF-8 path"),
        "--free",
        free,
    ];
    args.extend_from_slice(extra);
    vmp_fit(&args)
}

/// The worst channel's NRMSE (%) before and after, from `vmp fit`'s `worst channel:` line
/// ("worst channel: thetam3 0.1234 % before, thetam3 0.0012 % after").
pub fn fit_worst_channel(stdout: &str) -> (f64, f64) {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("worst channel:"))
        .unwrap_or_else(|| panic!("no worst-channel line in\n{stdout}"));
    let num = |part: &str| -> f64 {
        part.split_whitespace()
            .nth(1)
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("no figure in `{line}`"))
    };
    let (before, after) = line
        .trim_start_matches("worst channel: ")
        .split_once(" before, ")
        .unwrap_or_else(|| panic!("`{line}`"));
    (num(before), num(after))
}

pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vmp-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

/// The arguments of `vmp run --config CONFIG --input INPUT --output OUTPUT EXTRA…`.
fn vmp_run_args<'a>(
    config: &'a Path,
    input: &'a Path,
    output: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        "--config",
        config.to_str().expect("a UTF-8 path"),
        "--input",
        input.to_str().expect("a UTF-8 path"),
        "--output",
        output.to_str().expect("a UTF-8 path"),
    ];
    args.extend_from_slice(extra);
    args
}

/// `vmp run --config CONFIG --input INPUT --output OUTPUT EXTRA…`, which must succeed.
pub fn vmp_run(config: &Path, input: &Path, output: &Path, extra: &[&str]) -> Output {
    run_ok(&vmp_run_args(config, input, output, extra))
}

/// `vmp run --config CONFIG --input INPUT --output OUTPUT EXTRA…`, which must refuse (exit
/// code 2): its stderr.
pub fn vmp_run_refused(config: &Path, input: &Path, output: &Path, extra: &[&str]) -> String {
    let out = vmp()
        .args(vmp_run_args(config, input, output, extra))
        .output()
        .expect("the vmp binary runs");
    assert_eq!(out.status.code(), Some(2), "refused with exit code 2");
    String::from_utf8_lossy(&out.stderr).into_owned()
}
