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
//! the commanding host, next to a no-flood baseline (`flood`); with `--through-shadow` what
//! `vmp shadow` adds to a host's round trip (`shadow`).
//!
//! Printed: the dialect measured, p50/p99/max of both round trips and the added p99, the lateness figures, the RSS,
//! and the load average before and after (the machine may be shared).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use crate::config::server::{DialectKind, Pacing, ServerSettings};
use crate::config::{self, Platform};
use crate::server::{serve, OnListen, ServeError, ServeOptions, ServeReport, StopHandle};

mod client;
mod error;
pub(crate) mod flood;
mod latency;
pub(crate) mod shadow;
mod strings;
use client::{stream, Client, Exchange};
pub use error::BenchError;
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
    /// `--dialect output-string`: frames a second the host sends (1000: the fastest
    /// SimTools/FlyPT output period).
    pub string_rate: f64,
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
    /// Platform file (default: the built-in T3R3). Its `[server]` table is ignored.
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
    /// a shadow to a second daemon, interleaved in the same run (`shadow`).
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
    /// A motion program's output string (`protocol/output-string.md`): open loop, so it has a
    /// benchmark of its own (`strings`).
    OutputString,
}

impl BenchDialect {
    fn kind(self) -> DialectKind {
        match self {
            BenchDialect::Vmp => DialectKind::Vmp,
            BenchDialect::Moog6dof2000e => DialectKind::Moog6dof2000e,
            BenchDialect::OutputString => DialectKind::OutputString,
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
    thread: std::thread::JoinHandle<Result<ServeReport, ServeError>>,
}

fn start(platform: &Platform, settings: ServerSettings) -> Result<Running, BenchError> {
    start_on(platform, settings, None)
}

/// [`start`], the daemon's network thread (the one that calls `serve`) pinned to `net_cpu`.
fn start_on(
    platform: &Platform,
    settings: ServerSettings,
    net_cpu: Option<usize>,
) -> Result<Running, BenchError> {
    let stop = StopHandle::new();
    let (tx, rx) = mpsc::channel();
    let p = platform.clone();
    let s2 = stop.clone();
    let live = settings.http.is_some();
    let thread = std::thread::spawn(move || {
        if let Some(cpu) = net_cpu {
            if let Err(e) = crate::sys::sched::pin_to_cpu(cpu) {
                tracing::warn!("bench: the daemon's network thread not pinned to CPU {cpu} ({e})");
            }
        }
        let on_listen: OnListen = Box::new(move |kind, a| {
            let _ = tx.send((kind, a));
        });
        let opts = ServeOptions {
            page: Some(crate::web::live_page),
            ..ServeOptions::default()
        };
        serve(&p, &settings, &opts, s2, Some(on_listen))
    });
    let (mut addr, mut http) = (None, None);
    while addr.is_none() || (live && http.is_none()) {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(("http", a)) => http = Some(a),
            Ok((_, a)) => addr = addr.or(Some(a)),
            Err(_) => return Err(BenchError::NotStarted),
        }
    }
    let addr = addr.ok_or(BenchError::NotStarted)?;
    Ok(Running {
        addr,
        http,
        stop,
        thread,
    })
}

impl Running {
    fn finish(self) -> Result<ServeReport, BenchError> {
        self.stop.stop();
        Ok(self
            .thread
            .join()
            .map_err(|_| BenchError::DaemonPanicked)??)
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
            .unwrap_or_else(crate::config::server::default_spin_us),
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

/// Run the benchmark `args` asks for and print its figures.
pub fn run(args: &BenchSettings) -> Result<(), BenchError> {
    let platform = match &args.config {
        Some(p) => config::load(p)?,
        None => config::parse(config::builtin::T3R3, "built-in config/t3r3.toml")?,
    };
    if args.dialect == BenchDialect::OutputString {
        if args.flood.is_some() || args.through_shadow || args.live_pages > 0 {
            return Err(BenchError::OpenLoop);
        }
        return strings::run(&strings::platform(platform)?, args);
    }
    if let Some(kind) = args.flood {
        return flood::run(&platform, args, kind);
    }
    if args.through_shadow {
        return shadow::run(&platform, args);
    }
    latency::run(&platform, args)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::client::VmpBench;
    use super::*;

    pub(super) fn args(dialect: BenchDialect) -> BenchSettings {
        BenchSettings {
            dialect,
            duration: 1.0,
            long: false,
            string_rate: 1000.0,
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
