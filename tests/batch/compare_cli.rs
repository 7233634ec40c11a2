//! `vmp compare` as a black box: exit codes, stdout, errors naming file and line, `--json`,
//! `--plot`.

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vmp"))
        .arg("compare")
        .args(args)
        .output()
        .expect("the vmp binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes a CSV with a header `t,<names>` and one row per time, values from `f(channel, t)`
/// (shortest round-trip formatting, so the file holds exactly these numbers).
fn write_csv(
    dir: &Path,
    file: &str,
    names: &[&str],
    t: &[f64],
    f: impl Fn(usize, f64) -> f64,
) -> PathBuf {
    let mut text = format!("t,{}\n", names.join(","));
    for &x in t {
        let _ = write!(text, "{x}");
        for c in 0..names.len() {
            let _ = write!(text, ",{}", f(c, x));
        }
        text.push('\n');
    }
    let path = dir.join(file);
    std::fs::write(&path, text).unwrap();
    path
}

fn times(rate: f64, duration: f64) -> Vec<f64> {
    let n = (duration * rate).round() as usize;
    (0..=n).map(|k| k as f64 / rate).collect()
}

fn s(t: f64) -> f64 {
    0.8 * (2.0 * PI * 0.31 * t).sin()
        + 0.5 * (2.0 * PI * 0.73 * t + 0.4).sin()
        + 0.2 * (2.0 * PI * 1.9 * t + 1.1).sin()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_file_against_itself() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_csv(
        dir.path(),
        "a.csv",
        &["p", "q"],
        &times(200.0, 5.0),
        |c, t| s(t) * (c + 1) as f64,
    );
    let j = dir.path().join("r.json");
    let o = vmp(&[p(&a), p(&a), "--json", p(&j), "--max-pct", "0"]);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("PASS"), "{out}");
    let r = json(&j);
    for c in r["channels"].as_array().unwrap() {
        assert_eq!(c["nrmse_pct"], 0.0);
        assert_eq!(c["max_abs_diff"], 0.0);
        assert_eq!(c["offset"], 0.0);
        assert_eq!(c["delay"]["seconds"], 0.0);
    }
    assert_eq!(r["verdict"]["pass"], true);
}

/// B = A(t − 37 ms) + 0.25 at 1 kHz; the table and the JSON give both.
#[test]
fn delay_and_offset_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let t = times(1000.0, 20.0);
    let a = write_csv(dir.path(), "a.csv", &["p"], &t, |_, t| s(t));
    let b = write_csv(dir.path(), "b.csv", &["p"], &t, |_, t| s(t - 0.037) + 0.25);
    let j = dir.path().join("r.json");
    let o = vmp(&[p(&a), p(&b), "--json", p(&j)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("+0.03700"), "{}", stdout(&o));
    let r = json(&j);
    let c = &r["channels"][0];
    let delay = c["delay"]["seconds"].as_f64().unwrap();
    assert!((delay - 0.037).abs() < 1e-6, "{delay}");
    // 0.25 plus mean(s(t − d) − s(t)) = (∫₋d⁰ s − ∫_{T−d}^T s)/T, at most 2·d·max|s|/T
    // = 2 · 0.037 · 1.5 / 20 ≈ 5.6e-3.
    let offset = c["offset"].as_f64().unwrap();
    assert!((offset - 0.25).abs() < 5.6e-3, "{offset}");
    // Opposite sign when the files swap places.
    let o = vmp(&[p(&b), p(&a), "--json", p(&j)]);
    assert_eq!(o.status.code(), Some(0));
    let back = json(&j)["channels"][0]["delay"]["seconds"]
        .as_f64()
        .unwrap();
    assert!((back + 0.037).abs() < 1e-6, "{back}");
}

#[test]
fn different_rates_near_zero() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_csv(dir.path(), "a.csv", &["p"], &times(1000.0, 10.0), |_, t| {
        s(t)
    });
    let b = write_csv(dir.path(), "b.csv", &["p"], &times(100.0, 10.0), |_, t| {
        s(t)
    });
    let j = dir.path().join("r.json");
    let o = vmp(&[p(&a), p(&b), "--json", p(&j), "--max-pct", "0.02"]);
    assert_eq!(o.status.code(), Some(0), "{}", stdout(&o));
    let nrmse = json(&j)["channels"][0]["nrmse_pct"].as_f64().unwrap();
    assert!(nrmse > 0.0 && nrmse < 0.02, "{nrmse}");
}

