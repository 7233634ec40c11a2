//! The Moog 6DOF2000E base as a sans-IO state machine. Spec: `protocol/moog-6dof2000e.md`.
//!
//! By concern: `intake` (who is answered and how: the owner, strays, malformed datagrams,
//! the command rate), `commands` (dispatch and the commands that change state), `follow`
//! (NEW POSITION while engaged: the envelope and step checks), `motion` (the ramps, the
//! watchdog, the fault levels). This file: the types, the shared helpers and the
//! [`Dialect`] implementation.

mod commands;
mod follow;
mod intake;
mod motion;

use motion::Ramp;

use super::frame::{moog_to_vmp, vmp_to_moog};
use super::settings::{CommandMode, MoogSettings, RangeFaultAction};
use super::wire::{
    dof, fault, io, parse_command, status, Command, Feedback, MachineState, Mcw, WireError,
};
use crate::outbox::{bump, outbox_polls, Outbox};
use crate::refusal::rules;
use crate::token::ReplyBudget;
use crate::{
    actuator_flags, ActuatorKind, Demand, Dialect, Instant, Peer, PlantState, PlatformInfo, Reach,
};

rules! {
    /// Host conformance rules of the Moog dialect (`protocol/moog-6dof2000e.md` §13); the wire
    /// names are stable.
    pub enum Rule {
        /// A datagram that is not a 32-byte command packet.
        MalformedDatagram = "malformed_datagram",
        /// A command word the base does not know.
        UnknownCommand = "unknown_command",
        /// The spare word of a command is not 0.
        SpareNotZero = "spare_not_zero",
        /// A command that is not valid in the current state.
        InvalidInState = "invalid_in_state",
        /// ENGAGE or START without a DOF MODE or LENGTH MODE command since power-up.
        ModeNotSelected = "mode_not_selected",
        /// ENGAGE with a position that is not neutral (START: not neutral except heave, or
        /// heave outside the stroke).
        EngageNotNeutral = "engage_not_neutral",
        /// ENGAGE or START while a fault bit is latched (when refused, see
        /// `refuse_engage_with_fault`).
        EngageWithFaultLatched = "engage_with_fault_latched",
        /// The position words changed between ENGAGE/START and ENGAGED.
        PositionChangedBeforeEngaged = "position_changed_before_engaged",
        /// The measured command rate is outside the expected rate ± tolerance.
        CommandRate = "command_rate",
        /// A change between two commands larger than the base accepts in one frame.
        StepTooLarge = "step_too_large",
        /// A command outside the published envelope or the platform's reach.
        OutOfEnvelope = "out_of_envelope",
        /// A NaN or infinite value in a command that is followed.
        NotFinite = "not_finite",
    }
}

/// A refused command: the fault bit it latches, the rule it broke and why (the base answers
/// every datagram with its feedback, refused or not).
type Refusal = crate::refusal::Refusal<Rule>;

/// A refused out-of-range command (ENGAGED): latches `bit`.
fn range(bit: u32, rule: Rule, detail: String) -> Refusal {
    Refusal::latching(bit, rule, (), detail)
}

/// The six degrees of freedom in packet order, for messages.
const DOF_NAMES: [&str; 6] = ["roll", "pitch", "heave", "surge", "yaw", "lateral"];

/// A command-rate window is restarted after a gap this long (ns).
const RATE_GAP_NS: u64 = 1_000_000_000;

/// What a ramp does when it ends.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Goal {
    /// Power-up homing: POWER UP → IDLE.
    Home,
    /// STANDBY → ENGAGED.
    Rise,
    /// PARKING → IDLE.
    Park,
    /// FAULT 1 → IDLE; FAULT 2 stays (RESET).
    FaultPark,
    /// DISABLED stays.
    DisablePark,
}

fn secs_to_ns(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).round() as u64
    } else {
        0
    }
}

/// The Moog 6DOF2000E dialect: see the module documentation and the spec.
pub struct MoogDialect {
    s: MoogSettings,
    info: PlatformInfo,
    reach: Box<dyn Reach>,
    state: MachineState,
    mode: CommandMode,
    faults: u32,
    low_limit_disabled: bool,
    /// The latest plant snapshot with finite positions, once one came.
    plant: Option<PlantState>,
    plant_errors: u64,
    setpoint: Vec<f64>,
    at_home: bool,
    ramp: Option<Ramp>,
    booted: bool,
    owner: Option<Peer>,
    owner_last: Instant,
    last_cmd: Option<Instant>,
    held: [f32; 6],
    last_accepted: [f64; 6],
    mode_selected: bool,
    ever_engaged: bool,
    shutting_down: bool,
    rate_start: Option<Instant>,
    rate_count: u32,
    /// A RESET came in FAULT 2 while the fault park was still running: applied when it ends
    /// (§6, note ³).
    reset_pending: bool,
    /// Answers to the commanding host's malformed datagrams left ([`MALFORMED_REPLY_BURST`]).
    malformed_budget: ReplyBudget,
    out: Outbox,
}

