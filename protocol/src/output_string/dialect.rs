//! The generic output-string controller as a sans-IO state machine (see
//! `protocol/output-string.md`): open loop (it never answers), one commanding host, a
//! watchdog that holds or parks.

use std::collections::BTreeMap;

use super::decode::{Framer, Item};
use super::settings::{
    BeforeStart, BeyondRange, Meaning, OutputStringSettings, OutputStringSettingsError, Resolved,
    WatchdogAction, POSE_AXIS_NAMES,
};
use super::template::{bits_for, Channel, OutputType, CHANNELS};
use crate::outbox::{bump, name_code, outbox_polls, Outbox};
use crate::refusal::rules;
use crate::{
    Decoded, DecodedAxis, Demand, Dialect, Instant, Peer, PeerClass, PlantState, PlatformInfo,
    Pose, Reach,
};

/// At most this many peers are tracked at once; bytes from more are dropped and counted.
pub const MAX_PEERS: usize = 64;
/// Frames further apart than this many output periods (and less than the watchdog) are a gap.
pub const GAP_PERIODS: f64 = 3.0;

rules! {
    /// Host conformance rules of the output-string dialect (`protocol/output-string.md`,
    /// "Events and counters"); the wire names are stable.
    pub enum Rule {
        /// A frame began (its first literal matched) and broke: torn, garbled, a number that
        /// is not one.
        MalformedFrame = "output-string.malformed-frame",
        /// A value beyond what its bit count holds, or beyond ±1.
        OutOfRange = "output-string.out-of-range",
        /// A whole frame of another bit count than configured.
        BitCount = "output-string.bit-count",
        /// A frame before the start string (once per peer and session).
        BeforeStart = "output-string.before-start",
        /// Frames further apart than 3 output periods.
        Gap = "output-string.gap",
        /// A frame from a peer that is not the commanding host.
        SingleHost = "output-string.single-host",
    }
}

/// Counters specific to the output-string dialect, beyond [`crate::Stats`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OutputStringCounters {
    /// Frames decoded (applied or not).
    pub frames: u64,
    /// Frames applied (a demand followed).
    pub applied: u64,
    /// Bytes outside any frame, start or stop string (a broken frame's included).
    pub skipped_bytes: u64,
    /// Frames that began and broke.
    pub malformed_frames: u64,
    /// Frames refused for a value beyond its range.
    pub out_of_range_frames: u64,
    /// Values clamped to ±1 (`beyond_range = "clamp"`).
    pub clamped_values: u64,
    /// Whole frames of another bit count (not applied).
    pub bit_count_frames: u64,
    /// Frames before the start string (applied or refused as `before_start` says).
    pub frames_before_start: u64,
    pub starts: u64,
    pub stops: u64,
    /// Intervals between the commanding host's frames longer than 3 periods.
    pub gaps: u64,
    pub watchdog_expiries: u64,
    /// Frames from a peer that is not the commanding host (ignored).
    pub foreign_frames: u64,
    /// Frames whose targets the platform cannot reach (refused; the last targets stay).
    pub unreachable: u64,
    /// Bytes from peers beyond [`MAX_PEERS`] (dropped).
    pub peers_refused_bytes: u64,
    /// Plant values that were missing or not finite.
    pub plant_errors: u64,
}

impl OutputStringCounters {
    /// Each counter named in words (the live view's rows), in the order they are shown.
    pub fn named(&self) -> [(&'static str, u64); 16] {
        let c = self;
        [
            ("frames decoded", c.frames),
            ("frames applied", c.applied),
            ("bytes outside a frame", c.skipped_bytes),
            ("frames that began and broke", c.malformed_frames),
            ("frames with a value out of range", c.out_of_range_frames),
            ("values clamped to ±1", c.clamped_values),
            ("frames of another bit count", c.bit_count_frames),
            ("frames before the start string", c.frames_before_start),
            ("start strings", c.starts),
            ("stop strings", c.stops),
            ("gaps of more than 3 periods", c.gaps),
            ("watchdog expiries", c.watchdog_expiries),
            ("frames from another host", c.foreign_frames),
            ("frames out of reach", c.unreachable),
            ("bytes from too many peers", c.peers_refused_bytes),
            ("plant values missing", c.plant_errors),
        ]
    }
}

/// The commanding host's frame rate and its jitter, over the frames applied.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameTiming {
    /// Intervals measured (frames − 1 of one session).
    pub intervals: u64,
    /// Mean interval (ms).
    pub mean_ms: f64,
    m2: f64,
    /// Longest interval (ms).
    pub max_ms: f64,
    /// The latest interval (ms).
    pub last_ms: f64,
}

