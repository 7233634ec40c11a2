//! `vmp run --from-state REC --at T`: a run started from the state its own output shows at T
//! follows the whole run's rows after T, its IMU's readings too, a controller with anti-windup
//! resumed in saturation too; a state the machine cannot be in is refused with the file and the
//! line.
//!
//! Not bit-identical: rapier keeps what no recording shows (the joints' warm-start impulses,
//! the solver's corrections in the bodies' velocities), so the resumed run's first step differs
//! from the whole run's by what those were, and the two stay within about an encoder count
//! (measured, `docs/run.md`).

use crate::common::*;

const T1R2: &str = "config/t1r2.toml";
const INPUT: &str = "examples/t1r2_demanding.csv";

/// The whole run's output, made once.
fn whole() -> std::path::PathBuf {
    static WHOLE: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    WHOLE
        .get_or_init(|| {
            let out = tmp("from_state_whole.csv");
            vmp_run(&root().join(T1R2), &root().join(INPUT), &out, &["--quiet"]);
            out
        })
        .clone()
}

/// Worst |a − b| over the rows both have, as a fraction of `a`'s range over those rows.
fn worst_share(a: &[f64], b: &[f64]) -> f64 {
    let (lo, hi) = a
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    worst / (hi - lo)
}

/// The run from the state the whole run's output shows at 3 s: the whole run's table, the
/// resumed one's, and its stderr.
fn resumed_at_3_s(name: &str) -> (Table, Table, String) {
    let whole_path = whole();
    let part_path = tmp(name);
    let out = vmp_run(
        &root().join(T1R2),
        &root().join(INPUT),
        &part_path,
        &[
            "--quiet",
            "--from-state",
            whole_path.to_str().unwrap(),
            "--at",
            "3",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (Table::read(&whole_path), Table::read(&part_path), err)
}

#[test]
fn a_run_from_its_own_output_at_t_follows_the_whole_run() {
    let (whole, part, err) = resumed_at_3_s("from_state_part.csv");
    assert!(
        err.contains("starting at t = 3 s from")
            && err.contains("integrators estimated from the recorded efforts"),
        "{err}"
    );
    let t = part.col("t");
    let skip = whole.col("t").iter().position(|&x| x == 3.0).unwrap();
    assert_eq!(t.len() + skip, whole.rows.len(), "every row from 3 s on");
    assert_eq!(t[0], 3.0);
    // Positions at T are the recorded ones exactly; so are the torques of the first tick (the
    // integrators estimated from the recorded efforts).
    for c in ["theta1", "theta2", "theta3", "tau1", "tau2", "tau3"] {
        assert_eq!(part.col(c)[0], whole.col(c)[skip], "{c} at 3 s");
    }
    // After T: within 1e-3 of each channel's range (measured worst: 3.2e-4, the roll).
    for c in ["theta1", "theta2", "theta3", "z", "roll", "pitch"] {
        let share = worst_share(&whole.col(c)[skip..], &part.col(c));
        assert!(share < 1e-3, "{c}: worst {share:.2e} of its range");
    }
    // A resumed run that ignored the state (from home at rest) would be far off.
    let theta = whole.col("theta2");
    assert!(
        (theta[skip] - theta[0]).abs() > 0.05,
        "the state at 3 s is not home"
    );
}

#[test]
fn a_resumed_runs_imu_reads_on_from_the_recorded_one() {
    let (whole, part, err) = resumed_at_3_s("from_state_imu.csv");
    assert!(
        err.contains("the IMU's filter run over the readings before it of the 1000 ticks before"),
        "{err}"
    );
    let skip = whole.col("t").iter().position(|&x| x == 3.0).unwrap();
    for c in ["accel_x", "accel_y", "accel_z"] {
        let (w, p) = (whole.col(c), part.col(c));
        let range = w.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x))
            - w.iter().fold(f64::INFINITY, |m, &x| m.min(x));
        // The filter as the run left it and the first tick's specific force the recorded
        // one: the first reading is the recorded one, to rounding.
        assert!(
            (p[0] - w[skip]).abs() < 1e-9 * range,
            "{c} at 3 s: {} against the recorded {}",
            p[0],
            w[skip]
        );
        // From rest, the filter would read gravity alone there: the plate is accelerating.
        let gravity_only = if c == "accel_z" { 9.81 } else { 0.0 };
        assert!(
            (w[skip] - gravity_only).abs() > 0.1,
            "{c} at 3 s is {}: gravity's alone",
            w[skip]
        );
        // After it, the servo chatter (which no recording lets a resumed run reproduce tick
        // for tick) through the filter: within 5 % of the range (measured worst: 3.6 %, `accel_y`).
        let share = worst_share(&w[skip..], &p);
        assert!(share < 0.05, "{c}: worst {share:.2e} of its range");
    }
}

