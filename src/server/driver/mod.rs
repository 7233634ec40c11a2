//! The tokio driver: sockets in, the dialect in the middle, setpoints to the worker, replies
//! and events out. Thin on purpose: every decision is the dialect's.
//!
//! One current-thread runtime and a `LocalSet`: the [`Driver`] (owning the dialect) sits in an
//! `Rc<RefCell<_>>` and every socket task calls it directly on input (no hop through a
//! channel), never holding the borrow across an `.await`. For every input the driver hands the
//! dialect the latest snapshot first, then the bytes, then drains `poll_transmit` (sent at
//! once, non-blocking), `poll_demand` (published to the worker's triple buffer) and
//! `poll_event`. A timer task ([`timer_loop`], on a [`Timer`]) honours `poll_timeout`,
//! refreshes the plant state at `plant_refresh_hz`, logs metrics and overruns, and runs the
//! shutdown.
//!
//! The transports are rooms of their own: [`super::udp`], [`super::tcp`], [`super::serial`]
//! each bind or open their endpoints, run their receiving tasks (which call the driver's
//! `on_…` methods) and own the sending half the driver replies through.

mod connections;
mod datagrams;
mod ptys;

use std::cell::RefCell;
use std::net::SocketAddr;
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::Arc;

use tokio::sync::Notify;
use tracing::Level;
use vmp_protocol::sources::{self, Admission, Source};
use vmp_protocol::{AllowList, Dialect, Event, Farewell, Instant, Peer, PeerClass, Stats};

use super::budget::Budgets;
use super::counters::Counters;
use super::live::LiveFeed;
use super::log::{self, Limiters};
use super::pacing::{Line, OverrunLog, StallBudget, Totals};
use super::report::Conformance;
use super::serial::{SendOutcome, SerialOut};
use super::stop::StopHandle;
use super::tcp::{ConnTasks, TcpOut, TcpSend};
use super::timer::Timer;
use super::udp::{self, UdpOut};
use super::worker::{DemandQueue, DemandSlot, Record, WorkerShared, DEMAND_DELAY_TICKS};
use crate::config::ServerSettings;
use crate::sim::{Snapshot, MAX_ACTUATORS};
use crate::sys::socket::{is_icmp_report, Unreachable};

/// Timing of the driver's own chores.
#[derive(Copy, Clone, Debug)]
pub struct DriverTiming {
    /// The plant refresh period when no input arrives.
    pub refresh_ns: u64,
    /// The metrics line's period (0: none).
    pub metrics_ns: u64,
    /// How long a stop waits for the platform to park.
    pub shutdown_timeout_ns: u64,
    /// A rate-rule violation this soon after the kernel dropped datagrams is not charged to
    /// the host: twice the rule's window (the Moog dialect's `rate_window` frames, the vmp
    /// dialect's command period), at least [`RATE_EXCUSE_MIN_NS`].
    pub rate_excuse_ns: u64,
    /// The longest physics stall the dialect's timing allows (a longer one is a loud line).
    pub stall_budget: StallBudget,
}

/// The shortest window of the rate-rule excuse: 1 s.
pub const RATE_EXCUSE_MIN_NS: u64 = 1_000_000_000;

impl DriverTiming {
    pub fn from_settings(s: &ServerSettings) -> DriverTiming {
        DriverTiming {
            refresh_ns: (1e9 / s.plant_refresh_hz).round() as u64,
            metrics_ns: (s.metrics_interval_s * 1e9).round() as u64,
            shutdown_timeout_ns: (s.shutdown_timeout_s * 1e9).round() as u64,
            rate_excuse_ns: rate_excuse_ns(s),
            stall_budget: s.stall_budget(),
        }
    }
}

fn rate_excuse_ns(s: &ServerSettings) -> u64 {
    let window_s = match s.dialect {
        crate::config::DialectKind::Moog6dof2000e if s.moog.frame_rate_hz > 0.0 => {
            f64::from(s.moog.rate_window) / s.moog.frame_rate_hz
        }
        crate::config::DialectKind::Vmp if s.vmp.command_rate_hz > 0.0 => {
            1.0 / s.vmp.command_rate_hz
        }
        _ => 0.0,
    };
    ((2.0 * window_s * 1e9) as u64).max(RATE_EXCUSE_MIN_NS)
}

