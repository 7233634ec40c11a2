//! `vmp fit`: platform parameters fitted to a recording.

use std::process::ExitCode;

pub use vmp::batch::fit::FitArgs;

pub fn run(args: &FitArgs) -> anyhow::Result<ExitCode> {
    vmp::batch::fit::run(args)
}
