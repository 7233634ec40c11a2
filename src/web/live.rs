//! What a running daemon publishes for the HTTP side, and the [`LiveSource`] it makes.
//!
//! ```text
//!  physics worker ── every tick: try-lock, copy ──▶ WorkerLive (in WorkerShared) ─┐
//!  driver ── events, counters (20 Hz, try-lock) ──▶ LiveFeed ──▶ Published ───────┴▶ LiveHub ─▶ http
//! ```
//!
//! - The worker never waits: it offers each tick's snapshot with a `try_lock` (when the HTTP
//!   side is copying the previous one, this tick's is skipped and counted) and records its
//!   timings in lock-free histograms. The HTTP side samples the latest snapshot at the rate a
//!   page asks for.
//! - The driver's end, [`LiveFeed`], is the driver's own: it folds the dialect's events into
//!   the controller's state, latched faults, commanding host, refusals by reason and
//!   violations by rule as they come, and hands a copy to the hub at most every
//!   [`PUBLISH_NS`], again with a `try_lock` (busy: the next timer tick tries again; events
//!   wait in a bounded queue meanwhile). Nothing of the HTTP side can hold the network thread.

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use vmp_protocol::{Event, Instant, Peer, Stats};

use super::metrics::{AtomicHistogram, Exposition, Kind, LATENESS_BOUNDS_NS, STEP_BOUNDS_NS};
use super::{Frame, Health, LiveEvent, LiveSource, Scene, Status, TransportCounters};
use crate::server::worker::WorkerShared;
use crate::server::{Counters, StopHandle};
use crate::sim::Snapshot;

/// How often the driver hands its view to the hub (ns): 20 Hz.
pub const PUBLISH_NS: u64 = 50_000_000;
/// Events kept for the pages (and queued by the driver while the hub is busy).
pub const MAX_EVENTS: usize = 256;
/// Distinct refusal reasons counted by name; the rest count as "other".
pub const MAX_REASONS: usize = 32;
/// A host commands while its last accepted command is at most this old (ns).
pub const HOST_FRESH_NS: u64 = 1_000_000_000;
/// `/health` is 503 when the physics is this far behind wall time (s).
pub const HEALTH_BEHIND_S: f64 = 0.5;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere while copying a value leaves a value: use it.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The worker's part: the latest snapshot and the timing histograms.
#[derive(Debug)]
pub struct WorkerLive {
    latest: Mutex<Option<Snapshot>>,
    /// Tick lateness and step time, ns.
    pub lateness: AtomicHistogram,
    pub step: AtomicHistogram,
    /// Ticks whose snapshot was not offered: the HTTP side held the previous one.
    pub skipped: AtomicU64,
}

impl Default for WorkerLive {
    fn default() -> Self {
        WorkerLive {
            latest: Mutex::new(None),
            lateness: AtomicHistogram::new(LATENESS_BOUNDS_NS),
            step: AtomicHistogram::new(STEP_BOUNDS_NS),
            skipped: AtomicU64::new(0),
        }
    }
}