/// What a [`Driver`] is built from.
pub struct DriverSetup {
    /// The dialect the daemon speaks.
    pub dialect: Box<dyn Dialect>,
    /// The daemon's time 0 (the worker's too).
    pub epoch: std::time::Instant,
    /// The worker's snapshots.
    pub snapshots: triple_buffer::Output<Option<Snapshot>>,
    /// The worker's demand.
    pub demand: triple_buffer::Input<DemandQueue>,
    /// The platform's actuator count.
    pub actuators: usize,
    /// `[server] allow`: who may talk to the daemon at all.
    pub allow: AllowList,
    pub conformance: Conformance,
    /// The recorder's queue, for host commands.
    pub recorder: Option<SyncSender<Record>>,
    /// The worker's counters.
    pub worker: Arc<WorkerShared>,
    pub timing: DriverTiming,
    /// The live view's feed (`[server] http`), if served.
    pub live: Option<LiveFeed>,
    pub limits: NetLimits,
}

/// The `[server]` limits of the transports.
#[derive(Copy, Clone, Debug)]
pub struct NetLimits {
    /// `udp_peer_rate_hz`: the budget of each UDP source that does not command.
    pub udp_peer_rate_hz: f64,
    /// `tcp_max_connections`, lowered to what the descriptor limit leaves room for.
    pub tcp_max_connections: usize,
    /// `tcp_max_per_source`.
    pub tcp_max_per_source: usize,
    /// `tcp_idle_timeout_s`.
    pub tcp_idle_timeout: std::time::Duration,
    /// `tcp_peer_queue_bytes`.
    pub tcp_peer_queue_bytes: usize,
}

impl NetLimits {
    pub fn from_settings(s: &ServerSettings) -> NetLimits {
        let mut max = s.tcp_max_connections;
        if let Some(room) = super::tcp::fd_room() {
            if max > room {
                tracing::warn!(
                    "tcp_max_connections {max} lowered to {room}: the descriptor limit (ulimit -n) \
                     leaves room for no more"
                );
                max = room;
            }
        }
        NetLimits {
            udp_peer_rate_hz: s.udp_peer_rate_hz,
            tcp_max_connections: max,
            tcp_max_per_source: s.tcp_max_per_source,
            tcp_idle_timeout: std::time::Duration::from_secs_f64(s.tcp_idle_timeout_s),
            tcp_peer_queue_bytes: s.tcp_peer_queue_bytes,
        }
    }
}

/// Why the driver closes a TCP connection itself.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum TcpClose {
    /// The table was full, or the newcomer's source held `tcp_max_per_source`: the least
    /// recently active connection that does not command (of that source; of the source
    /// holding the most) made room for a new one.
    Evicted,
    /// Every open connection commands (or the limit is 0): the newcomer is turned away.
    Full,
    /// Silent for `tcp_idle_timeout_s`, and not the commanding host.
    Idle,
}

impl TcpClose {
    fn describe(self) -> &'static str {
        match self {
            TcpClose::Evicted => "evicted to make room for a new connection",
            TcpClose::Full => "turned away: every connection slot is taken",
            TcpClose::Idle => "closed: idle",
        }
    }
}

/// Batches [`Driver::read_pending_udp`] reads from one socket before a due timeout.
const PENDING_BATCHES: usize = 8;

/// How often the driver looks for idle TCP connections.
const TCP_SWEEP_NS: u64 = 250_000_000;

