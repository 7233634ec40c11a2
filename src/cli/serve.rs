//! `vmp serve`: the real-time daemon, a drop-in controller on the network (or a serial port).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use vmp::config::LogFormat;
use vmp::config::{self, Platform};
use vmp::server::log;
use vmp::server::{self, ServeOptions, StopHandle};

#[derive(clap::Args)]
pub struct ServeArgs {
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
    log_format: Option<LogFormatArg>,
}

super::value_enum! {
    /// How log lines are written.
    LogFormatArg => LogFormat {
        /// `vmp: <t> s <message>`, for a terminal.
        Human = "human",
        /// One JSON object per line, for containers and log collectors.
        Json = "json",
    }
}

/// The platform file, or the embedded default (`config/server-default.toml`).
pub fn platform(path: Option<&Path>) -> Result<Platform, config::ConfigError> {
    match path {
        Some(path) => config::load(path),
        None => config::parse(
            vmp::config::server::DEFAULT_SERVER_TOML,
            vmp::config::server::DEFAULT_ORIGIN,
        ),
    }
}

pub fn run(args: &ServeArgs) -> anyhow::Result<ExitCode> {
    // A format asked for on the command line holds from the start (load errors included).
    if let Some(f) = args.log_format {
        log::init(f.into());
    }
    let platform = platform(args.config.as_deref())?;
    let settings = platform.server.clone();
    // Without --log-format the file's choice (a no-op when the flag installed one).
    log::init(settings.log_format);
    let opts = ServeOptions {
        record: args.record.clone(),
        conformance_report: args.conformance_report.clone(),
        strict: args.strict,
        signals: true,
        announce: true,
        page: Some(vmp::web::live_page),
    };
    let report = server::serve(&platform, &settings, &opts, StopHandle::new(), None)?;
    Ok(ExitCode::from(report.exit_code(args.strict)))
}
