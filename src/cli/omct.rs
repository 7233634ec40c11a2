//! `vmp omct`: the Objective Motion Cueing Test of a platform file's washout on its simulated
//! machine (and on the ideal one): gain and phase per pair and frequency.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use vmp::config;
use vmp::cueing::omct;

#[derive(clap::Args)]
pub struct OmctArgs {
    /// Platform file (its `[cueing]` table).
    #[arg(long)]
    config: PathBuf,
    /// Write the table (one row per pair and frequency) as CSV here.
    #[arg(long)]
    output: Option<PathBuf>,
    /// Only the ideal machine (the washout's own response; no physics).
    #[arg(long)]
    ideal_only: bool,
}

pub fn run(args: &OmctArgs) -> anyhow::Result<ExitCode> {
    let platform = config::load(&args.config)?;
    let started = std::time::Instant::now();
    let points = omct::run(&platform, !args.ideal_only).context("the OMCT failed")?;
    let wall = started.elapsed().as_secs_f64();
    let mut table = String::from(omct::HEADER);
    table.push('\n');
    for p in &points {
        table.push_str(&omct::row(p));
        table.push('\n');
    }
    match &args.output {
        Some(path) => std::fs::write(path, &table)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => print!("{table}"),
    }
    for &pair in &omct::PAIRS {
        let of: Vec<&omct::Point> = points.iter().filter(|p| p.pair == pair).collect();
        let worst = |f: &dyn Fn(&omct::Point) -> Option<(f64, f64)>| {
            of.iter()
                .filter_map(|p| f(p))
                .fold((0.0f64, 0.0f64), |a, (g, ph)| {
                    (a.0.max(g.abs()), a.1.max(ph.abs()))
                })
        };
        let vs = |h: Option<nalgebra::Complex<f64>>, e: nalgebra::Complex<f64>| {
            h.map(|h| {
                let r = h / e;
                (100.0 * (r.norm() - 1.0), r.arg().to_degrees())
            })
        };
        let (mg, mp) = worst(&|p| vs(p.machine, p.ideal));
        let (ig, ip) = worst(&|p| vs(Some(p.ideal), p.expected));
        let limited: u64 = of
            .iter()
            .map(|p| p.washout_limited + p.unreachable + p.machine_limited)
            .sum();
        eprintln!(
            "{:<14} ({}) ideal vs the washout's transfer function: ≤ {ig:.2} % / {ip:.2}°; machine vs ideal: ≤ {mg:.1} % / {mp:.1}°; limited ticks {limited}",
            omct::pair_name(pair),
            omct::unit(pair)
        );
    }
    eprintln!(
        "{} tests in {wall:.1} s wall on {} threads",
        points.len(),
        rayon::current_num_threads()
    );
    Ok(ExitCode::SUCCESS)
}
