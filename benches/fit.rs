//! `vmp fit`'s speed and its uncertainties' coverage (issue 24, docs/fit.md "Speed" and
//! "Uncertainties that mean what they say"). `cargo bench --bench fit` runs both;
//! `-- --speed` or `-- --coverage` one of them, `-- --cases N` sets the coverage's cases (20),
//! `-- --case K` fits only case K of them (its iterations printed as the search goes).
//!
//! - **Speed**: a T3R3 with its viscous friction +8 %, reflected inertia −6 % and payload +3 %
//!   plays set A (tests/data/validation/t3r3_a.input.csv, 22 s smooth) as `vmp run` does; the
//!   recording is fitted from config/t3r3.toml for the three, on a pool of 1 and of 2 threads:
//!   wall time, model runs, iterations, each parameter's error and the 1 → 2 speed-up.
//! - **Coverage**: N T3R3s, each with its payload, friction and inertia changed by a seeded
//!   random −5 … +5 %, play the first 8 s of set A; each recording is fitted from the shipped
//!   file. The truth should lie within 2σ of the fit in at least 90 % of the 3N
//!   parameter-cases; printed with the mean |error|/σ per parameter.
//!
//! The 1-minute load average is printed with the figures: on a shared machine it, not the
//! code, explains a slow run.

use std::path::Path;
use std::time::Instant;

use vmp::batch::fit::{self, Delay, FitRecording, Problem};
use vmp::batch::run::{read_commands, run_to_writer, RunOptions};
use vmp::config::{self, Platform};

mod common;
use common::{cpu_seconds, loadavg};

const FREE: [&str; 3] = [
    "actuators.viscous_friction",
    "actuators.reflected_inertia",
    "plate.mass",
];

fn fail(e: impl std::fmt::Display) -> ! {
    eprintln!("{e}");
    std::process::exit(1)
}

/// The platform's value at `path` (`table.key`) in its tree.
fn at<'a>(tree: &'a mut toml::Value, path: &str) -> &'a mut toml::Value {
    let (table, key) = path.split_once('.').unwrap_or_else(|| fail(path));
    tree.get_mut(table)
        .and_then(|t| t.get_mut(key))
        .unwrap_or_else(|| fail(path))
}

/// The values of [`FREE`] in `platform`.
fn values_of(platform: &Platform) -> [f64; 3] {
    let mut tree = platform.file.to_value().unwrap_or_else(|e| fail(e));
    FREE.map(|path| at(&mut tree, path).as_float().unwrap_or_else(|| fail(path)))
}

/// The platform with each of [`FREE`] scaled by `1 + change`.
fn changed(base: &Platform, change: [f64; 3]) -> Platform {
    let mut tree = base.file.to_value().unwrap_or_else(|e| fail(e));
    for (path, c) in FREE.iter().zip(change) {
        let v = at(&mut tree, path);
        let x = v.as_float().unwrap_or_else(|| fail(path));
        *v = toml::Value::Float(x * (1.0 + c));
    }
    config::from_value(tree, "changed t3r3").unwrap_or_else(|e| fail(e))
}

/// What `vmp run` writes for `platform` on `input`, its first `seconds`.
fn record(platform: &Platform, input: &Path, seconds: Option<f64>) -> String {
    let commands = read_commands(input, platform).unwrap_or_else(|e| fail(e));
    let opts = RunOptions {
        duration: seconds,
        every: 1,
    };
    let mut out = Vec::new();
    run_to_writer(platform, &commands, (&opts, None), &mut out, |_| {}).unwrap_or_else(|e| fail(e));
    String::from_utf8(out).unwrap_or_else(|e| fail(e))
}

/// One fit's figures.
struct Fitted {
    wall_s: f64,
    /// CPU seconds, every thread.
    cpu_s: f64,
    runs: usize,
    iterations: usize,
    converged: bool,
    /// Per parameter: (fitted, 1-σ).
    values: Vec<(f64, f64)>,
}

/// `vmp fit --free FREE --delay auto` of `text` from `base`, on `jobs` threads.
fn fit_once(base: &Platform, text: &str, jobs: Option<usize>) -> Fitted {
    let rec =
        FitRecording::parse(text, "recording", base.actuator_count()).unwrap_or_else(|e| fail(e));
    // A `vmp run` recording has no `state` column: every row is scored, as `vmp fit` does.
    let rows: Vec<usize> = (0..rec.t.len()).collect();
    let free: Vec<String> = FREE.iter().map(|s| s.to_string()).collect();
    let (mut problem, _) = Problem::new(base, &free, &rec, None, rows).unwrap_or_else(|e| fail(e));
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = jobs {
        b = b.num_threads(j);
    }
    let pool = b.build().unwrap_or_else(|e| fail(e));
    let (started, cpu) = (Instant::now(), cpu_seconds());
    let report = pool
        .install(|| fit::fit(&mut problem, 30, Delay::Auto))
        .unwrap_or_else(|e| fail(e));
    Fitted {
        wall_s: started.elapsed().as_secs_f64(),
        cpu_s: cpu_seconds() - cpu,
        runs: problem.runs(),
        iterations: report.iterations,
        converged: report.status.converged() && report.assessment.failing().is_empty(),
        values: report
            .estimates
            .iter()
            .map(|e| (e.fitted, e.sigma.unwrap_or(0.0)))
            .collect(),
    }
}

