//! `vmp fit`: a recording made by `vmp run` with a platform whose friction, rotor inertia and
//! payload differ from the shipped file is fitted from the shipped file, and the changed values
//! come back; bad recordings are refused with the file and line; a fit that does not converge
//! writes nothing.

use crate::common::*;

const MOOG: &str = "config/moog-6dof2000e.toml";

/// The shipped Moog base with the friction, the rotor inertia and the payload changed — the
/// "real machine" the fitter is not told about.
const REAL_MASS: f64 = 680.0;
const REAL_ROTOR_INERTIA: f64 = 1.3e-3;
const REAL_FRICTION: f64 = 2.1e-3;

fn real_moog() -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join(MOOG)).unwrap();
    let changed = text
        .replacen("mass = 600.0", &format!("mass = {REAL_MASS:?}"), 1)
        .replacen(
            "rotor_inertia = 1.1e-3",
            &format!("rotor_inertia = {REAL_ROTOR_INERTIA:e}"),
            1,
        )
        .replacen(
            "viscous_friction = 1.5e-3",
            &format!("viscous_friction = {REAL_FRICTION:e}"),
            1,
        );
    assert_eq!(changed.lines().count(), text.lines().count());
    assert_eq!(
        changed
            .lines()
            .zip(text.lines())
            .filter(|(a, b)| a != b)
            .count(),
        3,
        "three values changed"
    );
    let path = tmp("fit_real_moog.toml");
    std::fs::write(&path, changed).unwrap();
    path
}

/// 4 s of motion on every axis at once (ramped in over 0.5 s), 100 Hz, pose form.
fn moog_poses() -> std::path::PathBuf {
    let mut s = String::from("t,x,y,z,roll,pitch,yaw\n");
    let axes = [
        (0.08, 0.6),
        (0.06, 0.9),
        (0.05, 1.2),
        (0.08, 0.8),
        (0.08, 1.1),
        (0.06, 0.7),
    ];
    for k in 0..=400 {
        let t = k as f64 / 100.0;
        let ramp = (t / 0.5).min(1.0);
        s.push_str(&format!("{t}"));
        for (a, f) in axes {
            let v = ramp * a * (2.0 * std::f64::consts::PI * f * t).sin();
            s.push_str(&format!(",{v}"));
        }
        s.push('\n');
    }
    let path = tmp("fit_moog_poses.csv");
    std::fs::write(&path, s).unwrap();
    path
}

/// The "real machine's" recording, made once for the tests that share it.
fn moog_recording() -> std::path::PathBuf {
    static RECORDING: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    RECORDING
        .get_or_init(|| {
            let rec = tmp("fit_moog_recording.csv");
            run_ok(&[
                "run",
                "--config",
                real_moog().to_str().unwrap(),
                "--input",
                moog_poses().to_str().unwrap(),
                "--output",
                rec.to_str().unwrap(),
                "--quiet",
            ]);
            rec
        })
        .clone()
}

#[test]
fn fit_recovers_the_friction_rotor_inertia_and_payload_of_a_moog_base_within_5_pct() {
    let rec = moog_recording();
    let out = tmp("fit_moog_fitted.toml");
    let _ = std::fs::remove_file(&out);
    let shipped = root().join(MOOG);
    let (code, stdout, stderr) = vmp_fit_of(
        &shipped,
        &rec,
        "plate.mass,actuators.rotor_inertia,actuators.viscous_friction,sensor.position[2]",
        &["--output", out.to_str().unwrap()],
    );
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    // The sensing point does not enter any recorded channel: said so, left alone.
    assert!(
        stdout.contains("warning: `sensor.position[2]` has no effect on this recording"),
        "{stdout}"
    );
    let fitted = vmp::config::load(&out).unwrap();
    let vmp::config::Machine::Linear(m) = &fitted.file.machine else {
        panic!("a linear machine");
    };
    let within = |name: &str, got: f64, want: f64| {
        let err = (got - want).abs() / want;
        assert!(
            err < 0.05,
            "{name}: fitted {got}, real {want} ({:.2} % off)\n{stdout}",
            100.0 * err
        );
    };
    within("plate.mass", fitted.file.plate.mass, REAL_MASS);
    within(
        "rotor_inertia",
        m.actuators.rotor_inertia.unwrap(),
        REAL_ROTOR_INERTIA,
    );
    within(
        "viscous_friction",
        m.actuators.viscous_friction,
        REAL_FRICTION,
    );
    assert_eq!(fitted.file.sensor.position, [0.0, 0.0, 1.0]);
    // The fit brings every channel down to the encoder's level: 0.15 µm in a travel of
    // centimetres is ~1e-4 %; the efforts are smoothed as `vmp compare` does.
    let after = fit_worst_channel(&stdout).1;
    assert!(
        after < 0.05,
        "worst channel after the fit {after} %\n{stdout}"
    );
    // The file differs from the shipped one only in the three fitted values and the comment.
    let original = std::fs::read_to_string(&shipped).unwrap();
    let written = std::fs::read_to_string(&out).unwrap();
    assert!(written.starts_with("# Fitted by `vmp fit`"), "{written}");
    let body: Vec<&str> = written.lines().skip_while(|l| l.starts_with('#')).collect();
    let head: Vec<&str> = original
        .lines()
        .skip_while(|l| l.starts_with('#'))
        .collect();
    assert_eq!(body.len(), head.len());
    let changed: Vec<&str> = body
        .iter()
        .zip(&head)
        .filter(|(a, b)| a != b)
        .map(|(a, _)| a.split('=').next().unwrap().trim())
        .collect();
    assert_eq!(
        changed,
        ["mass", "rotor_inertia", "viscous_friction"],
        "{written}"
    );
}

