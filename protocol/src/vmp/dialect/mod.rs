//! The vmp controller: state machine, safety checks and host conformance rules
//! (`protocol/vmp.md`, sections "Controller" and "Conformance").
//!
//! By concern: [`validation`] (the UDP address proof, §2.1), [`messages`] (decoding, the
//! sequence and commander checks, dispatch, error answers), [`commands`] (engage and motion
//! commands, the safety checks of §6.3), [`motion`] (the engage and park ramps, the
//! watchdog), [`streams`] (feedback, the description, subscriptions and the shutdown
//! farewell). This file: the types, the shared helpers and the [`Dialect`] implementation.

mod commands;
mod messages;
mod motion;
mod streams;
mod validation;

use motion::Ramp;
use validation::Unproved;
pub use validation::{NOTICE_AFTER_MS, NOTICE_PERIOD_MS};

use std::collections::BTreeMap;

use super::settings::VmpSettings;
use super::wire::{
    self, faults, DecodeError, ErrorCode, ErrorReply, Frame, Message, MessageType, Reassembled,
    Reassembler, WireState,
};
use crate::outbox::{outbox_polls, Outbox};
use crate::refusal::rules;
use crate::token::{AddressTokens, ReplyBudget};
use crate::{
    Demand, Dialect, Farewell, Instant, Peer, PeerClass, PlantState, PlatformInfo, Pose, Reach,
};

/// Most peers (UDP addresses and TCP connections) the controller keeps state for. When the
/// table is full, the peer heard from least recently (never the commander) is forgotten.
pub const MAX_PEERS: usize = 64;
/// Error answers to malformed input, per peer: at most this many at once …
pub const ERROR_REPLY_BURST: f64 = 50.0;
/// … refilled at this many per second (`protocol/vmp.md` §7).
pub const ERROR_REPLY_RATE_HZ: f64 = 50.0;
/// The key of the address-validation tokens until [`VmpDialect::with_secret`] sets one (fine
/// for tests, predictable for everyone else: the daemon always sets a random one).
const DEFAULT_SECRET: [u8; 16] = *b"vmp-test-secret!";
rules! {
    /// Host conformance rules of the vmp dialect (`protocol/vmp.md` §8); the wire names are
    /// stable.
    pub enum Rule {
        /// Only well-formed messages of this version (§7).
        WellFormed = "well_formed",
        /// Messages numbered increasingly, per peer (§6.5).
        SequenceIncreases = "sequence_increases",
        /// Motion commands at the declared command rate while engaged.
        DeclaredRate = "declared_rate",
        /// Targets or pose only while engaged.
        EngageBeforeCommand = "engage_before_command",
        /// No command while another host commands.
        SingleCommander = "single_commander",
        /// No step beyond the max steps (§6.3).
        WithinStepLimit = "within_step_limit",
        /// Within the actuator limits and the reach.
        WithinReach = "within_reach",
        /// Finite numbers only.
        FiniteValues = "finite_values",
        /// Keep talking while engaged.
        Watchdog = "watchdog",
        /// Reset latched faults before engaging.
        ResetBeforeEngage = "reset_before_engage",
        /// Subscribe at 1 … `stream_max_hz` Hz.
        ValidSubscribeRate = "valid_subscribe_rate",
        /// No TCP disconnect while engaging or engaged.
        StayConnected = "stay_connected",
    }
}

/// A refused command: the fault bit it latches, the rule it broke, the error reply (code and
/// argument) and why.
type Refusal = crate::refusal::Refusal<Rule, (ErrorCode, u16)>;

/// Controller state.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum State {
    Parked,
    Engaging,
    Engaged,
    Parking,
    /// A fault parked (or is parking) the machine; only reset leaves it.
    Fault,
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::Parked => "parked",
            State::Engaging => "engaging",
            State::Engaged => "engaged",
            State::Parking => "parking",
            State::Fault => "fault",
        }
    }
    pub fn wire(self) -> WireState {
        match self {
            State::Parked => WireState::Parked,
            State::Engaging => WireState::Engaging,
            State::Engaged => WireState::Engaged,
            State::Parking => WireState::Parking,
            State::Fault => WireState::Fault,
        }
    }
}

/// Name of a fault bit (for `Event::Fault`).
pub fn fault_name(bit: u32) -> &'static str {
    match bit {
        faults::WATCHDOG => "watchdog",
        faults::OUT_OF_REACH => "out_of_reach",
        faults::STEP_TOO_LARGE => "step_too_large",
        faults::NOT_FINITE => "not_finite",
        faults::HOST_LOST => "host_lost",
        _ => "unknown",
    }
}

#[derive(Clone, Debug)]
struct Subscription {
    period: u64,
    next: Instant,
}

