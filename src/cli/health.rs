//! `vmp health [ADDR]`: ask a running daemon's `GET /health` (the container's health check).

use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

#[derive(clap::Args)]
pub struct HealthArgs {
    /// The daemon's `[server] http` address.
    #[arg(default_value = vmp::web::probe::DEFAULT_HEALTH_ADDR)]
    addr: SocketAddr,
}

/// 0 and the body if healthy, 1 and why not otherwise.
pub fn run(args: &HealthArgs) -> ExitCode {
    match vmp::web::probe::health(args.addr, Duration::from_secs(5)) {
        Ok(body) => {
            println!("{body}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("unhealthy: {}", vmp::error::chain(&e));
            ExitCode::from(1)
        }
    }
}