impl FrameTiming {
    fn add(&mut self, ms: f64) {
        self.intervals += 1;
        let d = ms - self.mean_ms;
        self.mean_ms += d / self.intervals as f64;
        self.m2 += d * (ms - self.mean_ms);
        self.max_ms = self.max_ms.max(ms);
        self.last_ms = ms;
    }
    /// Frames per second (0 before two frames).
    pub fn rate_hz(&self) -> f64 {
        if self.intervals == 0 || self.mean_ms <= 0.0 {
            0.0
        } else {
            1000.0 / self.mean_ms
        }
    }
    /// Standard deviation of the interval (ms).
    pub fn jitter_ms(&self) -> f64 {
        if self.intervals < 2 {
            0.0
        } else {
            (self.m2 / (self.intervals - 1) as f64).sqrt()
        }
    }
}

/// The controller's state.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum State {
    /// No frame yet.
    Idle,
    /// Frames arrive.
    Running,
    /// The watchdog expired (held or parked).
    Lost,
    /// The stop string came (held or parked).
    Stopped,
    /// Shutting down: parking.
    Parking,
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::Idle => "idle",
            State::Running => "running",
            State::Lost => "lost",
            State::Stopped => "stopped",
            State::Parking => "parking",
        }
    }
}

#[derive(Clone, Debug, Default)]
struct PeerState {
    carry: Vec<u8>,
    /// The start string came (and no stop since).
    started: bool,
    /// A before-start violation was raised this session.
    warned: bool,
}

/// The output-string dialect: a controller that takes a motion program's output string.
pub struct OutputStringDialect {
    settings: OutputStringSettings,
    resolved: Resolved,
    framer: std::sync::Arc<Framer>,
    info: PlatformInfo,
    reach: Box<dyn Reach>,
    peers: BTreeMap<Peer, PeerState>,
    commander: Option<(Peer, Instant)>,
    last_frame: Option<Instant>,
    state: State,
    /// The latest applied axis values per channel (after clamping; NaN before the first).
    values: [f64; CHANNELS],
    plant_seen: bool,
    measured: Vec<f64>,
    timing: FrameTiming,
    out: Outbox,
    counters: OutputStringCounters,
}

impl OutputStringDialect {
    pub fn new(
        settings: OutputStringSettings,
        info: PlatformInfo,
        reach: Box<dyn Reach>,
    ) -> Result<OutputStringDialect, OutputStringSettingsError> {
        let resolved = settings.resolve(&info)?;
        let framer = std::sync::Arc::new(Framer::new(
            resolved.template.clone(),
            resolved.encoding,
            resolved.start.clone(),
            resolved.stop.clone(),
        ));
        Ok(OutputStringDialect {
            settings,
            resolved,
            framer,
            info,
            reach,
            peers: BTreeMap::new(),
            commander: None,
            last_frame: None,
            state: State::Idle,
            values: [f64::NAN; CHANNELS],
            plant_seen: false,
            measured: Vec::new(),
            timing: FrameTiming::default(),
            out: Outbox::default(),
            counters: OutputStringCounters::default(),
        })
    }

    pub fn resolved(&self) -> &Resolved {
        &self.resolved
    }
    pub fn counters(&self) -> &OutputStringCounters {
        &self.counters
    }
    pub fn timing(&self) -> &FrameTiming {
        &self.timing
    }
    pub fn state(&self) -> State {
        self.state
    }
    pub fn commander(&self) -> Option<Peer> {
        self.commander.map(|(p, _)| p)
    }
    /// The latest applied value of every channel (NaN: none yet, or not in the template).
    pub fn values(&self) -> &[f64; CHANNELS] {
        &self.values
    }