pub struct Driver {
    dialect: Box<dyn Dialect>,
    epoch: std::time::Instant,
    snap: triple_buffer::Output<Option<Snapshot>>,
    last_plant_tick: Option<u64>,
    demand: triple_buffer::Input<DemandQueue>,
    /// The demands handed to the worker lately (the triple buffer carries them all).
    demands: DemandQueue,
    demand_seq: u64,
    n: usize,
    /// The transports' sending halves.
    pub(super) udp: UdpOut,
    pub(super) tcp: TcpOut,
    serial: Vec<SerialOut>,
    allow: AllowList,
    /// The budgets of the UDP sources that do not command.
    budgets: Budgets,
    limits: NetLimits,
    next_tcp_sweep: Instant,
    /// Per UDP socket, the kernel's drop counter as last read.
    udp_drops: Vec<u32>,
    /// When the kernel last dropped datagrams on a UDP socket.
    last_drop_at: Option<Instant>,
    /// The buffers of [`Driver::read_pending_udp`] (allocated on first use).
    pending_batch: Option<Box<crate::sys::socket::Batch>>,
    pub counters: Counters,
    pub conformance: Conformance,
    recorder: Option<SyncSender<Record>>,
    shared: Arc<WorkerShared>,
    log: Limiters,
    config: DriverTiming,
    next_refresh: Instant,
    next_metrics: Instant,
    /// The overrun lines, and whether the pacing floor was logged yet.
    overruns: OverrunLog,
    floor_logged: bool,
    shutdown_deadline: Option<Instant>,
    pub done: bool,
    pub parked_on_exit: bool,
    pub error: Option<String>,
    live: Option<LiveFeed>,
}

impl Driver {
    pub fn new(setup: DriverSetup) -> Driver {
        let DriverSetup {
            dialect,
            epoch,
            snapshots,
            demand,
            actuators,
            allow,
            conformance,
            recorder,
            worker,
            timing,
            live,
            limits,
        } = setup;
        Driver {
            dialect,
            epoch,
            snap: snapshots,
            last_plant_tick: None,
            demand,
            demands: DemandQueue::default(),
            demand_seq: 0,
            n: actuators,
            udp: UdpOut::default(),
            tcp: TcpOut::new(limits.tcp_peer_queue_bytes),
            serial: Vec::new(),
            allow,
            budgets: Budgets::new(limits.udp_peer_rate_hz),
            limits,
            next_tcp_sweep: Instant::ZERO,
            udp_drops: Vec::new(),
            last_drop_at: None,
            pending_batch: None,
            counters: Counters::default(),
            conformance,
            recorder,
            shared: worker,
            log: Limiters::default(),
            next_refresh: Instant::ZERO,
            next_metrics: Instant(timing.metrics_ns),
            config: timing,
            overruns: OverrunLog::new(Some(timing.stall_budget)),
            floor_logged: false,
            shutdown_deadline: None,
            done: false,
            parked_on_exit: true,
            error: None,
            live,
        }
    }

    pub fn now(&self) -> Instant {
        Instant(self.epoch.elapsed().as_nanos() as u64)
    }

    pub fn stats(&self) -> Stats {
        self.dialect.stats()
    }

    /// Drop the recorder's sender (so the writer can finish).
    pub fn close_recorder(&mut self) {
        self.recorder = None;
    }

    fn allowed(&self, addr: &SocketAddr) -> bool {
        self.allow.admits(addr.ip())
    }

    fn deny(&mut self, now: Instant, peer: Peer) {
        self.counters.denied += 1;
        self.log.denied.log(now, "denied", Level::INFO, || {
            format!("{peer} is not in the allow list: ignored")
        });
    }

    /// Hand the dialect the latest snapshot, if it is new.
    fn refresh_plant(&mut self, now: Instant) {
        if let Some(s) = self.snap.read().as_ref() {
            if self.last_plant_tick != Some(s.tick) {
                self.last_plant_tick = Some(s.tick);
                let p = s.to_plant_state();
                self.dialect.handle_plant(now, &p);
            }
        }
    }

    // --- The serial (pty) transport (`serial.rs`): `Peer::Serial(index)`. ---

    /// SIGHUP: the operator's restart of the controller ([`Dialect::restart`]), logged.
    pub fn on_restart(&mut self) {
        let now = self.now();
        let name = self.dialect.name();
        if self.dialect.restart(now) {
            log::info(
                now,
                format_args!("SIGHUP: the {name} controller restarts (power cycle)"),
            );
        } else {
            log::info(
                now,
                format_args!("SIGHUP ignored: the {name} dialect has no restart"),
            );
        }
        self.drain(now);
    }

    pub fn on_recv_error(&mut self, what: &str, e: &std::io::Error) {
        let now = self.now();
        self.counters.recv_errors += 1;
        self.log
            .io
            .log(now, "io", Level::WARN, || format!("{what}: {e}"));
    }

