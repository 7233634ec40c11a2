//! The daemon's end of the live view (`[server] http`): its port, the state the worker and
//! driver publish, and the page it is handed to serve it.
//!
//! ```text
//!  physics worker ── every tick: try-lock, copy ──▶ WorkerLive (in WorkerShared) ─┐
//!  driver ── events, counters (20 Hz, try-lock) ──▶ LiveFeed ──▶ Published ───────┴▶ LiveHub ─▶ page
//! ```
//!
//! - The worker never waits: it offers each tick's snapshot with a `try_lock` (when the HTTP
//!   side is copying the previous one, this tick's is skipped and counted) and records its
//!   timings in lock-free histograms. The HTTP side samples the latest snapshot at the rate a
//!   page asks for.
//! - The driver's end, [`LiveFeed`] ([`feed`]), is the driver's own: it folds the dialect's
//!   events into the controller's state, latched faults, commanding host, refusals by reason
//!   and violations by rule as they come, and hands a copy to the hub at most every
//!   [`hub::PUBLISH_NS`], again with a `try_lock` (busy: the next timer tick tries again;
//!   events wait in a bounded queue meanwhile). Nothing of the HTTP side can hold the network
//!   thread.
//! - The [`LiveHub`] ([`hub`]) is the daemon's [`LiveSource`](crate::telemetry::LiveSource);
//!   the page that serves it (the `web` room's) is started through the
//!   [`StartPage`] the caller hands [`super::serve`], so that the daemon names no room above it.
//!
//! The wire protocol is the product, the page is not: an HTTP address that cannot be bound
//! (the port is taken, the address is not this machine's) is a warning naming the address and
//! the key to change, and the controller is served without the page (`/health` then cannot be
//! reached, so `vmp health` and a container's health check fail and say so).

pub(crate) mod feed;
pub(crate) mod hub;
mod reason;

use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;

pub use feed::LiveFeed;
pub use hub::{LiveHub, WorkerLive};

use super::stop::StopHandle;
use super::worker::WorkerShared;
use crate::config::Platform;
use crate::config::ServerSettings;
use crate::telemetry::{LivePage, Scene, StartPage};

/// Bind the live view's address, if one is configured; one that cannot be bound is a warning
/// (see the module documentation), not an error.
pub fn bind(addr: Option<SocketAddr>) -> Option<TcpListener> {
    let addr = addr?;
    match TcpListener::bind(addr) {
        Ok(l) => Some(l),
        Err(e) => {
            tracing::warn!(
                "warning: LIVE VIEW OFF: cannot bind http {addr}: {e}. The controller is served \
                 without the page, /metrics and /health (`vmp health` fails): set [server] http \
                 to a free \"ip:port\" (port 0 picks one), or to \"off\""
            );
            None
        }
    }
}

/// The live view of one serve run: the hub the worker and driver publish to, and its page.
pub struct Live {
    hub: Arc<LiveHub>,
    page: Box<dyn LivePage>,
}

impl Live {
    /// Start serving on `listener` with `page` (none without a listener; a page that cannot
    /// start is a warning, and the controller served without it).
    pub fn start(
        listener: Option<TcpListener>,
        page: StartPage,
        platform: &Platform,
        dialect: &str,
        worker: &Arc<WorkerShared>,
        epoch: std::time::Instant,
        stop: &StopHandle,
    ) -> Option<Live> {
        let listener = listener?;
        let hub = LiveHub::new(
            Scene::new(platform, "live", dialect),
            worker.clone(),
            epoch,
            platform.file.controller.rate_hz,
            stop.clone(),
        );
        match page(listener, hub.clone()) {
            Ok(page) => Some(Live { hub, page }),
            Err(e) => {
                tracing::warn!("warning: LIVE VIEW OFF: cannot start its server: {e}");
                None
            }
        }
    }

    /// The driver's end: what it publishes (state, faults, host, counters, events).
    pub fn feed(&self, settings: &ServerSettings, dialect: &'static str) -> LiveFeed {
        let served = [
            ("udp", !settings.udp.is_empty()),
            ("tcp", !settings.tcp.is_empty()),
            ("serial", !settings.serial.is_empty()),
        ];
        LiveFeed::new(
            self.hub.clone(),
            dialect,
            feed::initial_state(settings.dialect),
            served.iter().filter(|t| t.1).map(|t| t.0).collect(),
        )
    }

    /// The address served (the bound port when the configured one was 0).
    pub fn addr(&self) -> SocketAddr {
        self.page.addr()
    }

    /// A handle the network side marks serving and stopped (`/health`).
    pub fn hub(&self) -> Arc<LiveHub> {
        self.hub.clone()
    }

    /// Stop the page (after the physics: `/health` says 503 while the platform parks).
    pub fn stop(self) {
        self.page.stop();
    }
}
