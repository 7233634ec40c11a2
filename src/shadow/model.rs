//! The model side: the shadow's own copy of the dialect, built from the platform file as
//! `vmp serve` builds it ([`crate::server::build_dialect`]'s constructors and settings), and the
//! [`Sim`], run in *simulated* time driven by the relay's timestamps (never paced).
//!
//! Before an event at time t the model is ticked up to t: every controller tick k with
//! k·Δt ≤ t runs (the latest demand due at k applied first, as the worker applies it: a demand
//! the dialect made with the snapshot of tick j is due at j + `DEMAND_DELAY_TICKS`), its snapshot is
//! handed to the dialect, and the dialect's timeouts due before the next tick are handled. Then
//! the host's bytes are fed to the dialect; what it would transmit is discarded (the host gets
//! the real controller's replies, never the model's).
//!
//! vmp over UDP: the host proves its address to the *real* controller with the real one's
//! token. The model dialect has a secret of the shadow's, so the host's `validate` is handed to
//! it with the token rewritten to the model's own for that address and instant: the model sees
//! the host validated exactly when the real controller did.

use vmp_protocol::moog::{MachineState, MoogDialect};
use vmp_protocol::smc3::Smc3Dialect;
use vmp_protocol::vmp::wire::{self as vw, Frame, Message};
use vmp_protocol::vmp::VmpDialect;
use vmp_protocol::{AddressTokens, Demand, Dialect, Event, Instant, Peer, PlantState};

use crate::config::Platform;
use crate::config::{DialectKind, ServerSettings};
use crate::server::{platform, DEMAND_DELAY_TICKS};
use crate::sim::{Sim, Snapshot};

use super::ShadowError;

/// The model's secret for vmp address-validation tokens (known to the shadow only: its
/// dialect's challenges never leave the process).
const MODEL_SECRET: [u8; 16] = *b"vmp-shadow-model";

/// The model's dialect, concretely (its state and faults are read for the comparison).
pub enum ModelDialect {
    Vmp(VmpDialect),
    Moog(MoogDialect),
    Smc3(Smc3Dialect),
}

impl ModelDialect {
    /// Built as `vmp serve` builds it: the same constructors, settings and platform info.
    pub fn build(settings: &ServerSettings, p: &Platform) -> Result<ModelDialect, ShadowError> {
        let info = crate::config::platform_info(p);
        let reach = Box::new(platform::KinematicReach::new(p.kinematics.clone()));
        Ok(match settings.dialect {
            DialectKind::Moog6dof2000e => {
                ModelDialect::Moog(MoogDialect::new(settings.moog.clone(), info, reach))
            }
            DialectKind::Vmp => ModelDialect::Vmp(
                VmpDialect::new(settings.vmp.clone(), info, reach).with_secret(MODEL_SECRET),
            ),
            DialectKind::Smc3 => ModelDialect::Smc3(
                Smc3Dialect::new(settings.smc3.clone(), info, reach).map_err(|e| {
                    ShadowError::Smc3 {
                        origin: p.origin.clone(),
                        message: e.to_string(),
                    }
                })?,
            ),
            DialectKind::OutputString => return Err(ShadowError::OpenLoop(p.origin.clone())),
        })
    }

    pub fn as_dyn(&mut self) -> &mut dyn Dialect {
        match self {
            ModelDialect::Vmp(d) => d,
            ModelDialect::Moog(d) => d,
            ModelDialect::Smc3(d) => d,
        }
    }

    fn as_ref(&self) -> &dyn Dialect {
        match self {
            ModelDialect::Vmp(d) => d,
            ModelDialect::Moog(d) => d,
            ModelDialect::Smc3(d) => d,
        }
    }

    /// The state code the real controller's feedback would carry (vmp: the wire state; Moog:
    /// the status word's machine state; SMC3: the status byte).
    pub fn state_code(&self) -> u32 {
        match self {
            ModelDialect::Vmp(d) => u32::from(u8::from(d.state().wire())),
            ModelDialect::Moog(d) => d.state().code(),
            ModelDialect::Smc3(d) => u32::from(d.status_byte()),
        }
    }

    /// Latched fault bits (vmp and Moog; 0 for SMC3, which has none).
    pub fn faults(&self) -> u32 {
        match self {
            ModelDialect::Vmp(d) => d.faults(),
            ModelDialect::Moog(d) => d.faults(),
            ModelDialect::Smc3(_) => 0,
        }
    }
}

