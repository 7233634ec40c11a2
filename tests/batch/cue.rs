//! `vmp cue`: bad vehicle logs refused with file and line, the `[cueing]` table's keys, the
//! false-cue detection on a constructed inversion, and the pipeline's determinism.

use crate::common;
use common::*;

use vmp::config::{self, builtin};
use vmp::cueing::cue::{self, CueReport};
use vmp::cueing::score::Scorer;
use vmp::cueing::vehicle::{self, Vehicle};

/// `vmp cue` on the T3R3 with this vehicle log; its exit code and stderr.
fn cue_cli(name: &str, log: &str) -> (Option<i32>, String) {
    let path = tmp(name);
    std::fs::write(&path, log).unwrap();
    let out = vmp()
        .args([
            "cue",
            "--config",
            root().join("config/t3r3.toml").to_str().unwrap(),
            "--vehicle",
            path.to_str().unwrap(),
            "--output",
            tmp(&format!("{name}.out.csv")).to_str().unwrap(),
        ])
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// Rows at `rate` Hz for `seconds`, at rest but for `fx`.
fn log_at(rate: f64, seconds: f64, fx: impl Fn(f64) -> f64) -> String {
    let mut s = String::from("t,fx,fy,fz,p,q,r\n");
    for i in 0..=((seconds * rate).round() as usize) {
        let t = i as f64 / rate;
        s.push_str(&format!("{t},{},0,9.81,0,0,0\n", fx(t)));
    }
    s
}

#[test]
fn bad_vehicle_logs_are_refused_with_file_and_line() {
    let cases = [
        (
            "nan.csv",
            "t,fx,fy,fz,p,q,r\n0,0,0,9.81,0,0,0\n0.01,NaN,0,9.81,0,0,0\n",
            ":3: column `fx`: `NaN` is not a finite number",
        ),
        (
            "missing.csv",
            "t,fx,fy,fz,p,r\n0,0,0,9.81,0,0\n",
            ":1: the header has no column `q`",
        ),
        (
            "backwards.csv",
            "t,fx,fy,fz,p,q,r\n0,0,0,9.81,0,0,0\n0.02,0,0,9.81,0,0,0\n0.01,0,0,9.81,0,0,0\n",
            ":4: t = 0.01 s is not after the previous row's 0.02 s",
        ),
        (
            "sparse.csv",
            "t,fx,fy,fz,p,q,r\n0,0,0,9.81,0,0,0\n0.01,0,0,9.81,0,0,0\n0.5,0,0,9.81,0,0,0\n",
            ":4: 0.49 s after the previous row: a rate of 2.041 Hz, below the 50 Hz",
        ),
        (
            "short.csv",
            "t,fx,fy,fz,p,q,r\n0,0,0,9.81,0,0\n",
            ":2: expected 7 values, got 6",
        ),
        (
            "extra.csv",
            "t,fx,fy,fz,p,q,r,speed\n0,0,0,9.81,0,0,0,1\n",
            ":1: column `speed` is not one of",
        ),
    ];
    for (name, log, want) in cases {
        let (code, err) = cue_cli(name, log);
        assert_eq!(code, Some(2), "{name}: {err}");
        assert!(err.contains(name) && err.contains(want), "{name}: {err}");
    }
}

#[test]
fn the_cueing_table_refuses_an_unknown_key_naming_it_and_check_accepts_it() {
    let text = format!(
        "{}\n[cueing.surge]\ngain = 0.3\ngian = 0.2\n",
        builtin::T3R3
    );
    let err = config::parse(&text, "t3r3-typo.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown field `gian`"), "{err}");
    let line = text.lines().position(|l| l.starts_with("gian")).unwrap() + 1;
    assert!(err.starts_with(&format!("t3r3-typo.toml:{line}:")), "{err}");

    let bad = format!("{}\n[cueing.pitch]\norder = 3\n", builtin::T3R3);
    let err = config::parse(&bad, "t3r3-order.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("`cueing.pitch.order`: expected 1 or 2, got 3"),
        "{err}"
    );

    let good = format!(
        "{}\n[cueing]\nmin_vehicle_rate_hz = 20\n[cueing.surge]\ngain = 0.3\n[cueing.tilt]\nrate_limit = 0.05\n",
        builtin::T3R3
    );
    let path = tmp("t3r3-cueing.toml");
    std::fs::write(&path, &good).unwrap();
    run_ok(&["check", path.to_str().unwrap()]);
    let p = config::parse(&good, "t3r3-cueing.toml").unwrap();
    assert_eq!(p.file.cueing.surge.gain, 0.3);
    // The keys not written keep their defaults.
    assert_eq!(p.file.cueing.sway.gain, 0.5);
    assert_eq!(p.file.cueing.tilt.rate_limit, 0.05);
}

