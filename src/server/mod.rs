//! The real-time daemon (`vmp serve`).
//!
//! ```text
//!  sockets (tokio, one thread)                physics worker (own OS thread)
//!  UDP/TCP ─▶ Driver ─▶ dialect ─▶ Demand ──▶ triple buffer ──▶ Sim::tick every Δt
//!     ▲        │  ▲                                              │ (absolute deadlines)
//!     └ reply ─┘  └── handle_plant ◀── triple buffer ◀── Snapshot ┤
//!                 events ─▶ conformance report, log              └─▶ bounded channel ─▶ recorder
//! ```
//!
//! - `settings`: the `[server]` table ([`ServerSettings`]).
//! - `platform`: [`vmp_protocol::PlatformInfo`] and the
//!   [`Reach`](vmp_protocol::Reach) of a platform.
//! - [`worker`]: the paced physics thread; `pacing`: what its pacing can promise here (logged
//!   at start-up) and the overrun summaries.
//! - `driver`: the tokio side, between the transports and the dialect (`driver::Driver`).
//! - The transports, one room each: `udp`, `tcp`, `serial` (pseudo-terminals).
//! - `timer`: the driver's microsecond timer (a Linux timerfd).
//! - `counters`, `stop`: what the driver counts; how a server is asked to stop.
//! - [`log`]: the log (`tracing`; human lines or JSON), with its rate limits.
//! - `live`: the live view's port, the state the worker and driver publish for it, and the
//!   page it is handed ([`ServeOptions::page`]; `[server] http`).
//! - `recorder`, `report`: the CSV recorder and the host conformance report.
//! - [`output_string`]: what `vmp check` prints of an output-string `[server]`.
//!
//! The benchmark client `vmp bench-serve` is [`crate::bench`], its hosts [`crate::client`].

pub(crate) mod budget;
pub(crate) mod counters;
pub(crate) mod driver;
mod error;
pub(crate) mod live;
pub mod log;
pub mod output_string;
pub(crate) mod pacing;
pub(crate) mod platform;
pub(crate) mod recorder;
pub(crate) mod report;
pub(crate) mod serial;
pub(crate) mod settings;
pub(crate) mod stop;
pub(crate) mod tcp;
pub(crate) mod timer;
pub(crate) mod udp;
pub mod worker;

use std::cell::RefCell;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::rc::Rc;

use tokio::sync::Notify;
use vmp_protocol::moog::MoogDialect;
use vmp_protocol::output_string::OutputStringDialect;
use vmp_protocol::smc3::Smc3Dialect;
use vmp_protocol::vmp::VmpDialect;
use vmp_protocol::{Dialect, PlatformInfo, Stats};

use crate::config::{DialectKind, Platform, ServerSettings};
use crate::sim::Sim;
use crate::telemetry::StartPage;
pub use counters::Counters;
pub use error::ServeError;
pub use stop::StopHandle;
pub use worker::DEMAND_DELAY_TICKS;
use worker::{DemandQueue, Worker, WorkerReport};

/// Options of one serve run (the command line's).
#[derive(Clone, Debug, Default)]
pub struct ServeOptions {
    /// Recorder CSV (overrides `[server] record`).
    pub record: Option<PathBuf>,
    /// Write the host conformance report here on exit.
    pub conformance_report: Option<PathBuf>,
    /// Exit non-zero when the host broke any rule.
    pub strict: bool,
    /// Stop on SIGINT/SIGTERM (the CLI). Library users stop with a [`StopHandle`].
    pub signals: bool,
    /// Print `listening udp ADDR` / `listening tcp ADDR` / `listening serial LINK -> /dev/pts/N`
    /// on stdout (flushed), then `listening http ADDR` when the live view is served.
    pub announce: bool,
    /// What serves the live view (`[server] http`): the web room's `web::live_page`. Without
    /// one the port is not bound, whatever `[server] http` says.
    pub page: Option<StartPage>,
}

/// What a finished serve run did.
#[derive(Clone, Debug, Default)]
pub struct ServeReport {
    pub dialect: String,
    pub duration_s: f64,
    pub worker: WorkerReport,
    pub counters: Counters,
    pub stats: Stats,
    pub violations: u64,
    pub parked: bool,
    pub recorder: Option<recorder::RecorderReport>,
    pub records_dropped: u64,
    /// Set when the run ended on an error (physics stopped, recorder failed).
    pub error: Option<String>,
}

