//! `vmp run` refuses bad command files with the file, line and what is wrong, and never writes
//! a partial run for them.

use crate::common;
use common::*;

fn run_err(input: &str) -> String {
    let path = tmp(&format!("in_{}.csv", input.len()));
    std::fs::write(&path, input).unwrap();
    vmp_run_refused(
        &root().join("config/t1r2.toml"),
        &path,
        &tmp("never.csv"),
        &[],
    )
}

#[test]
fn bad_header() {
    let e = run_err("t,a,b,c\n0,0,0,0\n");
    assert!(
        e.contains(":1: header `t,a,b,c`") && e.contains("t,m1,m2,m3"),
        "{e}"
    );
}

#[test]
fn not_a_number_nan_and_infinity() {
    for (cell, shown) in [
        ("abc", "`abc`"),
        ("NaN", "`NaN`"),
        ("inf", "`inf`"),
        ("", "an empty cell"),
    ] {
        let e = run_err(&format!("t,m1,m2,m3\n0,0,0,0\n0.1,0,{cell},0\n"));
        assert!(
            e.contains(&format!(":3: column `m2`: {shown} is not a finite number")),
            "{cell}: {e}"
        );
    }
}

#[test]
fn wrong_width_and_time_order() {
    let e = run_err("t,m1,m2,m3\n0,0,0\n");
    assert!(e.contains(":2: expected 4 values, got 3"), "{e}");
    let e = run_err("t,m1,m2,m3\n0,0,0,0\n0.2,0,0,0\n0.1,0,0,0\n");
    assert!(
        e.contains(":4: t = 0.1 is not after the previous row's 0.2"),
        "{e}"
    );
    let e = run_err("t,m1,m2,m3\n-1,0,0,0\n");
    assert!(e.contains("negative"), "{e}");
    let e = run_err("");
    assert!(e.contains("empty"), "{e}");
    let e = run_err("t,m1,m2,m3\n");
    assert!(e.contains("no data rows"), "{e}");
}

#[test]
fn unreachable_pose_names_row_time_and_actuator() {
    let e = run_err("t,x,y,z,roll,pitch,yaw\n0,0,0,0,0,0,0\n0.5,0,0,0,0.4,0,0\n");
    assert!(
        e.contains(":3 (row 2, t = 0.5 s): pose unreachable: actuator"),
        "{e}"
    );
    // The T1R2's guide holds x: a pose in x is refused, naming the axis.
    let e = run_err("t,x,y,z,roll,pitch,yaw\n0,0.01,0,0,0,0,0\n");
    assert!(e.contains("cannot move in x"), "{e}");
}

/// A crank target far outside the travel (3.0 rad = 171.9°, travel ±75°) ran to the end and
/// exited 0, the machine pinned at its end stop; pose rows were refused and so were such targets
/// in `serve` and `fit`. Now it is refused the same way, naming the line, row, actuator and travel.
#[test]
fn regression_run_accepted_crank_targets_outside_the_travel() {
    let e = run_err("t,m1,m2,m3\n0,0,0,0\n0.5,3.0,0,0\n");
    assert!(
        e.contains(":3 (row 2, t = 0.5 s): target outside the travel: actuator 1: crank angle 171.89° is outside its travel -75.0…75.0°"),
        "{e}"
    );
    // The check is per actuator: the third one named, and a target just inside is taken.
    let e = run_err("t,m1,m2,m3\n0,0,0,-1.31\n");
    assert!(
        e.contains(":2 (row 1, t = 0 s): target outside the travel: actuator 3"),
        "{e}"
    );
}

#[test]
fn every_k_thins_the_output_and_duration_overrides() {
    let out = tmp("every.csv");
    run_ok(&[
        "run",
        "--config",
        root().join("config/t1r2.toml").to_str().unwrap(),
        "--input",
        root().join("examples/t1r2_targets.csv").to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--every",
        "10",
        "--duration",
        "1.5",
    ]);
    let t = Table::read(&out);
    assert_eq!(t.rows.len(), 151);
    assert_eq!(t.col("t")[150], 1.5);
    assert_eq!(&t.names[..4], &["t", "theta1", "theta2", "theta3"]);
    assert_eq!(&t.names[10..16], &["x", "y", "z", "roll", "pitch", "yaw"]);
}
