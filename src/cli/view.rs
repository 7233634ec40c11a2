//! `vmp view FILE.csv`: the live view's page, offline, replaying a recording.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ViewArgs {
    /// The CSV to replay.
    file: PathBuf,
    /// The platform it was made with (default: the embedded config/server-default.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where the page is served.
    #[arg(long, default_value = vmp::web::view::DEFAULT_VIEW_ADDR)]
    http: SocketAddr,
}

pub fn run(args: &ViewArgs) -> anyhow::Result<ExitCode> {
    super::human_log();
    let platform = super::serve::platform(args.config.as_deref())?;
    vmp::web::view::run(&args.file, &platform, args.http)?;
    Ok(ExitCode::SUCCESS)
}