/// A state code's name, per dialect.
pub fn state_name(kind: DialectKind, code: u32) -> String {
    match kind {
        DialectKind::Vmp => match code {
            0 => "parked".into(),
            1 => "engaging".into(),
            2 => "engaged".into(),
            3 => "parking".into(),
            4 => "fault".into(),
            c => format!("state {c}"),
        },
        DialectKind::Moog6dof2000e => MachineState::from_code(code).name().to_string(),
        DialectKind::Smc3 | DialectKind::OutputString => format!("status {code:#04x}"),
    }
}

/// The model: dialect + physics, in simulated time.
pub struct Model {
    pub dialect: ModelDialect,
    sim: Sim,
    n: usize,
    dt_ns: u64,
    /// Ticks run so far; the next one runs at `ticks · Δt`.
    ticks: u64,
    /// The latest snapshot (none before the first tick).
    snap: Option<Snapshot>,
    plant: PlantState,
    /// The dialect's demands with the tick each takes effect at, oldest first.
    pending: std::collections::VecDeque<(u64, Demand)>,
    tokens: Option<AddressTokens>,
    /// The physics failed (non-finite state): the model stops, the relay goes on.
    pub failed: Option<String>,
    /// Demands the model's physics refused (wrong count, non-finite).
    pub demand_errors: u64,
    /// Events of the model's dialect (state changes and faults) since last taken.
    pub events: Vec<Event>,
    /// The tick grid's offset from the shadow's clock: tick k runs at `k·Δt + phase` (vmp:
    /// set to the real controller's grid, [`Model::align`]).
    phase_ns: u64,
    /// The latest snapshots with the shadow time of their tick, newest last.
    history: std::collections::VecDeque<(u64, Snapshot)>,
    /// The targets of the latest demand the dialect made (the setpoint in force for the
    /// dialect, applied by the physics `DEMAND_DELAY_TICKS` after the tick it was made at).
    demand_targets: Vec<f64>,
}

/// Demands waiting for their tick at most (more come only from a host sending faster than the
/// ticks, where the latest per tick is all that counts).
const MAX_PENDING: usize = 64;

/// Snapshots kept for [`Model::snapshot_at`].
const HISTORY: usize = 256;

impl Model {
    pub fn new(settings: &ServerSettings, p: &Platform) -> Result<Model, ShadowError> {
        let dialect = ModelDialect::build(settings, p)?;
        let sim = Sim::new(p);
        let initial_targets = sim.targets().to_vec();
        let dt_ns = (sim.dt() * 1e9).round().max(1.0) as u64;
        let tokens = matches!(dialect, ModelDialect::Vmp(_)).then(|| {
            AddressTokens::new(
                MODEL_SECRET,
                settings
                    .vmp
                    .validation_lifetime_ms
                    .saturating_mul(1_000_000),
            )
        });
        Ok(Model {
            dialect,
            n: sim.actuator_count(),
            sim,
            dt_ns,
            ticks: 0,
            snap: None,
            plant: PlantState::default(),
            pending: std::collections::VecDeque::new(),
            tokens,
            failed: None,
            demand_errors: 0,
            events: Vec::new(),
            phase_ns: 0,
            history: std::collections::VecDeque::with_capacity(HISTORY),
            demand_targets: initial_targets,
        })
    }

    /// The latest snapshot of the model's machine.
    pub fn snapshot(&self) -> Option<&Snapshot> {
        self.snap.as_ref()
    }

    /// The shadow time of the next tick, ns.
    pub fn now_ns(&self) -> u64 {
        self.ticks
            .saturating_mul(self.dt_ns)
            .saturating_add(self.phase_ns)
    }

    /// Simulated time, s (ticks run × Δt).
    pub fn sim_time(&self) -> f64 {
        self.ticks as f64 * self.dt_ns as f64 * 1e-9
    }

    /// Put the tick grid on the real controller's: its ticks run at shadow times ≡ `offset`
    /// modulo Δt. Moves the next tick by less than one Δt.
    pub fn align(&mut self, offset_ns: i64) {
        self.phase_ns = offset_ns.rem_euclid(self.dt_ns as i64) as u64;
    }

    /// The snapshot of the tick nearest to shadow time `t_ns` among the latest ones.
    pub fn snapshot_at(&self, t_ns: u64) -> Option<&Snapshot> {
        self.history
            .iter()
            .min_by_key(|(at, _)| at.abs_diff(t_ns))
            .map(|(_, s)| s)
    }

    /// The targets of the dialect's latest demand (the physics' initial targets before any).
    pub fn demand_targets(&self) -> &[f64] {
        &self.demand_targets
    }