#[test]
fn a_fit_that_does_not_converge_says_so_and_writes_nothing() {
    let rec = moog_recording();
    let out = tmp("fit_moog_never.toml");
    let _ = std::fs::remove_file(&out);
    let (code, stdout, stderr) = vmp_fit_of(
        &root().join(MOOG),
        &rec,
        "plate.mass,actuators.viscous_friction",
        &["--max-iterations", "1", "--output", out.to_str().unwrap()],
    );
    assert_eq!(code, Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains("did not converge"), "{stdout}");
    assert!(stdout.contains("nothing written"), "{stdout}");
    assert!(
        !out.exists(),
        "no fitted file after a fit that did not converge"
    );
}

fn refused(recording: &str, name: &str) -> String {
    let path = tmp(name);
    std::fs::write(&path, recording).unwrap();
    let (code, stdout, stderr) =
        vmp_fit_of(&root().join("config/t1r2.toml"), &path, "plate.mass", &[]);
    assert_eq!(code, Some(2), "{stdout}\n{stderr}");
    stderr.replace(path.to_str().unwrap(), name)
}

fn rows(header: &str, n: usize, times: impl Fn(usize) -> f64) -> String {
    let cols = header.split(',').count();
    let mut s = format!("{header}\n");
    for k in 0..n {
        s.push_str(&format!("{}", times(k)));
        for c in 1..cols {
            s.push_str(&format!(",{}", (k * c) as f64 * 1e-3));
        }
        s.push('\n');
    }
    s
}

#[test]
fn recordings_that_do_not_fit_the_platform_are_refused_with_the_file_and_line() {
    let t = |k: usize| k as f64 / 100.0;
    // Six actuators' columns against the three of the T1R2.
    let six = "t,thetam1,thetam2,thetam3,thetam4,thetam5,thetam6,target1,target2,target3";
    let e = refused(
        &format!("# from another machine\n{}", rows(six, 20, t)),
        "six.csv",
    );
    assert!(
        e.contains("six.csv:2: columns `thetam1..thetam6`: the platform has 3 actuators"),
        "{e}"
    );
    let e = refused(&rows("t,thetam1,thetam2,thetam3,x", 20, t), "nocmd.csv");
    assert!(e.contains("nocmd.csv:1: no command columns"), "{e}");
    let e = refused(
        &rows("t,thetam1,thetam3,target1,target2,target3", 20, t),
        "hole.csv",
    );
    assert!(e.contains("hole.csv:1: column `thetam2` is missing"), "{e}");
    let gap = |k: usize| {
        if k < 12 {
            k as f64 / 100.0
        } else {
            2.0 + (k - 12) as f64 / 100.0
        }
    };
    let e = refused(
        &rows("t,thetam1,thetam2,thetam3,target1,target2,target3", 20, gap),
        "gap.csv",
    );
    assert!(
        e.contains("gap.csv:14: a gap in time: t = 2 s follows 0.11 s"),
        "{e}"
    );
    let nan = rows("t,thetam1,thetam2,thetam3,target1,target2,target3", 20, t)
        .replacen("\n0.05,", "\n0.05,inf,", 1)
        .replacen(",inf,0.005,", ",inf,", 1);
    let e = refused(&nan, "nan.csv");
    assert!(
        e.contains("nan.csv:7: column `thetam1`: `inf` is not a finite number"),
        "{e}"
    );
}

