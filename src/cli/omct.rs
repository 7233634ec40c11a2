//! `vmp omct`: the Objective Motion Cueing Test of a platform file's washout on its simulated
//! machine (and on the ideal one): gain and phase per pair and frequency, optionally against
//! boundaries the user gives.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use vmp::config;
use vmp::cueing::{boundary, omct, plot};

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
    /// Draw the Bode plots (gain and phase per pair) as SVG.
    #[arg(long, value_name = "F.svg")]
    plot: Option<PathBuf>,
    /// Gain and phase bounds per pair (CSV: pair,omega_rad_s,gain_min,gain_max,phase_min_deg,
    /// phase_max_deg; docs/cueing.md); the tests outside them are listed and the exit status
    /// is 1.
    #[arg(long, value_name = "F.csv")]
    boundaries: Option<PathBuf>,
}

pub fn run(args: &OmctArgs) -> anyhow::Result<ExitCode> {
    let platform = config::load(&args.config)?;
    let bounds = match &args.boundaries {
        Some(path) => Some(boundary::read(path)?),
        None => None,
    };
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
        eprintln!("{}", pair_summary(pair, &of));
    }
    eprintln!(
        "{} tests in {wall:.1} s wall on {} threads",
        points.len(),
        rayon::current_num_threads()
    );
    let outside = bounds
        .as_ref()
        .map(|b| b.check(&points))
        .unwrap_or_default();
    if let Some(path) = &args.plot {
        let title = format!(
            "vmp omct {}{}",
            args.config.display(),
            match &args.boundaries {
                Some(b) => format!(" against {}: {} tests outside", b.display(), outside.len()),
                None => String::new(),
            }
        );
        plot::omct_svg(path, &title, &points, bounds.as_ref(), &outside)?;
    }
    let Some(b) = &args.boundaries else {
        return Ok(ExitCode::SUCCESS);
    };
    let which = if args.ideal_only {
        "ideal"
    } else {
        "simulated"
    };
    if outside.is_empty() {
        eprintln!(
            "every test is inside the boundaries of {} (the {which} machine)",
            b.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "{} tests outside the boundaries of {} (the {which} machine):",
        outside.len(),
        b.display()
    );
    for o in &outside {
        eprintln!("  {o}");
    }
    Ok(ExitCode::from(1))
}

/// One pair's line: the amplitudes used, how close the ideal machine is to the washout's
/// transfer function and the simulated one to the ideal, and the limited ticks.
fn pair_summary(pair: (usize, usize), of: &[&omct::Point]) -> String {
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
    let (ig, ip) = worst(&|p| vs(Some(p.ideal), p.expected));
    let machine = if of.iter().any(|p| p.machine.is_some()) {
        let (mg, mp) = worst(&|p| vs(p.machine, p.ideal));
        format!("machine vs ideal: ≤ {mg:.1} % / {mp:.1}°")
    } else {
        "machine not run".to_string()
    };
    let sum = |f: fn(&omct::Point) -> u64| of.iter().map(|p| f(p)).sum::<u64>();
    let (a_lo, a_hi) = of.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
        (lo.min(p.amplitude), hi.max(p.amplitude))
    });
    format!(
        "{:<14} ({}) amplitude {a_lo:.3}–{a_hi:.3}; ideal vs the washout's transfer function: ≤ {ig:.2} % / {ip:.2}°; {machine}; limited ticks: washout {}, out of reach {}, actuator {}",
        omct::pair_name(pair),
        omct::unit(pair),
        sum(|p| p.washout_limited),
        sum(|p| p.unreachable),
        sum(|p| p.machine_limited),
    )
}
