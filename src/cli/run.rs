//! `vmp run`: a command file through the simulated platform, unpaced, every tick written.

use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use vmp::batch::fit::FitRecording;
use vmp::batch::run::{self, state, RunOptions};
use vmp::config;
use vmp::sim::State;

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
    /// Start from the state this recording shows at `--at` (a `vmp run` output, a `vmp serve
    /// --record` file, any recording `vmp fit` reads), not from home.
    #[arg(long, value_name = "REC.csv", requires = "at")]
    from_state: Option<PathBuf>,
    /// The time (s) of the `--from-state` row to start from (or the latest row before it).
    #[arg(long, value_name = "T", requires = "from_state")]
    at: Option<f64>,
}

/// The state `--from-state REC --at T` names, checked against the platform (with the file and
/// the line of its row when it is not one); what it was taken from on stderr.
fn start_state(args: &RunArgs, platform: &config::Platform) -> anyhow::Result<Option<State>> {
    let (Some(path), Some(at)) = (&args.from_state, args.at) else {
        return Ok(None);
    };
    let rec = FitRecording::read(path, platform.actuator_count())?;
    let row = state::row_at(&rec, at)?;
    let rate = platform.file.controller.rate_hz;
    let tick = run::tick_of(rec.t[row], rate);
    let (st, notes) = state::state_at(&rec, row, tick, platform)?;
    state::sim_at(&rec, row, platform, &st)?;
    eprintln!(
        "starting at t = {} s from {}:{} ({})",
        tick as f64 / rate,
        rec.origin,
        rec.lines.get(row).copied().unwrap_or(0),
        notes.join("; ")
    );
    Ok(Some(st))
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let platform = config::load(&args.config)?;
    let commands = run::read_commands(&args.input, &platform)?;
    let start = start_state(args, &platform)?;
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
    let summary = run::run_to_writer(
        &platform,
        &commands,
        (&opts, start.as_ref()),
        &mut out,
        |k| {
            if let Some(b) = &bar {
                b.set_position(k);
            }
        },
    )
    .with_context(|| format!("run of {} failed", args.input.display()))?;
    out.flush()
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    eprintln!("{summary}");
    Ok(ExitCode::SUCCESS)
}
