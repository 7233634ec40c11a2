//! What a running platform shows an observer: the [`LiveSource`] trait the daemon implements
//! and the web room serves, the data it returns, the platform as the page draws it
//! ([`Scene`]) and the Prometheus text format ([`metrics`]).
//!
//! The interface between `server` (which implements [`LiveSource`]) and `web` (which serves
//! any [`LiveSource`], and a recording's frames): neither names the other's internals.
//!
//! - `scene`: the platform description the page draws ([`Scene`], `GET /api/describe`).
//! - [`metrics`]: the Prometheus text format ([`Exposition`]) and the lock-free histograms
//!   the physics worker records its timings in.

pub mod metrics;
pub(crate) mod scene;

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;

use serde::Serialize;

pub use metrics::Exposition;
pub use scene::Scene;

use crate::sim::Snapshot;

/// One sampled state of the machine, as the page draws it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Frame {
    /// Controller tick and simulated time (s).
    pub tick: u64,
    pub t: f64,
    /// True position (crank angle, rad, or length, m) per actuator.
    pub theta: Vec<f64>,
    /// Measured (encoder) position per actuator.
    pub measured: Vec<f64>,
    /// Target in force per actuator.
    pub target: Vec<f64>,
    /// Torque (N·m) or force (N) per actuator.
    pub effort: Vec<f64>,
    /// Speed per actuator (rad/s or m/s).
    pub speed: Vec<f64>,
    /// Per actuator: [`crate::sim::flags`] bits.
    pub flags: Vec<u8>,
    /// Plate pose relative to home [x, y, z, roll, pitch, yaw].
    pub pose: [f64; 6],
    /// The virtual IMU: specific force (m/s²) and angular rate (rad/s), sensor frame.
    pub specific_force: [f64; 3],
    pub angular_velocity: [f64; 3],
}

impl Frame {
    pub fn from_snapshot(s: &Snapshot) -> Frame {
        Frame {
            tick: s.tick,
            t: s.time,
            theta: s.theta().to_vec(),
            measured: s.measured().to_vec(),
            target: s.target().to_vec(),
            effort: s.torque().to_vec(),
            speed: s.speed().to_vec(),
            flags: s.flags().to_vec(),
            pose: s.pose,
            specific_force: s.specific_force,
            angular_velocity: s.angular_velocity,
        }
    }
}

/// The controller as an operator sees it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Status {
    pub dialect: String,
    /// The controller's state ("parked", "engaged", "FAULT 3", … the dialect's own names).
    pub state: String,
    /// Faults latched since the controller last left a fault.
    pub faults: Vec<String>,
    /// The host that commands the platform, if one does ("udp:10.0.0.2:5000").
    pub host: Option<String>,
    /// Per transport ("udp", "tcp", "serial"): what came in and went out.
    pub transports: BTreeMap<String, TransportCounters>,
    /// Other named counters: ticks, overruns, decode errors, …
    pub counters: BTreeMap<String, u64>,
    /// Tick lateness and step time, µs: `lateness_p50`, `lateness_p99`, `lateness_max`, …
    pub timing_us: BTreeMap<String, f64>,
    /// Refused commands, by reason.
    pub refusals: BTreeMap<String, u64>,
    /// Host conformance rules broken, by rule.
    pub violations: BTreeMap<String, u64>,
    /// What the dialect decoded of the host's latest frame, axis by axis, and the frames'
    /// rate (an output-string session; none for the other dialects).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decoded: Option<vmp_protocol::Decoded>,
}

/// A counter of [`Status::counters`] (or a figure of [`Status::timing_us`]) as the page names
/// it: its key, a label in words and the sentence `/metrics` gives as its help.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct CounterName {
    pub key: &'static str,
    pub label: &'static str,
    pub help: &'static str,
}

/// One transport's traffic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct TransportCounters {
    /// Datagrams (UDP) or chunks read (streams) in, and datagrams or writes out.
    pub messages_in: u64,
    pub messages_out: u64,
    pub bytes_in: u64,
    pub bytes_out: u64,
}

impl TransportCounters {
    /// One message of `bytes` in.
    pub fn count_in(&mut self, bytes: usize) {
        self.messages_in += 1;
        self.bytes_in += bytes as u64;
    }

    /// One message of `bytes` out.
    pub fn count_out(&mut self, bytes: usize) {
        self.messages_out += 1;
        self.bytes_out += bytes as u64;
    }
}

/// Something that happened, as the page lists it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LiveEvent {
    /// Increases by one per event; the stream sends each event once.
    pub seq: u64,
    /// Daemon time, s.
    pub t: f64,
    /// "violation", "fault", "state", "refused".
    pub kind: &'static str,
    /// The rule, fault or state name.
    pub name: String,
    pub detail: String,
}

/// Whether the daemon does its job (`GET /health`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Health {
    Ok,
    /// Why not (the worker stopped ticking, a transport is not bound, …).
    Unavailable(String),
}

/// What the daemon shows the HTTP side. Every method returns at once with a copy.
pub trait LiveSource: Send + Sync + 'static {
    /// The platform (fixed for the run).
    fn scene(&self) -> &Scene;
    /// The latest sampled snapshot (None before the first tick).
    fn frame(&self) -> Option<Frame>;
    fn status(&self) -> Status;
    /// Events with `seq > after`, oldest first, at most `max` (the newest of them).
    fn events_after(&self, after: u64, max: usize) -> Vec<LiveEvent>;
    /// Frames sampled before now, oldest first (what a page just opened draws at once). The
    /// default: none.
    fn history(&self) -> Vec<Frame> {
        Vec::new()
    }
    /// Append the daemon's metrics.
    fn metrics(&self, out: &mut Exposition);
    fn health(&self) -> Health;
}

/// The live view's HTTP server as the daemon holds it (the web room's `web::HttpServer`).
pub trait LivePage: Send {
    /// The address served (the bound port when the configured one was 0).
    fn addr(&self) -> SocketAddr;
    /// Close the port and every connection.
    fn stop(self: Box<Self>);
}

/// What starts the live view's page on the daemon's bound port (`web::live_page`): the daemon
/// is handed one, so that it names no room above it.
pub type StartPage = fn(TcpListener, Arc<dyn LiveSource>) -> std::io::Result<Box<dyn LivePage>>;
