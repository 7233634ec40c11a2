//! `vmp bench-serve`: the daemon's latency and memory on this machine, in one run.
//!
//! 1. A bare UDP echo on loopback (a thread that sends every datagram back): the baseline.
//! 2. The daemon in this process (the T3R3, or `--config`, on UDP 127.0.0.1:0, 1 kHz physics)
//!    speaking `--dialect`: `vmp` (default; `protocol/vmp.md`: describe, engage, poll until
//!    state engaged, then `targets` — a small sine on every actuator around its neutral) or
//!    `moog-6dof2000e` (NEW POSITION commands, a slow sine of the pose). Commands go at 100 Hz
//!    for `--duration` s; each command's round trip is timed (vmp: send → the feedback whose
//!    echoed sequence and timestamp are the command's; Moog: send → the next feedback
//!    datagram), commands without that reply within 200 ms are counted lost, and an echo ping
//!    is timed next to each (before odd commands, after even ones: the first exchange after the
//!    client's sleep is the slower one, as every thread on the path wakes from idle), so both
//!    see the same load and the same wake-ups. At the end the worker's tick lateness
//!    (p50/p99/max, overruns) over the whole serve, next to that of an empty loop paced the same
//!    way and run just before on its own (the machine's floor).
//!    With `--live-pages N` the latency phase runs a second time, the live view on and N
//!    clients reading its stream as pages do (`--live-hz`, 30 by default), and both are printed
//!    with the difference (with − without, in the same run).
//! 3. Memory: a second serve at 500 commands/s for `--mem-duration` s; RSS of the process
//!    right after engaging and at the end.
//!
//! With `--flood KIND` the benchmark measures instead what a flood from another peer costs
//! the commanding host, next to a no-flood baseline ([`flood`]); with `--through-shadow` what
//! `vmp shadow` adds to a host's round trip ([`shadow`]).
//!
//! Printed: the dialect measured, p50/p99/max of both round trips and the added p99, the lateness figures, the RSS,
//! and the load average before and after (the machine may be shared).

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use vmp_protocol::moog::Mcw;
use vmp_protocol::vmp::wire::Message;

use crate::client::moog::MoogHost;
use crate::client::vmp::{VmpHost, VmpReply};
use crate::config::{self, Platform};
use crate::server::settings::{DialectKind, Pacing, ServerSettings};
use crate::server::{serve, worker, OnListen, ServeOptions, ServeReport, StopHandle};

pub mod flood;
pub mod shadow;
pub use flood::FloodKind;

