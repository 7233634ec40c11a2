//! `vmp sweep` and `vmp sweep merge`: many variants of a platform, in parallel.

use std::process::ExitCode;

pub use vmp::batch::sweep::SweepArgs;

pub fn run(args: &SweepArgs) -> anyhow::Result<ExitCode> {
    vmp::batch::sweep::run(args)
}