    fn send(&mut self, now: Instant, peer: Peer, payload: Vec<u8>) {
        match peer {
            Peer::Udp(addr) => match self.udp.send(addr, &payload) {
                Ok(n) => {
                    self.counters.datagrams_out += 1;
                    self.counters.bytes_out += n as u64;
                    self.counters.udp.count_out(n);
                }
                Err(udp::SendError::NoSocket) => self.counters.send_errors += 1,
                // The socket reports a queued ICMP error once, on whichever call comes first:
                // read which peer it names (not necessarily `addr`) and go on.
                Err(udp::SendError::Io(e)) if is_icmp_report(&e) => {
                    self.counters.send_errors += 1;
                    for u in self.udp.unreachable() {
                        self.on_unreachable(now, u);
                    }
                }
                Err(udp::SendError::Io(e)) => {
                    self.counters.send_errors += 1;
                    self.log
                        .io
                        .log(now, "io", Level::WARN, || format!("send to {addr}: {e}"));
                }
            },
            Peer::Tcp(addr) => {
                let len = payload.len() as u64;
                match self.tcp.send(&addr, payload) {
                    TcpSend::Sent => {
                        self.counters.stream_writes_out += 1;
                        self.counters.bytes_out += len;
                        self.counters.tcp.count_out(len as usize);
                    }
                    TcpSend::NoConnection => self.counters.send_errors += 1,
                    TcpSend::Stalled => {
                        // A peer that does not read its replies: cutting bytes out of a stream
                        // would break its framing, so the connection is closed instead.
                        self.counters.send_errors += 1;
                        self.log.io.log(now, "io", Level::WARN, || {
                            format!("tcp:{addr} does not keep up: disconnected")
                        });
                        self.tcp.remove(&addr);
                        self.dialect.handle_disconnect(now, Peer::Tcp(addr));
                    }
                }
            }
            Peer::Serial(i) => self.send_serial(now, i, &payload),
        }
    }

    /// Replies first (latency), then the setpoint, then the events.
    fn drain(&mut self, now: Instant) {
        loop {
            let mut progressed = false;
            while let Some(t) = self.dialect.poll_transmit() {
                progressed = true;
                self.send(now, t.peer, t.payload);
            }
            while let Some(d) = self.dialect.poll_demand() {
                progressed = true;
                self.publish_demand(now, &d);
            }
            while let Some(e) = self.dialect.poll_event() {
                progressed = true;
                self.on_event(e);
            }
            if !progressed {
                break;
            }
        }
    }

    /// Hand a demand to the worker, to take effect [`DEMAND_DELAY_TICKS`] after the tick of the
    /// snapshot the dialect has (at once before the first). A wrong count is passed on as it
    /// is: the worker refuses it and counts it (`demand_errors`), keeping the last good targets.
    fn publish_demand(&mut self, now: Instant, d: &vmp_protocol::Demand) {
        self.counters.demands += 1;
        if d.targets.len() != self.n {
            let (got, n) = (d.targets.len(), self.n);
            self.log.io.log(now, "io", Level::WARN, || {
                format!("the dialect demanded {got} targets for {n} actuators: refused")
            });
        }
        self.demand_seq += 1;
        let mut slot = DemandSlot {
            seq: self.demand_seq,
            apply_at: self
                .last_plant_tick
                .map_or(0, |k| k.saturating_add(DEMAND_DELAY_TICKS)),
            n: d.targets.len(),
            heard_ns: now.nanos(),
            ..DemandSlot::default()
        };
        let m = d.targets.len().min(MAX_ACTUATORS);
        slot.targets[..m].copy_from_slice(&d.targets[..m]);
        if let Some(drive) = &d.drive {
            for (s, v) in slot.drive.iter_mut().zip(drive) {
                *s = *v;
            }
        }
        self.demands.push(slot);
        self.demand.write(self.demands);
    }

