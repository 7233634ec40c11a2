//! Step benchmark: µs per controller tick (median, p99) and real-time factor of the full model
//! (rapier world + controller) of both reference platforms, on one core, over the validation
//! inputs. `cargo bench --bench step` prints the figures; the targets are T3R3 ≥ 60× and
//! T1R2 ≥ 80× real time.

use std::path::PathBuf;
use std::time::Instant;

use vmp::batch::run::read_commands;
use vmp::config;
use vmp::sim::Sim;

/// CPU time of this thread, s (excludes time the thread was preempted by other processes).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let quick = std::env::args().any(|a| a == "--quick");
    let repeats = if quick { 1 } else { 3 };
    println!(
        "{:<6} {:>10} {:>10} {:>10} {:>12} {:>14}",
        "", "median µs", "p99 µs", "max µs", "real time ×", "rod err mm"
    );
    for (name, target) in [("t1r2", 80.0), ("t3r3", 60.0)] {
        let p = match config::load(&root.join(format!("config/{name}.toml"))) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let cmds = match read_commands(
            &root.join(format!("tests/data/validation/{name}_a.input.csv")),
            &p,
        ) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let last = cmds.ticks.last().copied().unwrap_or(0);
        let mut samples = Vec::with_capacity((last as usize + 1) * repeats);
        let mut total_wall = 0.0;
        let mut total_cpu = 0.0;
        let mut total_sim = 0.0;
        let mut rod: f64 = 0.0;
        for _ in 0..repeats {
            let mut sim = Sim::new(&p);
            let mut next = 0;
            let start = Instant::now();
            let cpu0 = thread_cpu_s();
            for k in 0..=last {
                let t0 = Instant::now();
                while next < cmds.ticks.len() && cmds.ticks[next] <= k {
                    let _ = sim.set_targets(&cmds.targets[next]);
                    next += 1;
                }
                match sim.tick() {
                    Ok(s) => rod = rod.max(s.rod_error),
                    Err(e) => {
                        eprintln!("{e}");
                        std::process::exit(1);
                    }
                }
                samples.push(t0.elapsed().as_secs_f64() * 1e6);
            }
            total_wall += start.elapsed().as_secs_f64();
            total_cpu += thread_cpu_s() - cpu0;
            total_sim += last as f64 * p.dt();
        }
        samples.sort_by(f64::total_cmp);
        let q = |f: f64| samples[((samples.len() - 1) as f64 * f) as usize];
        let rtf = total_sim / total_wall;
        let rtf_cpu = total_sim / total_cpu;
        println!(
            "{:<6} {:>10.2} {:>10.2} {:>10.2} {:>12.1} {:>12.1} {:>11.4}   target ≥ {target}×: {}",
            name,
            q(0.5),
            q(0.99),
            q(1.0),
            rtf,
            rtf_cpu,
            rod * 1e3,
            if rtf >= target {
                "met"
            } else if rtf_cpu >= target {
                "met on CPU time (machine loaded)"
            } else {
                "NOT met"
            }
        );
    }
}