    fn watchdog_ns(&self) -> u64 {
        self.settings.watchdog_ms.saturating_mul(1_000_000)
    }

    fn set_state(&mut self, now: Instant, to: State) {
        if self.state != to {
            self.out.state(now, self.state.name(), to.name());
            self.state = to;
        }
    }

    fn park_demand(&mut self) {
        if self.info.park.len() == self.info.actuators.len() {
            self.out.demand(Demand {
                targets: self.info.park.clone(),
                drive: None,
            });
        }
    }

    /// The watchdog action, after the watchdog or the stop string: hold, or park.
    fn lose(&mut self, now: Instant, to: State) {
        self.commander = None;
        self.set_state(now, to);
        if self.settings.watchdog == WatchdogAction::Park {
            self.park_demand();
        }
    }

    fn peer(&mut self, now: Instant, peer: Peer, len: usize) -> bool {
        if self.peers.contains_key(&peer) {
            return true;
        }
        if self.peers.len() >= MAX_PEERS {
            bump(&mut self.out.stats.ignored_peers);
            self.counters.peers_refused_bytes =
                self.counters.peers_refused_bytes.saturating_add(len as u64);
            self.out.reject(
                now,
                peer,
                format!("{len} bytes dropped: more than {MAX_PEERS} peers"),
            );
            return false;
        }
        self.peers.insert(peer, PeerState::default());
        true
    }

    /// Scan bytes of `peer` (`end`: a datagram) and act on what they hold.
    fn input(&mut self, now: Instant, peer: Peer, data: &[u8], end: bool) {
        if !self.peer(now, peer, data.len()) {
            return;
        }
        let mut carry = match self.peers.get_mut(&peer) {
            Some(ps) if !end => std::mem::take(&mut ps.carry),
            _ => Vec::new(),
        };
        let framer = std::sync::Arc::clone(&self.framer);
        let mut skipped = 0u64;
        framer.scan(&mut carry, data, end, |item| match item {
            Item::Frame { raw, bytes } => self.on_frame(now, peer, &raw, bytes),
            Item::Start => self.on_start(now, peer),
            Item::Stop => self.on_stop(now, peer),
            Item::OtherWidth { width, bytes } => {
                bump(&mut self.counters.bit_count_frames);
                bump(&mut self.out.stats.decode_errors);
                let (lo, hi) = (width * 8 - 7, width * 8);
                let detail = format!(
                    "a whole frame with {width}-byte values ({lo}…{hi} bits): the host sends another bit count than the configured {} (ignored)",
                    self.resolved.encoding.bits
                );
                self.out
                    .violation(now, peer, Rule::BitCount, detail.clone(), bytes);
                self.out.reject(now, peer, detail);
            }
            Item::Broken { bytes } => {
                bump(&mut self.counters.malformed_frames);
                self.out.violation(
                    now,
                    peer,
                    Rule::MalformedFrame,
                    format!("a frame began and broke: {bytes:02x?}"),
                    bytes,
                );
            }
            Item::Skipped(n) => skipped += n as u64,
        });
        if skipped > 0 {
            self.out.stats.decode_errors = self.out.stats.decode_errors.saturating_add(skipped);
            self.counters.skipped_bytes = self.counters.skipped_bytes.saturating_add(skipped);
            self.out.reject(
                now,
                peer,
                format!("{skipped} bytes outside a frame skipped"),
            );
        }
        if let Some(ps) = self.peers.get_mut(&peer) {
            ps.carry = carry;
        }
    }

    fn on_start(&mut self, now: Instant, peer: Peer) {
        bump(&mut self.counters.starts);
        if let Some(ps) = self.peers.get_mut(&peer) {
            ps.started = true;
            ps.warned = false;
        }
        self.out
            .host_command(now, peer, "start", name_code("start"), vec![]);
    }

    fn on_stop(&mut self, now: Instant, peer: Peer) {
        bump(&mut self.counters.stops);
        if let Some(ps) = self.peers.get_mut(&peer) {
            ps.started = false;
            ps.warned = false;
        }
        self.out
            .host_command(now, peer, "stop", name_code("stop"), vec![]);
        if self.commander() == Some(peer) && self.state != State::Parking {
            self.last_frame = None;
            self.lose(now, State::Stopped);
        }
    }

