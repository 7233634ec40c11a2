//! Sans-IO wire dialects of motion platform controllers.
//!
//! Every dialect in this crate is a state machine that holds no socket, no thread and no clock:
//! the driver passes in the time ([`Instant`]), the bytes it received and the latest state of
//! the simulated machine ([`PlantState`]); it polls out the bytes to send ([`Transmit`]), the
//! setpoint for the physics ([`Demand`]), the next time the dialect wants to be woken
//! ([`Dialect::poll_timeout`]) and what happened ([`Event`]) for logs, the recorder and the host
//! conformance report.
//!
//! The specification of each dialect is in `protocol/<dialect>.md`; the conformance vectors in
//! `protocol/vectors/`.
//!
//! Conventions shared by all dialects (the vmp frame, `protocol/vmp.md` §1): SI units,
//! world z up, x forward, y left; a pose is (surge x, sway y, heave z, roll, pitch, yaw) of the
//! plate relative to home, rotation R = Rz(yaw)·Ry(pitch)·Rx(roll). Dialects whose wire uses
//! another frame (Moog: z down, y right) convert at their edge.

#![forbid(unsafe_code)]

use std::fmt;
use std::net::SocketAddr;

mod allow;
#[cfg(feature = "testkit")]
pub mod fuzzing;
pub mod moog;
mod outbox;
pub mod output_string;
mod refusal;
pub mod smc3;
pub mod sources;
mod token;
pub mod vmp;

pub use allow::{AllowEntryError, AllowList, IpNet};
pub use outbox::{MAX_EVENTS, MAX_PENDING_OUT, MAX_VIOLATION_BYTES};
pub use token::{AddressTokens, ReplyBudget};

/// Monotonic time since the driver started, in nanoseconds. Never read from a clock in this
/// crate: always passed in.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Instant(pub u64);

impl Instant {
    pub const ZERO: Instant = Instant(0);

    pub fn from_secs_f64(s: f64) -> Instant {
        if s.is_finite() && s > 0.0 {
            Instant((s * 1e9).round() as u64)
        } else {
            Instant(0)
        }
    }
    pub fn from_millis(ms: u64) -> Instant {
        Instant(ms.saturating_mul(1_000_000))
    }
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }
    pub fn nanos(self) -> u64 {
        self.0
    }
    /// `self + d` nanoseconds, saturating.
    pub fn add_nanos(self, d: u64) -> Instant {
        Instant(self.0.saturating_add(d))
    }
    /// Nanoseconds from `earlier` to `self` (0 if `earlier` is later).
    pub fn since(self, earlier: Instant) -> u64 {
        self.0.saturating_sub(earlier.0)
    }
}

impl fmt::Display for Instant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.6} s", self.as_secs_f64())
    }
}

/// Who sent bytes, or where bytes go. A TCP connection is identified by its remote address; a
/// serial line (pseudo-terminal) by the driver's index for it.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Peer {
    Udp(SocketAddr),
    Tcp(SocketAddr),
    Serial(u32),
}

impl Peer {
    /// The remote IP address, where the transport has one (for allow lists).
    pub fn ip(&self) -> Option<std::net::IpAddr> {
        match self {
            Peer::Udp(a) | Peer::Tcp(a) => Some(a.ip()),
            Peer::Serial(_) => None,
        }
    }
    /// True for byte-stream transports (TCP, serial), false for datagrams.
    pub fn is_stream(&self) -> bool {
        !matches!(self, Peer::Udp(_))
    }
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Peer::Udp(a) => write!(f, "udp:{a}"),
            Peer::Tcp(a) => write!(f, "tcp:{a}"),
            Peer::Serial(i) => write!(f, "serial:{i}"),
        }
    }
}

/// Bytes to send to one peer. For a datagram peer, one datagram; for a stream peer, bytes to
/// append to the stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Transmit {
    pub peer: Peer,
    pub payload: Vec<u8>,
}

/// A plate pose relative to home in the vmp frame: [x, y, z, roll, pitch, yaw] (m, rad).
pub type Pose = [f64; 6];

/// What kind of joint an actuator drives.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ActuatorKind {
    /// A crank: position in rad.
    Rotary,
    /// A linear (ball-screw) actuator: position is its length in m.
    Linear,
}