fn truth_of(base: &Platform, change: [f64; 3]) -> [f64; 3] {
    let start = values_of(base);
    std::array::from_fn(|k| start[k] * (1.0 + change[k]))
}

fn speed(base: &Platform, root: &Path) {
    let change = [0.08, -0.06, 0.03];
    let truth = truth_of(base, change);
    let input = root.join("tests/data/validation/t3r3_a.input.csv");
    let text = record(&changed(base, change), &input, None);
    println!("\n## Speed: set A (22 s), friction +8 %, inertia −6 %, payload +3 %\n");
    println!("| jobs | wall s | CPU s | model runs | iterations | converged | friction error | inertia error | payload error | load |");
    println!("| ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: |");
    let mut walls = Vec::new();
    for jobs in [1, 2] {
        let f = fit_once(base, &text, Some(jobs));
        let errors: Vec<String> = f
            .values
            .iter()
            .zip(truth)
            .map(|((v, s), t)| format!("{:+.3} % (σ {:.3} %)", 100.0 * (v - t) / t, 100.0 * s / t))
            .collect();
        println!(
            "| {jobs} | {:.1} | {:.1} | {} | {} | {} | {} | {} |",
            f.wall_s,
            f.cpu_s,
            f.runs,
            f.iterations,
            f.converged,
            errors.join(" | "),
            loadavg()
        );
        walls.push(f.wall_s);
    }
    println!("\nspeed-up 1 → 2 threads: {:.2}×", walls[0] / walls[1]);
}

/// A seeded generator (SplitMix64): the same cases on every machine.
struct Seeded(u64);

impl Seeded {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn coverage(base: &Platform, root: &Path, cases: usize, only: Option<usize>) {
    let input = root.join("tests/data/validation/t3r3_a.input.csv");
    let mut rng = Seeded(24);
    println!(
        "\n## Coverage: {cases} seeded T3R3s (each of the three −5 … +5 %), set A's first 8 s\n"
    );
    println!("| case | friction | inertia | payload | error/σ friction | inertia | payload | wall s | runs | iterations | converged |");
    println!("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |");
    let (mut inside, mut total) = (0usize, 0usize);
    let mut ratio_sum = [0.0; 3];
    let started = Instant::now();
    for case in 0..cases {
        let change: [f64; 3] = std::array::from_fn(|_| 0.1 * rng.next() - 0.05);
        if only.is_some_and(|k| k != case) {
            continue;
        }
        let truth = truth_of(base, change);
        let text = record(&changed(base, change), &input, Some(8.0));
        let f = fit_once(base, &text, None);
        let ratios: Vec<f64> = f
            .values
            .iter()
            .zip(truth)
            .map(|((v, s), t)| (v - t).abs() / s.max(f64::MIN_POSITIVE))
            .collect();
        for (k, r) in ratios.iter().enumerate() {
            ratio_sum[k] += r;
            total += 1;
            if *r <= 2.0 {
                inside += 1;
            }
        }
        println!(
            "| {case} | {:+.2} % | {:+.2} % | {:+.2} % | {:.2} | {:.2} | {:.2} | {:.1} | {} | {} | {} |",
            100.0 * change[0],
            100.0 * change[1],
            100.0 * change[2],
            ratios[0],
            ratios[1],
            ratios[2],
            f.wall_s,
            f.runs,
            f.iterations,
            f.converged
        );
    }
    let n = (total / 3).max(1) as f64;
    println!(
        "\ntruth within 2σ: {inside} of {total} ({:.0} %); mean |error|/σ: friction {:.2}, inertia {:.2}, payload {:.2}; {:.0} s, load {}",
        100.0 * inside as f64 / total.max(1) as f64,
        ratio_sum[0] / n,
        ratio_sum[1] / n,
        ratio_sum[2] / n,
        started.elapsed().as_secs_f64(),
        loadavg()
    );
}

/// The number after the flag `name` in `args`, if it is there.
fn number_after(args: &[String], name: &str) -> Option<usize> {
    let k = args.iter().position(|a| a == name)?;
    let n = args
        .get(k + 1)
        .unwrap_or_else(|| fail(format!("{name}: a number")));
    Some(
        n.parse()
            .unwrap_or_else(|_| fail(format!("{name} {n}: a number"))),
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let only_speed = args.iter().any(|a| a == "--speed");
    let only_coverage = args.iter().any(|a| a == "--coverage");
    let cases = number_after(&args, "--cases").unwrap_or(20);
    let only = number_after(&args, "--case");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let base = config::load(&root.join("config/t3r3.toml")).unwrap_or_else(|e| fail(e));
    println!("load average before: {}", loadavg());
    if !only_coverage {
        speed(&base, root);
    }
    if !only_speed {
        coverage(&base, root, cases, only);
    }
    println!("\nload average after: {}", loadavg());
}