/// Options of `vmp bench-serve`, one per flag of `vmp bench-serve --help`.
#[derive(Clone, Debug)]
pub struct BenchSettings {
    /// Wire dialect the daemon speaks and the benchmark host uses.
    pub dialect: BenchDialect,
    /// Duration of the latency phase (s).
    pub duration: f64,
    /// 60 s latency phase (overrides --duration).
    pub long: bool,
    /// Duration of the memory phase at 500 commands/s (s).
    pub mem_duration: f64,
    /// Run the physics thread under SCHED_FIFO at this priority (0: normal scheduling).
    pub rt_priority: u8,
    /// Run the network thread under SCHED_FIFO at this priority (0: normal scheduling).
    pub net_rt_priority: u8,
    /// How the physics thread waits for a tick (the `pacing` setting).
    pub pacing: Pacing,
    /// The worker's spin window before each tick with sleep pacing (µs; default: the
    /// `spin_us` default).
    pub spin_us: Option<u64>,
    /// Lock the process's memory (the `lock_memory` setting; implied by --rt-priority).
    pub lock_memory: bool,
    /// Pin the physics thread (and the pacer baseline) to this CPU.
    pub physics_cpu: Option<usize>,
    /// Skip the pacer baseline phase.
    pub no_baseline: bool,
    /// Platform file (default: the built-in T3R3). Its [server] table is ignored.
    pub config: Option<PathBuf>,
    /// Run the latency phase a second time with the live view on and this many pages reading
    /// its stream (`vmp::web::client::LiveClients`), and print both (0: once, no live view).
    pub live_pages: usize,
    /// The stream rate those pages ask for (Hz).
    pub live_hz: u32,
    /// Measure a flood from another peer instead: a no-flood baseline, then this kind
    /// (`garbage`, `valid`, `small` or `all`).
    pub flood: Option<FloodKind>,
    /// Datagrams per second of the flood (default: garbage 85000, valid 130000, small 150000).
    pub flood_rate: Option<f64>,
    /// Duration of each flood phase (s).
    pub flood_duration: f64,
    /// The daemon's `udp_receive_buffer` (bytes; default: the setting's default). 212992 is
    /// the usual kernel default, the daemon's before issue 11.
    pub udp_receive_buffer: Option<usize>,
    /// The daemon's `udp_peer_rate_hz` (0: no budget; default: the setting's default).
    pub udp_peer_rate_hz: Option<f64>,
    /// Measure instead what `vmp shadow` adds: a host straight to a daemon and a host through
    /// a shadow to a second daemon, interleaved in the same run ([`shadow`]).
    pub through_shadow: bool,
    /// With --through-shadow: the shadow's `--spin-us`.
    pub shadow_spin_us: u64,
    /// With --through-shadow: commands a second to each of the two hosts, 1..=1000 (more
    /// round trips a run: the p99 of 3000 sits among the machine's rare stalls, and moves by
    /// tens of µs from run to run on its own).
    pub shadow_rate: f64,
    /// With --through-shadow: also a third host straight to a third daemon, in the same
    /// rotation: the "added" figures of two direct paths (an A/A control), which is what the
    /// comparison reads on this machine when nothing is added.
    pub control: bool,
    /// With --through-shadow: the shadow's queue to its model (1: nearly every copy dropped,
    /// the relay measured without the model's work).
    pub shadow_queue: usize,
    /// With --through-shadow: the shadow's `--rt-priority` (its relay threads under
    /// SCHED_FIFO).
    pub shadow_rt_priority: u8,
    /// With --through-shadow: the shadow's `--cpu` (its relay threads pinned there, its model
    /// kept off it).
    pub shadow_cpu: Option<usize>,
    /// With --through-shadow: the shadow's `--busy-poll`.
    pub shadow_busy_poll: bool,
    /// With --through-shadow: the settings of a low-latency shadow, for every thread on the
    /// path: the shadow's relay under SCHED_FIFO 50 on one CPU (`--shadow-cpu`, default 0),
    /// each daemon's network thread under SCHED_FIFO 40 on that CPU and its physics thread
    /// under SCHED_FIFO 50 on another, the benchmark's host thread under SCHED_FIFO 60 on the
    /// first (non-zero options given explicitly win). With --shadow-busy-poll the relay polls
    /// at normal priority on the other CPU instead.
    pub low_latency: bool,
    /// With --through-shadow: who forwards the shadow's traffic, `relay` (its threads) or
    /// `kernel` (an nftables table, the shadow watching through a packet tap: as
    /// `vmp shadow --forward kernel`; root). With `kernel` the --shadow-* relay options do not
    /// apply, --low-latency sets the daemons and the host only.
    pub forward: crate::shadow::Forward,
}

/// The dialect `vmp bench-serve` measures.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum BenchDialect {
    /// vmp's own protocol (`protocol/vmp.md`).
    Vmp,
    /// The Moog 6DOF2000E real-time Ethernet interface.
    Moog6dof2000e,
}

impl BenchDialect {
    fn kind(self) -> DialectKind {
        match self {
            BenchDialect::Vmp => DialectKind::Vmp,
            BenchDialect::Moog6dof2000e => DialectKind::Moog6dof2000e,
        }
    }
}

/// Round trips in µs, sorted on demand.
#[derive(Default)]
struct Samples(Vec<f64>);

impl Samples {
    /// The `q` quantile (nearest rank), NaN without samples.
    fn q(&self, q: f64) -> f64 {
        crate::shadow::report::quantile(&mut self.0.clone(), q).unwrap_or(f64::NAN)
    }
    fn line(&self, name: &str, lost: u64) -> String {
        format!(
            "{name:<22} n {:>6}  p50 {:>7.1} µs  p99 {:>7.1} µs  max {:>8.1} µs  lost {lost}",
            self.0.len(),
            self.q(0.5),
            self.q(0.99),
            self.q(1.0)
        )
    }
}

