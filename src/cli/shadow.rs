//! `vmp shadow`: a relay between a host and a real controller, the model compared beside it.

use std::process::ExitCode;

pub use vmp::shadow::ShadowArgs;

pub fn run(args: &ShadowArgs) -> anyhow::Result<ExitCode> {
    super::human_log();
    vmp::shadow::run(args)
}
