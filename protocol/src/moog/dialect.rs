//! The Moog 6DOF2000E base as a sans-IO state machine. Spec: `protocol/moog-6dof2000e.md`.

use std::collections::VecDeque;

use super::frame::{moog_to_vmp, vmp_to_moog};
use super::settings::{CommandMode, MoogSettings, RangeFaultAction};
use super::wire::{dof, fault, io, parse_command, status, Command, Feedback, MachineState, Mcw};
use crate::{
    actuator_flags, ActuatorKind, Demand, Dialect, Event, Instant, Peer, PlantState, PlatformInfo,
    Reach, Stats, Transmit,
};

/// Rule names of the host conformance report (`Event::Violation::rule`). Stable.
pub mod rule {
    /// A datagram that is not a 32-byte command packet.
    pub const MALFORMED_DATAGRAM: &str = "malformed_datagram";
    /// A command word the base does not know.
    pub const UNKNOWN_COMMAND: &str = "unknown_command";
    /// The spare word of a command is not 0.
    pub const SPARE_NOT_ZERO: &str = "spare_not_zero";
    /// A command that is not valid in the current state.
    pub const INVALID_IN_STATE: &str = "invalid_in_state";
    /// ENGAGE or START without a DOF MODE or LENGTH MODE command since power-up.
    pub const MODE_NOT_SELECTED: &str = "mode_not_selected";
    /// ENGAGE with a position that is not neutral (START: not neutral except heave, or heave
    /// outside the stroke).
    pub const ENGAGE_NOT_NEUTRAL: &str = "engage_not_neutral";
    /// ENGAGE or START while a fault bit is latched (when refused, see
    /// `refuse_engage_with_fault`).
    pub const ENGAGE_WITH_FAULT_LATCHED: &str = "engage_with_fault_latched";
    /// The position words changed between ENGAGE/START and ENGAGED.
    pub const POSITION_CHANGED_BEFORE_ENGAGED: &str = "position_changed_before_engaged";
    /// The measured command rate is outside the expected rate ± tolerance.
    pub const COMMAND_RATE: &str = "command_rate";
    /// A change between two commands larger than the base accepts in one frame.
    pub const STEP_TOO_LARGE: &str = "step_too_large";
    /// A command outside the published envelope or the platform's reach.
    pub const OUT_OF_ENVELOPE: &str = "out_of_envelope";
    /// A NaN or infinite value in a command that is followed.
    pub const NOT_FINITE: &str = "not_finite";

    /// Every rule, for the report's index.
    pub const ALL: [&str; 12] = [
        MALFORMED_DATAGRAM,
        UNKNOWN_COMMAND,
        SPARE_NOT_ZERO,
        INVALID_IN_STATE,
        MODE_NOT_SELECTED,
        ENGAGE_NOT_NEUTRAL,
        ENGAGE_WITH_FAULT_LATCHED,
        POSITION_CHANGED_BEFORE_ENGAGED,
        COMMAND_RATE,
        STEP_TOO_LARGE,
        OUT_OF_ENVELOPE,
        NOT_FINITE,
    ];
}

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

#[derive(Clone, Debug)]
struct Ramp {
    from: Vec<f64>,
    to: Vec<f64>,
    start: Instant,
    dur: u64,
    next: Instant,
    goal: Goal,
    /// The ramp starts where the plant is (a homing: power-up, restart): at its first demand,
    /// `from` is taken again from the plant's latest measured positions (if it reports them),
    /// so the first demand is where the plant is then, not where it was when the ramp started.
    from_plant: bool,
}