/// B = A + 0.04 on p = sin(2πt) (range 2): NRMSE exactly 2 %.
#[test]
fn max_pct_sets_the_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    let t = times(100.0, 4.0);
    let a = write_csv(dir.path(), "a.csv", &["p", "x"], &t, |c, t| {
        if c == 0 {
            (2.0 * PI * t).sin()
        } else {
            0.0
        }
    });
    let b = write_csv(dir.path(), "b.csv", &["p", "x"], &t, |c, t| {
        if c == 0 {
            (2.0 * PI * t).sin() + 0.04
        } else {
            1.0
        }
    });
    let o = vmp(&[p(&a), p(&b), "--max-pct", "3"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        stdout(&o).contains("PASS: worst NRMSE 2.000 % (p)"),
        "{}",
        stdout(&o)
    );
    let o = vmp(&[p(&a), p(&b), "--max-pct", "1.5"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stdout(&o).contains("FAIL: worst NRMSE 2.000 % (p) exceeds --max-pct 1.5 %"),
        "{}",
        stdout(&o)
    );
    // Without --max-pct there is no verdict and the status is 0.
    let o = vmp(&[p(&a), p(&b)]);
    assert_eq!(o.status.code(), Some(0));
    assert!(!stdout(&o).contains("PASS") && !stdout(&o).contains("FAIL"));
    // Only the flat x: nothing scored, which --max-pct does not accept.
    let o = vmp(&[p(&a), p(&b), "--channels", "x", "--max-pct", "50"]);
    assert_eq!(o.status.code(), Some(1), "{}", stdout(&o));
    assert!(stdout(&o).contains("no channel could be scored"));
    // A bad threshold is a usage error.
    assert_eq!(
        vmp(&[p(&a), p(&b), "--max-pct", "-1"]).status.code(),
        Some(2)
    );
    assert_eq!(
        vmp(&[p(&a), p(&b), "--max-pct", "NaN"]).status.code(),
        Some(2)
    );
}

#[test]
fn unmatched_channels_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let t = times(100.0, 2.0);
    let a = write_csv(
        dir.path(),
        "a.csv",
        &["theta1", "z", "flags"],
        &t,
        |_, t| s(t),
    );
    let b = write_csv(
        dir.path(),
        "b.csv",
        &["z", "theta1", "host_t"],
        &t,
        |_, t| s(t),
    );
    let o = vmp(&[p(&a), p(&b)]);
    assert_eq!(o.status.code(), Some(0));
    let out = stdout(&o);
    assert!(out.contains("only in A (not compared): flags"), "{out}");
    assert!(out.contains("only in B (not compared): host_t"), "{out}");
    let o = vmp(&[p(&a), p(&b), "--channels", "flags"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("`flags` matches no channel of B"),
        "{}",
        stderr(&o)
    );
}

/// Each malformed file: exit status 2 and a message naming the file, the line and, for a
/// cell, the column.
#[test]
fn malformed_files_name_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_csv(
        dir.path(),
        "good.csv",
        &["p"],
        &times(100.0, 1.0),
        |_, t| s(t),
    );
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "word.csv",
            "t,a,b\n0,1,2\n0.01,1,2\n0.02,1,oops\n",
            &["word.csv:4: column `b`: `oops` is not a finite number"],
        ),
        (
            "nan.csv",
            "t,a\n0,1\n0.01,NaN\n",
            &["nan.csv:3: column `a`: `NaN` is not a finite number"],
        ),
        (
            "back.csv",
            "t,a\n0,1\n0.02,1\n0.01,1\n",
            &["back.csv:4: column `t`: t = 0.01 s does not increase"],
        ),
        (
            "same.csv",
            "t,a\n0,1\n0,1\n",
            &["same.csv:3: ", "does not increase"],
        ),
        (
            "notime.csv",
            "time,a\n0,1\n",
            &["notime.csv:1: first column is `time`, expected `t`"],
        ),
        ("empty.csv", "", &["empty.csv: empty"]),
        (
            "header.csv",
            "t,a\n",
            &["header.csv: a header but no data rows"],
        ),
        (
            "short.csv",
            "t,a,b\n0,1,2\n0.01,1\n",
            &["short.csv:3: 2 fields, but the header has 3"],
        ),
        (
            "hole.csv",
            "t,a\n0,1\n0.01,\n",
            &["hole.csv:3: column `a`: an empty cell is not a finite number"],
        ),
        (
            "comment.csv",
            "# recorded 2026-12-13\nt,a\n0,1\n0.01,x\n",
            &["comment.csv:4: column `a`: `x` is not a finite number"],
        ),
    ];
    for (name, text, expect) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        for args in [[p(&path), p(&good)], [p(&good), p(&path)]] {
            let o = vmp(&args);
            assert_eq!(o.status.code(), Some(2), "{name}: {}", stdout(&o));
            let err = stderr(&o);
            for e in *expect {
                assert!(err.contains(e), "{name}: expected `{e}` in: {err}");
            }
            assert!(o.stdout.is_empty(), "{name}: no report on error");
        }
    }
    let missing = dir.path().join("missing.csv");
    let o = vmp(&[p(&missing), p(&good)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("missing.csv: cannot read: No such file or directory"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn no_overlap_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_csv(dir.path(), "a.csv", &["p"], &times(100.0, 1.0), |_, t| s(t));
    let later: Vec<f64> = times(100.0, 1.0).iter().map(|t| t + 2.0).collect();
    let b = write_csv(dir.path(), "b.csv", &["p"], &later, |_, t| s(t));
    let o = vmp(&[p(&a), p(&b)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("do not overlap"), "{}", stderr(&o));
}

#[test]
fn plot_is_written_and_shows_every_channel() {
    let dir = tempfile::tempdir().unwrap();
    let names = ["theta1", "tau1", "z", "x"];
    let t = times(500.0, 6.0);
    let a = write_csv(dir.path(), "a.csv", &names, &t, |c, t| {
        if c == 3 {
            0.0
        } else {
            s(t + c as f64)
        }
    });
    let b = write_csv(dir.path(), "b.csv", &names, &t, |c, t| {
        if c == 3 {
            0.0
        } else {
            1.02 * s(t - 0.01 + c as f64)
        }
    });
    let svg = dir.path().join("plot.svg");
    let o = vmp(&[p(&a), p(&b), "--plot", p(&svg)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"), "{}", &text[..100.min(text.len())]);
    assert!(text.trim_end().ends_with("</svg>"));
    for n in names {
        assert!(text.contains(&format!("{n} · ")), "caption of {n}");
    }
    assert!(text.contains("NRMSE") && text.contains("flat (not scored)"));
    // Units per channel, from the recording's schema, and the time axis (each text element's
    // content is a line of its own).
    let texts: Vec<&str> = text.lines().map(str::trim).collect();
    for unit in ["rad or m", "N·m or N", "m", "t (s)"] {
        assert!(texts.contains(&unit), "no axis title {unit}");
    }
    // The flat channel (x = 0) is drawn on a sensible span, not on its rounding noise.
    assert!(
        !texts
            .iter()
            .any(|l| l.ends_with("e-9") || l.ends_with("e-10")),
        "a ±1e-9 axis"
    );
    // A, B and B − A per channel, plus the zero line: at least 4 polylines per panel.
    let lines = text.matches("<polyline").count();
    assert!(lines >= 4 * names.len(), "{lines} polylines");
    // Decimated: 3000 samples per line do not all end up in the file.
    assert!(
        text.len() > 20_000 && text.len() < 2_000_000,
        "{} bytes",
        text.len()
    );

    // An unwritable path is an error, not a silent success.
    let o = vmp(&[p(&a), p(&b), "--plot", "/nonexistent-dir/plot.svg"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("plot"), "{}", stderr(&o));
}

#[test]
fn help_documents_the_conventions() {
    let o = vmp(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    let h = stdout(&o);
    for needle in [
        "POSITIVE = B LAGS A",
        "--max-pct",
        "--smooth-ms",
        "tau*",
        "--max-delay",
        "--flat-below",
        "--plot",
        "--json",
        "Exit status",
    ] {
        assert!(h.contains(needle), "`{needle}` missing in --help:\n{h}");
    }
}

#[test]
fn output_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_csv(
        dir.path(),
        "a.csv",
        &["p", "tau1"],
        &times(1000.0, 5.0),
        |c, t| s(t + c as f64),
    );
    let b = write_csv(
        dir.path(),
        "b.csv",
        &["p", "tau1"],
        &times(300.0, 5.0),
        |c, t| 1.01 * s(t - 0.013 + c as f64),
    );
    let (j1, j2) = (dir.path().join("1.json"), dir.path().join("2.json"));
    let o1 = vmp(&[p(&a), p(&b), "--json", p(&j1)]);
    let o2 = vmp(&[p(&a), p(&b), "--json", p(&j2)]);
    assert_eq!(o1.stdout, o2.stdout);
    assert_eq!(std::fs::read(&j1).unwrap(), std::fs::read(&j2).unwrap());
}