#[test]
fn an_inversion_is_a_false_cue_and_a_cue_below_threshold_a_missing_one() {
    // Surge threshold 0.17: the vehicle's +0.5 throughout; delivered +0.5, then −0.5 (the
    // inversion), then 0.1 (below threshold: missing).
    let mut s = Scorer::new([0.17, 0.17, 0.28, 0.05, 0.06, 0.05], 1000.0);
    for k in 0..1000 {
        let d = match k {
            0..500 => 0.5,
            500..800 => -0.5,
            _ => 0.1,
        };
        s.add(
            &[0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
            &[d, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }
    let r = s.finish();
    assert!(
        (r.axes[0].false_pct - 30.0).abs() < 1e-9,
        "{}",
        r.axes[0].false_pct
    );
    assert!((r.axes[0].missing_pct - 20.0).abs() < 1e-9);
    assert_eq!((r.false_pct, r.missing_pct), (30.0, 20.0));
    // Nothing felt on the other axes: neither false nor missing.
    assert_eq!(r.axes[1].false_pct + r.axes[1].missing_pct, 0.0);
}

/// The T3R3 with `extra` appended (a `[cueing]` table).
fn t3r3(extra: &str) -> config::Platform {
    config::parse(&format!("{}\n{extra}", builtin::T3R3), "t3r3").unwrap()
}

fn run(platform: &config::Platform, log: &str) -> (CueReport, Vec<u8>) {
    let v: Vehicle = vehicle::parse(log, "log", 50.0, 1000.0).unwrap();
    let mut out = Vec::new();
    let r = cue::cue_to_writer(platform, &v, 1, &mut out).unwrap();
    (r, out)
}

#[test]
fn a_sustained_surge_washed_out_without_tilt_is_felt_the_wrong_way() {
    // A braking step held 6 s: the washout's high-pass returns the platform to centre by
    // accelerating it the other way, which the rider feels as the force reversing (the
    // inversion the SimHub users report); tilt coordination holds the sustained part instead.
    let log = log_at(100.0, 8.0, |t| if t >= 0.5 { -2.0 } else { 0.0 });
    let small =
        "[cueing.surge]\ngain = 1.0\n[cueing.perception]\nforce_threshold = [0.05, 0.05, 0.05]\n";
    let (no_tilt, _) = run(&t3r3(&format!("{small}[cueing.tilt]\ngain = 0\n")), &log);
    let (tilt, _) = run(
        &t3r3(&format!("{small}[cueing.tilt]\nrate_limit = 1\n")),
        &log,
    );
    let surge = |r: &CueReport| r.ideal.axes[0].false_pct;
    assert!(surge(&no_tilt) > 10.0, "{}", surge(&no_tilt));
    assert!(
        surge(&tilt) < 0.5 * surge(&no_tilt),
        "{} vs {}",
        surge(&tilt),
        surge(&no_tilt)
    );
}

#[test]
fn the_pipeline_is_deterministic_and_the_machine_follows_the_washout() {
    let log = log_at(100.0, 3.0, |t| 2.0 * (3.0 * t).sin());
    let p = t3r3("[cueing.surge]\ngain = 0.2\n");
    let (a, bytes_a) = run(&p, &log);
    let (b, bytes_b) = run(&p, &log);
    assert_eq!(bytes_a, bytes_b, "the same input gives the same bytes");
    // (Debug: a score of a constant signal is NaN, which is not equal to itself.)
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
    assert_eq!(a.ticks, 3001);
    let text = String::from_utf8(bytes_a).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 8 * 6 + 1 + 2 * 6);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (cmd, reached) = (col("cmd_x"), col("x"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    let peak = rows.iter().map(|r| r[cmd].abs()).fold(0.0, f64::max);
    assert!(peak > 1e-3, "the washout moves the platform: {peak}");
    // The machine follows the commanded surge, late by its servo (at 3 rad/s, within half
    // the peak).
    let worst = rows
        .iter()
        .map(|r| (r[cmd] - r[reached]).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.5 * peak, "{worst} of {peak}");
    // The surge reached follows the surge commanded.
    let (hx, ix) = (reached, cmd);
    let n = rows.len() as f64;
    let mean = |c: usize| rows.iter().map(|r| r[c]).sum::<f64>() / n;
    let (mh, mi) = (mean(hx), mean(ix));
    let cov: f64 = rows.iter().map(|r| (r[hx] - mh) * (r[ix] - mi)).sum();
    let var = |c: usize, m: f64| rows.iter().map(|r| (r[c] - m).powi(2)).sum::<f64>();
    let corr = cov / (var(hx, mh) * var(ix, mi)).sqrt();
    assert!(corr > 0.9, "surge reached against commanded: {corr}");
}

#[test]
fn the_omct_on_the_ideal_machine_is_the_washouts_own_transfer_function() {
    use vmp::cueing::omct;
    // The T3R3 (6-DoF) with a second-order pitch channel, so that both orders are tested.
    let p = t3r3("[cueing.pitch]\norder = 2\nfrequency = 0.8\ndamping = 0.7\n");
    let points = omct::run(&p, false).unwrap();
    assert_eq!(points.len(), 120);
    for pt in &points {
        let r = pt.ideal / pt.expected;
        let (gain, phase) = (r.norm(), r.arg().to_degrees());
        assert!(
            (gain - 1.0).abs() < 0.01 && phase.abs() < 1.0,
            "{} at {:.3} rad/s (amplitude {}): gain ratio {gain}, phase {phase}° (ideal {}, expected {})",
            omct::pair_name(pt.pair),
            pt.omega,
            pt.amplitude,
            pt.ideal,
            pt.expected
        );
        assert_eq!(pt.washout_limited, 0, "{:?}", pt.pair);
    }
}
