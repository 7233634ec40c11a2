//! Why the daemon could not start, or stopped on an error.

use std::io;
use std::net::SocketAddr;

/// An error of [`serve`](super::serve), with what it was doing and on what.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("cannot bind {proto} {addr}")]
    Bind {
        proto: &'static str,
        addr: SocketAddr,
        #[source]
        source: io::Error,
    },
    #[error("udp {addr}: cannot {what}")]
    UdpOption {
        addr: SocketAddr,
        what: &'static str,
        #[source]
        source: io::Error,
    },
    #[error("cannot open a pseudo-terminal at {path}")]
    OpenPty {
        path: String,
        #[source]
        source: io::Error,
    },
    #[error("cannot watch the pseudo-terminal of {link}")]
    WatchPty {
        link: String,
        #[source]
        source: io::Error,
    },
    /// The `[server.smc3]` settings do not fit the platform.
    #[error("{origin}: [server.smc3]: {message}")]
    Smc3 { origin: String, message: String },
    /// The `[server.output_string]` settings do not fit the platform.
    #[error("{origin}: [server.output_string]: {message}")]
    OutputString { origin: String, message: String },
    #[error("cannot create the recording {path}")]
    Record {
        path: String,
        #[source]
        source: io::Error,
    },
    #[error("cannot start the tokio runtime")]
    Runtime(#[source] io::Error),
    #[error("cannot start the physics thread")]
    Worker(#[source] io::Error),
    #[error(transparent)]
    Io(#[from] io::Error),
}