    fn on_frame(&mut self, now: Instant, peer: Peer, raw: &[f64; CHANNELS], bytes: &[u8]) {
        bump(&mut self.out.stats.packets_in);
        bump(&mut self.counters.frames);
        if self.state == State::Parking {
            let r =
                crate::refusal::Refusal::<Rule>::plain((), "frame refused: shutting down".into());
            return self.out.refuse(now, peer, &[], &r);
        }
        if let Some((c, last)) = self.commander {
            if c != peer {
                if now.since(last) < self.watchdog_ns() {
                    bump(&mut self.counters.foreign_frames);
                    bump(&mut self.out.stats.ignored_peers);
                    self.out.violation(
                        now,
                        peer,
                        Rule::SingleHost,
                        format!("frame ignored: {c} is the commanding host"),
                        bytes,
                    );
                    return;
                }
                self.commander = None;
            }
        }
        if !self.resolved.start.is_empty() {
            let refuse = self.settings.before_start == BeforeStart::Refuse;
            if let Some(ps) = self.peers.get_mut(&peer) {
                if !ps.started {
                    bump(&mut self.counters.frames_before_start);
                    let warn = !ps.warned;
                    ps.warned = true;
                    if warn {
                        let what = if refuse { "refused" } else { "applied" };
                        self.out.violation(
                            now,
                            peer,
                            Rule::BeforeStart,
                            format!("a frame before the start string ({what}; counted, reported once per session)"),
                            bytes,
                        );
                    }
                    if refuse {
                        bump(&mut self.out.stats.refused_commands);
                        self.out
                            .reject(now, peer, "frame before the start string refused".into());
                        return;
                    }
                }
            }
        }
        let Some(values) = self.values_of(now, peer, raw, bytes) else {
            return;
        };
        let targets = match self.targets_of(&values) {
            Ok(t) => t,
            Err(why) => {
                bump(&mut self.counters.unreachable);
                bump(&mut self.out.stats.refused_commands);
                self.out.reject(now, peer, format!("frame refused: {why}"));
                return;
            }
        };
        if let Some(last) = self.last_frame.filter(|_| self.commander() == Some(peer)) {
            let ms = now.since(last) as f64 * 1e-6;
            self.timing.add(ms);
            if ms > GAP_PERIODS * self.settings.period_ms {
                bump(&mut self.counters.gaps);
                self.out.violation(
                    now,
                    peer,
                    Rule::Gap,
                    format!(
                        "{ms:.3} ms since the last frame; the output period is {} ms",
                        self.settings.period_ms
                    ),
                    &[],
                );
            }
        }
        if self.commander.is_none() {
            self.timing = FrameTiming::default();
        }
        self.commander = Some((peer, now));
        self.last_frame = Some(now);
        self.set_state(now, State::Running);
        bump(&mut self.counters.applied);
        let recorded: Vec<f64> = self
            .resolved
            .template
            .channels()
            .map(|c| values[c.index()])
            .collect();
        self.values = values;
        self.out
            .host_command(now, peer, "frame", name_code("frame"), recorded);
        self.out.demand(Demand {
            targets,
            drive: None,
        });
    }