/// Quintic minimum-jerk profile: 0 → 1 with zero speed and acceleration at both ends.
fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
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
    plant: PlantState,
    have_plant: bool,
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
    transmits: VecDeque<Transmit>,
    demand: Option<Demand>,
    events: VecDeque<Event>,
    stats: Stats,
}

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
            plant: PlantState::default(),
            have_plant: false,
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
            transmits: VecDeque::new(),
            demand: None,
            events: VecDeque::new(),
            stats: Stats::default(),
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
        let values: [f64; 6] = match self.mode {
            CommandMode::Length => std::array::from_fn(|i| {
                match (self.plant.measured.get(i), self.info.actuators.get(i)) {
                    (Some(m), Some(a)) => m - (a.min + a.max) / 2.0,
                    _ => 0.0,
                }
            }),
            CommandMode::Dof | CommandMode::Mda => {
                vmp_to_moog(&self.plant.pose, self.s.heave_neutral())
            }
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
        if self
            .plant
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
        if !self.have_plant || self.plant.measured.len() != self.n() {
            return None;
        }
        let clamped = self
            .plant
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
        if self.state != to {
            self.events.push_back(Event::State {
                at: now,
                from: self.state.name(),
                to: to.name(),
            });
            self.state = to;
        }
    }

    fn latch(&mut self, now: Instant, bit: u32, detail: String) {
        if self.faults & bit == 0 {
            self.events.push_back(Event::Fault {
                at: now,
                name: fault::name(bit),
                detail,
            });
        }
        self.faults |= bit;
    }

    fn violation(
        &mut self,
        now: Instant,
        peer: Peer,
        rule: &'static str,
        detail: String,
        data: &[u8],
    ) {
        self.stats.violations += 1;
        self.events.push_back(Event::Violation {
            at: now,
            peer,
            rule,
            detail,
            bytes: data.to_vec(),
        });
    }

    fn reject(&mut self, now: Instant, peer: Peer, reason: String) {
        self.events.push_back(Event::Rejected {
            at: now,
            peer,
            reason,
        });
    }

    /// A command refused: counted, `Rejected`, and a violation when `rule` is given.
    fn refuse(
        &mut self,
        now: Instant,
        peer: Peer,
        data: &[u8],
        rule: Option<&'static str>,
        detail: String,
    ) {
        self.stats.refused_commands += 1;
        if let Some(rule) = rule {
            self.violation(now, peer, rule, detail.clone(), data);
        }
        self.reject(now, peer, detail);
    }

    fn invalid(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        let detail = format!("{} is not valid in {}", cmd.mcw, self.state.name());
        self.refuse(now, peer, data, Some(rule::INVALID_IN_STATE), detail);
    }

    fn accept(&mut self, now: Instant, peer: Peer, cmd: &Command) {
        self.events.push_back(Event::HostCommand {
            at: now,
            peer,
            kind: cmd.mcw.name(),
            values: cmd.values.iter().map(|v| f64::from(*v)).collect(),
        });
    }

    fn push_demand(&mut self, targets: Vec<f64>, drive: Option<Vec<f64>>) {
        self.setpoint = targets.clone();
        self.demand = Some(Demand { targets, drive });
    }

    fn ramp_period(&self) -> u64 {
        ((1e9 / self.s.ramp_rate_hz).round() as u64).max(1)
    }

    fn start_ramp(&mut self, now: Instant, from: Vec<f64>, to: Vec<f64>, dur_s: f64, goal: Goal) {
        self.at_home = false;
        let dur = secs_to_ns(dur_s);
        if dur == 0 {
            self.ramp = None;
            self.push_demand(to, None);
            self.finish(now, goal);
            return;
        }
        let next = now.add_nanos(self.ramp_period().min(dur));
        self.ramp = Some(Ramp {
            from,
            to,
            start: now,
            dur,
            next,
            goal,
            // The power-up homing and the restart's homing are the ramps from the plant.
            from_plant: goal == Goal::Home,
        });
    }

    fn tick(&mut self, now: Instant) {
        let Some(r) = self.ramp.as_ref() else {
            return;
        };
        if now < r.next {
            return;
        }
        if r.from_plant {
            // First demand of a ramp from the plant: start where the plant is now.
            let from = self.measured_in_limits();
            if let Some(r) = self.ramp.as_mut() {
                if let Some(m) = from {
                    r.from = m;
                }
                r.from_plant = false;
            }
        }
        let Some(r) = self.ramp.as_ref() else {
            return;
        };
        let elapsed = now.since(r.start).min(r.dur);
        let k = smooth(elapsed as f64 / r.dur as f64);
        let targets: Vec<f64> = r
            .from
            .iter()
            .zip(&r.to)
            .map(|(a, b)| a + (b - a) * k)
            .collect();
        let done = elapsed >= r.dur;
        let goal = r.goal;
        let period = self.ramp_period();
        let (start, dur) = (r.start, r.dur);
        self.push_demand(targets, None);
        if done {
            self.ramp = None;
            self.finish(now, goal);
        } else if let Some(r) = self.ramp.as_mut() {
            let steps = elapsed / period + 1;
            r.next = start.add_nanos(steps.saturating_mul(period).min(dur));
        }
    }

    fn finish(&mut self, now: Instant, goal: Goal) {
        match goal {
            Goal::Home => {
                self.at_home = true;
                if self.state == MachineState::PowerUp {
                    self.set_state(now, MachineState::Idle);
                }
            }
            Goal::Rise => {
                if self.state == MachineState::Standby {
                    self.last_accepted = self.held.map(f64::from);
                    self.set_state(now, MachineState::Engaged);
                }
            }
            Goal::Park => {
                self.at_home = true;
                if self.state == MachineState::Parking {
                    self.set_state(now, MachineState::Idle);
                }
            }
            Goal::FaultPark => {
                self.at_home = true;
                if self.state == MachineState::Fault1 {
                    self.set_state(now, MachineState::Idle);
                }
            }
            Goal::DisablePark => self.at_home = true,
        }
    }

    fn park_to(&mut self, now: Instant, goal: Goal) {
        let from = self.setpoint.clone();
        let to = self.info.park.clone();
        self.start_ramp(now, from, to, self.s.park_s, goal);
    }

    fn watchdog_deadline(&self) -> Option<Instant> {
        match self.state {
            MachineState::Standby | MachineState::Engaged => self
                .last_cmd
                .map(|t| t.add_nanos(secs_to_ns(self.s.watchdog_s))),
            _ => None,
        }
    }

    fn enter_fault_park(&mut self, now: Instant, level: MachineState) {
        self.set_state(now, level);
        self.park_to(now, Goal::FaultPark);
    }

    fn enter_fault3(&mut self, now: Instant, detail: String) {
        self.latch(now, fault::LIMIT_SWITCH, detail);
        self.set_state(now, MachineState::Fault3);
        self.ramp = None;
        self.at_home = false;
        let targets = self
            .measured_in_limits()
            .unwrap_or_else(|| self.setpoint.clone());
        let n = targets.len();
        self.push_demand(targets, Some(vec![0.0; n]));
    }

    fn reply(&mut self, peer: Peer) {
        let payload = self.feedback().to_bytes().to_vec();
        self.stats.packets_out += 1;
        self.transmits.push_back(Transmit { peer, payload });
    }

    fn check_rate(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        let fresh = match (self.last_cmd, self.rate_start) {
            (Some(last), Some(_)) => now.since(last) > RATE_GAP_NS,
            _ => true,
        };
        if fresh {
            self.rate_start = Some(now);
            self.rate_count = 0;
            return;
        }
        self.rate_count += 1;
        if self.rate_count < self.s.rate_window {
            return;
        }
        let start = self.rate_start.unwrap_or(now);
        let secs = now.since(start) as f64 * 1e-9;
        let rate = if secs > 0.0 {
            f64::from(self.rate_count) / secs
        } else {
            f64::INFINITY
        };
        let want = self.s.frame_rate_hz;
        if (rate - want).abs() > self.s.frame_rate_tolerance * want {
            let detail = format!(
                "{} commands in {secs:.3} s: {rate:.1} Hz, expected {want} Hz ± {:.0} %",
                self.rate_count,
                self.s.frame_rate_tolerance * 100.0
            );
            self.violation(now, peer, rule::COMMAND_RATE, detail, data);
        }
        self.rate_start = Some(now);
        self.rate_count = 0;
    }

    /// The six values relative to neutral (heave convention removed), packet order.
    fn about_neutral(&self, v: &[f64; 6]) -> [f64; 6] {
        let mut d = *v;
        d[dof::HEAVE] -= self.s.heave_neutral();
        d
    }

    fn dof_tolerance(&self, i: usize) -> f64 {
        match i {
            dof::HEAVE | dof::SURGE | dof::LATERAL => self.s.neutral_tolerance_m,
            _ => self.s.neutral_tolerance_rad,
        }
    }

    fn dof_step(&self, i: usize) -> f64 {
        match i {
            dof::HEAVE | dof::SURGE | dof::LATERAL => self.s.max_step_m,
            _ => self.s.max_step_rad,
        }
    }

    fn actuator_tolerance(&self, i: usize) -> f64 {
        match self.info.actuators.get(i).map(|a| a.kind) {
            Some(ActuatorKind::Rotary) => self.s.neutral_tolerance_rad,
            _ => self.s.neutral_tolerance_m,
        }
    }

    fn actuator_step(&self, i: usize) -> f64 {
        match self.info.actuators.get(i).map(|a| a.kind) {
            Some(ActuatorKind::Rotary) => self.s.max_step_rad,
            _ => self.s.max_step_m,
        }
    }

    fn mid(&self, i: usize) -> f64 {
        self.info
            .actuators
            .get(i)
            .map(|a| (a.min + a.max) / 2.0)
            .unwrap_or(0.0)
    }

    /// Length mode: targets from the six values (relative to mid-stroke), or why not.
    fn length_targets(&self, v: &[f64; 6]) -> Result<Vec<f64>, String> {
        let n = self.n().min(6);
        for (i, x) in v.iter().enumerate().skip(n) {
            if x.abs() > self.actuator_tolerance(i) {
                return Err(format!(
                    "actuator {} does not exist on this platform (asked {x})",
                    i + 1
                ));
            }
        }
        Ok((0..n).map(|i| self.mid(i) + v[i]).collect())
    }

    fn dispatch(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        use MachineState as S;
        let st = self.state;
        match cmd.mcw {
            Mcw::Disable => {
                self.accept(now, peer, cmd);
                self.disable(now);
            }
            Mcw::Park => match st {
                S::Engaged | S::Standby => {
                    self.accept(now, peer, cmd);
                    self.set_state(now, S::Parking);
                    self.park_to(now, Goal::Park);
                }
                S::Parking | S::Idle | S::Fault1 | S::Fault2 => self.accept(now, peer, cmd),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::LowLimitEnable => {
                self.accept(now, peer, cmd);
                self.low_limit_disabled = false;
            }
            Mcw::LowLimitDisable => {
                self.accept(now, peer, cmd);
                self.low_limit_disabled = true;
            }
            Mcw::Engage | Mcw::Start => match st {
                S::Idle => self.engage(now, peer, cmd, data),
                S::Standby => {
                    self.check_held(now, peer, cmd, data);
                    self.accept(now, peer, cmd);
                }
                S::Engaged => self.accept(now, peer, cmd),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::LengthMode | Mcw::DofMode => {
                let m = if cmd.mcw == Mcw::DofMode {
                    CommandMode::Dof
                } else {
                    CommandMode::Length
                };
                match st {
                    S::Idle | S::PowerUp => {
                        self.accept(now, peer, cmd);
                        self.mode = m;
                        self.mode_selected = true;
                    }
                    _ if self.mode == m => self.accept(now, peer, cmd),
                    _ => self.invalid(now, peer, cmd, data),
                }
            }
            Mcw::Reset => self.reset(now, peer, cmd, data),
            Mcw::Inhibit => match st {
                S::Idle | S::PowerUp => {
                    self.accept(now, peer, cmd);
                    self.set_state(now, S::Inhibited);
                }
                S::Inhibited => self.accept(now, peer, cmd),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::MdaMode => match st {
                S::Idle | S::PowerUp => self.refuse(
                    now,
                    peer,
                    data,
                    None,
                    "MDA mode is not supported by vmp (mode unchanged)".into(),
                ),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::NewPosition => match st {
                S::Engaged => self.follow(now, peer, cmd, data),
                S::Standby => {
                    self.check_held(now, peer, cmd, data);
                    self.accept(now, peer, cmd);
                }
                _ => self.accept(now, peer, cmd),
            },
            Mcw::Unknown(v) => {
                self.refuse(now, peer, data, None, format!("unknown command word {v}"));
            }
        }
    }

    /// STANDBY: the position words must stay those sent with ENGAGE/START.
    fn check_held(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        let same = cmd
            .values
            .iter()
            .zip(&self.held)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if !same {
            let detail = format!(
                "position words {:?} differ from {:?} sent with the engage command",
                cmd.values, self.held
            );
            self.violation(
                now,
                peer,
                rule::POSITION_CHANGED_BEFORE_ENGAGED,
                detail,
                data,
            );
        }
    }

    fn engage(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        if self.shutting_down {
            self.refuse(now, peer, data, None, "shutting down: not engaging".into());
            return;
        }
        if self.s.refuse_engage_with_fault && self.faults != 0 {
            let detail = format!(
                "{} refused: fault word 0x{:04x} latched (RESET first)",
                cmd.mcw, self.faults
            );
            self.refuse(
                now,
                peer,
                data,
                Some(rule::ENGAGE_WITH_FAULT_LATCHED),
                detail,
            );
            return;
        }
        if !self.mode_selected {
            self.violation(
                now,
                peer,
                rule::MODE_NOT_SELECTED,
                format!("{} without DOF MODE or LENGTH MODE first", cmd.mcw),
                data,
            );
        }
        let v: [f64; 6] = cmd.values.map(f64::from);
        let is_start = cmd.mcw == Mcw::Start;
        let target = match self.mode {
            CommandMode::Dof | CommandMode::Mda => {
                let d = self.about_neutral(&v);
                let names = ["roll", "pitch", "heave", "surge", "yaw", "lateral"];
                let mut bad = None;
                for (i, x) in d.iter().enumerate() {
                    let ok = if is_start && i == dof::HEAVE {
                        let [lo, hi] = self.s.envelope.heave;
                        x.is_finite() && *x >= lo && *x <= hi
                    } else {
                        x.is_finite() && x.abs() <= self.dof_tolerance(i)
                    };
                    if !ok && bad.is_none() {
                        bad = Some(format!(
                            "{} refused: {} is {} (wire {}), not neutral",
                            cmd.mcw, names[i], x, v[i]
                        ));
                    }
                }
                if let Some(detail) = bad {
                    self.refuse(now, peer, data, Some(rule::ENGAGE_NOT_NEUTRAL), detail);
                    return;
                }
                if is_start {
                    match self.reach.inverse(&moog_to_vmp(&v, self.s.heave_neutral())) {
                        Ok(t) => t,
                        Err(e) => {
                            let detail = format!("START pose out of reach: {e}");
                            self.latch(now, fault::ENVELOPE, detail.clone());
                            self.refuse(now, peer, data, Some(rule::OUT_OF_ENVELOPE), detail);
                            return;
                        }
                    }
                } else {
                    self.info.neutral.clone()
                }
            }
            CommandMode::Length => {
                let targets = match self.length_targets(&v) {
                    Ok(t) if t.iter().all(|x| x.is_finite()) => t,
                    Ok(_) => {
                        let detail = format!("{} refused: lengths not finite", cmd.mcw);
                        self.refuse(now, peer, data, Some(rule::ENGAGE_NOT_NEUTRAL), detail);
                        return;
                    }
                    Err(why) => {
                        let detail = format!("{} refused: {why}", cmd.mcw);
                        self.refuse(now, peer, data, Some(rule::ENGAGE_NOT_NEUTRAL), detail);
                        return;
                    }
                };
                if is_start {
                    if let Err(e) = self.reach.check_targets(&targets) {
                        let detail = format!("START lengths out of reach: {e}");
                        self.latch(now, fault::ENVELOPE, detail.clone());
                        self.refuse(now, peer, data, Some(rule::OUT_OF_ENVELOPE), detail);
                        return;
                    }
                    targets
                } else {
                    let off = targets
                        .iter()
                        .zip(&self.info.neutral)
                        .enumerate()
                        .find(|(i, (t, nt))| (*t - *nt).abs() > self.actuator_tolerance(*i));
                    if let Some((i, (t, nt))) = off {
                        let detail = format!(
                            "ENGAGE refused: actuator {} at {} not neutral ({})",
                            i + 1,
                            t,
                            nt
                        );
                        self.refuse(now, peer, data, Some(rule::ENGAGE_NOT_NEUTRAL), detail);
                        return;
                    }
                    self.info.neutral.clone()
                }
            }
        };
        self.accept(now, peer, cmd);
        self.held = cmd.values;
        self.ever_engaged = true;
        self.set_state(now, MachineState::Standby);
        let from = self.setpoint.clone();
        self.start_ramp(now, from, target, self.s.engage_s, Goal::Rise);
    }

    fn reset(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        use MachineState as S;
        match self.state {
            S::Fault2 if self.ramp.is_none() => {
                self.accept(now, peer, cmd);
                self.faults = 0;
                self.set_state(now, S::Idle);
            }
            S::Inhibited => {
                self.accept(now, peer, cmd);
                if self.s.reset_clears_latched {
                    self.faults = 0;
                }
                // INHIBIT during the power-up homing: back to POWER UP until it is done.
                let to = if self.ramp.as_ref().map(|r| r.goal) == Some(Goal::Home) {
                    S::PowerUp
                } else {
                    S::Idle
                };
                self.set_state(now, to);
            }
            S::PowerUp | S::Idle | S::Standby | S::Engaged | S::Parking
                if self.s.reset_clears_latched =>
            {
                self.accept(now, peer, cmd);
                self.faults = 0;
            }
            _ => self.invalid(now, peer, cmd, data),
        }
    }

    fn disable(&mut self, now: Instant) {
        let prev = self.state;
        self.set_state(now, MachineState::Disabled);
        if prev == MachineState::Fault3 {
            return;
        }
        let parking_already = self
            .ramp
            .as_ref()
            .is_some_and(|r| r.to == self.info.park && r.goal != Goal::Rise);
        if parking_already {
            if let Some(r) = self.ramp.as_mut() {
                r.goal = Goal::DisablePark;
            }
        } else if !self.at_home {
            self.park_to(now, Goal::DisablePark);
        }
    }

    /// Refuse an out-of-range command: latch `bit`, keep the last safe setpoint.
    fn range_refuse(
        &mut self,
        now: Instant,
        peer: Peer,
        data: &[u8],
        bit: u32,
        rule: &'static str,
        detail: String,
    ) {
        self.latch(now, bit, detail.clone());
        self.refuse(now, peer, data, Some(rule), detail);
        if self.s.range_fault_action == RangeFaultAction::Park {
            self.enter_fault_park(now, MachineState::Fault1);
        }
    }

    /// ENGAGED: follow a NEW POSITION, or refuse it and hold.
    #[allow(clippy::needless_range_loop)] // v, d, env and last_accepted share the index
    fn follow(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        let v: [f64; 6] = cmd.values.map(f64::from);
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            let detail = format!("value {} of the command is {}", i + 1, v[i]);
            self.range_refuse(
                now,
                peer,
                data,
                fault::COMMAND_RANGE_ERROR,
                rule::NOT_FINITE,
                detail,
            );
            return;
        }
        let targets = match self.mode {
            CommandMode::Dof | CommandMode::Mda => {
                let d = self.about_neutral(&v);
                let names = ["roll", "pitch", "heave", "surge", "yaw", "lateral"];
                let env = self.s.envelope.ranges();
                for i in 0..6 {
                    if d[i] < env[i][0] || d[i] > env[i][1] {
                        let detail = format!(
                            "{} {} (about neutral) outside the envelope [{}, {}]",
                            names[i], d[i], env[i][0], env[i][1]
                        );
                        self.range_refuse(
                            now,
                            peer,
                            data,
                            fault::COMMAND_RANGE_ERROR,
                            rule::OUT_OF_ENVELOPE,
                            detail,
                        );
                        return;
                    }
                }
                for i in 0..6 {
                    let step = v[i] - self.last_accepted[i];
                    if step.abs() > self.dof_step(i) {
                        let detail = format!(
                            "{} jumps {} in one frame (limit {})",
                            names[i],
                            step,
                            self.dof_step(i)
                        );
                        self.range_refuse(
                            now,
                            peer,
                            data,
                            fault::COMMAND_RANGE_ERROR,
                            rule::STEP_TOO_LARGE,
                            detail,
                        );
                        return;
                    }
                }
                match self.reach.inverse(&moog_to_vmp(&v, self.s.heave_neutral())) {
                    Ok(t) => t,
                    Err(e) => {
                        let detail = format!("pose out of the platform's reach: {e}");
                        self.range_refuse(
                            now,
                            peer,
                            data,
                            fault::ENVELOPE,
                            rule::OUT_OF_ENVELOPE,
                            detail,
                        );
                        return;
                    }
                }
            }
            CommandMode::Length => {
                let targets = match self.length_targets(&v) {
                    Ok(t) => t,
                    Err(why) => {
                        self.range_refuse(
                            now,
                            peer,
                            data,
                            fault::COMMAND_RANGE_ERROR,
                            rule::OUT_OF_ENVELOPE,
                            why,
                        );
                        return;
                    }
                };
                for i in 0..targets.len() {
                    let step = v[i] - self.last_accepted[i];
                    if step.abs() > self.actuator_step(i) {
                        let detail = format!(
                            "actuator {} jumps {} in one frame (limit {})",
                            i + 1,
                            step,
                            self.actuator_step(i)
                        );
                        self.range_refuse(
                            now,
                            peer,
                            data,
                            fault::COMMAND_RANGE_ERROR,
                            rule::STEP_TOO_LARGE,
                            detail,
                        );
                        return;
                    }
                }
                if let Err(e) = self.reach.check_targets(&targets) {
                    let detail = format!("lengths out of the platform's reach: {e}");
                    self.range_refuse(
                        now,
                        peer,
                        data,
                        fault::ENVELOPE,
                        rule::OUT_OF_ENVELOPE,
                        detail,
                    );
                    return;
                }
                targets
            }
        };
        self.accept(now, peer, cmd);
        self.last_accepted = v;
        self.push_demand(targets, None);
    }
}

impl Dialect for MoogDialect {
    fn name(&self) -> &'static str {
        "moog-6dof2000e"
    }

    fn handle_datagram(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        self.boot(now);
        self.stats.packets_in += 1;
        if let Some(owner) = self.owner {
            if owner != peer {
                if now.since(self.owner_last) >= secs_to_ns(self.s.owner_timeout_s) {
                    self.owner = None;
                } else {
                    self.stats.ignored_peers += 1;
                    self.reject(now, peer, format!("{owner} is the commanding host"));
                    return;
                }
            }
        }
        if self.state == MachineState::Disabled {
            self.stats.refused_commands += 1;
            self.reject(now, peer, "base is DISABLED: datagram ignored".into());
            if self.s.disabled_answers {
                self.reply(peer);
            }
            return;
        }
        let cmd = match parse_command(data) {
            Ok(c) => c,
            Err(e) => {
                self.stats.decode_errors += 1;
                let detail = e.to_string();
                self.latch(now, fault::INVALID_FRAME, detail.clone());
                self.violation(now, peer, rule::MALFORMED_DATAGRAM, detail.clone(), data);
                self.reject(now, peer, detail);
                self.reply(peer);
                return;
            }
        };
        if let Mcw::Unknown(v) = cmd.mcw {
            self.stats.refused_commands += 1;
            let detail = format!("unknown command word {v}");
            self.latch(now, fault::INVALID_FRAME, detail.clone());
            self.violation(now, peer, rule::UNKNOWN_COMMAND, detail.clone(), data);
            self.reject(now, peer, detail);
            self.reply(peer);
            return;
        }
        if cmd.spare != 0 {
            self.violation(
                now,
                peer,
                rule::SPARE_NOT_ZERO,
                format!("spare word is 0x{:08x}", cmd.spare),
                data,
            );
        }
        self.owner = Some(peer);
        self.owner_last = now;
        self.check_rate(now, peer, data);
        self.last_cmd = Some(now);
        self.dispatch(now, peer, &cmd, data);
        self.reply(peer);
    }

    fn handle_stream(&mut self, now: Instant, peer: Peer, _data: &[u8]) {
        self.boot(now);
        self.stats.packets_in += 1;
        self.stats.decode_errors += 1;
        self.reject(now, peer, "the Moog 6DOF2000E interface is UDP only".into());
    }

    fn handle_disconnect(&mut self, _now: Instant, _peer: Peer) {}

    fn handle_plant(&mut self, now: Instant, plant: &PlantState) {
        if plant.measured.iter().any(|m| !m.is_finite()) {
            // A plant that reports garbage positions: counted, the previous snapshot stays.
            self.plant_errors = self.plant_errors.saturating_add(1);
            self.boot(now);
            return;
        }
        self.plant = plant.clone();
        self.have_plant = true;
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

    fn poll_transmit(&mut self) -> Option<Transmit> {
        self.transmits.pop_front()
    }

    fn poll_demand(&mut self) -> Option<Demand> {
        self.demand.take()
    }

    fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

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

    fn stats(&self) -> Stats {
        self.stats.clone()
    }
}