pub(crate) fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// Resident set size of this process, KiB.
pub fn rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

struct Running {
    addr: SocketAddr,
    /// The live view's address, when `[server] http` is on.
    http: Option<SocketAddr>,
    stop: StopHandle,
    thread: std::thread::JoinHandle<anyhow::Result<ServeReport>>,
}

fn start(platform: &Platform, settings: ServerSettings) -> anyhow::Result<Running> {
    start_on(platform, settings, None)
}

/// [`start`], the daemon's network thread (the one that calls `serve`) pinned to `net_cpu`.
fn start_on(
    platform: &Platform,
    settings: ServerSettings,
    net_cpu: Option<usize>,
) -> anyhow::Result<Running> {
    let stop = StopHandle::new();
    let (tx, rx) = mpsc::channel();
    let p = platform.clone();
    let s2 = stop.clone();
    let live = settings.http.is_some();
    let thread = std::thread::spawn(move || {
        if let Some(cpu) = net_cpu {
            if let Err(e) = worker::pin_to_cpu(cpu) {
                tracing::warn!("bench: the daemon's network thread not pinned to CPU {cpu} ({e})");
            }
        }
        let on_listen: OnListen = Box::new(move |kind, a| {
            let _ = tx.send((kind, a));
        });
        serve(&p, &settings, &ServeOptions::default(), s2, Some(on_listen))
    });
    let (mut addr, mut http) = (None, None);
    while addr.is_none() || (live && http.is_none()) {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(("http", a)) => http = Some(a),
            Ok((_, a)) => addr = addr.or(Some(a)),
            Err(_) => bail!("the daemon did not start"),
        }
    }
    let addr = addr.ok_or_else(|| anyhow!("the daemon did not start"))?;
    Ok(Running {
        addr,
        http,
        stop,
        thread,
    })
}

impl Running {
    fn finish(self) -> anyhow::Result<ServeReport> {
        self.stop.stop();
        self.thread
            .join()
            .map_err(|_| anyhow!("the daemon thread panicked"))?
    }
}

fn bench_settings(rate_hz: f64, args: &BenchSettings) -> ServerSettings {
    let mut s = ServerSettings {
        rt_priority: args.rt_priority,
        net_rt_priority: args.net_rt_priority,
        pacing: args.pacing,
        lock_memory: args.lock_memory,
        spin_us: args
            .spin_us
            .unwrap_or_else(crate::server::settings::default_spin_us),
        physics_cpu: args.physics_cpu,
        dialect: args.dialect.kind(),
        udp: vec![SocketAddr::from(([127, 0, 0, 1], 0))],
        // UDP only: the benchmark must not take (or collide on) the default TCP port.
        tcp: Vec::new(),
        // No live view unless --live-pages asks for one.
        http: None,
        metrics_interval_s: 0.0,
        shutdown_timeout_s: 5.0,
        ..ServerSettings::default()
    };
    if let Some(b) = args.udp_receive_buffer {
        s.udp_receive_buffer = b;
    }
    if let Some(r) = args.udp_peer_rate_hz {
        s.udp_peer_rate_hz = r;
    }
    s.moog.power_up_s = 0.2;
    s.moog.engage_s = 0.5;
    s.moog.park_s = 0.5;
    s.moog.watchdog_s = 0.5;
    s.moog.frame_rate_hz = rate_hz;
    s.vmp.engage_time_s = 0.5;
    s.vmp.park_time_s = 0.5;
    s.vmp.watchdog_ms = 500;
    // The rate the host really sends at, so `declared_rate` holds in both phases.
    s.vmp.command_rate_hz = rate_hz;
    s
}