/// A recording as the shadow makes of a Moog base: each row timed by the command its feedback
/// answers, some way after the base's tick whose sample the feedback carries (a different way
/// each time: the network's jitter), and that command acting two ticks after that tick. Put
/// back on the ticks, the real base's own file reproduces it exactly; at their own times, with
/// the best fractional delay, it does not.
#[test]
fn rows_timed_by_the_command_they_answer_are_put_back_on_the_ticks() {
    let truth = Table::read(&moog_recording());
    let (t, dt) = (truth.col("t"), 1e-3);
    let pose = ["x", "y", "z", "roll", "pitch", "yaw"];
    let targets: Vec<Vec<f64>> = (1..=6).map(|i| truth.col(&format!("target{i}"))).collect();
    let poses: Vec<Vec<f64>> = pose.iter().map(|c| truth.col(c)).collect();
    let mut s =
        String::from("t,target1,target2,target3,target4,target5,target6,x,y,z,roll,pitch,yaw\n");
    // The input's commands change every 10 ticks: the feedback of tick 10j − 2 answers the
    // command in force from tick 10j.
    for j in 1..400usize {
        let k = 10 * j - 2;
        // 0.15 … 0.64 ms after the tick, deterministic.
        let jitter = (0.15 + ((j * 7919) % 50) as f64 / 100.0) * dt;
        assert!((t[k] - k as f64 * dt).abs() < 1e-9);
        s.push_str(&format!("{}", k as f64 * dt + jitter));
        for q in &targets {
            s.push_str(&format!(",{}", q[k + 2]));
        }
        for p in &poses {
            s.push_str(&format!(",{}", p[k]));
        }
        s.push('\n');
    }
    let rec = tmp("fit_moog_on_ticks.csv");
    std::fs::write(&rec, s).unwrap();
    let real = real_moog();
    let fit = |delay: &str| {
        let (code, stdout, stderr) = vmp_fit_of(
            &real,
            &rec,
            "plate.mass",
            &["--max-iterations", "0", "--delay", delay],
        );
        assert_eq!(code, Some(1), "nothing to fit: {stdout}\n{stderr}");
        stdout
    };
    let auto = fit("auto");
    assert!(
        auto.contains("rows put on the controller's ticks")
            && auto.contains("commands take effect 2.0000 ms (2.000 ticks) after them"),
        "{auto}"
    );
    let on_ticks = fit_worst_channel(&auto).1;
    // At their own times, two ticks after them (what the jitter averages to, near enough).
    let at_times = fit_worst_channel(&fit("0.0016")).1;
    eprintln!("worst channel with the real file: {on_ticks} % on the ticks, {at_times} % at the rows' times");
    assert!(
        on_ticks < 1e-4 && at_times > 100.0 * on_ticks.max(1e-6),
        "on the ticks {on_ticks} %, at the rows' times {at_times} %\n{auto}"
    );
}

/// The three parameters of issue 24's tests, by their paths.
const THREE: &str = "plate.mass,actuators.viscous_friction,actuators.reflected_inertia";

/// `config` with each `key = old` line (the first) made `key = new`, and `drop` lines removed:
/// the "real machine" the fitter is not told about.
fn real_platform(
    config: &str,
    name: &str,
    changes: &[(&str, &str)],
    drop: &[&str],
) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join(config)).unwrap();
    let mut changed = text.clone();
    for (old, new) in changes {
        assert!(changed.contains(old), "{config}: no `{old}`");
        changed = changed.replacen(old, new, 1);
    }
    let changed: String = changed
        .lines()
        .filter(|l| !drop.iter().any(|d| l.starts_with(d)))
        .map(|l| format!("{l}\n"))
        .collect();
    let path = tmp(name);
    std::fs::write(&path, changed).unwrap();
    path
}