#[derive(Clone, Debug)]
struct PeerState {
    last_seq: Option<u32>,
    /// Sequence number and timestamp of the latest valid message (echoed in feedback).
    echo_seq: u32,
    echo_time: u64,
    /// Latest valid message.
    last_heard: Option<Instant>,
    /// Latest motion command while engaged (for the `declared_rate` rule).
    last_motion: Option<Instant>,
    out_seq: u32,
    subscription: Option<Subscription>,
    /// A message other than a motion command came since the last motion command: the host
    /// held still (a long interval is not a `declared_rate` breach).
    held: bool,
    /// Last time this peer sent anything, valid or not (for eviction).
    last_seen: Instant,
    /// A UDP peer's proof of its address lasts until then (stream peers need none).
    proved_until: Option<Instant>,
    /// Error answers to malformed input left ([`ERROR_REPLY_BURST`], [`ERROR_REPLY_RATE_HZ`]).
    error_budget: ReplyBudget,
}

impl PeerState {
    fn new(now: Instant) -> PeerState {
        PeerState {
            last_seq: None,
            echo_seq: 0,
            echo_time: 0,
            last_heard: None,
            last_motion: None,
            out_seq: 0,
            subscription: None,
            held: false,
            last_seen: now,
            proved_until: None,
            error_budget: ReplyBudget::full(now, ERROR_REPLY_BURST),
        }
    }
}

/// vmp's own controller, sans-IO.
pub struct VmpDialect {
    settings: VmpSettings,
    info: PlatformInfo,
    reach: Box<dyn Reach>,
    state: State,
    faults: u32,
    commander: Option<Peer>,
    /// The setpoint in force (the last demand emitted).
    setpoint: Option<Vec<f64>>,
    /// The last accepted motion command's targets and pose (for the step limit).
    last_targets: Option<Vec<f64>>,
    last_pose: Option<Pose>,
    ramp: Option<Ramp>,
    engaged_since: Instant,
    plant: Option<PlantState>,
    peers: BTreeMap<Peer, PeerState>,
    streams: BTreeMap<Peer, Reassembler>,
    shutting_down: bool,
    /// Peers told when the shutdown park is done (the commander and the subscribers at the
    /// shutdown); `None` once told.
    farewell: Option<Vec<Peer>>,
    tokens: AddressTokens,
    /// UDP addresses challenged and not yet proved (§2.2), at most [`MAX_PEERS`].
    unproved: BTreeMap<std::net::SocketAddr, Unproved>,
    out: Outbox,
}

/// The message being handled: when, from whom, its type, header echo and bytes.
#[derive(Copy, Clone)]
struct Msg<'a> {
    now: Instant,
    peer: Peer,
    ty: MessageType,
    echo: (u32, u64),
    bytes: &'a [u8],
}

/// What the controller answers to one message.
enum Reply {
    Feedback,
    Description,
    Error(ErrorCode, u16),
}

impl VmpDialect {
    /// A controller for the machine `info`, with `reach` its kinematics. Settings are used as
    /// [`VmpSettings::sanitized`] (call [`VmpSettings::validate`] first to report bad values).
    pub fn new(settings: VmpSettings, info: PlatformInfo, reach: Box<dyn Reach>) -> VmpDialect {
        let settings = settings.sanitized();
        let lifetime_ns = settings.validation_lifetime_ms.saturating_mul(1_000_000);
        VmpDialect {
            settings,
            info,
            reach,
            state: State::Parked,
            faults: 0,
            commander: None,
            setpoint: None,
            last_targets: None,
            last_pose: None,
            ramp: None,
            engaged_since: Instant::ZERO,
            plant: None,
            peers: BTreeMap::new(),
            streams: BTreeMap::new(),
            shutting_down: false,
            farewell: None,
            tokens: AddressTokens::new(DEFAULT_SECRET, lifetime_ns),
            unproved: BTreeMap::new(),
            out: Outbox::default(),
        }
    }

    /// The same controller with `key` as the secret of its address-validation tokens. The
    /// daemon draws a random key at start; whoever knows the key can validate any address.
    pub fn with_secret(mut self, key: [u8; 16]) -> VmpDialect {
        let lifetime_ns = self
            .settings
            .validation_lifetime_ms
            .saturating_mul(1_000_000);
        self.tokens = AddressTokens::new(key, lifetime_ns);
        self
    }

    pub fn state(&self) -> State {
        self.state
    }
    /// Latched fault bits ([`wire::faults`]).
    pub fn faults(&self) -> u32 {
        self.faults
    }
    pub fn commander(&self) -> Option<Peer> {
        self.commander
    }
    pub fn settings(&self) -> &VmpSettings {
        &self.settings
    }
    /// The setpoint in force.
    pub fn setpoint(&self) -> Option<&[f64]> {
        self.setpoint.as_deref()
    }
    /// Number of peers with a subscription.
    pub fn subscribers(&self) -> usize {
        self.peers
            .values()
            .filter(|p| p.subscription.is_some())
            .count()
    }

