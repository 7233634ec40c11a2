//! `vmp bench-serve`: the daemon's round trip, tick lateness and memory on this machine.

use std::process::ExitCode;

pub use vmp::bench::BenchArgs;

pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    super::human_log();
    vmp::bench::run(args)?;
    Ok(ExitCode::SUCCESS)
}