/// The vmp host of the benchmark: the platform's description, and per actuator the neutral
/// (home) target, the sine's amplitude and the accepted range.
struct VmpBench {
    host: VmpHost,
    neutral: Vec<f64>,
    amplitude: Vec<f64>,
    range: Vec<(f64, f64)>,
    /// Commands answered with an error instead of feedback.
    refused: u64,
}

impl VmpBench {
    fn new(server: SocketAddr, actuators: usize) -> anyhow::Result<VmpBench> {
        let mut host = VmpHost::new(server)?;
        let d = host.describe()?;
        if d.actuators.len() != actuators {
            bail!(
                "the daemon describes {} actuators, the platform has {actuators}",
                d.actuators.len()
            );
        }
        let mut h = VmpBench {
            host,
            neutral: Vec::new(),
            amplitude: Vec::new(),
            range: Vec::new(),
            refused: 0,
        };
        for (i, a) in d.actuators.iter().enumerate() {
            let finite = a.neutral.is_finite() && a.min.is_finite() && a.max.is_finite();
            if !(finite && a.min <= a.neutral && a.neutral <= a.max) {
                bail!(
                    "actuator {i}: neutral {} outside [{}, {}]",
                    a.neutral,
                    a.min,
                    a.max
                );
            }
            // 2 % of the stroke, kept inside the range and well within the step limit.
            let amp = (0.02 * (a.max - a.min))
                .min(a.max - a.neutral)
                .min(a.neutral - a.min)
                .min(d.max_step);
            h.neutral.push(a.neutral);
            h.amplitude.push(amp.max(0.0));
            h.range.push((a.min, a.max));
        }
        Ok(h)
    }

    /// Targets at time `t` of the stream: per actuator, a 0.5 Hz sine with phases 60° apart,
    /// offset so that it starts exactly at neutral (the first command is no step from the
    /// engage ramp's end), clamped into the actuator's range.
    fn targets(&self, t: f64) -> Vec<f64> {
        (0..self.neutral.len())
            .map(|i| {
                let phase0 = std::f64::consts::TAU * i as f64 / 6.0;
                let phase = std::f64::consts::TAU * 0.5 * t + phase0;
                let (lo, hi) = self.range[i];
                let dev = self.amplitude[i] * (phase.sin() - phase0.sin());
                (self.neutral[i] + dev).clamp(lo, hi)
            })
            .collect()
    }
}

/// The benchmark's host, in the dialect measured.
enum Client {
    /// With its frame rate (commands/s).
    Moog(MoogHost, f64),
    Vmp(VmpBench),
}

impl Client {
    fn connect(
        dialect: BenchDialect,
        server: SocketAddr,
        actuators: usize,
        rate_hz: f64,
    ) -> anyhow::Result<Client> {
        Ok(match dialect {
            BenchDialect::Moog6dof2000e => Client::Moog(MoogHost::new(server)?, rate_hz),
            BenchDialect::Vmp => Client::Vmp(VmpBench::new(server, actuators)?),
        })
    }

    fn engage(&mut self) -> anyhow::Result<()> {
        match self {
            Client::Moog(h, rate) => h.engage(*rate).map(|_| ())?,
            Client::Vmp(h) => h.host.engage()?,
        }
        Ok(())
    }

    /// The motion command at stream time `t`; its round trip in µs, `None` when lost.
    fn command(&mut self, t: f64) -> anyhow::Result<Option<f64>> {
        match self {
            Client::Moog(h, _) => {
                let mut v = h.neutral();
                v[2] += (0.02 * (std::f64::consts::TAU * 0.5 * t).sin()) as f32;
                v[0] = (0.05 * (std::f64::consts::TAU * 0.3 * t).sin()) as f32;
                Ok(h.exchange(Mcw::NewPosition, v)?.map(|(_, us)| us))
            }
            Client::Vmp(h) => {
                let targets = h.targets(t);
                Ok(match h.host.exchange(Message::Targets(targets))? {
                    Some((VmpReply::Feedback(_), us)) => Some(us),
                    Some((_, us)) => {
                        h.refused += 1;
                        Some(us)
                    }
                    None => None,
                })
            }
        }
    }