impl ServeReport {
    /// 0 clean, 1 rules broken under `--strict`, 2 an error.
    pub fn exit_code(&self, strict: bool) -> u8 {
        if self.error.is_some() {
            2
        } else if strict && self.violations > 0 {
            1
        } else {
            0
        }
    }
}

/// Build the configured dialect (an error when its settings do not fit the platform).
pub fn build_dialect(
    settings: &ServerSettings,
    info: PlatformInfo,
    platform: &Platform,
) -> Result<Box<dyn Dialect>, ServeError> {
    let reach = Box::new(platform::KinematicReach::new(platform.kinematics.clone()));
    Ok(match settings.dialect {
        DialectKind::Moog6dof2000e => {
            Box::new(MoogDialect::new(settings.moog.clone(), info, reach))
        }
        DialectKind::Vmp => {
            Box::new(VmpDialect::new(settings.vmp.clone(), info, reach).with_secret(token_secret()))
        }
        DialectKind::Smc3 => Box::new(
            Smc3Dialect::new(settings.smc3.clone(), info, reach).map_err(|e| ServeError::Smc3 {
                origin: platform.origin.clone(),
                message: e.to_string(),
            })?,
        ),
        DialectKind::OutputString => Box::new(
            OutputStringDialect::new(settings.output_string.clone(), info, reach).map_err(|e| {
                ServeError::OutputString {
                    origin: platform.origin.clone(),
                    message: e.to_string(),
                }
            })?,
        ),
    })
}

/// The secret of the vmp dialect's address-validation tokens, drawn at random for every run
/// (`/dev/urandom`; where that cannot be read, the standard library's randomly keyed hasher
/// over the time and the process id).
fn token_secret() -> [u8; 16] {
    use std::io::Read;
    let mut key = [0u8; 16];
    if std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut key))
        .is_ok()
    {
        return key;
    }
    use std::hash::{BuildHasher, Hasher};
    for half in key.chunks_mut(8) {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u128(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0),
        );
        h.write_u32(std::process::id());
        half.copy_from_slice(&h.finish().to_le_bytes());
    }
    key
}

