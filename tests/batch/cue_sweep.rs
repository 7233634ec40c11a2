//! `vmp sweep` over vehicle logs: every `cueing.*` key a parameter, the cue scores the
//! summary's columns, `--find-min`/`--where` on them checked before any run.

use crate::common;
use common::*;

use vmp::config::{self, builtin};
use vmp::cueing::{cue, score, vehicle};

/// A braking step (−3 m/s² from 0.5 s) for 4 s at 100 Hz.
fn brake_log() -> String {
    let mut s = String::from("t,fx,fy,fz,p,q,r\n");
    for i in 0..=400 {
        let t = i as f64 / 100.0;
        let fx = if t >= 0.5 { -3.0 } else { 0.0 };
        s.push_str(&format!("{t},{fx},0,9.81,0,0,0\n"));
    }
    s
}

/// A sweep of the T3R3's surge gain over the brake log in a fresh directory.
fn sweep_dir(log: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("brake.vehicle.csv"), log).unwrap();
    std::fs::write(dir.path().join("t3r3.toml"), builtin::T3R3).unwrap();
    let sweep = dir.path().join("s.sweep.toml");
    std::fs::write(
        &sweep,
        "base = \"t3r3.toml\"\ninputs = [\"brake.vehicle.csv\"]\n[set]\n\"cueing.tilt.gain\" = 0.0\n[[vary]]\npath = \"cueing.surge.gain\"\nvalues = [0.05, 0.2]\n",
    )
    .unwrap();
    (dir, sweep)
}

fn sweep_cli(sweep: &std::path::Path, out: &std::path::Path, where_: &str) -> std::process::Output {
    vmp()
        .args([
            "sweep",
            sweep.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--no-timing",
            "--quiet",
            "--find-min",
            "cueing.surge.gain",
            "--where",
            where_,
        ])
        .output()
        .unwrap()
}

#[test]
fn a_sweep_over_cueing_keys_has_the_cue_scores_as_columns() {
    let (dir, sweep) = sweep_dir(&brake_log());
    let out = dir.path().join("s.csv");
    let o = sweep_cli(
        &sweep,
        &out,
        "cue_workspace_pct < 100 && ideal_surge_rms < 10",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("smallest cueing.surge.gain with cue_workspace_pct < 100"),
        "{stdout}"
    );
    let t = vmp::batch::sweep::Table::read(&out).unwrap();
    let col = |name: &str| {
        t.column(name)
            .unwrap_or_else(|| panic!("{name}: {:?}", t.header))
    };
    assert_eq!(t.rows.len(), 2);
    assert!(t.rows.iter().all(|r| r[col("status")] == "ok"));
    let num = |r: &Vec<String>, name: &str| r[col(name)].parse::<f64>().unwrap();
    let (a, b) = (&t.rows[0], &t.rows[1]);
    assert_eq!(
        (num(a, "cueing.surge.gain"), num(b, "cueing.surge.gain")),
        (0.05, 0.2)
    );
    // Four times the gain, about four times the travel, on both machines.
    for ws in ["cue_workspace_pct", "ideal_workspace_pct"] {
        assert!(
            num(b, ws) > 3.0 * num(a, ws),
            "{ws}: {} vs {}",
            num(a, ws),
            num(b, ws)
        );
    }
    // Each row is the `vmp cue` run of its variant: the same scores, to the digit.
    let platform = config::parse(
        &format!(
            "{}\n[cueing]\ntilt.gain = 0.0\nsurge.gain = 0.2\n",
            builtin::T3R3
        ),
        "t3r3",
    )
    .unwrap();
    let v = vehicle::parse(&brake_log(), "brake", 50.0, 1000.0).unwrap();
    let report = cue::simulate(&platform, &v, |_| Ok(())).unwrap();
    assert_eq!(num(b, "ticks") as u64, report.ticks);
    for (name, x) in report.columns() {
        assert_eq!(b[col(&name)], score::cell(x), "{name}");
    }
}

#[test]
fn a_cue_sweep_refuses_an_unknown_score_and_a_bad_log_before_any_run() {
    let (dir, sweep) = sweep_dir(&brake_log());
    let out = dir.path().join("s.csv");
    let o = sweep_cli(&sweep, &out, "cue_wrkspace_pct < 100");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("`cue_wrkspace_pct` is not a column"), "{err}");
    assert!(
        err.contains("cue_workspace_pct"),
        "the columns it could be: {err}"
    );
    assert!(!out.exists(), "nothing ran");

    // Time going backwards on line 5: every variant invalid, naming the file and line.
    let mut bad = brake_log();
    bad = bad.replacen("0.03,", "0.01,", 1);
    let (dir, sweep) = sweep_dir(&bad);
    let out = dir.path().join("s.csv");
    let o = sweep_cli(&sweep, &out, "cue_workspace_pct < 100");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("2 of 2 variants are invalid"), "{err}");
    assert!(err.contains("brake.vehicle.csv:5"), "{err}");
    assert!(!out.exists(), "nothing ran");
}

#[test]
fn a_delay_not_found_is_none_and_no_where_condition_holds_on_it() {
    use vmp::batch::sweep::{find_min, parse_where, Table};
    // Variant 0's surge delay was found (0.12 s), variant 1's not.
    let t = Table::parse(
        "# vmp sweep: sweep=s fingerprint=0 variants=2 inputs=1\n\
         variant,cueing.surge.gain,input,status,ticks,cue_surge_delay_s\n\
         0,0.3,car,ok,10,0.12\n\
         1,0.2,car,ok,10,none\n",
        "s.csv",
    )
    .unwrap();
    for (cond, best) in [
        ("cue_surge_delay_s < 0.5", Some(0)),
        ("cue_surge_delay_s >= 0", Some(0)),
        ("cue_surge_delay_s != 7", Some(0)),
        ("cue_surge_delay_s > 0.5", None),
    ] {
        let f = find_min(&t, "cueing.surge.gain", &parse_where(cond).unwrap()).unwrap();
        assert_eq!(f.best.map(|(_, v)| v), best, "{cond}");
        assert_eq!(f.qualifying, usize::from(best.is_some()), "{cond}");
    }
    assert_eq!(score::cell(None), "none");
}