    /// What the host saw besides round trips (vmp: refused commands, stray datagrams).
    fn notes(&self) -> String {
        match self {
            Client::Moog(..) => String::new(),
            Client::Vmp(h) => format!("  refused {}  stray {}", h.refused, h.host.stray()),
        }
    }
}

/// Sleep until `t` (coarse; the client's own pacing).
fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}

/// Where [`stream`] calls its callback: before a command's exchange, or after it with
/// the round trip (`None`: lost).
enum Exchange {
    Before,
    After(Option<f64>),
}

/// Stream motion commands ([`Client::command`]: Moog, heave ±20 mm at 0.5 Hz and roll
/// ±0.05 rad at 0.3 Hz; vmp, a 0.5 Hz sine of 2 % of each stroke) at `rate` for `secs`,
/// calling `each` before and after each exchange with the command's index.
fn stream(
    host: &mut Client,
    rate: f64,
    secs: f64,
    mut each: impl FnMut(u64, Exchange) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let period = Duration::from_secs_f64(1.0 / rate);
    let n = (secs * rate).round() as u64;
    let t0 = Instant::now();
    for k in 0..n {
        let t = k as f64 / rate;
        each(k, Exchange::Before)?;
        let r = host.command(t)?;
        each(k, Exchange::After(r))?;
        sleep_until(t0 + period * (k as u32 + 1));
    }
    Ok(())
}

/// One line of lateness figures: count, p50/p99/max, overruns and the stalls they came in.
fn lateness_line(label: &str, h: &worker::Histogram, o: worker::Overruns, note: &str) -> String {
    format!(
        "{label:<22} n {:>6}  p50 {:>7.1} µs  p99 {:>7.1} µs  max {:>8.1} µs  overruns {} in {} stall(s){note}",
        h.count(),
        h.quantile_us(0.5),
        h.quantile_us(0.99),
        h.max_us(),
        o.count,
        o.episodes,
    )
}

/// What one latency phase measured.
struct Latency {
    daemon: Samples,
    echo: Samples,
    lost_d: u64,
    lost_e: u64,
    notes: String,
    report: ServeReport,
    /// What the live pages read (none without).
    pages: crate::web::client::LiveClientReport,
}

impl Latency {
    fn print(&self, dialect: BenchDialect, indent: &str) {
        let w = &self.report.worker;
        println!(
            "{indent}{}",
            self.echo.line("udp echo (baseline)", self.lost_e)
        );
        println!(
            "{indent}{}{}",
            self.daemon
                .line(&format!("{} cmd→fb", dialect.kind().name()), self.lost_d),
            self.notes
        );
        println!(
            "{indent}added round trip       p50 {:>7.1} µs  p99 {:>7.1} µs   (target: p99 ≤ 200 µs over the echo)",
            self.daemon.q(0.5) - self.echo.q(0.5),
            self.daemon.q(0.99) - self.echo.q(0.99)
        );
        println!(
            "{indent}{}",
            lateness_line(
                "tick lateness",
                &w.lateness,
                w.overruns,
                "   (target: p99 ≤ 100 µs, 0 overruns)"
            )
        );
        println!(
            "{indent}physics step           p50 {:>7.1} µs  p99 {:>7.1} µs  max {:>8.1} µs",
            w.step.quantile_us(0.5),
            w.step.quantile_us(0.99),
            w.step.max_us()
        );
    }
}

