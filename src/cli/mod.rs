//! The `vmp` command line, one file per subcommand (as mini-redis's `cmd/`): each holds its
//! clap arguments and turns them into the plain settings the library takes. `anyhow` lives
//! here only; the library's errors are `thiserror` enums, printed here with their whole chain.
//! Nothing in the library uses this module.
//!
//! Adding a subcommand: a file here with its `Args` and a `run`, a variant of [`Command`] and
//! its arm in [`dispatch`].

mod bench_serve;
mod check;
mod compare;
mod cue;
mod fit;
mod health;
mod omct;
mod run;
mod serve;
mod shadow;
mod sweep;
mod view;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use vmp::config::LogFormat;
use vmp::server::log;

#[derive(Parser)]
#[command(name = "vmp", version, about = "A virtual motion platform")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a command file through the simulated platform, unpaced, and write every tick.
    Run(run::RunArgs),
    /// Validate a platform file (its `[server]` table too, as `vmp run` and `vmp serve` do) and
    /// print a summary.
    Check(check::CheckArgs),
    /// Compare two recordings channel by channel (NRMSE, max difference, delay).
    Compare(compare::CompareArgs),
    /// Motion cueing: a vehicle log (specific force, angular velocity) through the washout and
    /// the simulated machine; what the rider's head gets and perceives, and the scores.
    Cue(cue::CueArgs),
    /// The Objective Motion Cueing Test: the frequency response of washout and machine at the
    /// head, ten input → output pairs at twelve frequencies.
    Omct(omct::OmctArgs),
    /// Fit named platform parameters to a recording (commands replayed through the model,
    /// the NRMSE of the measured channels minimised); write the fitted platform file.
    Fit(fit::FitArgs),
    /// Run many variants of a platform over the same inputs, in parallel; one summary row per
    /// variant × input (`vmp sweep merge` joins shard summaries).
    Sweep(sweep::SweepArgs),
    /// Serve the simulated platform in real time on the network (a drop-in controller).
    Serve(serve::ServeArgs),
    /// Relay a host to a real controller, unchanged, and compare the model with the real
    /// feedback channel by channel (a line a second, a final report, `--record` both sides).
    Shadow(shadow::ShadowArgs),
    /// Measure the daemon's round trip, tick lateness and memory on this machine.
    BenchServe(bench_serve::BenchArgs),
    /// Replay a `vmp run` output or a `vmp serve`/`vmp shadow` `--record` file in the browser.
    View(view::ViewArgs),
    /// Ask a running daemon whether it is healthy (`GET /health`): exit 0 if so, 1 if not.
    Health(health::HealthArgs),
}

/// Exit status of every command: 0 done; 1 a verdict that failed (`vmp serve --strict`: the
/// host broke a rule; `vmp compare --max-pct`; `vmp sweep` finding no variant that qualifies); 2 an error (a file that
/// cannot be read or is not valid, a port that cannot be bound, …), printed as `error: …`.
pub const EXIT_ERROR: u8 = 2;

/// Run the command `cli` names.
pub fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Run(args) => run::run(&args),
        Command::Check(args) => Ok(check::run(&args)),
        Command::Compare(args) => compare::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Fit(args) => fit::run(&args),
        Command::Cue(args) => cue::run(&args),
        Command::Omct(args) => omct::run(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Shadow(args) => shadow::run(&args),
        Command::BenchServe(args) => bench_serve::run(&args),
        Command::View(args) => view::run(&args),
        Command::Health(args) => Ok(health::run(&args)),
    }
}

/// `error: …` on stderr, with the whole chain of causes, or an error event where the log is
/// JSON.
pub fn report_error(e: &anyhow::Error) {
    if log::is_json() {
        tracing::error!("{e:#}");
    } else {
        eprintln!("error: {e:#}");
    }
}

/// A clap value enum mirroring a library enum variant for variant (the library knows no
/// clap), with its `From`: the doc comments are the help's descriptions of the values.
macro_rules! value_enum {
    ($(#[$m:meta])* $name:ident => $lib:ident {
        $($(#[$vm:meta])* $v:ident = $value:literal,)*
    }) => {
        $(#[$m])*
        #[derive(clap::ValueEnum, Copy, Clone, Debug, PartialEq, Eq)]
        pub enum $name {
            $($(#[$vm])* #[value(name = $value)] $v,)*
        }

        impl From<$name> for $lib {
            fn from(x: $name) -> $lib {
                match x {
                    $($name::$v => $lib::$v,)*
                }
            }
        }
    };
}
use value_enum;

/// The human log on stderr, for the commands that log but have no format of their own.
fn human_log() {
    log::init(LogFormat::Human);
}
