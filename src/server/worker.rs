//! The real-time physics worker: the [`Sim`] on its own OS thread, one controller tick per
//! period, paced with absolute deadlines against the monotonic clock.
//!
//! - Tick k is due at `epoch + k·Δt`. The worker sleeps until [`WorkerConfig::spin`] before the
//!   deadline, then spins to it, so simulated time (k·Δt) is wall time since the epoch. A late
//!   tick is never skipped and the deadlines never move: after a stall the worker runs the
//!   missed ticks back to back until it is on time again, so simulated time cannot drift.
//! - A tick that starts more than one period after its deadline is an *overrun* (counted, with
//!   the stalls they come in; the driver logs a summary of them, `super::pacing`: the worker
//!   does no I/O). Its first ticks measure what the pacing can promise here (the pacing floor).
//! - Setpoints come in through a triple buffer (latest value wins, wait-free on both sides) and
//!   snapshots go out through another one: nothing the network holds can stall the physics.
//!   Each setpoint carries the tick it takes effect at, [`DEMAND_DELAY_TICKS`] after the
//!   snapshot its dialect had ([`DemandQueue`]), so the latency from a feedback to the drive is
//!   fixed rather than whatever the two threads' timing gives.
//! - Every snapshot is offered to the recorder with `try_send` on a bounded channel; a full
//!   channel drops the record and counts it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::pacing::{Floor, FloorSampler, Pacing};
use crate::sim::{Sim, Snapshot, MAX_ACTUATORS};
use crate::sys::sched::{pin_to_cpu, realtime, rt_throttled, tighten_timer_slack};

/// The drive's command latency, in ticks: a demand the dialect made while the latest snapshot
/// it had was that of tick k is applied by the physics at tick k + `DEMAND_DELAY_TICKS` (its
/// target is in force from that tick on), however late in tick k's period the network thread
/// got to it. The tick a feedback reports therefore fixes when the setpoint it accepted takes
/// effect, which a host (and `vmp fit` on a recording) can rely on. One tick of slack over the
/// shortest possible latency (the next tick): the network thread may take up to a whole period
/// (less the physics step) between reading the snapshot and publishing the demand. A demand
/// published later than that is applied at the first tick that sees it, and counted
/// ([`WorkerShared::late_demands`]).
pub const DEMAND_DELAY_TICKS: u64 = 2;

/// A setpoint as the worker takes it: fixed size, no allocation on either side.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct DemandSlot {
    /// Increases with every new demand (0: none, an empty slot).
    pub seq: u64,
    /// The tick from which this demand is in force (0: the next tick the worker runs).
    pub apply_at: u64,
    /// Number of targets the dialect gave (refused by the worker unless it is the platform's).
    pub n: usize,
    pub targets: [f64; MAX_ACTUATORS],
    /// Drive fraction per actuator (1 = full power).
    pub drive: [f64; MAX_ACTUATORS],
    /// When the network thread had the message this demand came from (ns since the epoch;
    /// 0: not known): the worker times it from there to the tick that applies it
    /// ([`WorkerReport::demand_age`]).
    pub heard_ns: u64,
}

impl Default for DemandSlot {
    fn default() -> Self {
        DemandSlot {
            seq: 0,
            apply_at: 0,
            n: 0,
            targets: [0.0; MAX_ACTUATORS],
            drive: [1.0; MAX_ACTUATORS],
            heard_ns: 0,
        }
    }
}

/// Demands not yet known to be applied, at most [`DemandQueue::LEN`] ticks of them: what the
/// network thread hands the worker through the triple buffer. The triple buffer keeps only
/// the latest value, so each value carries the recent demands as well: a demand published
/// while the worker was between two reads is not lost when the next one follows before the
/// worker reads again. Per apply tick only the latest demand is kept (it supersedes the
/// others at that tick).
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct DemandQueue {
    slots: [DemandSlot; DemandQueue::LEN],
}