    fn n(&self) -> usize {
        self.info.actuators.len()
    }

    fn allowed(&self, peer: &Peer) -> bool {
        // Serial lines have no address: the allow list does not apply to them.
        self.settings.allow.admits_peer(peer)
    }

    fn set_state(&mut self, now: Instant, to: State) {
        if self.state != to {
            self.out.state(now, self.state.name(), to.name());
            self.state = to;
        }
    }

    fn latch(&mut self, now: Instant, bit: u32, detail: String) {
        self.faults |= bit;
        self.out.fault(now, fault_name(bit), detail);
    }

    fn demand(&mut self, targets: Vec<f64>) {
        self.setpoint = Some(targets.clone());
        self.out.demand(Demand {
            targets,
            drive: None,
        });
    }

    /// Measured positions, if the plant reported a full, finite set.
    fn measured(&self) -> Option<Vec<f64>> {
        let p = self.plant.as_ref()?;
        if p.measured.len() == self.n() && p.measured.iter().all(|v| v.is_finite()) {
            Some(p.measured.clone())
        } else {
            None
        }
    }

    fn peer_mut(&mut self, now: Instant, peer: Peer) -> &mut PeerState {
        if !self.peers.contains_key(&peer) && self.peers.len() >= MAX_PEERS {
            let commander = self.commander;
            let victim = self
                .peers
                .iter()
                .filter(|(p, _)| Some(**p) != commander)
                .min_by_key(|(p, s)| (s.last_seen, **p))
                .map(|(p, _)| *p);
            if let Some(v) = victim {
                self.peers.remove(&v);
            }
        }
        let st = self
            .peers
            .entry(peer)
            .or_insert_with(|| PeerState::new(now));
        st.last_seen = now;
        st
    }

    fn send(&mut self, now: Instant, peer: Peer, message: Message) {
        let ps = self.peer_mut(now, peer);
        ps.out_seq = ps.out_seq.wrapping_add(1);
        let frame = Frame::new(ps.out_seq, now.nanos(), message);
        let payload = if peer.is_stream() {
            frame.emit_framed()
        } else {
            frame.emit()
        };
        self.out.send(peer, payload);
    }

    fn reply(&mut self, now: Instant, peer: Peer, refers: MessageType, echo: (u32, u64), r: Reply) {
        let msg = match r {
            Reply::Feedback => Message::Feedback(self.feedback(peer, echo.0, echo.1, false)),
            Reply::Description => Message::Description(self.description(echo.0, echo.1)),
            Reply::Error(code, arg) => Message::Error(ErrorReply {
                echo_seq: echo.0,
                echo_time: echo.1,
                code,
                refers_to: u8::from(refers),
                arg,
            }),
        };
        self.send(now, peer, msg);
    }
}

fn kind_name(ty: MessageType) -> &'static str {
    match ty {
        MessageType::Targets => "targets",
        MessageType::Pose => "pose",
        MessageType::Engage => "engage",
        MessageType::Park => "park",
        MessageType::Reset => "reset",
        MessageType::Subscribe => "subscribe",
        MessageType::Unsubscribe => "unsubscribe",
        MessageType::Describe => "describe",
        MessageType::Poll => "poll",
        _ => "other",
    }
}