/// Called with ("udp" | "tcp", bound address) once every socket is bound, then with ("http",
/// address) for the live view when it is served.
pub type OnListen = Box<dyn FnMut(&'static str, SocketAddr) + Send>;

/// Every endpoint, bound or opened before anything starts (a busy port or a path that may
/// not be replaced is an error then, not later).
struct Endpoints {
    udp: Vec<udp::Bound>,
    tcp: Vec<std::net::TcpListener>,
    serial: Vec<crate::sys::pty::Pty>,
    /// The live view's; none when off or when it cannot be bound ([`live::bind`]).
    http: Option<std::net::TcpListener>,
}

impl Endpoints {
    fn open(settings: &ServerSettings, page: bool) -> Result<Endpoints, ServeError> {
        if settings.http.is_some() && !page {
            tracing::warn!("warning: LIVE VIEW OFF: this caller of serve has no page to serve");
        }
        Ok(Endpoints {
            udp: udp::bind_all(&settings.udp, settings.udp_receive_buffer)?,
            tcp: tcp::bind_all(&settings.tcp)?,
            http: live::bind(settings.http.filter(|_| page)),
            serial: serial::open_all(&settings.serial)?,
        })
    }
}

/// Run the daemon until stopped; blocks the calling thread.
pub fn serve(
    platform: &Platform,
    settings: &ServerSettings,
    opts: &ServeOptions,
    stop: StopHandle,
    on_listen: Option<OnListen>,
) -> Result<ServeReport, ServeError> {
    let mut endpoints = Endpoints::open(settings, opts.page.is_some())?;

    let info = crate::config::platform_info(platform);
    let dialect = build_dialect(settings, info, platform)?;
    let dialect_name = dialect.name().to_string();
    let n = platform.actuator_count();
    let rate = platform.file.controller.rate_hz;

    let recorder = start_recorder(opts, settings, n, rate)?;

    let sim = Sim::new(platform);
    let (demand_in, demand_out) = triple_buffer::triple_buffer(&DemandQueue::default());
    let (snap_in, snap_out) = triple_buffer::triple_buffer(&None);

    // The network thread (this one), when asked for.
    let driver_rt = network_priority(settings.net_rt_priority);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(ServeError::Runtime)?;
    let local = tokio::task::LocalSet::new();

    // Real-time pacing: no page fault may stall the physics thread.
    if settings.locks_memory() {
        if let Err(e) = crate::sys::sched::lock_memory() {
            tracing::warn!("memory not locked ({e}): page faults may delay ticks");
        }
    }
    let epoch = std::time::Instant::now();
    let worker = Worker::start(
        sim,
        epoch,
        settings.worker_config(),
        demand_out,
        snap_in,
        recorder.as_ref().map(|r| r.tx.clone()),
    )
    .map_err(ServeError::Worker)?;
    let shared = worker.shared.clone();
    let live = opts.page.and_then(|page| {
        live::Live::start(
            endpoints.http.take(),
            page,
            platform,
            &dialect_name,
            &shared,
            epoch,
            &stop,
        )
    });

    let feed = live.as_ref().map(|l| l.feed(settings, dialect.name()));
    let drv: driver::Shared = Rc::new(RefCell::new(driver::Driver::new(driver::DriverSetup {
        dialect,
        epoch,
        snapshots: snap_out,
        demand: demand_in,
        actuators: n,
        allow: settings.allow.clone(),
        conformance: report::Conformance::new(settings.report_limit),
        recorder: recorder.as_ref().map(|r| r.tx.clone()),
        worker: shared.clone(),
        timing: driver::DriverTiming::from_settings(settings),
        live: feed,
        limits: driver::NetLimits::from_settings(settings),
    })));

    let network = Network {
        driver: drv.clone(),
        stop: stop.clone(),
        signals: opts.signals,
        announce: opts.announce,
        on_listen,
        live: live.as_ref().map(|l| (l.addr(), l.hub())),
        banner: format!(
            "serving {} ({}) with the {} dialect; {} Hz physics, {} pacing",
            platform.name(),
            platform.origin,
            dialect_name,
            rate,
            settings.pacing.name()
        ),
    };
    let run = local.block_on(&rt, network.run(endpoints));

    // Stop the physics, then the recorder (it drains what the worker queued), then report.
    let worker_report = worker.stop();
    if let Some(l) = live {
        l.stop();
    }
    if driver_rt {
        let _ = crate::sys::sched::realtime(0);
    }
    let mut ended = Ended::from_driver(&mut drv.borrow_mut());
    drop(local);
    drop(rt);
    drop(drv);
    if let Err(e) = run {
        ended.error.get_or_insert(crate::error::chain(&e));
    }
    Ok(finish(
        ended,
        worker_report,
        recorder,
        &shared,
        opts,
        dialect_name,
        platform,
    ))
}

/// The recorder of `--record` (or `[server] record`), started.
fn start_recorder(
    opts: &ServeOptions,
    settings: &ServerSettings,
    n: usize,
    rate: f64,
) -> Result<Option<recorder::Recorder>, ServeError> {
    let Some(p) = opts.record.as_ref().or(settings.record.as_ref()) else {
        return Ok(None);
    };
    recorder::Recorder::start(p, n, rate, settings.record_every, settings.record_queue)
        .map(Some)
        .map_err(|source| ServeError::Record {
            path: p.display().to_string(),
            source,
        })
}

/// The network thread (this one) at SCHED_FIFO `priority`, when one is asked for (0: none);
/// whether it was asked for.
fn network_priority(priority: u8) -> bool {
    if priority > 0 {
        match crate::sys::sched::realtime(priority) {
            Ok(()) => tracing::info!("network thread at SCHED_FIFO priority {priority}"),
            Err(e) => tracing::warn!("SCHED_FIFO refused for the network thread ({e})"),
        }
    }
    priority > 0
}

/// What the driver holds at the end of a run (read before its tasks are dropped).
struct Ended {
    counters: Counters,
    stats: Stats,
    duration_s: f64,
    parked: bool,
    error: Option<String>,
    violations: u64,
    conformance: report::Conformance,
}

impl Ended {
    /// Close the driver's recorder queue and take what it counted.
    fn from_driver(d: &mut driver::Driver) -> Ended {
        d.close_recorder();
        Ended {
            counters: d.counters.clone(),
            stats: d.stats(),
            duration_s: d.now().as_secs_f64(),
            parked: d.parked_on_exit,
            error: d.error.clone(),
            violations: d.conformance.total(),
            conformance: d.conformance.clone(),
        }
    }
}

/// The run's report, once the physics has stopped: the recorder drained, the conformance
/// report written (`--conformance-report`), the exit summary logged.
fn finish(
    ended: Ended,
    worker_report: WorkerReport,
    recorder: Option<recorder::Recorder>,
    shared: &worker::WorkerShared,
    opts: &ServeOptions,
    dialect_name: String,
    platform: &Platform,
) -> ServeReport {
    let Ended {
        counters,
        stats,
        duration_s,
        parked,
        mut error,
        violations,
        conformance,
    } = ended;
    if let Some(e) = &worker_report.error {
        error.get_or_insert(format!("physics: {e}"));
    }
    let rec_report = recorder.map(|r| r.finish());
    if let Some(e) = rec_report.as_ref().and_then(|r| r.error.clone()) {
        error.get_or_insert(format!("recorder: {e}"));
    }
    let records_dropped = shared
        .records_dropped
        .load(std::sync::atomic::Ordering::Relaxed)
        + counters.record_dropped;

    if let Some(path) = &opts.conformance_report {
        let json = conformance.to_json(&dialect_name, platform.name(), duration_s);
        if let Err(e) = std::fs::write(path, json + "\n") {
            error.get_or_insert(format!("cannot write {}: {e}", path.display()));
        }
    }

    let report = ServeReport {
        dialect: dialect_name,
        duration_s,
        worker: worker_report,
        counters,
        stats,
        violations,
        parked,
        recorder: rec_report,
        records_dropped,
        error,
    };
    for line in summary(&report, &conformance).lines() {
        tracing::info!("{line}");
    }
    report
}

/// The network side of one serve run: the transports' tasks, the signals, the announcement,
/// then the driver's timer loop until it is done.
struct Network {
    driver: driver::Shared,
    stop: StopHandle,
    signals: bool,
    announce: bool,
    on_listen: Option<OnListen>,
    /// The live view's address and hub, when served.
    live: Option<(SocketAddr, std::sync::Arc<live::LiveHub>)>,
    /// The line logged once everything is listening.
    banner: String,
}

impl Network {
    async fn run(mut self, endpoints: Endpoints) -> Result<(), ServeError> {
        let wake = Rc::new(Notify::new());
        let drv = &self.driver;
        let mut bound = Vec::new();
        for a in udp::spawn_all(drv, endpoints.udp, &wake)? {
            bound.push(("udp", a));
        }
        for a in tcp::spawn_all(drv, endpoints.tcp, &wake)? {
            bound.push(("tcp", a));
        }
        let serial_lines = serial::spawn_all(drv, endpoints.serial, &wake)?;
        if self.signals {
            self.spawn_signals(&wake)?;
        }
        self.announce(&bound, &serial_lines)?;
        if let Some((addr, hub)) = &self.live {
            hub.set_serving();
            tracing::info!("{}", live_view_banner(*addr));
        }
        tracing::info!("{}", self.banner);
        driver::timer_loop(self.driver.clone(), wake, self.stop.clone()).await;
        if let Some((_, hub)) = &self.live {
            hub.set_stopped();
        }
        Ok(())
    }

    /// SIGINT/SIGTERM stop the server, SIGHUP restarts the controller.
    fn spawn_signals(&self, wake: &Rc<Notify>) -> std::io::Result<()> {
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = signal(SignalKind::terminate())?;
        let mut int = signal(SignalKind::interrupt())?;
        let mut hup = signal(SignalKind::hangup())?;
        let stop = self.stop.clone();
        let d = self.driver.clone();
        let w = wake.clone();
        tokio::task::spawn_local(async move {
            loop {
                tokio::select! {
                    _ = term.recv() => stop.stop(),
                    _ = int.recv() => stop.stop(),
                    _ = hup.recv() => {
                        d.borrow_mut().on_restart();
                        w.notify_one();
                    }
                }
            }
        });
        Ok(())
    }

    /// `listening KIND ADDR` (and `listening serial LINK -> PTS`) on stdout, flushed; the
    /// library caller's `on_listen`.
    fn announce(
        &mut self,
        bound: &[(&'static str, SocketAddr)],
        serial_lines: &[String],
    ) -> std::io::Result<()> {
        use std::io::Write;
        for (kind, addr) in bound {
            if self.announce {
                let mut out = std::io::stdout().lock();
                writeln!(out, "listening {kind} {addr}")?;
                out.flush()?;
            }
            if let Some(f) = self.on_listen.as_mut() {
                f(kind, *addr);
            }
        }
        if self.announce {
            let mut out = std::io::stdout().lock();
            for line in serial_lines {
                writeln!(out, "{line}")?;
            }
            // Last: the transports' lines come first, as before the live view.
            if let Some((addr, _)) = &self.live {
                writeln!(out, "listening http {addr}")?;
            }
            out.flush()?;
        }
        if let (Some(f), Some((addr, _))) = (self.on_listen.as_mut(), &self.live) {
            f("http", *addr);
        }
        Ok(())
    }
}

/// The exit summary, one log line per line.
fn summary(r: &ServeReport, conformance: &report::Conformance) -> String {
    let w = &r.worker;
    let c = &r.counters;
    let s = &r.stats;
    let mut out = format!(
        "served {:.3} s: {} ticks, {} overruns in {} stall(s), tick lateness p50 {:.0} µs p99 {:.0} µs max {:.0} µs, step p50 {:.0} µs max {:.0} µs\n",
        r.duration_s,
        w.ticks,
        w.overruns.count,
        w.overruns.episodes,
        w.lateness.quantile_us(0.5),
        w.lateness.quantile_us(0.99),
        w.lateness.max_us(),
        w.step.quantile_us(0.5),
        w.step.max_us(),
    );
    out += &format!(
        "receive drops {} (kernel), rate limited {}, rate rules excused {}; tcp connections {}, evicted {}, turned away {}, idle closed {}\n",
        c.receive_drops, c.rate_limited, c.rate_excused, c.tcp_connections, c.tcp_evicted, c.tcp_refused, c.tcp_idle_closed
    );
    out += &format!(
        "datagrams in {} out {}, stream chunks in {} writes out {}, decode errors {}, refused {}, ignored peers {}, denied {}, send errors {}, host commands {}, demands {} ({} applied late)\n",
        c.datagrams_in, c.datagrams_out, c.stream_chunks_in, c.stream_writes_out, s.decode_errors,
        s.refused_commands, s.ignored_peers, c.denied, c.send_errors, c.host_commands, c.demands,
        w.late_demands
    );
    if c.unreachable > 0 {
        out += &format!(
            "udp: {} ICMP error(s) for datagrams sent (peer unreachable): their streams stopped\n",
            c.unreachable
        );
    }
    if let Some(rec) = &r.recorder {
        out += &format!(
            "recorder: {} rows, {} replay rows, {} records dropped\n",
            rec.rows, rec.replay_rows, r.records_dropped
        );
    }
    out += &format!(
        "{}\nplatform {}",
        conformance.summary(),
        if r.parked { "parked" } else { "NOT parked" }
    );
    if let Some(e) = &r.error {
        out += &format!("\nerror: {e}");
    }
    out
}

/// The start-up line that names the live view: a URL a person can open. A wildcard bind
/// (`0.0.0.0`, `[::]`) is not an address to open; it says so and names the loopback URL.
fn live_view_banner(addr: std::net::SocketAddr) -> String {
    if addr.ip().is_unspecified() {
        let local = std::net::SocketAddr::new(
            if addr.is_ipv4() {
                std::net::Ipv4Addr::LOCALHOST.into()
            } else {
                std::net::Ipv6Addr::LOCALHOST.into()
            },
            addr.port(),
        );
        format!(
            "live view at http://{local}/ (/metrics, /health); listening on every interface ({addr}): from another machine use this machine's address"
        )
    } else {
        format!("live view at http://{addr}/ (/metrics, /health)")
    }
}

#[cfg(test)]
mod tests {
    use super::live_view_banner;

    #[test]
    fn a_wildcard_bind_names_a_url_to_open_and_says_it_listens_everywhere() {
        let b = live_view_banner("0.0.0.0:7480".parse().unwrap());
        assert!(b.starts_with("live view at http://127.0.0.1:7480/ "), "{b}");
        assert!(b.contains("every interface (0.0.0.0:7480)"), "{b}");
        let b = live_view_banner("[::]:7480".parse().unwrap());
        assert!(b.starts_with("live view at http://[::1]:7480/ "), "{b}");
        let b = live_view_banner("127.0.0.1:7480".parse().unwrap());
        assert_eq!(b, "live view at http://127.0.0.1:7480/ (/metrics, /health)");
    }
}