/// The commanding host's malformed datagrams are answered (as the real base does) at most this
/// many at once …
pub const MALFORMED_REPLY_BURST: f64 = 240.0;
/// … refilled at this many per second (four times the 60 Hz frame rate).
pub const MALFORMED_REPLY_RATE_HZ: f64 = 240.0;

impl MoogDialect {
    /// A base at POWER UP. Unusable numbers in `settings` are replaced by their defaults (call
    /// [`MoogSettings::validate`] first to report them). The first call with a time (any
    /// `handle_*`) starts the power-up homing from where the plant is (its measured positions,
    /// clamped into the actuator limits, if a [`PlantState`] with finite positions came first,
    /// else `info.neutral`, where vmp's physics starts) to `info.park`.
    pub fn new(settings: MoogSettings, info: PlatformInfo, reach: Box<dyn Reach>) -> MoogDialect {
        let s = settings.sanitized();
        let mode = s.power_up_mode;
        let setpoint = info.neutral.clone();
        MoogDialect {
            s,
            info,
            reach,
            state: MachineState::PowerUp,
            mode,
            faults: 0,
            low_limit_disabled: false,
            plant: None,
            plant_errors: 0,
            setpoint,
            at_home: false,
            ramp: None,
            booted: false,
            owner: None,
            owner_last: Instant::ZERO,
            last_cmd: None,
            held: [0.0; 6],
            last_accepted: [0.0; 6],
            mode_selected: false,
            ever_engaged: false,
            shutting_down: false,
            rate_start: None,
            rate_count: 0,
            reset_pending: false,
            malformed_budget: ReplyBudget::full(Instant::ZERO, MALFORMED_REPLY_BURST),
            out: Outbox::default(),
        }
    }

    pub fn state(&self) -> MachineState {
        self.state
    }
    /// The latched fault word.
    pub fn faults(&self) -> u32 {
        self.faults
    }
    pub fn mode(&self) -> CommandMode {
        self.mode
    }
    /// The actuator targets last demanded.
    pub fn setpoint(&self) -> &[f64] {
        &self.setpoint
    }
    /// The commanding host, once one has claimed the base.
    pub fn owner(&self) -> Option<Peer> {
        self.owner
    }
    pub fn settings(&self) -> &MoogSettings {
        &self.s
    }

    /// Plant snapshots ignored because a measured position was NaN or infinite (the previous
    /// snapshot was kept).
    pub fn plant_errors(&self) -> u64 {
        self.plant_errors
    }

    /// The operator's restart (the daemon's equivalent of cycling the base's power): leaves
    /// DISABLED or FAULT 3, clears every latched fault and the commanding host, and homes to
    /// park again through POWER UP, from where the plant is (its measured positions, clamped
    /// into the actuator limits; the last setpoint if the plant reports none).
    pub fn restart(&mut self, now: Instant) {
        self.booted = true;
        if let Some(m) = self.measured_in_limits() {
            self.setpoint = m;
        }
        self.faults = 0;
        self.owner = None;
        self.last_cmd = None;
        self.mode = self.s.power_up_mode;
        self.mode_selected = false;
        self.low_limit_disabled = false;
        self.rate_start = None;
        self.set_state(now, MachineState::PowerUp);
        let from = self.setpoint.clone();
        let to = self.info.park.clone();
        self.start_ramp(now, from, to, self.s.power_up_s, Goal::Home);
    }