/// One actuator, as the dialects see it.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorInfo {
    pub kind: ActuatorKind,
    /// Lowest and highest position the controller will command (rad or m).
    pub min: f64,
    pub max: f64,
    /// No-load speed (rad/s or m/s).
    pub max_speed: f64,
    /// Peak torque (N·m) or force (N).
    pub max_effort: f64,
}

/// What a dialect knows of the machine behind it. Built by the daemon from the platform config.
#[derive(Clone, Debug, PartialEq)]
pub struct PlatformInfo {
    pub name: String,
    /// Degrees of freedom of the plate (3 or 6).
    pub dof: u8,
    /// Which pose axes [x, y, z, roll, pitch, yaw] the platform can move.
    pub free_axes: [bool; 6],
    pub actuators: Vec<ActuatorInfo>,
    /// Actuator positions at neutral (the home pose).
    pub neutral: Vec<f64>,
    /// Actuator positions when parked (settled, lowest).
    pub park: Vec<f64>,
    /// Plate pose when parked, relative to home.
    pub park_pose: Pose,
    /// Controller (physics) rate, Hz.
    pub controller_rate_hz: f64,
    /// Reach from home along one axis at a time, [min, max] per pose axis (m, rad).
    pub reach: [[f64; 2]; 6],
    /// The sensing point of [`PlantState::specific_force`] and
    /// [`PlantState::angular_velocity`], in the plate frame (m).
    pub sensor_position: [f64; 3],
}

/// Why a pose or a set of actuator targets cannot be commanded.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReachError {
    #[error("value {index} is not finite")]
    NotFinite { index: usize },
    #[error("axis {axis} is not free on this platform (asked {value})")]
    AxisNotFree { axis: usize, value: f64 },
    #[error("actuator {actuator} cannot reach: {why}")]
    Actuator { actuator: usize, why: String },
    #[error("expected {expected} values, got {got}")]
    Count { expected: usize, got: usize },
}

/// The kinematics of the machine, as a pure function the dialects may call (inverse kinematics
/// and limit checks). Implemented by the daemon with the platform's real IK.
pub trait Reach: Send {
    /// Actuator targets that put the plate at `pose` (relative to home, vmp frame).
    fn inverse(&self, pose: &Pose) -> Result<Vec<f64>, ReachError>;
    /// Check actuator targets against the actuators' limits.
    fn check_targets(&self, targets: &[f64]) -> Result<(), ReachError>;
}

/// Flags of one actuator in a snapshot.
pub mod actuator_flags {
    pub const TORQUE_SATURATED: u8 = 0x01;
    pub const SPEED_LIMITED: u8 = 0x02;
    pub const AT_END_STOP: u8 = 0x04;
}

/// The latest state of the simulated machine, handed to the dialect by the driver.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PlantState {
    /// Simulated time, s.
    pub time: f64,
    /// Per actuator: measured position (encoder), speed, applied torque or force.
    pub measured: Vec<f64>,
    pub speed: Vec<f64>,
    pub effort: Vec<f64>,
    /// Per actuator: [`actuator_flags`].
    pub flags: Vec<u8>,
    /// Plate pose relative to home (vmp frame) and twist (linear m/s in world, angular rad/s in
    /// world).
    pub pose: Pose,
    pub twist: [f64; 6],
    /// Specific force (m/s², accelerometer reading: a − g, in the sensor frame) and angular
    /// velocity (rad/s, sensor frame) at the configured sensing point.
    pub specific_force: [f64; 3],
    pub angular_velocity: [f64; 3],
}

/// The setpoint a dialect asks the physics to follow: actuator targets (rad or m), applied from
/// the next controller tick. The latest demand wins.
#[derive(Clone, Debug, PartialEq)]
pub struct Demand {
    pub targets: Vec<f64>,
    /// Per actuator, the fraction (0..=1) of the peak torque or force the drive may give:
    /// 0 is a disabled (limp) motor, 1 full power. `None` is full power on every actuator.
    pub drive: Option<Vec<f64>>,
}

