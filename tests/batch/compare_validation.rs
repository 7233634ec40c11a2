//! `vmp compare` on the validation data (`tests/data/validation/`, see `docs/validation.md`):
//! each reference against itself, and against copies perturbed in
//! known ways whose effect on every figure is known independently of the tool.

use std::path::{Path, PathBuf};
use std::process::Command;

use vmp::batch::compare::{compare, CompareOptions};
use vmp::recording::Recording;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/validation")
        .join(name)
}

fn reference(platform: &str) -> Recording {
    Recording::read_csv(data(&format!("{platform}_a.reference.csv"))).unwrap()
}

/// `r` with channel `name` mapped through `f`.
fn with(r: &Recording, name: &str, f: impl Fn(f64) -> f64) -> Recording {
    let mut out = r.clone();
    let i = out.names.iter().position(|n| n == name).unwrap();
    out.columns[i].iter_mut().for_each(|v| *v = f(*v));
    out
}

fn write(r: &Recording, path: &Path) {
    let mut text = format!("t,{}\n", r.names.join(","));
    for (k, t) in r.t.iter().enumerate() {
        text.push_str(&t.to_string());
        for c in &r.columns {
            text.push(',');
            text.push_str(&c[k].to_string());
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

fn ptp(x: &[f64]) -> f64 {
    let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = x.iter().copied().fold(f64::INFINITY, f64::min);
    max - min
}

#[test]
fn references_read_with_their_channels() {
    let r = reference("t1r2");
    assert_eq!(r.len(), 2201);
    assert_eq!(r.names.len(), 15);
    assert_eq!(r.names[0], "theta1");
    assert_eq!(r.names[14], "yaw");
    assert_eq!(*r.t.last().unwrap(), 22.0);
    let r = reference("t3r3");
    assert_eq!(r.names.len(), 24);
}

#[test]
fn each_reference_against_itself_is_zero_with_the_flat_channels_unscored() {
    for (platform, flat) in [("t1r2", &["x", "y", "yaw"][..]), ("t3r3", &[][..])] {
        let r = reference(platform);
        let rep = compare(&r, &r, &CompareOptions::default()).unwrap();
        assert_eq!(rep.channels.len(), r.names.len());
        for c in &rep.channels {
            assert_eq!(
                c.is_flat(),
                flat.contains(&c.name.as_str()),
                "{platform} {}",
                c.name
            );
            assert!(c.nrmse_pct.is_none_or(|p| p == 0.0));
            assert_eq!((c.max_abs_diff, c.offset), (0.0, 0.0));
            if !c.is_flat() {
                assert_eq!(c.delay.unwrap().seconds, 0.0, "{platform} {}", c.name);
            }
        }
        assert!(rep.only_in_a.is_empty() && rep.only_in_b.is_empty());
    }
}

/// theta1 × 1.01: its NRMSE is 1 % of RMS(theta1) / p-p(theta1); z + 1 mm: NRMSE 0.1 mm over
/// z's range (≈ 1.62 %), offset 1 mm; nothing else changes.
#[test]
fn scale_and_offset_perturbations() {
    let a = reference("t1r2");
    let b = with(&with(&a, "theta1", |v| v * 1.01), "z", |v| v + 1e-3);
    let rep = compare(&a, &b, &CompareOptions::default()).unwrap();
    let th = a.channel("theta1").unwrap();
    let c = rep.channel("theta1").unwrap();
    let expected = 100.0 * 0.01 * rms(th) / ptp(th);
    assert!(
        (c.nrmse_pct.unwrap() - expected).abs() < 1e-9 * expected,
        "{c:?}"
    );
    // Scaling does not move the correlation peak (only rounding does).
    assert!(c.delay.unwrap().seconds.abs() < 1e-9, "{c:?}");

    let z = a.channel("z").unwrap();
    let c = rep.channel("z").unwrap();
    let expected = 100.0 * 1e-3 / ptp(z);
    assert!((c.nrmse_pct.unwrap() - expected).abs() < 1e-9, "{c:?}");
    assert!((c.offset - 1e-3).abs() < 1e-12 && (c.max_abs_diff - 1e-3).abs() < 1e-12);
    assert_eq!(rep.worst_channel().unwrap().name, "z");

    for c in rep
        .channels
        .iter()
        .filter(|c| c.name != "theta1" && c.name != "z")
    {
        assert!(c.nrmse_pct.is_none_or(|p| p == 0.0), "{}", c.name);
    }
}

/// B's clock 30 ms behind (every row's t + 0.03 s): every moving channel reports a delay of
/// +30 ms. At 100 Hz that is 3 whole samples, so only the peak's asymmetry from the slightly
/// different stretches compared at neighbouring lags moves it; 0.5 ms (1/20 sample) allowed.
#[test]
fn a_time_shift_is_found_in_every_moving_channel() {
    for platform in ["t1r2", "t3r3"] {
        let a = reference(platform);
        let mut b = a.clone();
        b.t.iter_mut().for_each(|t| *t += 0.03);
        let rep = compare(&a, &b, &CompareOptions::default()).unwrap();
        assert!((rep.overlap.t_start - 0.03).abs() < 1e-12);
        for c in &rep.channels {
            match c.delay {
                Some(d) => {
                    assert!(
                        (d.seconds - 0.03).abs() < 5e-4,
                        "{platform} {}: {}",
                        c.name,
                        d.seconds
                    );
                    assert!(!d.at_limit && d.correlation > 0.99);
                }
                None => assert!(c.is_flat(), "{platform} {}", c.name),
            }
        }
    }
}

/// Through the binary, scoring what the validation README scores (crank angles and pose): a
/// slightly perturbed copy (theta* × 1.005, z + 0.5 mm, B 10 ms late) passes the published 3 %
/// bar and fails a 0.5 % one, naming z (0.5 mm of 61.7 mm: 0.81 % plus the lag's share).
/// (The torques are left out as the README advises: 10 ms of lag on their tick-to-tick chatter
/// alone is worth about 5 %.)
#[test]
fn cli_on_a_perturbed_copy() {
    let dir = tempfile::tempdir().unwrap();
    let a_path = data("t1r2_a.reference.csv");
    let a = Recording::read_csv(&a_path).unwrap();
    let mut b = a.clone();
    for name in ["theta1", "theta2", "theta3"] {
        b = with(&b, name, |v| v * 1.005);
    }
    b = with(&b, "z", |v| v + 5e-4);
    b.t.iter_mut().for_each(|t| *t += 0.01);
    let b_path = dir.path().join("perturbed.csv");
    write(&b, &b_path);
    let svg = dir.path().join("p.svg");
    let json = dir.path().join("p.json");

    let run = |max: &str| {
        Command::new(env!("CARGO_BIN_EXE_vmp"))
            .args([
                "compare",
                a_path.to_str().unwrap(),
                b_path.to_str().unwrap(),
            ])
            .args(["--channels", "theta*,x,y,z,roll,pitch,yaw"])
            .args(["--max-pct", max, "--plot", svg.to_str().unwrap()])
            .args(["--json", json.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let o = run("3");
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{out}");
    assert!(out.contains("PASS"), "{out}");
    let o = run("0.5");
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("FAIL") && out.contains("(z)"), "{out}");
    // x, y and yaw are flat in the reference.
    for line in out.lines().filter(|l| {
        let first = l.split_whitespace().next().unwrap_or("");
        ["x", "y", "yaw"].contains(&first)
    }) {
        assert!(line.contains("flat"), "{line}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["worst_channel"]["name"], "z");
    assert_eq!(r["channels"].as_array().unwrap().len(), 12);
    for c in r["channels"].as_array().unwrap() {
        if let Some(d) = c["delay"]["seconds"].as_f64() {
            assert!((d - 0.01).abs() < 5e-4, "{}: {d}", c["name"]);
        }
    }
    assert!(std::fs::metadata(&svg).unwrap().len() > 50_000);
}
