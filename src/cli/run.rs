//! `vmp run`: a command file through the simulated platform, unpaced, every tick written.

use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use vmp::batch::run::{self, RunOptions};
use vmp::config;

#[derive(clap::Args)]
pub struct RunArgs {
    /// Platform file.
    #[arg(long)]
    config: PathBuf,
    /// Command CSV: `t,m1..mN` (targets, rad) or `t,x,y,z,roll,pitch,yaw` (pose from home).
    #[arg(long)]
    input: PathBuf,
    /// Output CSV, one row per controller tick.
    #[arg(long)]
    output: PathBuf,
    /// Simulated duration in s (default: the last input row's time).
    #[arg(long)]
    duration: Option<f64>,
    /// Write every K-th tick only.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let platform = config::load(&args.config)?;
    let commands = run::read_commands(&args.input, &platform)?;
    let file = std::fs::File::create(&args.output)
        .with_context(|| format!("cannot create {}", args.output.display()))?;
    let mut out = BufWriter::new(file);
    let opts = RunOptions {
        duration: args.duration,
        every: args.every,
    };
    let rate = platform.file.controller.rate_hz;
    let total_ticks = run::tick_of(opts.duration.unwrap_or_else(|| commands.last_time()), rate);
    let bar = (!args.quiet && std::io::stderr().is_terminal() && total_ticks > 5000).then(|| {
        let b = indicatif::ProgressBar::new(total_ticks);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} ticks ({eta} left)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let summary = run::run_to_writer(&platform, &commands, &opts, &mut out, |k| {
        if let Some(b) = &bar {
            b.set_position(k);
        }
    })
    .with_context(|| format!("run of {} failed", args.input.display()))?;
    out.flush()
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    eprintln!("{summary}");
    Ok(ExitCode::SUCCESS)
}