/// Something that happened, for logs, counters, the recorder and the conformance report.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A host command was accepted (for the recorder: what the host sent, as numbers).
    HostCommand {
        at: Instant,
        peer: Peer,
        /// Short name of the command ("targets", "pose", "engage", …).
        kind: &'static str,
        /// The command's numeric label, as its dialect gives it: the code on the wire where
        /// there is one (vmp: the message type, 1 targets … 9 poll; Moog: the motion command
        /// word, 130 NEW POSITION, 180 ENGAGE, …), else a stable 24-bit hash of `kind`, ≥ 1
        /// (SMC3). The recorder's `host_kind` column.
        code: u32,
        values: Vec<f64>,
    },
    /// The controller state changed.
    State {
        at: Instant,
        from: &'static str,
        to: &'static str,
    },
    /// A fault was latched.
    Fault {
        at: Instant,
        name: &'static str,
        detail: String,
    },
    /// Input that could not be decoded or was refused (counted; log rate-limited by the driver).
    Rejected {
        at: Instant,
        peer: Peer,
        reason: String,
    },
    /// A rule of the host conformance report was broken.
    Violation {
        at: Instant,
        peer: Peer,
        /// The rule's wire name (`vmp::Rule`, `moog::Rule`, `smc3::Rule`: `wire_name()`).
        rule: &'static str,
        detail: String,
        /// The offending bytes, at most [`MAX_VIOLATION_BYTES`].
        bytes: Vec<u8>,
    },
}

/// Counters every dialect keeps.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    pub packets_in: u64,
    pub packets_out: u64,
    pub decode_errors: u64,
    pub refused_commands: u64,
    pub ignored_peers: u64,
    pub violations: u64,
    /// Replies dropped because [`MAX_PENDING_OUT`] bytes were already waiting to be polled.
    pub replies_dropped: u64,
    /// Events dropped because [`MAX_EVENTS`] were already waiting to be polled.
    pub events_dropped: u64,
    /// Answers withheld so as not to reflect or amplify: to a source that has not proved its
    /// address (vmp) or was never the commanding host (Moog), or beyond a source's budget of
    /// answers to malformed input.
    pub replies_withheld: u64,
    /// Address-validation challenges sent (vmp over UDP).
    pub challenges: u64,
    /// `error bad_version` notices sent to UDP sources that do not validate (vmp §2.2).
    pub revision_notices: u64,
}

/// What a dialect decoded of its commanding host's latest frame, for an observer (the live
/// view): each axis's value and what it commands, and the frames' rate
/// ([`Dialect::decoded`]). The output-string dialect's, whose frames no event names axis by
/// axis.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Decoded {
    /// The axes of the frame, in the template's order.
    pub axes: Vec<DecodedAxis>,
    /// Frames per second, over the commanding host's frames applied (0 before two).
    pub rate_hz: f64,
    /// The output period configured (ms).
    pub period_ms: f64,
    /// Standard deviation, longest and latest of the interval between frames (ms).
    pub jitter_ms: f64,
    pub max_interval_ms: f64,
    pub last_interval_ms: f64,
    /// Intervals measured.
    pub intervals: u64,
    /// The dialect's own counters, each named in words, in the order they are shown.
    pub counters: Vec<(&'static str, u64)>,
}

/// One axis of a [`Decoded`] frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DecodedAxis {
    /// The channel as configured (`Axis1a`).
    pub channel: String,
    /// The number on the wire of the value applied (after clamping; NaN before the first frame).
    pub raw: f64,
    /// The axis value, −1…1 (NaN before the first frame).
    pub value: f64,
    /// What it commands: `"actuator"` (`index` 1-based) or `"pose"` (`index` 0…5: surge, sway,
    /// heave, roll, pitch, yaw).
    pub meaning: &'static str,
    pub index: usize,
    /// Its name: `actuator 3`, `heave`.
    pub name: String,
    /// The value after reversal and dead band: the fraction of the travel or range, −1…1.
    pub fraction: f64,
    /// The target it makes: the actuator's position (rad or m) or the pose axis's (m or rad).
    pub target: f64,
}

/// What a peer is to a dialect, for the socket layer's priorities (the commander's traffic
/// first, then hosts that proved their address, then the rest) and for eviction.
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PeerClass {
    /// The commanding host: never evicted, served first.
    Commander,
    /// A peer that has proved it receives at its address (a UDP host that passed address
    /// validation, any TCP connection or serial line) but does not command.
    Host,
    /// A source that has proved nothing (an unvalidated UDP address, or one the dialect keeps
    /// no state for): answered at most with as many bytes as it sent.
    Stranger,
}