/// What the worker does with the queue at a tick.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Due {
    /// Nothing new is due at this tick.
    Nothing,
    /// Apply this demand from this tick on; `late` when it was due at an earlier tick (it was
    /// published after that tick had started).
    Apply { slot: DemandSlot, late: bool },
}

impl DemandQueue {
    /// Distinct apply ticks kept: covers a worker up to this many ticks behind its reads.
    pub const LEN: usize = 4;

    /// Add `slot` (its `seq` above every earlier one): it replaces a demand for the same apply
    /// tick, else the one with the lowest apply tick (the oldest, applied long since).
    pub fn push(&mut self, slot: DemandSlot) {
        let i = self
            .slots
            .iter()
            .position(|s| s.seq != 0 && s.apply_at == slot.apply_at)
            .or_else(|| self.slots.iter().position(|s| s.seq == 0))
            .or_else(|| {
                (0..self.slots.len()).min_by_key(|&j| (self.slots[j].apply_at, self.slots[j].seq))
            })
            .unwrap_or(0);
        self.slots[i] = slot;
    }

    /// The demand to apply at tick `k`, given that every demand up to `applied` (a seq) was
    /// applied already: the newest one due (apply tick ≤ k) above `applied`.
    pub fn due(&self, k: u64, applied: u64) -> Due {
        let best = self
            .slots
            .iter()
            .filter(|s| s.seq > applied && s.apply_at <= k)
            .max_by_key(|s| s.seq);
        match best {
            Some(s) => Due::Apply {
                slot: *s,
                late: s.apply_at != 0 && s.apply_at < k,
            },
            None => Due::Nothing,
        }
    }
}

/// What the worker sends to the recorder.
#[derive(Clone, Debug)]
pub enum Record {
    Tick(Box<Snapshot>),
    /// A host command the dialect accepted, at `at_ns` since the epoch.
    Host {
        at_ns: u64,
        code: f64,
        values: [f64; 6],
    },
}

/// Counters shared between the worker and the driver (relaxed atomics: figures, not sync).
#[derive(Debug, Default)]
pub struct WorkerShared {
    pub stop: AtomicBool,
    pub ticks: AtomicU64,
    pub overruns: AtomicU64,
    /// Runs of consecutive overruns (stalls).
    pub stalls: AtomicU64,
    /// The pacing floor, measured over the first ticks (set once).
    pub floor: OnceLock<Floor>,
    /// Largest lateness since the driver last swapped it to 0 (ns).
    pub recent_max_late_ns: AtomicU64,
    pub max_late_ns: AtomicU64,
    pub max_step_ns: AtomicU64,
    pub step_ns_total: AtomicU64,
    pub demands: AtomicU64,
    pub demand_errors: AtomicU64,
    /// Demands applied after their tick ([`DEMAND_DELAY_TICKS`]): published too late for it.
    pub late_demands: AtomicU64,
    pub records_dropped: AtomicU64,
    /// Set when the physics stopped (diverged).
    pub failed: AtomicBool,
    /// The latest snapshot and the timing histograms, for the live view (never waits).
    pub live: super::live::WorkerLive,
}

/// Lateness histogram: 1 µs buckets up to 10 ms, then one overflow bucket.
#[derive(Clone, Debug)]
pub struct Histogram {
    buckets: Vec<u64>,
    count: u64,
    max_ns: u64,
}

const BUCKETS: usize = 10_000;

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            buckets: vec![0; BUCKETS + 1],
            count: 0,
            max_ns: 0,
        }
    }
}

impl Histogram {
    pub fn record(&mut self, ns: u64) {
        let b = ((ns / 1000) as usize).min(BUCKETS);
        self.buckets[b] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }
    pub fn count(&self) -> u64 {
        self.count
    }
    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 / 1000.0
    }
    /// The q-quantile (0..=1) in µs (upper edge of its bucket; the max for the overflow).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return if i == BUCKETS {
                    self.max_us()
                } else {
                    ((i + 1) as f64).min(self.max_us().max(i as f64))
                };
            }
        }
        self.max_us()
    }
}

