//! `vmp omct` against boundaries the user gives (the file's errors with file and line, the
//! tests outside them found) and `--plot` of `vmp cue`.

use crate::common;
use common::*;

use nalgebra::Complex;
use vmp::cueing::boundary::{self, Boundaries};
use vmp::cueing::omct::Point;

const HEADER: &str = "pair,omega_rad_s,gain_min,gain_max,phase_min_deg,phase_max_deg\n";

fn point(pair: (usize, usize), omega: f64, gain: f64, phase_deg: f64) -> Point {
    let h = Complex::from_polar(gain, phase_deg.to_radians());
    Point {
        pair,
        omega,
        amplitude: 0.1,
        machine: Some(h),
        // The ideal one is well inside: a check that took it would find nothing.
        ideal: Complex::new(1.0, 0.0),
        expected: Complex::new(1.0, 0.0),
        washout_limited: 0,
        unreachable: 0,
        machine_limited: 0,
    }
}

#[test]
fn bad_boundary_files_are_refused_with_file_and_line() {
    let cases = [
        ("pair,omega\n", "b.csv:1: expected the header"),
        (
            "# c\npitch->pitch,1,0.5,1,0,10\n",
            "b.csv:2: expected the header",
        ),
        (
            "pitch->pich,1,0.5,1,,\n",
            "b.csv:2: `pitch->pich` is not an OMCT pair",
        ),
        (
            "heave->pitch,1,0.5,1,,\n",
            "b.csv:2: `heave->pitch` is not an OMCT pair",
        ),
        (
            "pitch->pitch,1,0.5,1,,\n\npitch->pitch,1,x,1,,\n",
            "b.csv:4: column `gain_min`: `x`",
        ),
        (
            "pitch->pitch,1,0.5,1,,\npitch->pitch,0.5,0.5,1,,\n",
            "b.csv:3: omega_rad_s = 0.5",
        ),
        ("pitch->pitch,,0.5,1,,\n", "b.csv:2: column `omega_rad_s`"),
        (
            "pitch->pitch,1,2,1,,\n",
            "b.csv:2: gain_min is above gain_max",
        ),
        (
            "pitch->pitch,1,,,50,10\n",
            "b.csv:2: phase_min is above phase_max",
        ),
        ("pitch->pitch,1,0,1,,\n", "b.csv:2: gain bounds must be > 0"),
        (
            "pitch->pitch,1,NaN,1,,\n",
            "b.csv:2: column `gain_min`: `NaN`",
        ),
        ("pitch->pitch,1,0.5,1\n", "b.csv:2: expected 6 cells, got 4"),
        ("", "b.csv: no boundary rows"),
    ];
    for (body, want) in cases {
        let text = if body.starts_with("pair,omega\n") || body.starts_with('#') || body.is_empty() {
            body.to_string()
        } else {
            format!("{HEADER}{body}")
        };
        match boundary::parse(&text, "b.csv") {
            Ok(b) => panic!("accepted {body:?}: {b:?}"),
            Err(e) => assert!(e.to_string().contains(want), "{body:?}: {e}"),
        }
    }
    // Through the command line: refused before the test runs, exit status 2.
    let path = tmp("omct_bad_bounds.csv");
    std::fs::write(&path, format!("{HEADER}pitch->pitch,1,2,1,,\n")).unwrap();
    let o = vmp()
        .args([
            "omct",
            "--config",
            root().join("config/t3r3.toml").to_str().unwrap(),
        ])
        .args(["--boundaries", path.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("omct_bad_bounds.csv:2: gain_min is above gain_max"),
        "{err}"
    );
}

#[test]
fn the_tests_outside_the_boundaries_are_found_between_their_rows() {
    let b: Boundaries = boundary::parse(
        &format!(
            "{HEADER}pitch→pitch,0.1,0.1,1.0,,\npitch->pitch,10,1.0,2.0,-30,30\nsurge->pitch,1,,,170,200\n"
        ),
        "b.csv",
    )
    .unwrap();
    // At ω = 1, half-way in log ω: the gain's bounds are √(0.1 · 1) .. √(1 · 2).
    let at = b.at((4, 4), 1.0).unwrap();
    assert!((at[0].unwrap() - 10f64.powf(-0.5)).abs() < 1e-12, "{at:?}");
    assert!((at[1].unwrap() - 2f64.sqrt()).abs() < 1e-12, "{at:?}");
    // A phase bound is only where both rows have it.
    assert_eq!((at[2], at[3]), (None, None));
    assert_eq!(b.at((4, 4), 0.05), None, "below the first row: not checked");
    assert_eq!(b.at((4, 4), 20.0), None, "above the last row: not checked");
    assert_eq!(b.at((3, 3), 1.0), None, "a pair without rows: not checked");

    let points = [
        point((4, 4), 1.0, 0.5, 0.0),    // inside
        point((4, 4), 1.0, 0.2, 0.0),    // gain below 0.316
        point((4, 4), 1.0, 1.5, 0.0),    // gain above 1.414
        point((4, 4), 10.0, 1.5, 45.0),  // phase above 30
        point((4, 4), 20.0, 100.0, 0.0), // outside the rows: not checked
        point((3, 3), 1.0, 100.0, 0.0),  // no rows
        point((0, 4), 1.0, 1.0, -175.0), // −175° is 185°: inside 170..200
        point((0, 4), 1.0, 1.0, 150.0),  // 150° below 170
    ];
    let out = b.check(&points);
    let found: Vec<(f64, &str, f64)> = out
        .iter()
        .map(|o| (o.omega, o.quantity, (o.value * 1e6).round() / 1e6))
        .collect();
    assert_eq!(
        found,
        vec![
            (1.0, "gain", 0.2),
            (1.0, "gain", 1.5),
            (10.0, "phase", 45.0),
            (1.0, "phase", 150.0),
        ]
    );
    assert!(
        out[0]
            .to_string()
            .starts_with("pitch→pitch at 1.000 rad/s: gain 0.2000 outside [0.3162, 1.4142]"),
        "{}",
        out[0]
    );
    // Without the simulated machine it is the ideal one that is checked.
    let mut ideal_only = point((4, 4), 1.0, 0.2, 0.0);
    ideal_only.machine = None;
    assert!(b.check(&[ideal_only]).is_empty());
}

#[test]
fn cue_plot_draws_every_axis_with_its_scores() {
    let log = tmp("cue_plot.vehicle.csv");
    let mut s = String::from("t,fx,fy,fz,p,q,r\n");
    for i in 0..=200 {
        let t = i as f64 / 100.0;
        s.push_str(&format!(
            "{t},{},0,9.81,0,0.05,0\n",
            if t > 0.5 { -2.0 } else { 0.0 }
        ));
    }
    std::fs::write(&log, s).unwrap();
    let svg = tmp("cue_plot.svg");
    let _ = std::fs::remove_file(&svg);
    let cue_plot = |svg: &str| {
        vmp()
            .args([
                "cue",
                "--config",
                root().join("config/t3r3.toml").to_str().unwrap(),
            ])
            .args(["--vehicle", log.to_str().unwrap()])
            .args(["--output", tmp("cue_plot.out.csv").to_str().unwrap()])
            .args(["--plot", svg])
            .output()
            .unwrap()
    };
    let o = cue_plot(svg.to_str().unwrap());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    for axis in ["surge", "sway", "heave", "roll", "pitch", "yaw"] {
        assert!(text.contains(&format!("{axis} · rms ")), "{axis}");
    }
    for line in [
        "perceived in the vehicle",
        "perceived on the machine",
        "perceived on the ideal machine",
    ] {
        assert!(text.contains(line), "{line}");
    }
    // Three lines per panel, each of the 2 s at 100 points a second.
    assert!(
        text.matches("<polyline").count() >= 12,
        "the solid lines are drawn"
    );

    // An unwritable plot is an error naming it, after the run.
    let o = cue_plot("/nonexistent/dir/p.svg");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("/nonexistent/dir/p.svg: cannot write the plot"),
        "{err}"
    );
}
