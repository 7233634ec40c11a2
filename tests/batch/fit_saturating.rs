//! `vmp fit --windows` on saturating recordings (issue 24 item 4): a T3R3 and a T1R2 on the
//! validation set C, a Moog 6-UPS base on its sines played three times as fast, each recorded
//! with `vmp run` of a platform file whose viscous friction, inertia and payload were changed
//! (+8 %, −6 %, +3 %), fitted from the shipped file. Each of the three comes back within 5 %,
//! and the report says how it fitted: how many windows, how long.
//!
//! The recordings are the part of each input that saturates, cut short to keep the tests'
//! time small; `whole_set_c_recordings_fit_in_windows` (ignored: minutes) fits the whole of
//! set C: `cargo test --test batch fit_saturating -- --ignored --nocapture`.

use crate::common::*;

/// A platform file and the three values changed in its "real machine".
struct Machine {
    config: &'static str,
    /// (the file's text, the changed text, the parameter's path, its real value).
    changes: [(&'static str, &'static str, &'static str, f64); 3],
}

/// A crank platform (T3R3, T1R2) with its friction +8 %, its reflected inertia −6 % and the
/// payload `mass` (the file's `from`, the real `to`).
const fn crank(config: &'static str, mass: (&'static str, &'static str, f64)) -> Machine {
    Machine {
        config,
        changes: [
            (
                "viscous_friction = 1.0 ",
                "viscous_friction = 1.08 ",
                "actuators.viscous_friction",
                1.08,
            ),
            (
                "reflected_inertia = 0.25 ",
                "reflected_inertia = 0.235 ",
                "actuators.reflected_inertia",
                0.235,
            ),
            (mass.0, mass.1, "plate.mass", mass.2),
        ],
    }
}

const T3R3: Machine = crank(
    "config/t3r3.toml",
    ("mass = 200.0\n", "mass = 206.0\n", 206.0),
);
const T1R2: Machine = crank(
    "config/t1r2.toml",
    ("mass = 150.0\n", "mass = 154.5\n", 154.5),
);

const MOOG: Machine = Machine {
    config: "config/moog-6dof2000e.toml",
    changes: [
        (
            "viscous_friction = 1.5e-3 ",
            "viscous_friction = 1.62e-3 ",
            "actuators.viscous_friction",
            1.62e-3,
        ),
        (
            "rotor_inertia = 1.1e-3 ",
            "rotor_inertia = 1.034e-3 ",
            "actuators.rotor_inertia",
            1.034e-3,
        ),
        ("mass = 600.0\n", "mass = 618.0\n", "plate.mass", 618.0),
    ],
};

impl Machine {
    /// The "real machine": the shipped file with the three values changed, nothing else.
    fn real(&self, name: &str) -> std::path::PathBuf {
        let text = std::fs::read_to_string(root().join(self.config)).unwrap();
        let mut changed = text.clone();
        for (from, to, _, _) in self.changes {
            assert_eq!(
                changed.matches(from).count(),
                1,
                "`{from}` in {}",
                self.config
            );
            changed = changed.replacen(from, to, 1);
        }
        let differ = changed.lines().zip(text.lines()).filter(|(a, b)| a != b);
        assert_eq!(differ.count(), 3, "three values changed");
        let path = tmp(&format!("fit_saturating_{name}.toml"));
        std::fs::write(&path, changed).unwrap();
        path
    }

    fn free(&self) -> String {
        let paths: Vec<&str> = self.changes.iter().map(|c| c.2).collect();
        paths.join(",")
    }
}

/// `input`'s rows up to `end` s, with their times divided by `faster`.
fn input_part(input: &str, end: f64, faster: f64, name: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join(input)).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for line in lines {
        let (t, rest) = line.split_once(',').unwrap();
        let t: f64 = t.parse::<f64>().unwrap() / faster;
        if t > end + 1e-9 {
            break;
        }
        out.push_str(&format!("{t:.4},{rest}\n"));
    }
    let path = tmp(&format!("fit_saturating_{name}.input.csv"));
    std::fs::write(&path, out).unwrap();
    path
}

/// The fitted value of each parameter in the report's table (`| path | start | fitted | …`).
fn fitted(stdout: &str, path: &str) -> f64 {
    stdout
        .lines()
        .find_map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells.len() > 3 && cells[1] == path).then(|| cells[3].parse().ok())?
        })
        .unwrap_or_else(|| panic!("no fitted `{path}` in\n{stdout}"))
}

