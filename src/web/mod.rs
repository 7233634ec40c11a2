//! The browser side: a live view of the platform, metrics and health for operators, and the
//! replay of a recording (`vmp view`).
//!
//! ```text
//!  vmp serve:  worker ─▶ snapshots ─┐
//!              driver ─▶ status, events, counters ─┴▶ LiveSource ─▶ http ─▶ page (SSE), /metrics, /health
//!  vmp view:   FILE.csv ─▶ Recording ───────────────────────────────▶ http ─▶ page (replay)
//! ```
//!
//! - [`http`]: a small HTTP/1.1 server on its own thread (its own current-thread tokio
//!   runtime): routes, server-sent events at the rate the page asks for, bounded connections
//!   and live clients, timeouts. It only reads: nothing it serves can command the platform.
//! - [`replay`]: a `vmp run` output or a `vmp serve`/`vmp shadow` `--record` file as frames
//!   ([`Recording`]), each channel the file's, derived (labelled) or absent.
//! - `page`: the page itself (`web/`), embedded in the binary.
//! - [`view`]: `vmp view`; [`probe`]: `vmp health`, the container's health check.
//! - `table`: the HTTP port's connection table (per-source bounds, which connection a full
//!   table gives up).
//! - [`client`]: live pages without a browser, for `vmp bench-serve`.
//!
//! The room knows the daemon only as a [`LiveSource`] ([`crate::telemetry`]): the description,
//! the latest sampled [`Frame`], the controller's [`Status`], the recent [`LiveEvent`]s, its
//! metrics and its health. Every call returns at once with a copy: the server never holds
//! anything of the daemon's across a network write. The daemon starts the page through
//! [`live_page`], which it is handed as a [`crate::telemetry::StartPage`].

pub mod client;
pub(crate) mod cue_replay;
pub mod http;
pub(crate) mod page;
pub mod probe;
pub mod replay;
mod table;
pub mod view;

use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;

use serde::Serialize;

pub use http::{HttpConfig, HttpServer, HttpStats};
pub use replay::Recording;

use crate::telemetry::{Frame, LiveEvent, LivePage, LiveSource, Status};

/// The daemon's live view: `source` served on `listener` with the default [`HttpConfig`] (the
/// [`crate::telemetry::StartPage`] `vmp serve` hands the daemon).
pub fn live_page(
    listener: TcpListener,
    source: Arc<dyn LiveSource>,
) -> std::io::Result<Box<dyn LivePage>> {
    let content = http::Content::Live(source);
    Ok(Box::new(HttpServer::start(
        listener,
        content,
        HttpConfig::default(),
    )?))
}

impl LivePage for HttpServer {
    fn addr(&self) -> SocketAddr {
        self.local_addr()
    }

    fn stop(self: Box<Self>) {
        HttpServer::stop(*self);
    }
}

/// One message of the live stream (and the body of `GET /api/snapshot`).
#[derive(Serialize)]
pub struct LiveMessage<'a> {
    pub frame: Option<&'a Frame>,
    pub status: &'a Status,
    pub events: &'a [LiveEvent],
}