    /// The axis values of a frame, or `None` (counted) when one is beyond its range and the
    /// setting refuses it.
    fn values_of(
        &mut self,
        now: Instant,
        peer: Peer,
        raw: &[f64; CHANNELS],
        bytes: &[u8],
    ) -> Option<[f64; CHANNELS]> {
        let enc = self.resolved.encoding;
        let max = enc.max_raw();
        let mut values = [f64::NAN; CHANNELS];
        let mut beyond: Option<String> = None;
        let mut clamped = 0u64;
        for ch in self.resolved.template.channels() {
            let r = raw[ch.index()];
            let v = enc.value(r);
            let over_bits = !(0.0..=max).contains(&r);
            if over_bits || !(-1.0..=1.0).contains(&v) {
                if beyond.is_none() {
                    beyond = Some(if over_bits {
                        let hint = match bits_for(r) {
                            Some(b) => {
                                format!(" (it takes {b} bits: does the host send {b}-bit output?)")
                            }
                            None => String::new(),
                        };
                        format!(
                            "<{ch}> is {r}, beyond the {max} that {} bits hold{hint}",
                            enc.bits
                        )
                    } else {
                        format!("<{ch}> is {r}, which is {v:.6}, beyond ±1")
                    });
                }
                clamped += 1;
                values[ch.index()] = v.clamp(-1.0, 1.0);
            } else {
                values[ch.index()] = v;
            }
        }
        if let Some(detail) = beyond {
            match self.settings.beyond_range {
                BeyondRange::Refuse => {
                    bump(&mut self.counters.out_of_range_frames);
                    bump(&mut self.out.stats.refused_commands);
                    self.out.violation(
                        now,
                        peer,
                        Rule::OutOfRange,
                        format!("frame refused: {detail}"),
                        bytes,
                    );
                    self.out.reject(now, peer, detail);
                    return None;
                }
                BeyondRange::Clamp => {
                    self.counters.clamped_values =
                        self.counters.clamped_values.saturating_add(clamped);
                    self.out.violation(
                        now,
                        peer,
                        Rule::OutOfRange,
                        format!("clamped to ±1: {detail}"),
                        bytes,
                    );
                }
            }
        }
        Some(values)
    }

    /// The actuator targets of axis values.
    fn targets_of(&self, values: &[f64; CHANNELS]) -> Result<Vec<f64>, String> {
        let maps = || {
            self.resolved
                .channels
                .iter()
                .enumerate()
                .filter_map(|(i, m)| m.map(|m| (i, m)))
        };
        let targets = if self.resolved.pose {
            let mut pose: Pose = [0.0; 6];
            for (i, m) in maps() {
                if let Meaning::Pose { index, .. } = m.meaning {
                    pose[index] = m.position(m.shaped(values[i]));
                }
            }
            self.reach.inverse(&pose).map_err(|e| e.to_string())?
        } else {
            let mut t = self.info.neutral.clone();
            t.resize(self.info.actuators.len(), 0.0);
            for (i, m) in maps() {
                if let Meaning::Actuator { index, .. } = m.meaning {
                    t[index] = m.position(m.shaped(values[i]));
                }
            }
            t
        };
        self.reach
            .check_targets(&targets)
            .map_err(|e| e.to_string())?;
        Ok(targets)
    }

    fn park_tolerance(&self, i: usize) -> f64 {
        let a = &self.info.actuators[i];
        0.01 * (a.max - a.min).abs()
    }
}

impl OutputStringDialect {
    /// The latest frame applied, axis by axis, and the frames' rate ([`Dialect::decoded`]).
    pub fn decoded_view(&self) -> Decoded {
        let enc = self.resolved.encoding;
        let axes = self
            .resolved
            .template
            .channels()
            .filter_map(|c| {
                let map = self.resolved.channels[c.index()]?;
                let value = self.values[c.index()];
                let fraction = map.shaped(value);
                let (meaning, index, name) = match map.meaning {
                    Meaning::Actuator { index, .. } => {
                        ("actuator", index + 1, format!("actuator {}", index + 1))
                    }
                    Meaning::Pose { index, .. } => {
                        ("pose", index, POSE_AXIS_NAMES[index].to_string())
                    }
                };
                Some(DecodedAxis {
                    channel: c.to_string(),
                    raw: if value.is_finite() {
                        enc.raw(value)
                    } else {
                        f64::NAN
                    },
                    value,
                    meaning,
                    index,
                    name,
                    fraction,
                    target: map.position(fraction),
                })
            })
            .collect();
        let t = &self.timing;
        Decoded {
            axes,
            rate_hz: t.rate_hz(),
            period_ms: self.settings.period_ms,
            jitter_ms: t.jitter_ms(),
            max_interval_ms: t.max_ms,
            last_interval_ms: t.last_ms,
            intervals: t.intervals,
            counters: self.counters.named().to_vec(),
        }
    }
}