impl Dialect for VmpDialect {
    fn name(&self) -> &'static str {
        "vmp"
    }

    /// `error closed` (code 16, arg the reason), then the daemon closes the connection.
    fn farewell(&mut self, now: Instant, peer: Peer, why: Farewell) {
        if !peer.is_stream() {
            return;
        }
        let arg = match why {
            Farewell::TurnedAway => 1,
            Farewell::Evicted => 2,
            Farewell::Idle => 3,
        };
        self.reply(
            now,
            peer,
            MessageType::Unknown(0),
            (0, 0),
            Reply::Error(ErrorCode::Closed, arg),
        );
    }

    fn handle_datagram(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        if !self.allowed(&peer) {
            self.out.stats.ignored_peers += 1;
            self.out
                .reject(now, peer, "peer not in the allow list".into());
            return;
        }
        self.handle_message(now, peer, data);
    }

    fn handle_stream(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        if !self.allowed(&peer) {
            self.out.stats.ignored_peers += 1;
            self.out
                .reject(now, peer, "peer not in the allow list".into());
            return;
        }
        if !self.streams.contains_key(&peer) && self.streams.len() >= MAX_PEERS {
            self.out.stats.ignored_peers += 1;
            self.out.reject(now, peer, "too many stream peers".into());
            return;
        }
        let items = self.streams.entry(peer).or_default().push(data);
        for item in items {
            match item {
                Reassembled::Message(m) => self.handle_message(now, peer, &m),
                Reassembled::TooLong { len, prefix } => {
                    self.out.stats.packets_in += 1;
                    let e = DecodeError::FrameTooLong {
                        len,
                        max: wire::MAX_MESSAGE_LEN,
                    };
                    self.decode_error(now, peer, &prefix, e, None);
                }
            }
        }
    }

    fn handle_disconnect(&mut self, now: Instant, peer: Peer) {
        self.streams.remove(&peer);
        self.peers.remove(&peer);
        if self.commander == Some(peer) {
            match self.state {
                State::Engaging | State::Engaged => {
                    self.out.violation(
                        now,
                        peer,
                        Rule::StayConnected,
                        format!("commanding host disconnected while {}", self.state.name()),
                        &[],
                    );
                    self.fault_park(now, faults::HOST_LOST, format!("{peer} disconnected"));
                }
                _ => self.commander = None,
            }
        }
    }

    fn handle_plant(&mut self, _now: Instant, plant: &PlantState) {
        match self.plant.as_mut() {
            Some(p) => p.clone_from(plant),
            None => self.plant = Some(plant.clone()),
        }
    }

    fn handle_timeout(&mut self, now: Instant) {
        self.tick_ramp(now);
        if let Some(d) = self.watchdog_deadline() {
            if now >= d {
                if let Some(c) = self.commander {
                    let ms = self.settings.watchdog_ms;
                    self.out.violation(
                        now,
                        c,
                        Rule::Watchdog,
                        format!("no message for {ms} ms while engaged"),
                        &[],
                    );
                    self.fault_park(now, faults::WATCHDOG, format!("{c} silent for {ms} ms"));
                }
            }
        }
        self.tick_streams(now);
        self.tick_farewell(now);
    }

    fn poll_timeout(&self) -> Option<Instant> {
        let ramp = self.ramp.as_ref().map(|r| r.next);
        let streams = self
            .peers
            .values()
            .filter_map(|p| p.subscription.as_ref().map(|s| s.next))
            .min();
        [ramp, self.watchdog_deadline(), streams]
            .into_iter()
            .flatten()
            .min()
    }

    outbox_polls!(out);

    fn shutdown(&mut self, now: Instant) {
        if self.farewell.is_none() {
            let told: Vec<Peer> = self
                .peers
                .iter()
                .filter(|(p, s)| s.subscription.is_some() || self.commander == Some(**p))
                .map(|(p, _)| *p)
                .collect();
            self.farewell = Some(told);
        }
        self.shutting_down = true;
        if matches!(self.state, State::Engaging | State::Engaged) {
            self.start_parking(now, State::Parking);
        }
        self.tick_farewell(now);
    }

    fn peer_class(&self, peer: &Peer) -> PeerClass {
        if self.commander == Some(*peer) {
            return PeerClass::Commander;
        }
        let proved = match peer {
            Peer::Udp(_) => self
                .peers
                .get(peer)
                .is_some_and(|p| p.proved_until.is_some()),
            Peer::Tcp(_) | Peer::Serial(_) => true,
        };
        if proved {
            PeerClass::Host
        } else {
            PeerClass::Stranger
        }
    }

    fn handle_unreachable(&mut self, _now: Instant, peer: Peer) {
        if let Some(ps) = self.peers.get_mut(&peer) {
            ps.subscription = None;
            if matches!(peer, Peer::Udp(_)) {
                ps.proved_until = None;
            }
        }
    }

    fn is_parked(&self) -> bool {
        match self.state {
            State::Parked => true,
            State::Fault => self.ramp.is_none(),
            _ => false,
        }
    }
}

#[cfg(all(test, feature = "testkit"))]
mod tests {
    use super::super::testkit::fixture_dialect;
    use super::*;
    use crate::Event;

    /// The recorder writes `code` as `host_kind`: a vmp command is labelled with its message
    /// type (what the recorder's own table of vmp names gave before the dialect labelled it).
    #[test]
    fn host_commands_are_labelled_with_their_message_type() {
        let mut d = fixture_dialect(VmpSettings {
            engage_time_s: 0.0,
            ..VmpSettings::default()
        });
        let peer = crate::Peer::Udp("10.0.0.1:5000".parse().expect("addr"));
        let now = Instant::from_millis(1);
        d.mark_proved(now, peer);
        d.handle_datagram(now, peer, &Frame::new(1, 0, Message::Engage).emit());
        let targets = Message::Targets(vec![0.01; 6]);
        d.handle_datagram(
            now.add_nanos(10_000_000),
            peer,
            &Frame::new(2, 0, targets).emit(),
        );
        let labels: Vec<(&str, u32)> = std::iter::from_fn(|| d.poll_event())
            .filter_map(|e| match e {
                Event::HostCommand { kind, code, .. } => Some((kind, code)),
                _ => None,
            })
            .collect();
        assert_eq!(labels, vec![("engage", 3), ("targets", 1)]);
    }
}
