//! The daemon's state as the HTTP side reads it: the worker's part ([`WorkerLive`]) and the
//! [`LiveHub`], the daemon's [`LiveSource`] (see [`super`] for who writes what, and how
//! nothing of the HTTP side can wait on the daemon).

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use crate::server::stop::StopHandle;
use crate::server::worker::WorkerShared;
use crate::sim::Snapshot;
use crate::telemetry::metrics::{
    AtomicHistogram, Exposition, Kind, LATENESS_BOUNDS_NS, STEP_BOUNDS_NS,
};
use crate::telemetry::{
    CounterName, Frame, Health, LiveEvent, LiveSource, Scene, Status, TransportCounters,
};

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
/// How often the driver samples a frame into the history a page opened later draws (ns):
/// 10 Hz.
pub const HISTORY_NS: u64 = 100_000_000;
/// Frames of history kept: 60 s at 10 Hz (the page's widest window).
pub const HISTORY_LEN: usize = 600;

pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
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
pub(super) struct Published {
    pub(super) status: Status,
    /// Whether a host commands (its name is in `status.host`).
    pub(super) commanding: bool,
    pub(super) events: VecDeque<LiveEvent>,
}

/// The daemon's state as the HTTP side reads it; a [`LiveSource`].
pub struct LiveHub {
    scene: Scene,
    worker: Arc<WorkerShared>,
    epoch: std::time::Instant,
    rate_hz: f64,
    pub(super) published: Mutex<Published>,
    /// Frames sampled every [`HISTORY_NS`], the newest [`HISTORY_LEN`].
    history: Mutex<VecDeque<Frame>>,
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
        let mut scene = scene;
        scene.counters = counter_names();
        Arc::new(LiveHub {
            scene,
            worker,
            epoch,
            rate_hz,
            published: Mutex::new(Published::default()),
            history: Mutex::new(VecDeque::with_capacity(HISTORY_LEN)),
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

    /// The driver's sample of the latest frame into the history, unless the HTTP side is
    /// copying it (then this sample is skipped) or the physics has not ticked since `last`.
    /// The tick sampled.
    pub(super) fn sample_history(&self, last: Option<u64>) -> Option<u64> {
        let snap = self.worker.live.latest()?;
        if Some(snap.tick) == last {
            return last;
        }
        let Ok(mut h) = self.history.try_lock() else {
            return last;
        };
        if h.len() >= HISTORY_LEN {
            h.pop_front();
        }
        h.push_back(Frame::from_snapshot(&snap));
        Some(snap.tick)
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

    /// The worker's counters, each with its name ([`WORKER_COUNTERS`], in that order).
    fn worker_counters(&self) -> impl Iterator<Item = (&'static CounterName, u64)> {
        let w = &self.worker;
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let values = [
            get(&w.ticks),
            get(&w.overruns),
            get(&w.demand_errors),
            get(&w.late_demands),
            get(&w.records_dropped),
            get(&w.live.skipped),
        ];
        WORKER_COUNTERS.iter().zip(values)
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
        for (c, v) in self.worker_counters() {
            s.counters.insert(c.key.into(), v);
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

    fn history(&self) -> Vec<Frame> {
        lock(&self.history).iter().cloned().collect()
    }

    fn metrics(&self, e: &mut Exposition) {
        let (status, commanding) = {
            let p = lock(&self.published);
            (p.status.clone(), p.commanding)
        };
        write_metrics(e, &status, commanding);
        for (c, v) in self.worker_counters() {
            let name = format!("vmp_{}_total", c.key);
            e.single(&name, c.help, Kind::Counter, v as f64);
        }
        let live = &self.worker.live;
        live.lateness
            .write(e, "vmp_tick_lateness_seconds", LATENESS_HELP);
        live.step.write(e, "vmp_step_seconds", STEP_HELP);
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
    for c in DRIVER_COUNTERS {
        if let Some(v) = s.counters.get(c.key) {
            let name = format!("vmp_{}_total", c.key);
            e.single(&name, c.help, Kind::Counter, *v as f64);
        }
    }
}

const fn counter(key: &'static str, label: &'static str, help: &'static str) -> CounterName {
    CounterName { key, label, help }
}

/// The worker's counters in the status: key (`vmp_<key>_total` in `/metrics`), label, help.
const WORKER_COUNTERS: &[CounterName] = &[
    counter("ticks", "controller ticks", "Controller ticks run."),
    counter(
        "overruns",
        "ticks started late (overruns)",
        "Ticks that started more than a period late.",
    ),
    counter(
        "demand_errors",
        "setpoints the physics refused",
        "Setpoints the physics refused (wrong count or not finite).",
    ),
    counter(
        "late_demands",
        "setpoints taken after their tick",
        "Setpoints the physics took after their tick (published too late for it).",
    ),
    counter(
        "records_dropped",
        "recorder rows dropped",
        "Recorder rows dropped: the writer fell behind.",
    ),
    counter(
        "live_snapshots_skipped",
        "snapshots the live view missed",
        "Ticks whose snapshot the live view did not get (it was reading the last).",
    ),
];

/// The figures of the status's `timing_us`, named as the page shows them (µs).
const TIMING_NAMES: &[CounterName] = &[
    counter("lateness_p50", "tick lateness, median", LATENESS_HELP),
    counter(
        "lateness_p99",
        "tick lateness, 99th percentile",
        LATENESS_HELP,
    ),
    counter("lateness_max", "tick lateness, worst", LATENESS_HELP),
    counter("step_p50", "physics step, median", STEP_HELP),
    counter("step_mean", "physics step, mean", STEP_HELP),
    counter("step_max", "physics step, worst", STEP_HELP),
];
const LATENESS_HELP: &str = "How late each controller tick started after its deadline.";
const STEP_HELP: &str = "Time of one tick's physics (the controller step and the rapier steps).";

/// Every counter and timing figure of the status, named in words: the page's labels, and
/// the help of the same counter in `/metrics`.
pub fn counter_names() -> Vec<CounterName> {
    [WORKER_COUNTERS, DRIVER_COUNTERS, TIMING_NAMES].concat()
}

/// The driver's and the dialect's counters in the status: key (`vmp_<key>_total` in
/// `/metrics`), label, help.
const DRIVER_COUNTERS: &[CounterName] = &[
    counter(
        "decode_errors",
        "input not decoded",
        "Input the dialect could not decode.",
    ),
    counter(
        "refused_commands",
        "commands refused",
        "Host commands the dialect refused.",
    ),
    counter(
        "ignored_peers",
        "input from other peers ignored",
        "Input from peers the dialect ignores (not the commanding host, not allowed).",
    ),
    counter(
        "denied",
        "denied by [server] allow",
        "Datagrams and connections from hosts outside [server] allow.",
    ),
    counter(
        "send_errors",
        "replies not sent",
        "Replies that could not be sent.",
    ),
    counter("recv_errors", "failed socket reads", "Failed socket reads."),
    counter(
        "host_commands",
        "host commands accepted",
        "Host commands the dialect accepted.",
    ),
    counter(
        "state_changes",
        "state changes",
        "Controller state changes.",
    ),
    counter("faults", "faults latched", "Faults latched."),
    counter(
        "replies_dropped",
        "replies dropped: too many waiting",
        "Replies the dialect dropped: too many waiting.",
    ),
    counter(
        "events_dropped",
        "events dropped: too many waiting",
        "Events the dialect dropped: too many waiting.",
    ),
    counter(
        "live_events_dropped",
        "events the live view missed",
        "Events the live view did not get: more came than it keeps.",
    ),
    counter(
        "tcp_connections",
        "TCP connections accepted",
        "TCP connections accepted.",
    ),
];

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A T3R3's hub at 1 kHz whose worker never ticks (the live tests' own).
    pub(in crate::server::live) fn hub() -> Arc<LiveHub> {
        let p = crate::config::parse(crate::config::builtin::T3R3, "t3r3").unwrap();
        LiveHub::new(
            Scene::new(&p, "live", "vmp"),
            Arc::new(WorkerShared::default()),
            std::time::Instant::now(),
            1000.0,
            StopHandle::new(),
        )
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
}