/// Serve, engage, stream 100 commands/s for `duration` s timing each round trip next to an
/// echo ping; with `pages` > 0 the live view is on (loopback, a free port) and that many pages
/// read its stream meanwhile.
fn latency_phase(
    platform: &Platform,
    mut settings: ServerSettings,
    args: &BenchSettings,
    duration: f64,
    pinger: &UdpSocket,
    pages: usize,
) -> anyhow::Result<Latency> {
    if pages > 0 {
        settings.http = Some(SocketAddr::from(([127, 0, 0, 1], 0)));
    }
    let srv = start(platform, settings)?;
    let mut host = Client::connect(args.dialect, srv.addr, platform.actuator_count(), 100.0)?;
    host.engage().context("engaging the platform")?;
    let clients = match srv.http {
        Some(a) if pages > 0 => Some(
            crate::web::client::LiveClients::open(a, pages, args.live_hz)
                .context("opening the live pages")?,
        ),
        _ => None,
    };
    let mut daemon = Samples::default();
    let mut echo_rtt = Samples::default();
    let (mut lost_d, mut lost_e) = (0u64, 0u64);
    let ping = [0u8; 32];
    let mut buf = [0u8; 64];
    // The first exchange after the client's sleep between commands is the slower one (every
    // thread on the path wakes from idle): the echo ping goes before the command on odd
    // commands and after it on even ones, so both figures hold as many first as second
    // exchanges.
    let mut ping_echo = || -> anyhow::Result<()> {
        let t0 = Instant::now();
        pinger.send(&ping)?;
        match pinger.recv(&mut buf) {
            Ok(_) => echo_rtt.0.push(t0.elapsed().as_secs_f64() * 1e6),
            Err(_) => lost_e += 1,
        }
        Ok(())
    };
    stream(&mut host, 100.0, duration, |k, step| {
        match step {
            Exchange::Before if k % 2 == 1 => ping_echo()?,
            Exchange::Before => {}
            Exchange::After(r) => {
                match r {
                    Some(us) => daemon.0.push(us),
                    None => lost_d += 1,
                }
                if k % 2 == 0 {
                    ping_echo()?;
                }
            }
        }
        Ok(())
    })?;
    let pages = clients.map(|c| c.stop()).unwrap_or_default();
    let report = srv.finish()?;
    Ok(Latency {
        daemon,
        echo: echo_rtt,
        lost_d,
        lost_e,
        notes: host.notes(),
        report,
        pages,
    })
}