    /// The feedback packet the base would send now.
    pub fn feedback(&self) -> Feedback {
        let empty = PlantState::default();
        let plant = self.plant.as_ref().unwrap_or(&empty);
        let values: [f64; 6] = match self.mode {
            CommandMode::Length => {
                std::array::from_fn(
                    |i| match (plant.measured.get(i), self.info.actuators.get(i)) {
                        (Some(m), Some(a)) => m - (a.min + a.max) / 2.0,
                        _ => 0.0,
                    },
                )
            }
            CommandMode::Dof | CommandMode::Mda => vmp_to_moog(&plant.pose, self.s.heave_neutral()),
        };
        let mode_bits = match self.mode {
            CommandMode::Length => status::MODE_LENGTH,
            CommandMode::Dof => status::MODE_DOF,
            CommandMode::Mda => status::MODE_MDA,
        };
        let mut iow = io::DRIVE_BUS_SENSE;
        if self.ramp.is_some() || self.state == MachineState::Engaged {
            iow |= io::AMPLIFIER_ENABLE;
        }
        if self.at_home {
            iow |= io::BASE_AT_HOME;
        }
        if self.low_limit_disabled {
            iow |= io::LIMIT_SHUNT;
        }
        if plant
            .flags
            .iter()
            .any(|f| f & actuator_flags::AT_END_STOP != 0)
        {
            iow |= io::LIMIT_SWITCH_SENSE;
        }
        Feedback {
            faults: self.faults,
            io: iow,
            status: self.state.code() | mode_bits,
            values: values.map(|v| v as f32),
            spare: 0,
        }
    }

    fn n(&self) -> usize {
        self.info.actuators.len()
    }

    /// Where the plant is, as a start for a ramp or a drives-off demand: the measured positions
    /// (finite, `handle_plant` keeps no others) clamped into the actuator limits, or `None` when
    /// the plant reports no positions for the actuators.
    fn measured_in_limits(&self) -> Option<Vec<f64>> {
        let plant = self.plant.as_ref()?;
        if plant.measured.len() != self.n() {
            return None;
        }
        let clamped = plant
            .measured
            .iter()
            .zip(&self.info.actuators)
            .map(|(m, a)| m.max(a.min).min(a.max))
            .collect();
        Some(clamped)
    }

    fn boot(&mut self, now: Instant) {
        if self.booted {
            return;
        }
        self.booted = true;
        let from = self
            .measured_in_limits()
            .unwrap_or_else(|| self.info.neutral.clone());
        self.setpoint = from.clone();
        let to = self.info.park.clone();
        self.start_ramp(now, from, to, self.s.power_up_s, Goal::Home);
    }

    fn set_state(&mut self, now: Instant, to: MachineState) {
        if to != MachineState::Fault2 {
            self.reset_pending = false;
        }
        if self.state != to {
            self.out.state(now, self.state.name(), to.name());
            self.state = to;
        }
    }

    fn latch(&mut self, now: Instant, bit: u32, detail: String) {
        if self.faults & bit == 0 {
            self.out.fault(now, fault::name(bit), detail);
        }
        self.faults |= bit;
    }

    /// Refuse a command: latch the refusal's fault, count it, report its rule and `Rejected`.
    fn refuse(&mut self, now: Instant, peer: Peer, data: &[u8], r: Refusal) {
        if let Some(bit) = r.fault {
            self.latch(now, bit, r.detail.clone());
        }
        self.out.refuse(now, peer, data, &r);
    }

    fn invalid(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        let detail = format!("{} is not valid in {}", cmd.mcw, self.state.name());
        let r = Refusal::broken(Rule::InvalidInState, (), detail);
        self.refuse(now, peer, data, r);
    }

    /// An accepted command, labelled with its motion command word.
    fn accept(&mut self, now: Instant, peer: Peer, cmd: &Command) {
        let values = cmd.values.iter().map(|v| f64::from(*v)).collect();
        self.out
            .host_command(now, peer, cmd.mcw.name(), u32::from(cmd.mcw), values);
    }

    fn push_demand(&mut self, targets: Vec<f64>, drive: Option<Vec<f64>>) {
        self.setpoint = targets.clone();
        self.out.demand(Demand { targets, drive });
    }
}

