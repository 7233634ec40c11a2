//! `vmp compare A.csv B.csv`: two recordings channel by channel.

use std::process::ExitCode;

pub use vmp::batch::compare::CompareArgs;

pub fn run(args: &CompareArgs) -> anyhow::Result<ExitCode> {
    vmp::batch::compare::run(args)
}