impl WorkerLive {
    /// The worker's offer of a tick's snapshot: a copy, or nothing if the lock is taken.
    pub fn offer(&self, s: &Snapshot) {
        match self.latest.try_lock() {
            Ok(mut g) => *g = Some(*s),
            Err(_) => {
                self.skipped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The worker's timings of a tick (wait-free).
    pub fn timing(&self, late_ns: u64, step_ns: u64) {
        self.lateness.record(late_ns);
        self.step.record(step_ns);
    }

    /// The latest snapshot offered.
    pub fn latest(&self) -> Option<Snapshot> {
        *lock(&self.latest)
    }
}

/// What the driver last handed over.
#[derive(Clone, Debug, Default)]
struct Published {
    status: Status,
    /// Whether a host commands (its name is in `status.host`).
    commanding: bool,
    events: VecDeque<LiveEvent>,
}

/// The daemon's state as the HTTP side reads it; a [`LiveSource`].
pub struct LiveHub {
    scene: Scene,
    worker: Arc<WorkerShared>,
    epoch: std::time::Instant,
    rate_hz: f64,
    published: Mutex<Published>,
    /// Set once every transport is bound and its task runs.
    serving: AtomicBool,
    /// Set when the daemon has stopped serving.
    stopped: AtomicBool,
    /// The daemon's stop handle: once asked to stop, it parks and exits (not healthy).
    stop: StopHandle,
}

impl LiveHub {
    /// `epoch`: tick 0's deadline; `rate_hz`: the controller rate; `stop`: the daemon's.
    pub fn new(
        scene: Scene,
        worker: Arc<WorkerShared>,
        epoch: std::time::Instant,
        rate_hz: f64,
        stop: StopHandle,
    ) -> Arc<LiveHub> {
        Arc::new(LiveHub {
            scene,
            worker,
            epoch,
            rate_hz,
            published: Mutex::new(Published::default()),
            serving: AtomicBool::new(false),
            stopped: AtomicBool::new(false),
            stop,
        })
    }

    /// Every transport is bound and served.
    pub fn set_serving(&self) {
        self.serving.store(true, Ordering::Release);
    }

    /// The daemon has stopped serving its transports.
    pub fn set_stopped(&self) {
        self.stopped.store(true, Ordering::Release);
    }

    fn tick_count(&self) -> u64 {
        self.worker.ticks.load(Ordering::Relaxed)
    }

    /// Ticks the physics is behind wall time (it catches up after a stall; a stopped worker
    /// falls behind by the rate every second).
    fn behind_s(&self) -> f64 {
        let due = self.epoch.elapsed().as_secs_f64() * self.rate_hz;
        (due - self.tick_count() as f64) / self.rate_hz
    }

    fn timing_us(&self) -> BTreeMap<String, f64> {
        let w = &self.worker;
        let live = &w.live;
        let ticks = self.tick_count().max(1) as f64;
        BTreeMap::from([
            ("lateness_p50".into(), live.lateness.quantile_us(0.5)),
            ("lateness_p99".into(), live.lateness.quantile_us(0.99)),
            (
                "lateness_max".into(),
                w.max_late_ns.load(Ordering::Relaxed) as f64 / 1e3,
            ),
            ("step_p50".into(), live.step.quantile_us(0.5)),
            (
                "step_mean".into(),
                w.step_ns_total.load(Ordering::Relaxed) as f64 / 1e3 / ticks,
            ),
            (
                "step_max".into(),
                w.max_step_ns.load(Ordering::Relaxed) as f64 / 1e3,
            ),
        ])
    }

    fn worker_counters(&self) -> [(&'static str, &'static str, u64); 6] {
        let w = &self.worker;
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        [
            ("ticks", "Controller ticks run.", get(&w.ticks)),
            (
                "overruns",
                "Ticks that started more than a period late.",
                get(&w.overruns),
            ),
            (
                "demand_errors",
                "Setpoints the physics refused (wrong count or not finite).",
                get(&w.demand_errors),
            ),
            (
                "late_demands",
                "Setpoints the physics took after their tick (published too late for it).",
                get(&w.late_demands),
            ),
            (
                "records_dropped",
                "Recorder rows dropped: the writer fell behind.",
                get(&w.records_dropped),
            ),
            (
                "live_snapshots_skipped",
                "Ticks whose snapshot the live view did not get (it was reading the last).",
                get(&w.live.skipped),
            ),
        ]
    }
}

impl LiveSource for LiveHub {
    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn frame(&self) -> Option<Frame> {
        self.worker.live.latest().map(|s| Frame::from_snapshot(&s))
    }

    fn status(&self) -> Status {
        let mut s = lock(&self.published).status.clone();
        for (name, _, v) in self.worker_counters() {
            s.counters.insert(name.into(), v);
        }
        s.timing_us = self.timing_us();
        s
    }

    fn events_after(&self, after: u64, max: usize) -> Vec<LiveEvent> {
        let p = lock(&self.published);
        let new: Vec<&LiveEvent> = p.events.iter().filter(|e| e.seq > after).collect();
        new[new.len().saturating_sub(max)..]
            .iter()
            .map(|e| (*e).clone())
            .collect()
    }

    fn metrics(&self, e: &mut Exposition) {
        let (status, commanding) = {
            let p = lock(&self.published);
            (p.status.clone(), p.commanding)
        };
        write_metrics(e, &status, commanding);
        for (name, help, v) in self.worker_counters() {
            e.single(&format!("vmp_{name}_total"), help, Kind::Counter, v as f64);
        }
        let live = &self.worker.live;
        live.lateness.write(
            e,
            "vmp_tick_lateness_seconds",
            "How late each controller tick started after its deadline.",
        );
        live.step.write(
            e,
            "vmp_step_seconds",
            "Time of one tick's physics (the controller step and the rapier steps).",
        );
        e.single(
            "vmp_physics_behind_seconds",
            "How far the physics is behind wall time (it catches up after a stall).",
            Kind::Gauge,
            self.behind_s().max(0.0),
        );
    }

    fn health(&self) -> Health {
        if self.stopped.load(Ordering::Acquire) {
            return Health::Unavailable("the daemon has stopped".into());
        }
        if self.stop.requests() > 0 {
            return Health::Unavailable("shutting down: parking the platform".into());
        }
        if !self.serving.load(Ordering::Acquire) {
            return Health::Unavailable("starting: the transports are not served yet".into());
        }
        if self.worker.failed.load(Ordering::Acquire) {
            return Health::Unavailable("the physics stopped (non-finite state)".into());
        }
        let behind = self.behind_s();
        if behind > HEALTH_BEHIND_S {
            return Health::Unavailable(format!(
                "the physics is {behind:.3} s behind wall time (the worker does not tick)"
            ));
        }
        Health::Ok
    }
}

/// The daemon's metrics that come from the driver's view.
fn write_metrics(e: &mut Exposition, s: &Status, commanding: bool) {
    e.family(
        "vmp_info",
        "The dialect served (always 1).",
        Kind::Gauge,
        [(vec![("dialect", s.dialect.as_str())], 1.0)],
    );
    e.family(
        "vmp_state",
        "The controller's state (1 for the current one, by the dialect's own name).",
        Kind::Gauge,
        [(vec![("state", s.state.as_str())], 1.0)],
    );
    e.single(
        "vmp_faults_latched",
        "Faults latched since the controller last left a fault.",
        Kind::Gauge,
        s.faults.len() as f64,
    );
    e.single(
        "vmp_host_commanding",
        "1 while a host commands the platform (an accepted command in the last second).",
        Kind::Gauge,
        if commanding { 1.0 } else { 0.0 },
    );
    type Field = fn(&TransportCounters) -> u64;
    let per_transport: [(&str, &str, Field); 4] = [
        (
            "vmp_messages_received_total",
            "Datagrams (UDP) or chunks read (streams) received, per transport.",
            |t| t.messages_in,
        ),
        (
            "vmp_messages_sent_total",
            "Datagrams or writes sent, per transport.",
            |t| t.messages_out,
        ),
        (
            "vmp_bytes_received_total",
            "Bytes received, per transport.",
            |t| t.bytes_in,
        ),
        ("vmp_bytes_sent_total", "Bytes sent, per transport.", |t| {
            t.bytes_out
        }),
    ];
    for (name, help, field) in per_transport {
        e.family(
            name,
            help,
            Kind::Counter,
            s.transports
                .iter()
                .map(|(k, t)| (vec![("transport", k.as_str())], field(t) as f64)),
        );
    }
    e.family(
        "vmp_refusals_total",
        "Host input refused, by reason (the rule it broke, or the refusal's text).",
        Kind::Counter,
        s.refusals
            .iter()
            .map(|(k, v)| (vec![("reason", k.as_str())], *v as f64)),
    );
    e.family(
        "vmp_violations_total",
        "Host conformance rules broken, by rule.",
        Kind::Counter,
        s.violations
            .iter()
            .map(|(k, v)| (vec![("rule", k.as_str())], *v as f64)),
    );
    for (key, name, help) in DRIVER_COUNTERS {
        if let Some(v) = s.counters.get(*key) {
            e.single(name, help, Kind::Counter, *v as f64);
        }
    }
}

/// The driver's and the dialect's counters in the status (key, metric, help).
const DRIVER_COUNTERS: &[(&str, &str, &str)] = &[
    (
        "decode_errors",
        "vmp_decode_errors_total",
        "Input the dialect could not decode.",
    ),
    (
        "refused_commands",
        "vmp_refused_commands_total",
        "Host commands the dialect refused.",
    ),
    (
        "ignored_peers",
        "vmp_ignored_peers_total",
        "Input from peers the dialect ignores (not the commanding host, not allowed).",
    ),
    (
        "denied",
        "vmp_denied_total",
        "Datagrams and connections from hosts outside [server] allow.",
    ),
    (
        "send_errors",
        "vmp_send_errors_total",
        "Replies that could not be sent.",
    ),
    (
        "recv_errors",
        "vmp_recv_errors_total",
        "Failed socket reads.",
    ),
    (
        "host_commands",
        "vmp_host_commands_total",
        "Host commands the dialect accepted.",
    ),
    (
        "state_changes",
        "vmp_state_changes_total",
        "Controller state changes.",
    ),
    ("faults", "vmp_faults_total", "Faults latched."),
    (
        "replies_dropped",
        "vmp_replies_dropped_total",
        "Replies the dialect dropped: too many waiting.",
    ),
    (
        "events_dropped",
        "vmp_events_dropped_total",
        "Events the dialect dropped: too many waiting.",
    ),
    (
        "live_events_dropped",
        "vmp_live_events_dropped_total",
        "Events the live view did not get: more came than it keeps.",
    ),
    (
        "tcp_connections",
        "vmp_tcp_connections_total",
        "TCP connections accepted.",
    ),
];

/// The driver's end of the live view (owned by the driver; see the module documentation).
pub struct LiveFeed {
    hub: Arc<LiveHub>,
    dialect: &'static str,
    state: &'static str,
    faults: Vec<String>,
    host: Option<(Peer, Instant)>,
    refusals: BTreeMap<String, u64>,
    violations: BTreeMap<String, u64>,
    /// The last violation's instant, detail and rule: a refusal with the same instant and
    /// detail is counted under that rule.
    last_violation: Option<(Instant, String, &'static str)>,
    transports: Vec<&'static str>,
    pending: VecDeque<LiveEvent>,
    seq: u64,
    events_dropped: u64,
    next_publish: u64,
}

impl LiveFeed {
    /// `state`: the controller's state before its first transition; `transports`: those
    /// served ("udp", "tcp", "serial").
    pub fn new(
        hub: Arc<LiveHub>,
        dialect: &'static str,
        state: &'static str,
        transports: Vec<&'static str>,
    ) -> LiveFeed {
        LiveFeed {
            hub,
            dialect,
            state,
            faults: Vec::new(),
            host: None,
            refusals: BTreeMap::new(),
            violations: BTreeMap::new(),
            last_violation: None,
            transports,
            pending: VecDeque::new(),
            seq: 0,
            events_dropped: 0,
            next_publish: 0,
        }
    }

    fn push(&mut self, at: Instant, kind: &'static str, name: String, detail: String) {
        if self.pending.len() >= MAX_EVENTS {
            self.pending.pop_front();
            self.events_dropped += 1;
        }
        self.seq += 1;
        self.pending.push_back(LiveEvent {
            seq: self.seq,
            t: at.as_secs_f64(),
            kind,
            name,
            detail,
        });
    }

    /// One event of the dialect, as the driver drains it.
    pub fn on_event(&mut self, e: &Event) {
        match e {
            Event::HostCommand { at, peer, .. } => self.host = Some((*peer, *at)),
            Event::State { at, from, to } => {
                if is_fault(from) && !is_fault(to) {
                    self.faults.clear();
                }
                self.state = to;
                self.push(*at, "state", (*to).into(), format!("{from} → {to}"));
            }
            Event::Fault { at, name, detail } => {
                if !self.faults.iter().any(|f| f == name) {
                    self.faults.push((*name).into());
                }
                self.push(*at, "fault", (*name).into(), detail.clone());
            }
            Event::Rejected { at, peer, reason } => {
                let label = match &self.last_violation {
                    Some((t, d, rule)) if t == at && d == reason => (*rule).to_string(),
                    _ => reason_label(reason),
                };
                let label =
                    if self.refusals.contains_key(&label) || self.refusals.len() < MAX_REASONS {
                        label
                    } else {
                        "other".into()
                    };
                *self.refusals.entry(label.clone()).or_default() += 1;
                self.push(*at, "refused", label, format!("{peer}: {reason}"));
            }
            Event::Violation {
                at,
                peer,
                rule,
                detail,
                ..
            } => {
                *self.violations.entry((*rule).into()).or_default() += 1;
                self.last_violation = Some((*at, detail.clone(), rule));
                self.push(
                    *at,
                    "violation",
                    (*rule).into(),
                    format!("{peer}: {detail}"),
                );
            }
        }
    }

    /// Hand the view to the hub when [`PUBLISH_NS`] has passed (`force`: now), unless the
    /// HTTP side holds it (then the next call tries again).
    pub fn publish(&mut self, now: Instant, counters: &Counters, stats: &Stats, force: bool) {
        if !force && now.nanos() < self.next_publish {
            return;
        }
        let Ok(mut p) = self.hub.published.try_lock() else {
            return;
        };
        self.next_publish = now.nanos().saturating_add(PUBLISH_NS);
        let host = self
            .host
            .filter(|(_, at)| now.since(*at) <= HOST_FRESH_NS)
            .map(|(peer, _)| peer.to_string());
        p.commanding = host.is_some();
        let s = &mut p.status;
        s.dialect.clear();
        s.dialect.push_str(self.dialect);
        s.state.clear();
        s.state.push_str(self.state);
        s.faults.clone_from(&self.faults);
        s.host = host;
        s.transports.clear();
        for t in &self.transports {
            let c = match *t {
                "udp" => counters.udp,
                "tcp" => counters.tcp,
                _ => counters.serial,
            };
            s.transports.insert((*t).into(), c);
        }
        s.counters = driver_counters(counters, stats, self.events_dropped);
        s.refusals.clone_from(&self.refusals);
        s.violations.clone_from(&self.violations);
        for e in self.pending.drain(..) {
            if p.events.len() >= MAX_EVENTS {
                p.events.pop_front();
            }
            p.events.push_back(e);
        }
    }
}

fn driver_counters(c: &Counters, s: &Stats, live_dropped: u64) -> BTreeMap<String, u64> {
    [
        ("decode_errors", s.decode_errors),
        ("refused_commands", s.refused_commands),
        ("ignored_peers", s.ignored_peers),
        ("denied", c.denied),
        ("send_errors", c.send_errors),
        ("recv_errors", c.recv_errors),
        ("host_commands", c.host_commands),
        ("state_changes", c.state_changes),
        ("faults", c.faults),
        ("replies_dropped", s.replies_dropped),
        ("events_dropped", s.events_dropped),
        ("live_events_dropped", live_dropped),
        ("tcp_connections", c.tcp_connections),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// A fault state by its name ("fault", "fault_2", …).
fn is_fault(state: &str) -> bool {
    state.contains("fault")
}

/// A refusal's text as a label: numbers as `N` (a reason, not each value), at most 80
/// characters.
pub fn reason_label(reason: &str) -> String {
    let mut out = String::new();
    let mut in_number = false;
    for c in reason.chars() {
        if c.is_ascii_digit() || (in_number && c == '.') {
            if !in_number {
                out.push('N');
                in_number = true;
            }
        } else {
            in_number = false;
            out.push(c);
        }
        if out.len() >= 80 {
            break;
        }
    }
    out
}

/// The state a dialect starts in (until its first `Event::State`).
pub fn initial_state(dialect: crate::server::DialectKind) -> &'static str {
    use crate::server::DialectKind;
    match dialect {
        DialectKind::Vmp => vmp_protocol::vmp::State::Parked.name(),
        DialectKind::Moog6dof2000e => vmp_protocol::moog::MachineState::PowerUp.name(),
        DialectKind::Smc3 => "no-host",
        DialectKind::OutputString => vmp_protocol::output_string::State::Idle.name(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::SocketAddr;

    fn hub() -> Arc<LiveHub> {
        let p = crate::config::parse(crate::config::builtin::T3R3, "t3r3").unwrap();
        LiveHub::new(
            Scene::new(&p, "live", "vmp"),
            Arc::new(WorkerShared::default()),
            std::time::Instant::now(),
            1000.0,
            StopHandle::new(),
        )
    }

    fn peer() -> Peer {
        Peer::Udp(SocketAddr::from(([127, 0, 0, 1], 5000)))
    }

    #[test]
    fn refusals_are_counted_by_rule_or_by_their_text_without_numbers() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "vmp", "parked", vec!["udp"]);
        let at = Instant(5);
        f.on_event(&Event::Violation {
            at,
            peer: peer(),
            rule: "step_too_large",
            detail: "step of 0.3 rad".into(),
            bytes: vec![],
        });
        f.on_event(&Event::Rejected {
            at,
            peer: peer(),
            reason: "step of 0.3 rad".into(),
        });
        for n in [12, 345] {
            f.on_event(&Event::Rejected {
                at: Instant(9),
                peer: peer(),
                reason: format!("datagram of {n} bytes, expected 24"),
            });
        }
        f.publish(Instant(10), &Counters::default(), &Stats::default(), true);
        let s = h.status();
        assert_eq!(s.violations["step_too_large"], 1);
        assert_eq!(s.refusals["step_too_large"], 1);
        assert_eq!(s.refusals["datagram of N bytes, expected N"], 2);
        let ev = h.events_after(0, 10);
        assert_eq!(ev.len(), 4);
        assert_eq!((ev[0].kind, ev[0].seq), ("violation", 1));
        assert_eq!(h.events_after(3, 10).len(), 1);
    }

    #[test]
    fn reasons_past_the_bound_count_as_other() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "vmp", "parked", vec![]);
        for i in 0..MAX_REASONS + 5 {
            let word: String = (0..3)
                .map(|k| (b'a' + ((i >> k) % 26) as u8) as char)
                .collect();
            f.on_event(&Event::Rejected {
                at: Instant(1),
                peer: peer(),
                reason: format!("reason {word}{i}"),
            });
        }
        f.publish(Instant(2), &Counters::default(), &Stats::default(), true);
        let r = h.status().refusals;
        assert_eq!(r.len(), MAX_REASONS + 1, "{r:?}");
        assert_eq!(r["other"], 5);
    }

    #[test]
    fn faults_latch_until_the_controller_leaves_the_fault_and_the_host_goes_stale() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "moog-6dof2000e", "engaged", vec!["udp"]);
        let s = Instant::from_secs_f64;
        f.on_event(&Event::HostCommand {
            at: s(1.0),
            peer: peer(),
            kind: "new_position",
            code: 130,
            values: vec![],
        });
        f.on_event(&Event::Fault {
            at: s(1.0),
            name: "envelope",
            detail: "x".into(),
        });
        f.on_event(&Event::State {
            at: s(1.0),
            from: "engaged",
            to: "fault_2",
        });
        f.publish(s(1.5), &Counters::default(), &Stats::default(), true);
        let st = h.status();
        assert_eq!(
            (st.state.as_str(), st.faults.clone(), st.host.clone()),
            (
                "fault_2",
                vec!["envelope".to_string()],
                Some(peer().to_string())
            )
        );
        f.on_event(&Event::State {
            at: s(2.0),
            from: "fault_2",
            to: "idle",
        });
        // Within PUBLISH_NS of the last: not published yet.
        f.publish(s(1.52), &Counters::default(), &Stats::default(), false);
        assert_eq!(h.status().state, "fault_2");
        f.publish(s(3.0), &Counters::default(), &Stats::default(), false);
        let st = h.status();
        assert_eq!(st.state, "idle");
        assert!(st.faults.is_empty());
        assert_eq!(st.host, None, "no command for 2 s");
    }

    #[test]
    fn a_busy_hub_keeps_the_events_for_the_next_publish_and_bounds_them() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "vmp", "parked", vec![]);
        let guard = h.published.lock().unwrap();
        for i in 0..MAX_EVENTS + 10 {
            f.on_event(&Event::Fault {
                at: Instant(i as u64),
                name: "watchdog",
                detail: String::new(),
            });
        }
        f.publish(Instant(1), &Counters::default(), &Stats::default(), true);
        drop(guard);
        assert!(h.events_after(0, 1000).is_empty(), "the hub was busy");
        f.publish(Instant(2), &Counters::default(), &Stats::default(), true);
        let ev = h.events_after(0, 1000);
        assert_eq!(ev.len(), MAX_EVENTS);
        assert_eq!(ev[0].seq, 11, "the oldest were dropped");
        assert_eq!(h.status().counters["live_events_dropped"], 10);
    }

    #[test]
    fn health_says_why_not() {
        let h = hub();
        assert!(matches!(h.health(), Health::Unavailable(w) if w.contains("starting")));
        h.set_serving();
        // The worker of this test never ticks: 1 kHz due since the epoch.
        std::thread::sleep(std::time::Duration::from_millis(600));
        assert!(matches!(h.health(), Health::Unavailable(w) if w.contains("behind")));
        h.worker.ticks.store(100_000, Ordering::Relaxed);
        assert_eq!(h.health(), Health::Ok);
        h.worker.failed.store(true, Ordering::Relaxed);
        assert!(matches!(h.health(), Health::Unavailable(w) if w.contains("physics stopped")));
        h.worker.failed.store(false, Ordering::Relaxed);
        h.stop.stop();
        assert!(matches!(h.health(), Health::Unavailable(w) if w.contains("shutting down")));
        h.set_stopped();
        assert!(matches!(h.health(), Health::Unavailable(w) if w.contains("stopped")));
    }

    #[test]
    fn the_worker_offer_never_waits() {
        let w = WorkerLive::default();
        let p = crate::config::parse(crate::config::builtin::T3R3, "t3r3").unwrap();
        let mut sim = crate::sim::Sim::new(&p);
        let snap = sim.tick().unwrap();
        {
            let _reader = w.latest.lock().unwrap();
            w.offer(&snap);
        }
        assert_eq!(w.skipped.load(Ordering::Relaxed), 1);
        assert!(w.latest().is_none());
        w.offer(&snap);
        assert_eq!(w.latest().map(|s| s.tick), Some(snap.tick));
    }

    #[test]
    fn reason_labels_drop_numbers() {
        assert_eq!(
            reason_label("udp:10.0.0.2:5000 is the commanding host"),
            "udp:N:N is the commanding host"
        );
        assert_eq!(reason_label("bad length 31"), "bad length N");
    }
}