/// The channel names of a template in order, for the live view and the recorder's header.
pub fn channel_names(resolved: &Resolved) -> Vec<String> {
    resolved
        .template
        .channels()
        .map(|c: Channel| c.to_string())
        .collect()
}

impl Dialect for OutputStringDialect {
    fn name(&self) -> &'static str {
        "output-string"
    }

    fn decoded(&self) -> Option<Decoded> {
        Some(self.decoded_view())
    }

    /// One datagram holds whole frames (a frame cut at its end is broken); a template without
    /// text between its values is exactly one frame per datagram.
    fn handle_datagram(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        if self.resolved.frames_streams() || self.resolved.encoding.output != OutputType::Binary {
            return self.input(now, peer, data, true);
        }
        if !self.peer(now, peer, data.len()) {
            return;
        }
        let w = self.resolved.encoding.width();
        let fits = |w: usize| self.framer.binary_len(w) == data.len();
        if fits(w) {
            self.input(now, peer, data, true);
        } else if let Some(other) = (1..=4).find(|&x| x != w && fits(x)) {
            bump(&mut self.counters.bit_count_frames);
            bump(&mut self.out.stats.decode_errors);
            let detail = format!(
                "a datagram of {} bytes is a frame of {other}-byte values: the host sends another bit count than the configured {} (ignored)",
                data.len(),
                self.resolved.encoding.bits
            );
            self.out
                .violation(now, peer, Rule::BitCount, detail.clone(), data);
            self.out.reject(now, peer, detail);
        } else {
            bump(&mut self.counters.malformed_frames);
            bump(&mut self.out.stats.decode_errors);
            self.counters.skipped_bytes = self
                .counters
                .skipped_bytes
                .saturating_add(data.len() as u64);
            self.out.violation(
                now,
                peer,
                Rule::MalformedFrame,
                format!(
                    "a datagram of {} bytes; a frame is {}",
                    data.len(),
                    self.framer.binary_len(w)
                ),
                data,
            );
        }
    }

    fn handle_stream(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        self.input(now, peer, data, false);
    }

    fn handle_disconnect(&mut self, now: Instant, peer: Peer) {
        self.peers.remove(&peer);
        // The watchdog decides what the platform does; the host may come back.
        if self.commander() == Some(peer) {
            self.commander = None;
        }
        let _ = now;
    }

    fn handle_plant(&mut self, _now: Instant, plant: &PlantState) {
        self.plant_seen = true;
        let n = self.info.actuators.len();
        self.measured.resize(n, f64::NAN);
        for i in 0..n {
            match plant.measured.get(i).copied().filter(|v| v.is_finite()) {
                Some(v) => self.measured[i] = v,
                None => bump(&mut self.counters.plant_errors),
            }
        }
    }

    fn handle_timeout(&mut self, now: Instant) {
        if let (State::Running, Some(last)) = (self.state, self.last_frame) {
            if now.since(last) >= self.watchdog_ns() {
                bump(&mut self.counters.watchdog_expiries);
                self.last_frame = None;
                self.lose(now, State::Lost);
            }
        }
    }

    fn poll_timeout(&self) -> Option<Instant> {
        match (self.state, self.last_frame) {
            (State::Running, Some(last)) => Some(last.add_nanos(self.watchdog_ns())),
            _ => None,
        }
    }

    outbox_polls!(out);

    fn shutdown(&mut self, now: Instant) {
        if self.state == State::Parking {
            return;
        }
        self.commander = None;
        self.last_frame = None;
        self.set_state(now, State::Parking);
        self.park_demand();
    }

    fn is_parked(&self) -> bool {
        if self.state != State::Parking {
            return false;
        }
        if !self.plant_seen || self.info.park.len() != self.info.actuators.len() {
            return true;
        }
        (0..self.info.actuators.len()).all(|i| {
            (self.measured.get(i).copied().unwrap_or(f64::NAN) - self.info.park[i]).abs()
                <= self.park_tolerance(i)
        })
    }

    fn peer_class(&self, peer: &Peer) -> PeerClass {
        if self.commander() == Some(*peer) {
            PeerClass::Commander
        } else if peer.is_stream() {
            PeerClass::Host
        } else {
            PeerClass::Stranger
        }
    }
}
