//! `vmp cue`: a vehicle log through the washout and the simulated machine; every tick written,
//! the scores printed.

use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use vmp::config;
use vmp::cueing::{cue, plot, vehicle};

#[derive(clap::Args)]
pub struct CueArgs {
    /// Platform file (its `[cueing]` table: the washout and the perception models).
    #[arg(long)]
    config: PathBuf,
    /// Vehicle log: `t,fx,fy,fz,p,q,r` (specific force m/s², angular velocity rad/s, at the
    /// head, vehicle axes x forward, y left, z up).
    #[arg(long)]
    vehicle: PathBuf,
    /// Output CSV, one row per controller tick.
    #[arg(long)]
    output: PathBuf,
    /// Write every K-th tick only.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// Also draw the perceived motion per axis (vehicle, simulated machine, ideal machine)
    /// with each axis's scores, as SVG.
    #[arg(long, value_name = "F.svg")]
    plot: Option<PathBuf>,
}

pub fn run(args: &CueArgs) -> anyhow::Result<ExitCode> {
    let platform = config::load(&args.config)?;
    let log = vehicle::read(
        &args.vehicle,
        platform.file.cueing.min_vehicle_rate_hz,
        platform.file.controller.rate_hz,
    )?;
    let file = std::fs::File::create(&args.output)
        .with_context(|| format!("cannot create {}", args.output.display()))?;
    let mut out = BufWriter::new(file);
    let started = std::time::Instant::now();
    let mut trace = plot::CueTrace::new(platform.file.controller.rate_hz, 100.0);
    let report = cue::cue_to_writer_and(&platform, &log, (args.every, &mut out), |t| {
        if args.plot.is_some() {
            trace.add(t)
        }
    })
    .with_context(|| format!("cue run of {} failed", args.vehicle.display()))?;
    out.flush()
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    let wall = started.elapsed().as_secs_f64();
    print!("{report}");
    if let Some(path) = &args.plot {
        let title = format!(
            "vmp cue {} on {}: false cues {:.2} % of ticks, missing {:.2} %, workspace {:.1} %",
            args.vehicle.display(),
            args.config.display(),
            report.machine.false_pct,
            report.machine.missing_pct,
            report.machine.workspace_pct
        );
        trace.write_svg(path, &title, &report)?;
    }
    eprintln!(
        "simulated {:.3} s in {:.3} s wall ({:.1}× real time)",
        report.simulated_s,
        wall,
        report.simulated_s / wall.max(1e-9)
    );
    Ok(ExitCode::SUCCESS)
}