/// Overruns (ticks that start more than a period late) and the runs they come in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Overruns {
    pub count: u64,
    /// Runs of consecutive overruns: one stall makes every tick due during it late.
    pub episodes: u64,
    late_before: bool,
}

impl Overruns {
    /// Count a tick `late_ns` after its deadline, with period `dt_ns`; true if it overran.
    pub fn record(&mut self, late_ns: u64, dt_ns: u64) -> bool {
        let over = late_ns > dt_ns;
        if over {
            self.count += 1;
            if !self.late_before {
                self.episodes += 1;
            }
        }
        self.late_before = over;
        over
    }
}

/// What the worker reports when it stops.
#[derive(Clone, Debug, Default)]
pub struct WorkerReport {
    pub ticks: u64,
    /// Demands applied after their tick ([`DEMAND_DELAY_TICKS`]).
    pub late_demands: u64,
    /// Overruns, and the stalls they came in (one stall of the thread makes every tick due
    /// during it late, then the worker catches up).
    pub overruns: Overruns,
    pub lateness: Histogram,
    pub step: Histogram,
    /// Per applied demand, from the moment the network thread had its message to the start
    /// of the tick that put its targets in force: what the daemon adds between a host's last
    /// byte and the physics (the transport before it not included).
    pub demand_age: Histogram,
    /// Why the physics stopped early, if it did.
    pub error: Option<String>,
}

/// Pacing of the worker.
#[derive(Copy, Clone, Debug)]
pub struct WorkerConfig {
    /// Sleep until this long before each deadline, then spin.
    pub spin: Duration,
    /// Never sleep: spin through the whole period (`pacing = "busy"`).
    pub busy: bool,
    /// 1..=99: run the worker under SCHED_FIFO at this priority (needs CAP_SYS_NICE; falls
    /// back to normal scheduling with a warning). 0: normal scheduling.
    pub rt_priority: u8,
    /// Pin the worker to this CPU (Linux; a refusal is a warning). `None`: wherever the
    /// scheduler puts it.
    pub cpu: Option<usize>,
}

/// A running worker.
pub struct Worker {
    pub shared: Arc<WorkerShared>,
    thread: Option<JoinHandle<WorkerReport>>,
}

impl Worker {
    /// Start the worker thread; tick 0 is due at `epoch`.
    pub fn start(
        sim: Sim,
        epoch: Instant,
        config: WorkerConfig,
        demand: triple_buffer::Output<DemandQueue>,
        snapshots: triple_buffer::Input<Option<Snapshot>>,
        recorder: Option<SyncSender<Record>>,
    ) -> std::io::Result<Worker> {
        let shared = Arc::new(WorkerShared::default());
        let s2 = shared.clone();
        let thread = std::thread::Builder::new()
            .name("vmp-physics".into())
            .spawn(move || run(sim, epoch, config, demand, snapshots, recorder, &s2))?;
        Ok(Worker {
            shared,
            thread: Some(thread),
        })
    }

