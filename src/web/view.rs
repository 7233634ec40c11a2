//! `vmp view FILE.csv`: the page, replaying a recording, on a loopback address until Ctrl-C.

use std::io::Write;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

use super::http::{self, Content, HttpConfig, HttpServer};
use super::replay::ReplayError;
use super::Recording;
use crate::config::Platform;

/// The address `vmp view` listens on unless told (next to the daemon's).
pub const DEFAULT_VIEW_ADDR: &str = "127.0.0.1:7481";

/// The URL a browser opens for a bound address (`localhost` for the unspecified one).
pub fn url_of(addr: SocketAddr) -> String {
    if addr.ip().is_unspecified() {
        format!("http://localhost:{}/", addr.port())
    } else {
        format!("http://{addr}/")
    }
}

/// Why `vmp view` could not serve its file.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error("cannot start the HTTP server")]
    Http(#[source] std::io::Error),
    #[error("cannot start the tokio runtime")]
    Runtime(#[source] std::io::Error),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// Read `file`, serve it on `addr`, print `listening http ADDR` (stdout) and the URL (stderr),
/// and serve until SIGINT or SIGTERM.
pub fn run(file: &Path, platform: &Platform, addr: SocketAddr) -> Result<(), ViewError> {
    let rec = Recording::read(file, platform)?;
    let what = format!(
        "{} ({} rows, {} frames, {:.3} s) on {}",
        file.display(),
        rec.rows,
        rec.frames,
        rec.duration(),
        platform.name()
    );
    let absent = rec.channels.absent();
    let listener = http::bind(addr)?;
    let server = HttpServer::start(
        listener,
        Content::Replay(Arc::new(rec)),
        HttpConfig::default(),
    )
    .map_err(ViewError::Http)?;
    let bound = server.local_addr();
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "listening http {bound}")?;
        out.flush()?;
    }
    eprintln!("vmp: {what}: open {} (Ctrl-C stops)", url_of(bound));
    if !absent.is_empty() {
        eprintln!(
            "vmp: not in {}: {} (the page says so)",
            file.display(),
            absent.join(", ")
        );
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(ViewError::Runtime)?;
    rt.block_on(async {
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = signal(SignalKind::terminate())?;
        let mut int = signal(SignalKind::interrupt())?;
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
        Ok::<(), std::io::Error>(())
    })?;
    server.stop();
    Ok(())
}