#[test]
fn a_controller_with_anti_windup_resumes_in_saturation_with_its_integral_held() {
    // A T3R3 whose integrators hold while the torque is limited, on set C's first 6 s:
    // actuator 1 is at its limits from 5.16 to 5.278 s. Resumed at 5.25 s, the integrator is
    // estimated at 5.159 s and carried over the limited rows, held as the controller held it.
    let text = std::fs::read_to_string(root().join("config/t3r3.toml")).unwrap();
    assert_eq!(text.matches("kd = 100.0\n").count(), 1);
    let config = tmp("from_state_anti_windup.toml");
    let held = text.replacen(
        "kd = 100.0\n",
        "kd = 100.0\nanti_windup = \"conditional\"\n",
        1,
    );
    std::fs::write(&config, held).unwrap();
    let input = tmp("from_state_anti_windup.input.csv");
    let set_c = std::fs::read_to_string(root().join("tests/data/validation/t3r3_c.input.csv"));
    let rows: Vec<&str> = set_c.as_ref().unwrap().lines().take(602).collect();
    std::fs::write(&input, rows.join("\n") + "\n").unwrap();
    let (whole_path, part_path) = (
        tmp("from_state_aw_whole.csv"),
        tmp("from_state_aw_part.csv"),
    );
    vmp_run(&config, &input, &whole_path, &["--quiet"]);
    let at = [
        "--quiet",
        "--from-state",
        whole_path.to_str().unwrap(),
        "--at",
        "5.25",
    ];
    vmp_run(&config, &input, &part_path, &at);
    let (whole, part) = (Table::read(&whole_path), Table::read(&part_path));
    let skip = whole.col("t").iter().position(|&x| x == 5.25).unwrap();
    let flags = whole.col("flags1");
    assert!(
        flags[skip - 80..=skip + 20].iter().all(|&f| f != 0.0),
        "actuator 1 is limited from 80 ticks before the start to 20 after"
    );
    // Integrated through the limited ticks instead, the integrator is wound up by what the
    // controller held back: the cranks then part from the whole run by 2.4e-2 of their
    // range and the pose by 4.2e-2 (x) over the next 0.3 s; held, 7.1e-4 and 1.1e-3 (measured).
    let n = 300.min(part.rows.len());
    for c in [
        "theta1", "theta2", "theta3", "x", "y", "z", "roll", "pitch", "yaw",
    ] {
        let share = worst_share(&whole.col(c)[skip..skip + n], &part.col(c)[..n]);
        assert!(share < 3e-3, "{c}: worst {share:.2e} of its range");
    }
}

/// The whole run's output with one cell of the row at 3 s replaced.
fn with_cell(column: &str, value: &str) -> (std::path::PathBuf, usize) {
    let text = std::fs::read_to_string(whole()).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let c = lines[0].split(',').position(|n| n == column).unwrap();
    let k = lines.iter().position(|l| l.starts_with("3,")).unwrap();
    let mut cells: Vec<String> = lines[k].split(',').map(str::to_string).collect();
    cells[c] = value.to_string();
    lines[k] = cells.join(",");
    let path = tmp(&format!("from_state_bad_{column}_{}.csv", value.len()));
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    (path, k + 1)
}

/// `vmp run` of the T1R2 from `rec`'s state at `at` (s), which must be refused: its stderr.
fn refused(rec: &std::path::Path, at: &str) -> String {
    let state = rec.to_str().unwrap();
    vmp_run_refused(
        &root().join(T1R2),
        &root().join(INPUT),
        &tmp("from_state_never.csv"),
        &["--from-state", state, "--at", at],
    )
}

#[test]
fn a_state_the_machine_cannot_be_in_is_refused_with_its_line() {
    let (path, line) = with_cell("theta2", "2.5");
    let e = refused(&path, "3");
    assert!(
        e.contains(&format!(
            "{}:{line} (t = 3 s): not a state of this platform",
            path.display()
        )) && e.contains("actuator 2: position 2.5 is outside its travel"),
        "{e}"
    );
    let (path, line) = with_cell("theta1", "NaN");
    let e = refused(&path, "3");
    assert!(
        e.contains(&format!("{}:{line}: column `theta1`", path.display()))
            && e.contains("is not a finite number"),
        "{e}"
    );
    // A pose the crank angles do not give.
    let (path, line) = with_cell("z", "0.05");
    let e = refused(&path, "3");
    assert!(
        e.contains(&format!("{}:{line} (t = 3 s)", path.display()))
            && e.contains("the recorded pose's `z` = 0.05"),
        "{e}"
    );
    let e = refused(&whole(), "99");
    assert!(
        e.contains("--at 99 s is outside the recording (0 … 10 s)"),
        "{e}"
    );
}
