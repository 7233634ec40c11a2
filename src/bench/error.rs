//! Why a benchmark could not run to its figures.

use crate::client::ClientError;
use crate::config::server::InvalidSetting;
use crate::config::ConfigError;
use crate::server::ServeError;
use crate::shadow::ShadowError;

/// An error of `vmp bench-serve`, naming the option or the phase it came from.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A duration or rate option that is not a finite number above 0 (`what` names it).
    #[error("{what} must be finite and > 0")]
    NotPositive { what: &'static str },
    #[error("--shadow-rate must be from 1 to 1000 commands/s, not {0}")]
    ShadowRate(f64),
    #[error("--forward kernel: the --shadow-* relay options do not apply (no relay threads)")]
    KernelRelayOptions,
    #[error("bench-serve options")]
    Settings(#[source] InvalidSetting),
    /// `--dialect output-string` with a phase that needs replies (the host is open loop).
    #[error("--dialect output-string measures frame → physics only: --flood, --through-shadow and --live-pages need a dialect that replies")]
    OpenLoop,
    /// The platform's output string does not resolve.
    #[error("the output string: {0}")]
    OutputString(String),
    #[error("the daemon did not start")]
    NotStarted,
    #[error("the daemon thread panicked")]
    DaemonPanicked,
    #[error("the flood thread panicked")]
    FloodPanicked,
    #[error("the shadow listens on no UDP address")]
    NoShadowUdp,
    #[error("the daemon describes {described} actuators, the platform has {platform}")]
    Actuators { described: usize, platform: usize },
    #[error("actuator {index}: neutral {neutral} outside [{min}, {max}]")]
    Neutral {
        index: usize,
        neutral: f64,
        min: f64,
        max: f64,
    },
    /// Engaging `whom` (the platform, directly, through the shadow, the control) failed.
    #[error("engaging {whom}")]
    Engage {
        whom: &'static str,
        #[source]
        source: ClientError,
    },
    #[error("opening the live pages")]
    LivePages(#[source] std::io::Error),
    #[error(transparent)]
    Client(#[from] ClientError),
    #[error(transparent)]
    Serve(#[from] ServeError),
    #[error(transparent)]
    Shadow(#[from] ShadowError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}
