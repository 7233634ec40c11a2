//! Sweep throughput: variants per second on 1 thread and on every core, and the scaling.
//! `cargo bench --bench sweep` (`-- --quick` for a shorter run).
//!
//! The sweep: the T1R2 over 5 s of `examples/t1r2_harsh.csv` (2 s at home, then the motion),
//! 8 torque variants (150…325 N·m). Each configuration is run twice and the faster run kept.
//! The machine's load is reported with the figures: the 1-minute load average before and
//! after, and the share of the wall time × threads the process actually got on a CPU
//! (getrusage), since on a shared machine a low share, not the code, explains poor scaling;
//! variants per CPU-second show the work per variant independently of the load.

use std::path::Path;
use std::time::Instant;

mod common;
use common::{cpu_seconds, loadavg};
use vmp::batch::sweep::{run_sweep, Sweep, SweepOptions};

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let count = if quick { 4 } else { 8 };
    let text = format!(
        "base = \"../config/t1r2.toml\"\ninputs = [\"t1r2_harsh.csv\"]\nduration = 5.0\n\
         [[vary]]\npath = \"actuators.torque_peak\"\nfrom = 150\nto = {}\nstep = 25\n",
        150 + 25 * (count - 1)
    );
    let sweep = match Sweep::parse(&text, "bench.sweep.toml", &root.join("examples")) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let variants = sweep.count();
    let simulated = variants as f64 * 5.0;
    println!(
        "sweep bench: T1R2, {variants} variants × 5 s simulated, {cores} cores; load average before {}",
        loadavg()
    );
    println!(
        "{:>8} {:>10} {:>12} {:>14} {:>10} {:>12} {:>16}",
        "threads",
        "wall s",
        "variants/s",
        "real time ×",
        "speed-up",
        "CPU share %",
        "variants/CPU-s"
    );
    let mut one = None;
    let mut reference = None;
    for jobs in [1, cores] {
        let mut best: Option<(f64, f64, f64)> = None;
        for _ in 0..2 {
            let opts = SweepOptions {
                jobs: Some(jobs),
                timing: false,
                ..Default::default()
            };
            let c0 = cpu_seconds();
            let t0 = Instant::now();
            let table = match run_sweep(&sweep, &opts) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(1);
                }
            };
            let wall = t0.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - c0;
            let share = 100.0 * cpu / (wall * jobs as f64);
            // Same summary whatever the thread count.
            match &reference {
                None => reference = Some(table),
                Some(r) if *r != table => {
                    eprintln!("the summary with {jobs} threads differs from the first run");
                    std::process::exit(1);
                }
                Some(_) => {}
            }
            if best.is_none_or(|(w, _, _)| wall < w) {
                best = Some((wall, share, cpu));
            }
        }
        let Some((wall, share, cpu)) = best else {
            continue;
        };
        let base = *one.get_or_insert(wall);
        println!(
            "{:>8} {:>10.3} {:>12.2} {:>14.1} {:>10.2} {:>12.0} {:>16.2}",
            jobs,
            wall,
            variants as f64 / wall,
            simulated / wall,
            base / wall,
            share,
            variants as f64 / cpu
        );
    }
    println!("load average after {}", loadavg());
}
