//! Motion cueing speed: `vmp cue` on one core (real-time factor per shipped config and
//! vehicle log, the output written to memory) and the whole OMCT on every core.
//! `cargo bench --bench cue` (`-- --quick`: the cue runs only).
//!
//! Each cue run is made twice (into one buffer) and the faster kept; the 1-minute load average is printed with
//! the figures, since on a shared machine the load, not the code, explains a slow run, and so
//! is the CPU time (what the run costs whatever the load: the real-time factor per CPU second).

use std::path::Path;
use std::time::Instant;

mod common;
use common::{cpu_seconds, loadavg};
use vmp::config;
use vmp::cueing::{cue, omct, vehicle};

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    println!("load average before: {}", loadavg());
    for cfg in ["t3r3", "t1r2", "moog-6dof2000e", "smc3-2dof"] {
        let platform = match config::load(&root.join(format!("config/{cfg}.toml"))) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{cfg}: {e}");
                std::process::exit(1);
            }
        };
        for log in ["car", "aircraft"] {
            let path = root.join(format!("examples/{log}.vehicle.csv"));
            let v = match vehicle::read(
                &path,
                platform.file.cueing.min_vehicle_rate_hz,
                platform.file.controller.rate_hz,
            ) {
                Ok(v) => v,
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(1);
                }
            };
            let (mut best, mut best_cpu) = (f64::INFINITY, f64::INFINITY);
            let mut simulated = 0.0;
            // One buffer for both runs: the second writes into memory already mapped, as
            // `vmp cue` writing to a file does (a fresh 64 MB each run was page faults).
            let mut out = Vec::with_capacity(64 << 20);
            for _ in 0..2 {
                out.clear();
                let started = Instant::now();
                let cpu0 = cpu_seconds();
                match cue::cue_to_writer(&platform, &v, 1, &mut out) {
                    Ok(r) => simulated = r.simulated_s,
                    Err(e) => {
                        eprintln!("{cfg} {log}: {e}");
                        std::process::exit(1);
                    }
                }
                best = best.min(started.elapsed().as_secs_f64());
                best_cpu = best_cpu.min(cpu_seconds() - cpu0);
            }
            println!(
                "vmp cue {cfg:<15} {log:<9} {simulated:5.1} s simulated in {best:6.3} s wall, {best_cpu:6.3} s CPU: {:6.1}× real time (one core), {:6.1}× per CPU second",
                simulated / best,
                simulated / best_cpu
            );
        }
    }
    if !quick {
        let platform = match config::load(&root.join("config/t3r3.toml")) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let started = Instant::now();
        let cpu0 = cpu_seconds();
        match omct::run(&platform, true) {
            Ok(points) => println!(
                "vmp omct t3r3: {} tests in {:.1} s wall, {:.1} s CPU, on {} threads",
                points.len(),
                started.elapsed().as_secs_f64(),
                cpu_seconds() - cpu0,
                rayon::current_num_threads()
            ),
            Err(e) => {
                eprintln!("omct: {e}");
                std::process::exit(1);
            }
        }
    }
    println!("load average after: {}", loadavg());
}