    fn on_event(&mut self, e: Event) {
        if let Some(live) = &mut self.live {
            live.on_event(&e);
        }
        match e {
            Event::HostCommand {
                at, code, values, ..
            } => {
                self.counters.host_commands += 1;
                if let Some(tx) = &self.recorder {
                    let mut v = [0.0; 6];
                    for (d, s) in v.iter_mut().zip(&values) {
                        *d = *s;
                    }
                    let r = Record::Host {
                        at_ns: at.nanos(),
                        code: f64::from(code),
                        values: v,
                    };
                    match tx.try_send(r) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => self.counters.record_dropped += 1,
                        Err(TrySendError::Disconnected(_)) => self.recorder = None,
                    }
                }
            }
            Event::State { at, from, to } => {
                // Never rate-limited: each transition is a line.
                self.counters.state_changes += 1;
                log::info(at, format_args!("state {from} → {to}"));
            }
            Event::Fault { at, name, detail } => {
                self.counters.faults += 1;
                self.log.fault.log(at, "fault", Level::WARN, || {
                    format!("fault {name}: {detail}")
                });
            }
            Event::Rejected { at, peer, reason } => {
                self.counters.rejected += 1;
                self.log.rejected.log(at, "rejected", Level::INFO, || {
                    format!("{peer}: refused: {reason}")
                });
            }
            Event::Violation {
                at,
                peer,
                rule,
                detail,
                bytes,
            } => {
                let rate_rule = matches!(rule, "command_rate" | "declared_rate");
                if rate_rule
                    && self
                        .last_drop_at
                        .is_some_and(|t| at.since(t) <= self.config.rate_excuse_ns)
                {
                    // The daemon lost the host's datagrams, not the host its pace.
                    self.counters.rate_excused += 1;
                    self.log.flood.log(at, "flood", Level::INFO, || {
                        format!("{peer}: rule {rule} not charged (the kernel dropped datagrams): {detail}")
                    });
                    return;
                }
                self.conformance.add(at, peer, rule, &detail, &bytes);
                self.log.violation.log(at, "violation", Level::INFO, || {
                    format!("{peer}: rule {rule} broken: {detail}")
                });
            }
        }
    }

    /// The next instant the timer task must run.
    pub fn next_wake(&self) -> Instant {
        let mut t = self.next_refresh;
        if let Some(d) = self.dialect.poll_timeout() {
            t = t.min(d);
        }
        if self.config.metrics_ns > 0 {
            t = t.min(self.next_metrics);
        }
        if let Some(d) = self.shutdown_deadline {
            t = t.min(d);
        }
        if !self.tcp.is_empty() {
            t = t.min(self.next_tcp_sweep);
        }
        t
    }

    /// A stop was requested (`count` requests so far).
    pub fn on_stop_request(&mut self, count: u32) {
        let now = self.now();
        if self.shutdown_deadline.is_none() {
            log::info(now, format_args!("shutting down: parking the platform"));
            self.refresh_plant(now);
            self.dialect.shutdown(now);
            self.drain(now);
            self.shutdown_deadline = Some(now.add_nanos(self.config.shutdown_timeout_ns));
        }
        if count >= 2 && !self.done {
            tracing::info!("second stop request: not waiting for the platform to park");
            self.parked_on_exit = self.dialect.is_parked();
            self.done = true;
        }
    }

    pub fn on_timer(&mut self) {
        let now = self.now();
        if now >= self.next_refresh || self.dialect.poll_timeout().is_some_and(|t| t <= now) {
            self.refresh_plant(now);
            let period = self.config.refresh_ns.max(1);
            self.next_refresh = self.next_refresh.add_nanos(period);
            if self.next_refresh <= now {
                self.next_refresh = now.add_nanos(period);
            }
        }
        if self.dialect.poll_timeout().is_some_and(|t| t <= now) {
            // What waits in the sockets came before the deadline: a command the network thread
            // had no time to read yet feeds the watchdog before it is judged.
            self.read_pending_udp();
            let now = self.now();
            if self.dialect.poll_timeout().is_some_and(|t| t <= now) {
                self.dialect.handle_timeout(now);
            }
        }
        self.drain(now);
        if !self.tcp.is_empty() {
            self.sweep_tcp(now);
        }

        self.log_pacing(now);
        if let Some(live) = &mut self.live {
            live.publish(now, &self.counters, &*self.dialect, false);
        }
        if self.config.metrics_ns > 0 && now >= self.next_metrics {
            self.next_metrics = now.add_nanos(self.config.metrics_ns);
            log::info(now, format_args!("{}", self.metrics_line()));
        }
        if self.shared.failed.load(Ordering::Acquire) && !self.done {
            self.error = Some("the physics stopped (non-finite state)".into());
            self.parked_on_exit = false;
            self.done = true;
        }
        if let Some(deadline) = self.shutdown_deadline {
            if self.dialect.is_parked() {
                self.done = true;
            } else if now >= deadline && !self.done {
                log::warn(
                    now,
                    format_args!("the platform did not park within the shutdown timeout"),
                );
                self.parked_on_exit = false;
                self.done = true;
            }
        }
    }

    /// The pacing floor once it is measured, and the overrun lines ([`super::pacing`]).
    fn log_pacing(&mut self, now: Instant) {
        if !self.floor_logged {
            // What the pacing can promise comes first; the overruns until then are counted
            // and go into the first summary.
            let Some(f) = self.shared.floor.get() else {
                return;
            };
            log::info(now, format_args!("{}", f.line()));
            self.floor_logged = true;
        }
        let totals = Totals {
            overruns: self.shared.overruns.load(Ordering::Relaxed),
            stalls: self.shared.stalls.load(Ordering::Relaxed),
        };
        let worst = if self.overruns.moved(totals) {
            self.shared.recent_max_late_ns.swap(0, Ordering::Relaxed)
        } else {
            0
        };
        for line in self.overruns.observe(now, totals, worst) {
            match line {
                Line::Summary(m) => tracing::info!(t = now.as_secs_f64(), kind = "overrun", "{m}"),
                Line::Loud(m) => tracing::warn!(t = now.as_secs_f64(), kind = "stall", "{m}"),
            }
        }
    }

    pub fn metrics_line(&self) -> String {
        let sh = &self.shared;
        let ticks = sh.ticks.load(Ordering::Relaxed);
        let step_total = sh.step_ns_total.load(Ordering::Relaxed);
        let st = self.dialect.stats();
        let c = &self.counters;
        format!(
            "metrics: ticks {ticks}, overruns {}, worst lateness {:.0} µs, step mean {:.1} µs max {:.0} µs; \
             datagrams in {} out {}, stream in {} out {}, decode errors {}, refused {}, ignored peers {}, \
             denied {}, violations {}, send errors {}, records dropped {}, receive drops {}, rate limited {}",
            sh.overruns.load(Ordering::Relaxed),
            sh.max_late_ns.load(Ordering::Relaxed) as f64 / 1e3,
            if ticks > 0 { step_total as f64 / ticks as f64 / 1e3 } else { 0.0 },
            sh.max_step_ns.load(Ordering::Relaxed) as f64 / 1e3,
            c.datagrams_in,
            c.datagrams_out,
            c.stream_chunks_in,
            c.stream_writes_out,
            st.decode_errors,
            st.refused_commands,
            st.ignored_peers,
            c.denied,
            st.violations,
            c.send_errors,
            sh.records_dropped.load(Ordering::Relaxed) + c.record_dropped,
            c.receive_drops,
            c.rate_limited,
        )
    }
}

pub type Shared = Rc<RefCell<Driver>>;

/// The timer loop; returns when the driver is done.
pub async fn timer_loop(driver: Shared, wake: Rc<Notify>, stop: StopHandle) {
    let epoch = tokio::time::Instant::from_std(driver.borrow().epoch);
    let timer = Timer::new();
    let mut seen_requests = 0;
    loop {
        let requests = stop.requests();
        if requests > seen_requests {
            seen_requests = requests;
            driver.borrow_mut().on_stop_request(requests);
        }
        driver.borrow_mut().on_timer();
        if driver.borrow().done {
            return;
        }
        let next = driver.borrow().next_wake();
        let now = driver.borrow().now();
        // A dialect asking for a time already past gets it handled above; never spin on it.
        let at = if next <= now {
            epoch + std::time::Duration::from_nanos(now.nanos() + 200_000)
        } else {
            epoch + std::time::Duration::from_nanos(next.nanos())
        };
        tokio::select! {
            _ = timer.sleep_until(at) => {}
            _ = wake.notified() => {}
            _ = stop.notified() => {}
        }
    }
}
