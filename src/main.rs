//! The `vmp` command line.

use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

use vmp::batch::run::{self, RunOptions};
use vmp::config;
use vmp::server::log::{self, LogFormat};

#[derive(Parser)]
#[command(name = "vmp", version, about = "A virtual motion platform")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a command file through the simulated platform, unpaced, and write every tick.
    Run(RunArgs),
    /// Validate a platform file (its `[server]` table too, as `vmp run` and `vmp serve` do) and
    /// print a summary.
    Check {
        /// The platform file(s).
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Compare two recordings channel by channel (NRMSE, max difference, delay).
    Compare(vmp::batch::compare::CompareArgs),
    /// Fit named platform parameters to a recording (commands replayed through the model,
    /// the NRMSE of the measured channels minimised); write the fitted platform file.
    Fit(vmp::batch::fit::FitArgs),
    /// Run many variants of a platform over the same inputs, in parallel; one summary row per
    /// variant × input (`vmp sweep merge` joins shard summaries).
    Sweep(vmp::batch::sweep::SweepArgs),
    /// Serve the simulated platform in real time on the network (a drop-in controller).
    Serve(ServeArgs),
    /// Relay a host to a real controller, unchanged, and compare the model with the real
    /// feedback channel by channel (a line a second, a final report, `--record` both sides).
    Shadow(vmp::shadow::ShadowArgs),
    /// Measure the daemon's round trip, tick lateness and memory on this machine.
    BenchServe(vmp::bench::BenchArgs),
    /// Replay a `vmp run` output or a `vmp serve`/`vmp shadow` `--record` file in the browser.
    View(ViewArgs),
    /// Ask a running daemon whether it is healthy (`GET /health`): exit 0 if so, 1 if not.
    Health {
        /// The daemon's `[server] http` address.
        #[arg(default_value = vmp::web::probe::DEFAULT_HEALTH_ADDR)]
        addr: std::net::SocketAddr,
    },
}

#[derive(clap::Args)]
struct ViewArgs {
    /// The CSV to replay.
    file: PathBuf,
    /// The platform it was made with (default: the embedded config/server-default.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where the page is served.
    #[arg(long, default_value = vmp::web::view::DEFAULT_VIEW_ADDR)]
    http: std::net::SocketAddr,
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Platform file with an optional [server] table (default: the embedded
    /// config/server-default.toml, the T3R3 with the default [server] table).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Record every tick (columns of `vmp run`, plus what the host sent) to this CSV.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write the host conformance report (JSON) here on exit.
    #[arg(long)]
    conformance_report: Option<PathBuf>,
    /// Exit with status 1 if the host broke any rule.
    #[arg(long)]
    strict: bool,
    /// The log's format on stderr (default: `[server] log_format`, else human): `json` writes
    /// one JSON object per line, for containers and log collectors.
    #[arg(long, value_enum)]
    log_format: Option<LogFormat>,
}

#[derive(clap::Args)]
struct RunArgs {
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

/// Exit status of every command: 0 done; 1 a verdict that failed (`vmp serve --strict`: the
/// host broke a rule; `vmp compare --max-pct`; `vmp sweep` finding no variant that qualifies); 2 an error (a file that
/// cannot be read or is not valid, a port that cannot be bound, …), printed as `error: …`.
const EXIT_ERROR: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A format asked for on the command line holds from the start (load errors included).
    if let Command::Serve(ServeArgs {
        log_format: Some(f),
        ..
    }) = &cli.command
    {
        log::init(*f);
    }
    let result = match cli.command {
        Command::Run(args) => cmd_run(&args),
        Command::Check { files } => cmd_check(&files),
        Command::Compare(args) => vmp::batch::compare::run(&args),
        Command::Sweep(args) => vmp::batch::sweep::run(&args),
        Command::Fit(args) => vmp::batch::fit::run(&args),
        Command::Serve(args) => cmd_serve(&args),
        Command::Shadow(args) => {
            log::init(LogFormat::Human);
            vmp::shadow::run(&args)
        }
        Command::BenchServe(args) => {
            log::init(LogFormat::Human);
            vmp::bench::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Command::View(args) => {
            log::init(LogFormat::Human);
            cmd_view(&args)
        }
        Command::Health { addr } => Ok(cmd_health(addr)),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            report_error(&e);
            ExitCode::from(EXIT_ERROR)
        }
    }
}

/// `error: …` on stderr, or an error event where the log is JSON.
fn report_error(e: &anyhow::Error) {
    if log::is_json() {
        tracing::error!("{e:#}");
    } else {
        eprintln!("error: {e:#}");
    }
}

fn cmd_check(files: &[PathBuf]) -> anyhow::Result<ExitCode> {
    let mut failed = false;
    for f in files {
        match config::load(f) {
            Ok(p) => {
                print!("{}", vmp::batch::check::summary(&p));
                println!(
                    "  server: the {} dialect, {} pacing",
                    p.server.dialect.name(),
                    p.server.pacing.name()
                );
            }
            Err(e) => {
                report_error(&e.into());
                failed = true;
            }
        }
    }
    Ok(if failed {
        ExitCode::from(EXIT_ERROR)
    } else {
        ExitCode::SUCCESS
    })
}

fn cmd_run(args: &RunArgs) -> anyhow::Result<ExitCode> {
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

fn cmd_health(addr: std::net::SocketAddr) -> ExitCode {
    match vmp::web::probe::health(addr, std::time::Duration::from_secs(5)) {
        Ok(body) => {
            println!("{body}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("unhealthy: {e}");
            ExitCode::from(1)
        }
    }
}

fn cmd_view(args: &ViewArgs) -> anyhow::Result<ExitCode> {
    let platform = match &args.config {
        Some(path) => config::load(path)?,
        None => config::parse(
            vmp::server::settings::DEFAULT_SERVER_TOML,
            vmp::server::settings::DEFAULT_ORIGIN,
        )?,
    };
    vmp::web::view::run(&args.file, &platform, args.http)?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_serve(args: &ServeArgs) -> anyhow::Result<ExitCode> {
    use vmp::server::{self, ServeOptions, StopHandle};
    let platform = match &args.config {
        Some(path) => config::load(path)?,
        None => config::parse(
            server::settings::DEFAULT_SERVER_TOML,
            server::settings::DEFAULT_ORIGIN,
        )?,
    };
    let settings = platform.server.clone();
    // Without --log-format the file's choice (a no-op when the flag installed one).
    log::init(settings.log_format);
    let opts = ServeOptions {
        record: args.record.clone(),
        conformance_report: args.conformance_report.clone(),
        strict: args.strict,
        signals: true,
        announce: true,
    };
    let report = server::serve(&platform, &settings, &opts, StopHandle::new(), None)?;
    Ok(ExitCode::from(report.exit_code(args.strict)))
}