    /// Stop after the current tick and return the report.
    pub fn stop(mut self) -> WorkerReport {
        self.shared.stop.store(true, Ordering::Release);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => WorkerReport {
                error: Some("the physics thread panicked".into()),
                ..WorkerReport::default()
            },
            None => WorkerReport::default(),
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Set the calling thread up as a paced thread: tight timer slack, then `config`'s CPU and
/// priority; returns the warnings (a refused pin or priority), for the caller to print.
fn prepare(config: &WorkerConfig, what: &str) -> Vec<String> {
    tighten_timer_slack();
    let mut notes = Vec::new();
    if let Some(cpu) = config.cpu {
        if let Err(e) = pin_to_cpu(cpu) {
            notes.push(format!("{what} not pinned to CPU {cpu} ({e})"));
        }
    }
    if config.rt_priority == 0 && config.busy {
        // A thread that never sleeps must not run under a real-time policy it inherited
        // (a process started under `chrt`, or spawned by a real-time thread): the kernel's
        // real-time throttling would stop it for 50 ms every second.
        if let Err(e) = realtime(0) {
            notes.push(format!("{what}: normal scheduling refused ({e})"));
        }
    }
    if config.rt_priority > 0 {
        if let Err(e) = realtime(config.rt_priority) {
            notes.push(format!(
                "SCHED_FIFO refused ({e}): {what} at normal priority"
            ));
        } else if config.busy && rt_throttled() {
            notes.push(format!(
                "{what}: busy pacing under SCHED_FIFO with kernel.sched_rt_runtime_us != -1: \
                 the kernel will stop it for 50 ms every second (use rt_priority = 0 with \
                 busy pacing, or set the sysctl to -1)"
            ));
        }
    }
    notes
}

/// What [`pacer_baseline`] measured: the lateness of an empty loop paced exactly as the worker.
#[derive(Clone, Debug, Default)]
pub struct PacerReport {
    pub lateness: Histogram,
    pub overruns: Overruns,
    pub notes: Vec<String>,
}

/// The machine's own pacing floor: a thread set up and paced exactly as the worker (`config`,
/// period `dt`), doing nothing in its ticks, for `duration`. Its lateness is what the OS and the
/// hypervisor add to any paced loop here; the worker's lateness above it is vmp's.
pub fn pacer_baseline(
    dt: Duration,
    duration: Duration,
    config: WorkerConfig,
) -> std::io::Result<PacerReport> {
    let t = std::thread::Builder::new()
        .name("vmp-pacer".into())
        .spawn(move || {
            let mut r = PacerReport {
                notes: prepare(&config, "pacer"),
                ..PacerReport::default()
            };
            let dt_ns = dt.as_nanos().max(1) as u64;
            let n = (duration.as_nanos() as u64 / dt_ns).max(1);
            let epoch = Instant::now() + dt;
            for k in 0..n {
                let deadline = epoch + Duration::from_nanos(k.saturating_mul(dt_ns));
                wait_until(deadline, config.spin, config.busy);
                let late = deadline.elapsed().as_nanos() as u64;
                r.lateness.record(late);
                r.overruns.record(late, dt_ns);
            }
            if config.rt_priority > 0 {
                let _ = realtime(0);
            }
            r
        })?;
    t.join()
        .map_err(|_| std::io::Error::other("the pacer thread panicked"))
}

/// Sleep until `spin` before `deadline`, then spin until it; with `busy`, spin all the way.
/// How late the (last) sleep woke, ns; `None` when it did not sleep.
fn wait_until(deadline: Instant, spin: Duration, busy: bool) -> Option<u64> {
    let mut overshoot = None;
    loop {
        let now = Instant::now();
        if now >= deadline {
            return overshoot;
        }
        let left = deadline - now;
        if left > spin && !busy {
            let wake = now + (left - spin);
            std::thread::sleep(left - spin);
            overshoot = Some(Instant::now().saturating_duration_since(wake).as_nanos() as u64);
        } else {
            while Instant::now() < deadline {
                std::hint::spin_loop();
            }
            return overshoot;
        }
    }
}

fn run(
    mut sim: Sim,
    epoch: Instant,
    config: WorkerConfig,
    mut demand: triple_buffer::Output<DemandQueue>,
    mut snapshots: triple_buffer::Input<Option<Snapshot>>,
    recorder: Option<SyncSender<Record>>,
    shared: &WorkerShared,
) -> WorkerReport {
    // Before the first tick: the only lines the worker ever prints.
    let notes = prepare(&config, "physics thread");
    for n in &notes {
        tracing::warn!("{n}");
    }
    if notes.is_empty() && (config.rt_priority > 0 || config.cpu.is_some()) {
        let prio = match config.rt_priority {
            0 => "normal priority".to_string(),
            p => format!("SCHED_FIFO priority {p}"),
        };
        let cpu = config
            .cpu
            .map(|c| format!(", on CPU {c}"))
            .unwrap_or_default();
        tracing::info!("physics thread at {prio}{cpu}");
    }
    let dt_ns = (sim.dt() * 1e9).round().max(1.0) as u64;
    let n = sim.actuator_count();
    let mut report = WorkerReport::default();
    let mut seq = 0u64;
    let mut recorder = recorder;
    let mut floor = Some(FloorSampler::new(Pacing {
        period_ns: dt_ns,
        spin_ns: config.spin.as_nanos() as u64,
        busy: config.busy,
    }));
    loop {
        if shared.stop.load(Ordering::Acquire) {
            break;
        }
        let k = sim.tick_index();
        let deadline = epoch + Duration::from_nanos(k.saturating_mul(dt_ns));
        let overshoot = wait_until(deadline, config.spin, config.busy);
        let start = Instant::now();
        let late = start.saturating_duration_since(deadline).as_nanos() as u64;
        report.lateness.record(late);
        shared.recent_max_late_ns.fetch_max(late, Ordering::Relaxed);
        shared.max_late_ns.fetch_max(late, Ordering::Relaxed);
        let stalls = report.overruns.episodes;
        if report.overruns.record(late, dt_ns) {
            if report.overruns.episodes > stalls {
                shared.stalls.fetch_add(1, Ordering::Relaxed);
            }
            shared.overruns.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(f) = floor.as_mut().and_then(|f| f.record(overshoot, late)) {
            let _ = shared.floor.set(f);
            floor = None;
        }

        demand.update();
        if let Due::Apply { slot: d, late } = demand.peek_output_buffer().due(k, seq) {
            seq = d.seq;
            shared.demands.fetch_add(1, Ordering::Relaxed);
            if d.heard_ns > 0 {
                let since_epoch = start.saturating_duration_since(epoch).as_nanos() as u64;
                report
                    .demand_age
                    .record(since_epoch.saturating_sub(d.heard_ns));
            }
            if late {
                shared.late_demands.fetch_add(1, Ordering::Relaxed);
            }
            // A wrong count or a non-finite target is refused: the last targets stay.
            let ok = d.n == n && sim.set_targets(&d.targets[..n]).is_ok();
            if ok {
                sim.set_drive(&d.drive[..n]);
            } else {
                shared.demand_errors.fetch_add(1, Ordering::Relaxed);
            }
        }

        match sim.tick() {
            Ok(s) => {
                snapshots.write(Some(s));
                shared.live.offer(&s);
                if let Some(tx) = &recorder {
                    match tx.try_send(Record::Tick(Box::new(s))) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => {
                            shared.records_dropped.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(TrySendError::Disconnected(_)) => recorder = None,
                    }
                }
            }
            Err(e) => {
                report.error = Some(e.to_string());
                shared.failed.store(true, Ordering::Release);
                break;
            }
        }
        let step = start.elapsed().as_nanos() as u64;
        report.step.record(step);
        shared.live.timing(late, step);
        shared.max_step_ns.fetch_max(step, Ordering::Relaxed);
        shared.step_ns_total.fetch_add(step, Ordering::Relaxed);
        report.ticks += 1;
        shared.ticks.fetch_add(1, Ordering::Relaxed);
    }
    report.late_demands = shared.late_demands.load(Ordering::Relaxed);
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{self, builtin};

    fn start_t3r3(queue: usize) -> (Worker, std::sync::mpsc::Receiver<Record>, Instant) {
        start_paced(queue, false)
    }

    fn start_paced(
        queue: usize,
        busy: bool,
    ) -> (Worker, std::sync::mpsc::Receiver<Record>, Instant) {
        let p = config::parse(builtin::T3R3, "t3r3").unwrap();
        let sim = Sim::new(&p);
        let (_din, dout) = triple_buffer::triple_buffer(&DemandQueue::default());
        let (sin, _sout) = triple_buffer::triple_buffer(&None);
        let (tx, rx) = std::sync::mpsc::sync_channel(queue);
        let epoch = Instant::now();
        let cfg = WorkerConfig {
            spin: Duration::from_micros(200),
            busy,
            rt_priority: 0,
            cpu: None,
        };
        let w = Worker::start(sim, epoch, cfg, dout, sin, Some(tx)).unwrap();
        (w, rx, epoch)
    }

    /// Simulated time is wall time: after a stretch of wall time the worker has run as many
    /// ticks as there were periods (it catches up after a stall instead of drifting), and a
    /// recorder that never reads does not slow it down: the records are dropped and counted.
    #[test]
    fn paced_to_wall_time_and_a_stuck_recorder_drops_instead_of_stalling() {
        let (w, rx, epoch) = start_t3r3(16);
        std::thread::sleep(Duration::from_millis(300));
        let shared = w.shared.clone();
        let elapsed = epoch.elapsed().as_secs_f64();
        let ticks = shared.ticks.load(Ordering::Relaxed) as f64;
        let report = w.stop();
        // Within 15 ticks of wall time (allowing for the stop and a loaded machine).
        assert!(
            (ticks - elapsed * 1000.0).abs() < 15.0,
            "{ticks} ticks in {elapsed} s"
        );
        let dropped = shared.records_dropped.load(Ordering::Relaxed);
        assert!(
            dropped as f64 > ticks - 40.0,
            "only {dropped} of {ticks} dropped"
        );
        assert_eq!(rx.try_iter().count(), 16);
        assert_eq!(report.ticks, report.lateness.count());
        assert!(report.error.is_none());
    }

    /// Busy pacing (never sleeping) keeps the same deadlines: never more ticks than periods
    /// (a pacer that runs free would step ~30 times as often). The lower bound is loose on
    /// purpose: on a loaded machine the thread is descheduled, and that is not what this checks
    /// (a hard lower bound failed with 301 ticks in 0.325 s under a load of 17 on 2 cores).
    #[test]
    fn busy_pacing_keeps_wall_time() {
        let (w, _rx, epoch) = start_paced(16, true);
        std::thread::sleep(Duration::from_millis(300));
        let ticks = w.shared.ticks.load(Ordering::Relaxed) as f64;
        let elapsed = epoch.elapsed().as_secs_f64();
        let report = w.stop();
        assert!(
            ticks <= elapsed * 1000.0 + 2.0 && ticks >= elapsed * 500.0,
            "{ticks} ticks in {elapsed} s"
        );
        assert!(report.error.is_none());
    }

    /// The pacer baseline takes one sample per period of its duration, each one late by a
    /// measured amount (never early), and reports a pin it could not make.
    #[test]
    fn pacer_baseline_samples_every_period() {
        let cfg = WorkerConfig {
            spin: Duration::from_micros(200),
            busy: false,
            rt_priority: 0,
            cpu: None,
        };
        let r = pacer_baseline(Duration::from_millis(1), Duration::from_millis(200), cfg).unwrap();
        assert_eq!(r.lateness.count(), 200);
        assert!(r.notes.is_empty(), "{:?}", r.notes);
        assert!(r.overruns.count <= r.lateness.count());
        let bad_pin = WorkerConfig {
            cpu: Some(1000),
            ..cfg
        };
        let r =
            pacer_baseline(Duration::from_millis(1), Duration::from_millis(5), bad_pin).unwrap();
        assert_eq!(r.lateness.count(), 5);
        assert!(
            r.notes.iter().any(|n| n.contains("CPU 1000")),
            "{:?}",
            r.notes
        );
    }

    fn slot(seq: u64, apply_at: u64, target: f64) -> DemandSlot {
        let mut s = DemandSlot {
            seq,
            apply_at,
            n: 1,
            ..DemandSlot::default()
        };
        s.targets[0] = target;
        s
    }

    /// A demand takes effect at its tick, not before (the latency from a feedback to the drive
    /// is fixed), and a late one at the first tick that sees it, flagged.
    #[test]
    fn a_demand_waits_for_its_tick_and_a_late_one_is_flagged() {
        let mut q = DemandQueue::default();
        q.push(slot(1, 12, 0.1));
        assert_eq!(q.due(10, 0), Due::Nothing);
        assert_eq!(q.due(11, 0), Due::Nothing);
        assert_eq!(
            q.due(12, 0),
            Due::Apply {
                slot: slot(1, 12, 0.1),
                late: false
            }
        );
        assert_eq!(q.due(13, 1), Due::Nothing, "applied once");
        assert_eq!(
            q.due(14, 0),
            Due::Apply {
                slot: slot(1, 12, 0.1),
                late: true
            }
        );
        // Before the first snapshot a demand is due at once, never late.
        let mut q = DemandQueue::default();
        q.push(slot(1, 0, 0.2));
        assert!(matches!(q.due(7, 0), Due::Apply { late: false, .. }));
    }

    /// Regression: the triple buffer keeps only the latest value, so a demand published while
    /// the worker was between two reads was lost when the next one (for a later tick) followed
    /// before the worker read again; the drive skipped a setpoint a feedback had reported.
    #[test]
    fn regression_a_demand_overwritten_before_the_worker_read_it_was_lost() {
        let mut q = DemandQueue::default();
        q.push(slot(1, 12, 0.1));
        q.push(slot(2, 13, 0.2));
        // The worker reads once, after both were published: each still comes at its tick.
        let d12 = q.due(12, 0);
        assert_eq!(
            d12,
            Due::Apply {
                slot: slot(1, 12, 0.1),
                late: false
            }
        );
        assert_eq!(
            q.due(13, 1),
            Due::Apply {
                slot: slot(2, 13, 0.2),
                late: false
            }
        );
        // Two for one tick: the later supersedes the earlier.
        q.push(slot(3, 14, 0.3));
        q.push(slot(4, 14, 0.4));
        assert_eq!(
            q.due(14, 2),
            Due::Apply {
                slot: slot(4, 14, 0.4),
                late: false
            }
        );
        // More ticks than the queue holds: the oldest goes, the newest stay.
        for (i, k) in (20..20 + DemandQueue::LEN as u64 + 2).enumerate() {
            q.push(slot(5 + i as u64, k, 0.0));
        }
        let last = 5 + DemandQueue::LEN as u64 + 1;
        let newest = 20 + DemandQueue::LEN as u64 + 1;
        assert_eq!(
            q.due(newest, 4),
            Due::Apply {
                slot: slot(last, newest, 0.0),
                late: false
            }
        );
        assert_eq!(q.due(19, 4), Due::Nothing);
    }

    #[test]
    fn overruns_are_counted_with_the_stalls_they_come_in() {
        let mut o = Overruns::default();
        // A 3.5 ms stall at 1 kHz: the three ticks due during it overrun, then on time.
        for late in [0, 3_500_000, 2_500_000, 1_500_000, 500_000, 0, 1_200_000, 0] {
            o.record(late, 1_000_000);
        }
        assert_eq!((o.count, o.episodes), (4, 2));
        assert!(
            !o.record(1_000_000, 1_000_000),
            "exactly a period late is on time"
        );
    }

    #[test]
    fn histogram_quantiles() {
        let mut h = Histogram::default();
        for us in 0..100u64 {
            h.record(us * 1000 + 500);
        }
        assert_eq!(h.count(), 100);
        assert_eq!(h.quantile_us(0.5), 50.0);
        assert_eq!(h.quantile_us(0.99), 99.0);
        assert!((h.max_us() - 99.5).abs() < 1e-9);
        h.record(50_000_000);
        assert_eq!(h.quantile_us(1.0), 50_000.0);
    }
}