    /// Run the model up to `t_ns` (nothing when it is already there).
    pub fn advance(&mut self, t_ns: u64) {
        if self.failed.is_some() {
            return;
        }
        // Timeouts at or before this instant were handled (a dialect that asks again for the
        // same instant waits for the next tick: no loop).
        let mut handled_until: Option<u64> = None;
        loop {
            let tick_at = self.now_ns();
            let due = self
                .dialect
                .as_ref()
                .poll_timeout()
                .map(|i| i.0)
                .filter(|&x| x <= t_ns && x < tick_at && handled_until.is_none_or(|h| x > h));
            if let Some(x) = due {
                let at = Instant(x);
                let d = self.dialect.as_dyn();
                d.handle_plant(at, &self.plant);
                d.handle_timeout(at);
                handled_until = Some(x);
                self.drain();
                continue;
            }
            if tick_at > t_ns {
                break;
            }
            let k = self.ticks;
            let mut due = None;
            while self.pending.front().is_some_and(|(at, _)| *at <= k) {
                due = self.pending.pop_front().map(|(_, d)| d);
            }
            if let Some(dem) = due {
                if dem.targets.len() == self.n && self.sim.set_targets(&dem.targets).is_ok() {
                    let full = vec![1.0; self.n];
                    self.sim.set_drive(dem.drive.as_deref().unwrap_or(&full));
                } else {
                    self.demand_errors += 1;
                }
            }
            match self.sim.tick() {
                Ok(s) => {
                    self.plant = s.to_plant_state();
                    self.snap = Some(s);
                    if self.history.len() >= HISTORY {
                        self.history.pop_front();
                    }
                    self.history.push_back((tick_at, s));
                }
                Err(e) => {
                    self.failed = Some(format!("at {:.3} s: {e}", tick_at as f64 * 1e-9));
                    return;
                }
            }
            self.ticks += 1;
            handled_until = None;
            self.dialect
                .as_dyn()
                .handle_plant(Instant(tick_at), &self.plant);
            self.drain();
        }
    }

    /// The host's bytes, as the real controller got them at `t_ns`.
    pub fn host_bytes(&mut self, t_ns: u64, peer: Peer, bytes: &[u8]) {
        self.advance(t_ns);
        let now = Instant(t_ns);
        let d = self.dialect.as_dyn();
        d.handle_plant(now, &self.plant);
        match peer {
            Peer::Udp(addr) => {
                let rewritten = self.tokens.as_ref().and_then(|tok| {
                    let f = vw::parse(bytes).ok()?;
                    match f.message {
                        Message::Validate { .. } => Some(
                            Frame::new(
                                f.seq,
                                f.time,
                                Message::Validate {
                                    token: tok.token(&addr, now),
                                },
                            )
                            .emit(),
                        ),
                        _ => None,
                    }
                });
                let d = self.dialect.as_dyn();
                d.handle_datagram(now, peer, rewritten.as_deref().unwrap_or(bytes));
            }
            Peer::Tcp(_) | Peer::Serial(_) => d.handle_stream(now, peer, bytes),
        }
        self.drain();
    }

    /// The host's stream closed at `t_ns`.
    pub fn host_closed(&mut self, t_ns: u64, peer: Peer) {
        self.advance(t_ns);
        self.dialect.as_dyn().handle_disconnect(Instant(t_ns), peer);
        self.drain();
    }

    /// Host input the model's dialect could not decode, so far.
    pub fn decode_errors(&self) -> u64 {
        self.dialect.as_ref().stats().decode_errors
    }

    fn drain(&mut self) {
        let d = self.dialect.as_dyn();
        while d.poll_transmit().is_some() {}
        // In force from the tick the daemon's worker would apply it at: a fixed delay after
        // the tick of the snapshot the dialect has (at once before the first).
        let apply_at = self
            .snap
            .as_ref()
            .map_or(0, |s| s.tick.saturating_add(DEMAND_DELAY_TICKS));
        while let Some(dem) = d.poll_demand() {
            if dem.targets.len() == self.n {
                self.demand_targets.clone_from(&dem.targets);
            }
            // Per apply tick the latest demand counts (as the worker's queue keeps it).
            if self.pending.back().is_some_and(|(at, _)| *at == apply_at) {
                self.pending.pop_back();
            }
            if self.pending.len() >= MAX_PENDING {
                self.pending.pop_front();
            }
            self.pending.push_back((apply_at, dem));
        }
        while let Some(ev) = d.poll_event() {
            if matches!(ev, Event::State { .. } | Event::Fault { .. }) && self.events.len() < 4096 {
                self.events.push(ev);
            }
        }
    }
}