/// Set A from 1.5 s on, its times less 1.5 s, up to `seconds`: 0.5 s still (the machine
/// settles on its drives), then the smooth motion on every axis that starts at 2 s. The still
/// start is what a model run spends most of its time on and tells the parameters apart least.
fn set_a_input(input: &str, seconds: f64, name: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join(input)).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for line in lines {
        let (t, rest) = line.split_once(',').unwrap();
        let t: f64 = t.parse::<f64>().unwrap() - 1.5;
        if (0.0..=seconds + 1e-9).contains(&t) {
            out.push_str(&format!("{t:.2},{rest}\n"));
        }
    }
    let path = tmp(name);
    std::fs::write(&path, out).unwrap();
    path
}

/// What `vmp run` records of `config` playing set A's `input` from 1.5 s on for `seconds`.
fn recording_of(
    config: &std::path::Path,
    input: &str,
    seconds: f64,
    name: &str,
) -> std::path::PathBuf {
    let rec = tmp(name);
    let trimmed = set_a_input(input, seconds, &format!("{name}.input.csv"));
    vmp_run(config, &trimmed, &rec, &["--quiet"]);
    rec
}

/// The value at `table.key` of a platform file.
fn value_at(file: &std::path::Path, path: &str) -> f64 {
    let text = std::fs::read_to_string(file).unwrap();
    let tree: toml::Value = toml::from_str(&text).unwrap();
    let (table, key) = path.split_once('.').unwrap();
    tree[table][key]
        .as_float()
        .unwrap_or_else(|| panic!("{}: no number at {path}", file.display()))
}

/// Set A (smooth, within the drives' torque and speed) on `config` with the payload, the
/// friction and the reflected inertia changed by +3 %, +6 % and −5 % (each more than the 2 %
/// asserted: the shipped values would fail), recorded for `seconds` ([`set_a_input`]), fitted from the shipped file: each of the three within 2 %, the
/// fitted file written. Returns the fit's stdout.
fn set_a_fits_within_2_pct(
    config: &str,
    input: &str,
    seconds: f64,
    real: [(&str, f64); 3],
) -> String {
    let name = config
        .trim_start_matches("config/")
        .trim_end_matches(".toml");
    let changes: Vec<(String, String)> = real
        .iter()
        .map(|(key, v)| {
            let old = std::fs::read_to_string(root().join(config))
                .unwrap()
                .lines()
                .find(|l| l.starts_with(&format!("{key} = ")))
                .unwrap_or_else(|| panic!("{config}: no `{key} = `"))
                .split('#')
                .next()
                .unwrap()
                .trim()
                .to_string();
            (old, format!("{key} = {v:?}"))
        })
        .collect();
    let changes: Vec<(&str, &str)> = changes
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let real_file = real_platform(config, &format!("fit_real_{name}_a.toml"), &changes, &[]);
    let rec = recording_of(&real_file, input, seconds, &format!("fit_{name}_a.csv"));
    let out = tmp(&format!("fit_{name}_a_fitted.toml"));
    let _ = std::fs::remove_file(&out);
    let (code, stdout, stderr) = vmp_fit_of(
        &root().join(config),
        &rec,
        THREE,
        &["--jobs", "2", "--output", out.to_str().unwrap()],
    );
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    let runs = stdout
        .lines()
        .find(|l| l.contains(" model runs (the delay"));
    eprintln!("{name} set A: {}", runs.unwrap_or("no count of model runs"));
    let paths = [
        "plate.mass",
        "actuators.viscous_friction",
        "actuators.reflected_inertia",
    ];
    for ((path, (_, want)), start) in paths
        .iter()
        .zip(real)
        .zip(paths.map(|p| value_at(&root().join(config), p)))
    {
        let got = value_at(&out, path);
        let err = (got - want).abs() / want;
        eprintln!(
            "{name} set A: {path} {start} → {got} (real {want}, {:+.3} %)",
            100.0 * (got - want) / want
        );
        assert!(
            err < 0.02,
            "{name}: {path} fitted {got}, real {want} ({:.2} % off)\n{stdout}",
            100.0 * err
        );
    }
    stdout
}

#[test]
fn set_a_on_a_t3r3_gives_back_its_payload_friction_and_inertia_within_2_pct() {
    set_a_fits_within_2_pct(
        "config/t3r3.toml",
        "tests/data/validation/t3r3_a.input.csv",
        3.5,
        [
            ("mass", 206.0),
            ("viscous_friction", 1.06),
            ("reflected_inertia", 0.2375),
        ],
    );
}