/// Record `input` on `machine`'s real one, fit it from the shipped file with `--windows` and
/// `extra`; every parameter within 5 % of the real value. The report's stdout.
fn fits_within_5_pct(
    machine: &Machine,
    name: &str,
    input: &std::path::Path,
    extra: &[&str],
) -> String {
    let rec = tmp(&format!("fit_saturating_{name}.rec.csv"));
    vmp_run(&machine.real(name), input, &rec, &["--quiet"]);
    let mut args = vec!["--windows", "--jobs", "2"];
    args.extend_from_slice(extra);
    let (code, stdout, stderr) =
        vmp_fit_of(&root().join(machine.config), &rec, &machine.free(), &args);
    for (_, _, path, real) in machine.changes {
        let got = fitted(&stdout, path);
        let err = (got - real).abs() / real;
        assert!(
            err < 0.05,
            "{name}: `{path}` fitted {got}, real {real} ({:.2} % off)\n{stdout}\n{stderr}",
            100.0 * err
        );
    }
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("\nconverged: "), "{stdout}");
    // The 1-σ says what it leaves out.
    assert!(
        stdout.contains("warning: in windows the 1-σ is the residuals' spread only"),
        "{stdout}"
    );
    stdout
}

/// The report's windows: how many, and their length in s.
fn windows(stdout: &str) -> (usize, f64) {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("note: multiple shooting: "))
        .unwrap_or_else(|| panic!("the report does not say how it cut the recording\n{stdout}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(
        (words[4], words[5], words[7]),
        ("windows", "of", "s,"),
        "{line}"
    );
    (words[3].parse().unwrap(), words[6].parse().unwrap())
}

#[test]
fn a_saturating_t3r3_fits_in_windows() {
    // Set C's first 6 s: 8.6 % of ticks torque-saturated, from 2 s on.
    let input = input_part("tests/data/validation/t3r3_c.input.csv", 6.0, 1.0, "t3r3_c");
    let stdout = fits_within_5_pct(&T3R3, "t3r3", &input, &[]);
    // Nearby models part within 3 s: windows of the longest length, 0.5 s, over 6 s.
    assert_eq!(windows(&stdout), (12, 0.5), "{stdout}");
    assert!(
        stdout.contains("parts from the start's by 0.5 % of"),
        "{stdout}"
    );
    // A per-tick file: its commands took effect at their own ticks.
    assert!(
        stdout.contains("commands take effect 0.0000 ms (0.000 ticks) after their rows"),
        "{stdout}"
    );
}

#[test]
fn a_saturating_t1r2_fits_in_windows() {
    // Set C's first 7 s, scored from 2 s on, where it saturates (4.6 % of ticks); the pose
    // axes the guide holds (x, y, yaw) are not scored by default.
    let input = input_part("tests/data/validation/t1r2_c.input.csv", 7.0, 1.0, "t1r2_c");
    let stdout = fits_within_5_pct(&T1R2, "t1r2", &input, &["--from", "2"]);
    // The two nearby models never part by 0.5 %: the longest windows, over 2 … 7 s.
    assert_eq!(windows(&stdout), (10, 0.5), "{stdout}");
    assert!(stdout.contains("the model stays within 0.5 %"), "{stdout}");
}

#[test]
fn a_saturating_6ups_fits_in_windows() {
    // The Moog base's validation sines three times as fast: 47 % of ticks torque-saturated.
    let input = input_part(
        "tests/data/validation/moog_sines.input.csv",
        8.0,
        3.0,
        "moog",
    );
    let stdout = fits_within_5_pct(&MOOG, "moog", &input, &[]);
    assert_eq!(windows(&stdout), (5, 0.5), "{stdout}");
}

/// The whole of set C on both reference platforms (minutes; its figures are in docs/fit.md).
#[test]
#[ignore = "minutes: cargo test --test batch fit_saturating -- --ignored --nocapture"]
fn whole_set_c_recordings_fit_in_windows() {
    for (machine, name, input, extra) in [
        (
            &T3R3,
            "t3r3_whole",
            "tests/data/validation/t3r3_c.input.csv",
            vec![],
        ),
        (
            &T1R2,
            "t1r2_whole",
            "tests/data/validation/t1r2_c.input.csv",
            vec![],
        ),
    ] {
        let input = input_part(input, 1e9, 1.0, name);
        let started = std::time::Instant::now();
        let stdout = fits_within_5_pct(machine, name, &input, &extra);
        println!(
            "{name}: {:.1} s wall\n{stdout}",
            started.elapsed().as_secs_f64()
        );
    }
}