/// Why the daemon closes a stream peer itself ([`Dialect::farewell`]).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Farewell {
    /// Every connection slot is taken by a commanding host: the newcomer is turned away.
    TurnedAway,
    /// The slot was needed for a new connection, and this one was the least recently active
    /// that does not command.
    Evicted,
    /// Silent for the daemon's idle timeout, and not the commanding host.
    Idle,
}

/// The interface between a dialect and its driver.
///
/// The driver's loop: feed input with `handle_*`, keep the plant state fresh with
/// [`Dialect::handle_plant`], call [`Dialect::handle_timeout`] when [`Dialect::poll_timeout`]
/// is due, then drain [`Dialect::poll_transmit`], [`Dialect::poll_demand`] and
/// [`Dialect::poll_event`].
pub trait Dialect: Send {
    /// Name of the dialect ("vmp", "moog-6dof2000e", "smc3", "output-string").
    fn name(&self) -> &'static str;
    /// One datagram from `peer`.
    fn handle_datagram(&mut self, now: Instant, peer: Peer, data: &[u8]);
    /// Bytes from a stream peer (TCP connection or serial line), in arrival order.
    fn handle_stream(&mut self, now: Instant, peer: Peer, data: &[u8]);
    /// A stream peer went away.
    fn handle_disconnect(&mut self, now: Instant, peer: Peer);
    /// The latest snapshot of the machine.
    fn handle_plant(&mut self, now: Instant, plant: &PlantState);
    /// Time has reached (or passed) [`Dialect::poll_timeout`].
    fn handle_timeout(&mut self, now: Instant);
    /// The next instant the dialect wants [`Dialect::handle_timeout`] called.
    fn poll_timeout(&self) -> Option<Instant>;
    /// The next bytes to send, in order (at most [`MAX_PENDING_OUT`] bytes wait; replies
    /// beyond are dropped and counted in [`Stats::replies_dropped`]).
    fn poll_transmit(&mut self) -> Option<Transmit>;
    /// The setpoint demanded since the last poll, if any: one at most, the latest wins.
    fn poll_demand(&mut self) -> Option<Demand>;
    /// The next event, in order (at most [`MAX_EVENTS`] wait; events beyond are dropped and
    /// counted in [`Stats::events_dropped`]).
    fn poll_event(&mut self) -> Option<Event>;
    /// The daemon is shutting down: park the platform (demands follow as usual).
    fn shutdown(&mut self, now: Instant);
    /// True once the platform is parked (or was never engaged) after [`Dialect::shutdown`].
    fn is_parked(&self) -> bool;
    fn stats(&self) -> Stats;
    /// The daemon is about to close stream peer `peer` itself ([`Farewell`]): a dialect with
    /// an error frame sends it now (the daemon hands it over before the close). The default
    /// says nothing (the close is all the peer hears). The dialect is told of the close by
    /// [`Dialect::handle_disconnect`] after.
    fn farewell(&mut self, now: Instant, peer: Peer, why: Farewell) {
        let _ = (now, peer, why);
    }
    /// The operator's restart, the daemon's equivalent of cycling the controller's power (the
    /// daemon calls it on SIGHUP). Returns false, doing nothing, for a dialect whose controller
    /// needs none (the default).
    fn restart(&mut self, now: Instant) -> bool {
        let _ = now;
        false
    }
    /// What `peer` is to the controller now ([`PeerClass`]). The default: a stream peer is a
    /// host (its transport proved its address), a datagram peer a stranger.
    fn peer_class(&self, peer: &Peer) -> PeerClass {
        if peer.is_stream() {
            PeerClass::Host
        } else {
            PeerClass::Stranger
        }
    }
    /// The network said `peer` does not receive (an ICMP port or host unreachable for a
    /// datagram sent to it): the dialect stops sending to it on its own schedule (streams)
    /// and forgets that it proved its address. The default does nothing (a dialect that sends
    /// only answers).
    fn handle_unreachable(&mut self, now: Instant, peer: Peer) {
        let _ = (now, peer);
    }
    /// What the dialect decoded of its host's latest frame, axis by axis ([`Decoded`]). The
    /// default: nothing (the dialects whose commands their events carry).
    fn decoded(&self) -> Option<Decoded> {
        None
    }
}
