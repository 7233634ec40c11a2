//! `vmp shadow`: a transparent relay between a host and a real controller, with the model
//! running beside it and compared with the real feedback, channel by channel.
//!
//! ```text
//!  host ──▶ relay thread ──▶ real controller        (every byte unchanged, forwarded first)
//!  host ◀── relay thread ◀── real controller
//!               │ copy, timestamped (ns since start), bounded queue: full → dropped, counted
//!               ▼
//!          model thread: the dialect + Sim in simulated time (ticked up to each event's t),
//!          the real replies decoded with the dialect's wire code, compared, recorded
//! ```
//!
//! - [`relay`]: the transports (UDP, TCP, a pseudo-terminal in front of a serial device).
//! - `model`: the shadow's copy of the dialect and the physics, driven by the timestamps.
//! - `decode`: the real controller's replies → `decode::Observation`s.
//! - `record`: the rows of both sides (`--record`), in memory and in files.
//! - `report`: the sliding window, silences and disagreements, the final report.
//!
//! It never invents a reply: the host only ever gets the real controller's bytes, and the
//! model's transmits are discarded.
//!
//! # The recording (`--record R.csv`): the contract
//!
//! One row per decoded real feedback, header first, numbers in their shortest round-trip form,
//! every cell a finite number (a row with a NaN or infinite decoded value is skipped and
//! counted, as is a row whose `t` is before the previous one's; of two rows with the same `t`,
//! the later is kept):
//!
//! - `t`, s: for the vmp dialect the real controller's simulated time from the feedback
//!   (offset 36: its own clock, immune to network jitter); for Moog and SMC3 the shadow's
//!   clock at the reply's arrival, since the shadow started.
//! - `target1..N`: for vmp the target in force from the feedback's actuator records; for Moog
//!   and SMC3 the shadow model dialect's demand in force at that instant.
//! - measured, vmp frame, SI units: vmp: `thetam1..N` (measured positions), `omega1..N`,
//!   `tau1..N`, `x,y,z,roll,pitch,yaw`; Moog: `x,y,z,roll,pitch,yaw` (the feedback's DOF
//!   values converted from the Moog frame to the vmp frame, relative to home); SMC3:
//!   `thetam1..N` (rad, the pot feedback through the model's scale).
//! - `state` last (vmp: the wire state 0 parked … 4 fault; Moog: the status word's machine
//!   state code). SMC3 frames carry no state: no `state` column.
//!
//! `R.model.csv` beside it (`run.csv` → `run.model.csv`) has the same columns from the
//! shadow's model at the same rows (the same `t`): `vmp compare R.csv R.model.csv`, `vmp view
//! R.csv --config F` and `vmp fit --config F --recording R.csv --free …` read both.

pub(crate) mod decode;
pub mod kernel;
pub(crate) mod model;
pub(crate) mod record;
pub mod relay;
pub(crate) mod report;
mod session;
mod settings;
mod side;

use std::net::SocketAddr;
use std::path::Path;

pub use session::{run, Session};
pub use settings::{Forward, Real, ShadowSettings};

/// Why a shadow cannot start, or could not finish its report.
#[derive(Debug, thiserror::Error)]
pub enum ShadowError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Kernel(#[from] kernel::KernelError),
    #[error(transparent)]
    Serial(#[from] relay::serial::SerialError),
    /// The `[server.smc3]` settings do not fit the platform.
    #[error("{origin}: [server.smc3]: {message}")]
    Smc3 { origin: String, message: String },
    #[error("{0}: the output-string controller never answers its host: vmp shadow has nothing to compare")]
    OpenLoop(String),
    #[error("cannot bind {proto} {addr}")]
    Bind {
        proto: &'static str,
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot create the recording {path}")]
    CreateRecording {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("--model-boot {0}: must be a finite number >= 0")]
    ModelBoot(f64),
    #[error("cannot start the model thread")]
    ModelThread(#[source] std::io::Error),
    #[error("the model thread panicked")]
    ModelPanicked,
    #[error("cannot block SIGINT/SIGTERM: {0}")]
    BlockSignals(std::io::Error),
    #[error("encoding the report")]
    EncodeReport(#[source] serde_json::Error),
    /// The recording failed while the shadow ran (its message).
    #[error("{0}")]
    Recording(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("--real {0:?}: cannot resolve it as HOST:PORT: {1}")]
    Resolve(String, std::io::Error),
    #[error("--real {0:?}: resolves to no address")]
    NoAddress(String),
    #[error("--real {path}: a serial device is for the smc3 dialect; {dialect} speaks over the network (give HOST:PORT)")]
    SerialNotSpoken { path: String, dialect: &'static str },
    #[error("--listen {0:?}: not an ADDR:PORT")]
    BadListen(String),
    #[error("nothing to listen on: the [server] table of {0} lists no {1} (or give --listen)")]
    NothingToListen(String, &'static str),
    #[error("--rt-priority {0}: expected 0..=99")]
    RtPriority(u8),
    #[error("--cpu {cpu}: this process may run on CPUs {allowed} only")]
    Cpu { cpu: usize, allowed: String },
}

fn write_file(path: &Path, text: &str) -> Result<(), ShadowError> {
    std::fs::write(path, text).map_err(|source| ShadowError::Write {
        path: path.display().to_string(),
        source,
    })
}