/// The T1R2's guide holds x, y and yaw at 0: by default they are not scored (what they show
/// is the solver's slop), and the fit is of the axes it moves.
#[test]
fn set_a_on_a_t1r2_gives_back_the_three_within_2_pct_its_guides_axes_not_scored() {
    let stdout = set_a_fits_within_2_pct(
        "config/t1r2.toml",
        "tests/data/validation/t1r2_a.input.csv",
        3.5,
        [
            ("mass", 154.5),
            ("viscous_friction", 1.06),
            ("reflected_inertia", 0.2375),
        ],
    );
    assert!(
        stdout.contains("note: not scored by default: x, y, yaw (this platform's heave-pitch-roll guide holds them"),
        "{stdout}"
    );
    let scored: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("| "))
        .filter_map(|l| l.split(" |").next())
        .filter(|c| ["x", "y", "yaw", "z", "roll", "pitch"].contains(c))
        .collect();
    assert_eq!(scored, ["z", "roll", "pitch"], "{stdout}");
}

/// A T3R3 with rods 5 % longer than the shipped file's (the rod length not freed) plays the
/// first 2.5 s of set A; the shipped file is fitted to it for the three with `extra`:
/// (exit code, stdout, stderr, whether a fitted file was written).
fn fit_with_the_wrong_rods(tag: &str, extra: &[&str]) -> (Option<i32>, String, String, bool) {
    let real = real_platform(
        "config/t3r3.toml",
        &format!("fit_real_t3r3_rods{tag}.toml"),
        &[("rod_length = 0.60", "rod_length = 0.63")],
        &["home_height"],
    );
    let rec = recording_of(
        &real,
        "tests/data/validation/t3r3_a.input.csv",
        2.5,
        &format!("fit_t3r3_rods{tag}.csv"),
    );
    let out = tmp(&format!("fit_t3r3_rods{tag}_fitted.toml"));
    let _ = std::fs::remove_file(&out);
    let mut args = extra.to_vec();
    args.extend(["--jobs", "2", "--output", out.to_str().unwrap()]);
    let (code, stdout, stderr) = vmp_fit_of(&root().join("config/t3r3.toml"), &rec, THREE, &args);
    (code, stdout, stderr, out.exists())
}

/// A model that cannot be the machine — its rods 5 % longer than the real ones, the rod length
/// not freed — is not fitted by moving the payload, the friction and the inertia: the fit says
/// it does not reproduce the recording, and what to try, and writes nothing.
#[test]
fn a_model_with_the_wrong_rod_length_does_not_reproduce_the_recording() {
    let (code, stdout, stderr, written) = fit_with_the_wrong_rods("", &[]);
    eprintln!("{stdout}");
    assert_eq!(code, Some(1), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("does not reproduce the recording"),
        "{stdout}"
    );
    assert!(stdout.contains("nothing written"), "{stdout}");
    assert!(
        stdout.contains("what to try:")
            && stdout.contains("free the parameters this machine differs in"),
        "{stdout}"
    );
    assert!(
        !written,
        "nothing written for a model that does not reproduce"
    );
}

/// The same wrong model fitted in windows (`--windows`): a window starts from the recorded
/// actuator positions and pose, which the model's longer rods cannot have at once. Regression:
/// the fit stopped with "the model does not run with the start values: the run stopped: the
/// start state is not one of this platform", exit 2, the cause cut off and no verdict.
#[test]
fn a_model_with_the_wrong_rod_length_does_not_reproduce_the_recording_in_windows_either() {
    let (code, stdout, stderr, written) = fit_with_the_wrong_rods("_w", &["--windows"]);
    assert_eq!(code, Some(1), "{stdout}\n{stderr}");
    let verdict = stdout
        .lines()
        .find(|l| l.starts_with("does not reproduce the recording: the window from t = "))
        .unwrap_or_else(|| panic!("no verdict\n{stdout}\n{stderr}"));
    // The cause is whole: which axis of the recorded pose, how far from the model's.
    assert!(
        verdict.contains("the recorded pose's `") && verdict.contains("nothing written"),
        "{verdict}"
    );
    assert!(
        stdout.contains("what to try: check that") && stdout.contains("its geometry"),
        "{stdout}"
    );
    assert!(
        !written,
        "nothing written for a model that is not the machine"
    );
}