/// Run the benchmark and print its figures.
pub fn run(args: &BenchSettings) -> anyhow::Result<()> {
    let platform = match &args.config {
        Some(p) => config::load(p)?,
        None => config::parse(config::builtin::T3R3, "built-in config/t3r3.toml")?,
    };
    if let Some(kind) = args.flood {
        return flood::run(&platform, args, kind);
    }
    if args.through_shadow {
        return shadow::run(&platform, args);
    }
    let duration = if args.long { 60.0 } else { args.duration };
    if !(duration.is_finite()
        && duration > 0.0
        && args.mem_duration.is_finite()
        && args.mem_duration > 0.0)
    {
        bail!("durations must be finite and > 0");
    }
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let settings = bench_settings(100.0, args);
    settings.validate().context("bench-serve options")?;
    let load_before = loadavg();
    println!(
        "bench-serve: dialect {}, {} ({} actuators, {} Hz physics), {cores} cores, load average before {load_before}; \
         SCHED_FIFO physics {} network {} (0: off); pacing {}{}{}",
        args.dialect.kind().name(),
        platform.name(),
        platform.actuator_count(),
        platform.file.controller.rate_hz,
        settings.rt_priority,
        settings.net_rt_priority,
        settings.pacing.name(),
        match settings.pacing {
            Pacing::Sleep => format!(" (spin {} µs)", settings.spin_us),
            Pacing::Busy => String::new(),
        },
        settings
            .physics_cpu
            .map(|c| format!(", physics on CPU {c}"))
            .unwrap_or_default()
    );

    if settings.locks_memory() {
        // As `vmp serve` does (here for the pacer baseline too).
        if let Err(e) = worker::lock_memory() {
            println!("memory not locked ({e})");
        }
    }

    // Pacing baseline: an empty loop paced as the worker, on its own.
    let pacer = if args.no_baseline {
        None
    } else {
        println!("pacer baseline: an empty 1 kHz loop paced as the worker, for {duration} s …");
        let r = worker::pacer_baseline(
            Duration::from_secs_f64(1.0 / platform.file.controller.rate_hz),
            Duration::from_secs_f64(duration),
            settings.worker_config(),
        )?;
        for n in &r.notes {
            println!("{n}");
        }
        Some(r)
    };

    // Echo baseline.
    let echo = UdpSocket::bind("127.0.0.1:0")?;
    let echo_addr = echo.local_addr()?;
    let net_prio = args.net_rt_priority;
    std::thread::spawn(move || {
        if net_prio > 0 {
            let _ = worker::realtime(net_prio);
        }
        let mut buf = [0u8; 2048];
        while let Ok((n, from)) = echo.recv_from(&mut buf) {
            if n == 1 && buf[0] == 0xff {
                break;
            }
            let _ = echo.send_to(&buf[..n], from);
        }
    });
    let pinger = UdpSocket::bind("127.0.0.1:0")?;
    pinger.connect(echo_addr)?;
    pinger.set_read_timeout(Some(Duration::from_millis(200)))?;

    // With --net-rt-priority the client (this thread) and the echo run at that priority too,
    // so the baseline and the daemon are measured under the same scheduling.
    if net_prio > 0 {
        if let Err(e) = worker::realtime(net_prio) {
            println!("client thread: SCHED_FIFO refused ({e})");
        }
    }

    // Latency phase, then (--live-pages) the same with live pages open.
    println!("latency phase: 100 commands/s for {duration} s …");
    let bare = latency_phase(&platform, settings.clone(), args, duration, &pinger, 0)?;
    let live = if args.live_pages > 0 {
        println!(
            "latency phase with {} live pages at {} Hz: 100 commands/s for {duration} s …",
            args.live_pages, args.live_hz
        );
        Some(latency_phase(
            &platform,
            settings,
            args,
            duration,
            &pinger,
            args.live_pages,
        )?)
    } else {
        None
    };
    let _ = pinger.send(&[0xff]);

    // Memory phase.
    println!("memory phase: 500 commands/s for {} s …", args.mem_duration);
    let srv = start(&platform, bench_settings(500.0, args))?;
    let mut host_m = Client::connect(args.dialect, srv.addr, platform.actuator_count(), 500.0)?;
    host_m.engage().context("engaging the platform")?;
    let rss0 = rss_kib();
    let mut lost_m = 0u64;
    // RSS at every tenth of the phase, to tell a plateau from a leak.
    let mem_n = (args.mem_duration * 500.0).round().max(1.0) as u64;
    let mut rss_series = Vec::new();
    stream(&mut host_m, 500.0, args.mem_duration, |k, step| {
        if let Exchange::After(r) = step {
            if r.is_none() {
                lost_m += 1;
            }
            if (k + 1) % (mem_n / 10).max(1) == 0 {
                rss_series.push(rss_kib());
            }
        }
        Ok(())
    })?;
    let rss1 = rss_kib();
    let rep_m = srv.finish()?;

    if let Some(p) = &pacer {
        println!(
            "{}",
            lateness_line("pacer alone (baseline)", &p.lateness, p.overruns, "")
        );
    }
    bare.print(args.dialect, "");
    if let Some(l) = &live {
        println!(
            "with {} live pages at {} Hz ({} messages, {:.1} MiB read by the pages):",
            args.live_pages,
            args.live_hz,
            l.pages.messages,
            l.pages.bytes as f64 / (1024.0 * 1024.0)
        );
        l.print(args.dialect, "  ");
        println!(
            "live pages change      round trip p50 {:+.1} µs p99 {:+.1} µs, tick lateness p50 {:+.1} µs p99 {:+.1} µs (with − without, same run)",
            l.daemon.q(0.5) - bare.daemon.q(0.5),
            l.daemon.q(0.99) - bare.daemon.q(0.99),
            l.report.worker.lateness.quantile_us(0.5) - bare.report.worker.lateness.quantile_us(0.5),
            l.report.worker.lateness.quantile_us(0.99) - bare.report.worker.lateness.quantile_us(0.99),
        );
    }
    let kib = |x: Option<u64>| {
        x.map(|v| format!("{:.1} MiB", v as f64 / 1024.0))
            .unwrap_or("?".into())
    };
    println!(
        "memory at 500 cmd/s    RSS {} after engaging, {} after {} s ({} commands, {} lost{}; {} overruns, tick p99 {:.1} µs)",
        kib(rss0),
        kib(rss1),
        args.mem_duration,
        (args.mem_duration * 500.0).round(),
        lost_m,
        host_m.notes(),
        rep_m.worker.overruns.count,
        rep_m.worker.lateness.quantile_us(0.99)
    );
    let series: Vec<String> = rss_series
        .iter()
        .map(|r| {
            r.map(|v| format!("{:.1}", v as f64 / 1024.0))
                .unwrap_or("?".into())
        })
        .collect();
    println!(
        "memory RSS every tenth (MiB): {}; rules broken by the bench host {} (the report lists at most {} of each rule with their bytes)",
        series.join(" "),
        rep_m.violations,
        crate::server::settings::default_report_limit()
    );
    println!("load average after {}", loadavg());
    if net_prio > 0 {
        let _ = worker::realtime(0);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(dialect: BenchDialect) -> BenchSettings {
        BenchSettings {
            dialect,
            duration: 1.0,
            long: false,
            mem_duration: 1.0,
            rt_priority: 0,
            net_rt_priority: 0,
            pacing: Pacing::Sleep,
            lock_memory: false,
            spin_us: None,
            physics_cpu: None,
            no_baseline: true,
            config: None,
            live_pages: 0,
            live_hz: 30,
            flood: None,
            flood_rate: None,
            flood_duration: 1.0,
            udp_receive_buffer: None,
            udp_peer_rate_hz: None,
            through_shadow: false,
            shadow_spin_us: 0,
            shadow_queue: 65_536,
            shadow_rate: 100.0,
            control: false,
            shadow_rt_priority: 0,
            shadow_cpu: None,
            shadow_busy_poll: false,
            low_latency: false,
            forward: crate::shadow::Forward::Relay,
        }
    }

    fn t3r3() -> Platform {
        config::parse(config::builtin::T3R3, "built-in config/t3r3.toml").unwrap()
    }

    /// Engage over `dialect`, stream 0.5 s at 100 Hz: every command answered, none refused.
    fn streams(dialect: BenchDialect) {
        let platform = t3r3();
        let srv = start(&platform, bench_settings(100.0, &args(dialect))).unwrap();
        let mut host =
            Client::connect(dialect, srv.addr, platform.actuator_count(), 100.0).unwrap();
        host.engage().unwrap();
        let (mut answered, mut lost) = (0, 0);
        stream(&mut host, 100.0, 0.5, |_, step| {
            match step {
                Exchange::Before => {}
                Exchange::After(Some(us)) => {
                    assert!(us.is_finite() && us > 0.0);
                    answered += 1;
                }
                Exchange::After(None) => lost += 1,
            }
            Ok(())
        })
        .unwrap();
        assert_eq!((answered, lost), (50, 0));
        if let Client::Vmp(h) = &host {
            assert_eq!(h.refused, 0, "the daemon refused targets");
        }
        let rep = srv.finish().unwrap();
        assert!(rep.worker.lateness.count() > 0);
    }

    #[test]
    fn vmp_host_engages_and_every_target_gets_its_feedback() {
        streams(BenchDialect::Vmp);
    }

    #[test]
    fn moog_host_still_engages_and_streams() {
        streams(BenchDialect::Moog6dof2000e);
    }

    #[test]
    fn vmp_targets_start_at_neutral_and_stay_in_range() {
        let platform = t3r3();
        let srv = start(&platform, bench_settings(100.0, &args(BenchDialect::Vmp))).unwrap();
        let h = VmpBench::new(srv.addr, platform.actuator_count()).unwrap();
        assert_eq!(h.targets(0.0), h.neutral);
        assert!(h.amplitude.iter().all(|a| *a > 0.0));
        for k in 0..1000 {
            for (i, v) in h.targets(k as f64 * 0.01).iter().enumerate() {
                assert!(*v >= h.range[i].0 && *v <= h.range[i].1);
            }
        }
        // The sine moves every actuator.
        assert!(h
            .targets(0.25)
            .iter()
            .zip(&h.neutral)
            .all(|(t, n)| (t - n).abs() > 1e-6));
        srv.finish().unwrap();
    }
}