impl Dialect for MoogDialect {
    fn name(&self) -> &'static str {
        "moog-6dof2000e"
    }

    fn handle_datagram(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        self.boot(now);
        self.out.stats.packets_in += 1;
        if let Some(owner) = self.owner {
            if owner != peer {
                if now.since(self.owner_last) >= secs_to_ns(self.s.owner_timeout_s) {
                    self.owner = None;
                } else {
                    self.out.stats.ignored_peers += 1;
                    self.out
                        .reject(now, peer, format!("{owner} is the commanding host"));
                    return;
                }
            }
        }
        let parsed = parse_command(data);
        let valid = matches!(&parsed, Ok(c) if !matches!(c.mcw, Mcw::Unknown(_)));
        if !valid && self.owner != Some(peer) {
            // Not a command, from a source that does not command (§12): counted and logged,
            // never latched (it must not lock a host out) and never answered (no reflection).
            return self.stray(now, peer, &parsed);
        }
        if self.state == MachineState::Disabled {
            if valid {
                self.claim(now, peer);
            }
            let r = Refusal::plain((), "base is DISABLED: datagram ignored".into());
            self.refuse(now, peer, data, r);
            if self.s.disabled_answers {
                self.reply(peer);
            }
            return;
        }
        let cmd = match parsed {
            Ok(c) => c,
            Err(e) => {
                self.out.stats.decode_errors += 1;
                let detail = e.to_string();
                self.latch(now, fault::INVALID_FRAME, detail.clone());
                let rule = Rule::MalformedDatagram;
                self.out.violation(now, peer, rule, detail.clone(), data);
                self.out.reject(now, peer, detail);
                self.reply_malformed(now, peer);
                return;
            }
        };
        if let Mcw::Unknown(v) = cmd.mcw {
            let detail = format!("unknown command word {v}");
            let r = Refusal::latching(fault::INVALID_FRAME, Rule::UnknownCommand, (), detail);
            self.refuse(now, peer, data, r);
            self.reply_malformed(now, peer);
            return;
        }
        if cmd.spare != 0 {
            let detail = format!("spare word is 0x{:08x}", cmd.spare);
            self.out
                .violation(now, peer, Rule::SpareNotZero, detail, data);
        }
        self.claim(now, peer);
        self.check_rate(now, peer, data);
        self.last_cmd = Some(now);
        self.dispatch(now, peer, &cmd, data);
        self.reply(peer);
    }

    fn handle_stream(&mut self, now: Instant, peer: Peer, _data: &[u8]) {
        self.boot(now);
        self.out.stats.packets_in += 1;
        self.out.stats.decode_errors += 1;
        self.out
            .reject(now, peer, "the Moog 6DOF2000E interface is UDP only".into());
    }

    fn handle_disconnect(&mut self, _now: Instant, _peer: Peer) {}

    fn peer_class(&self, peer: &Peer) -> crate::PeerClass {
        if self.owner == Some(*peer) {
            crate::PeerClass::Commander
        } else {
            crate::PeerClass::Stranger
        }
    }

    fn handle_plant(&mut self, now: Instant, plant: &PlantState) {
        if plant.measured.iter().any(|m| !m.is_finite()) {
            // A plant that reports garbage positions: counted, the previous snapshot stays.
            self.plant_errors = self.plant_errors.saturating_add(1);
            self.boot(now);
            return;
        }
        self.plant = Some(plant.clone());
        self.boot(now);
        if self.s.limit_switch_fault && self.state == MachineState::Engaged {
            if let Some(i) = plant
                .flags
                .iter()
                .position(|f| f & actuator_flags::AT_END_STOP != 0)
            {
                self.enter_fault3(now, format!("actuator {} at its end stop", i + 1));
            }
        }
    }

    fn handle_timeout(&mut self, now: Instant) {
        self.boot(now);
        if let Some(deadline) = self.watchdog_deadline() {
            if now >= deadline {
                let silent = self.last_cmd.map(|t| now.since(t)).unwrap_or(0);
                self.latch(
                    now,
                    fault::WATCHDOG,
                    format!("no command for {:.3} s", silent as f64 * 1e-9),
                );
                self.enter_fault_park(now, MachineState::Fault2);
            }
        }
        self.tick(now);
    }

    fn poll_timeout(&self) -> Option<Instant> {
        if !self.booted {
            return Some(Instant::ZERO);
        }
        let ramp = self.ramp.as_ref().map(|r| r.next);
        match (ramp, self.watchdog_deadline()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    outbox_polls!(out);

    fn shutdown(&mut self, now: Instant) {
        self.boot(now);
        self.shutting_down = true;
        if matches!(self.state, MachineState::Engaged | MachineState::Standby) {
            self.set_state(now, MachineState::Parking);
            self.park_to(now, Goal::Park);
        }
    }

    fn restart(&mut self, now: Instant) -> bool {
        MoogDialect::restart(self, now);
        true
    }

    fn is_parked(&self) -> bool {
        if !self.ever_engaged {
            return true;
        }
        self.ramp.is_none() && (self.at_home || self.state == MachineState::Fault3)
    }
}
