//! `vmp bench-serve`: the daemon's latency and memory on this machine, in one run.
//!
//! 1. A bare UDP echo on loopback (a thread that sends every datagram back): the baseline.
//! 2. The daemon in this process (the T3R3, or `--config`, speaking Moog 6DOF2000E on
//!    127.0.0.1:0, 1 kHz physics), engaged, fed NEW POSITION commands (a slow sine) at 100 Hz
//!    for `--duration` s; each command's round trip (send → its feedback datagram) is timed,
//!    and an echo ping is timed right after it, so both see the same load. At the end the
//!    worker's tick lateness (p50/p99/max, overruns) over the whole serve.
//! 3. Memory: a second serve at 500 commands/s for `--mem-duration` s; RSS of the process
//!    right after engaging and at the end.
//!
//! Printed: p50/p99/max of both round trips and the added p99, the lateness figures, the RSS,
//! and the load average before and after (the machine may be shared).

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use vmp_protocol::moog::{Command, Feedback, MachineState, Mcw};

use super::settings::{DialectKind, ServerSettings};
use super::{serve, ServeOptions, ServeReport, StopHandle};
use crate::config::{self, Platform};

/// Options of `vmp bench-serve`.
#[derive(Clone, Debug, clap::Args)]
pub struct BenchArgs {
    /// Duration of the latency phase (s).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// 60 s latency phase (overrides --duration).
    #[arg(long)]
    pub long: bool,
    /// Duration of the memory phase at 500 commands/s (s).
    #[arg(long, default_value_t = 10.0)]
    pub mem_duration: f64,
    /// Run the physics thread under SCHED_FIFO at this priority (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    pub rt_priority: u8,
    /// Run the network thread under SCHED_FIFO at this priority (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    pub net_rt_priority: u8,
    /// Platform file (default: the built-in T3R3). Its [server] table is ignored.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Round trips in µs, sorted on demand.
#[derive(Default)]
struct Samples(Vec<f64>);

impl Samples {
    fn q(&self, q: f64) -> f64 {
        if self.0.is_empty() {
            return f64::NAN;
        }
        let mut v = self.0.clone();
        v.sort_by(f64::total_cmp);
        let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
        v[i]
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

fn loadavg() -> String {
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
    stop: StopHandle,
    thread: std::thread::JoinHandle<anyhow::Result<ServeReport>>,
}

fn start(platform: &Platform, settings: ServerSettings) -> anyhow::Result<Running> {
    let stop = StopHandle::new();
    let (tx, rx) = mpsc::channel();
    let p = platform.clone();
    let s2 = stop.clone();
    let thread = std::thread::spawn(move || {
        let on_listen: super::OnListen = Box::new(move |_, a| {
            let _ = tx.send(a);
        });
        serve(&p, &settings, &ServeOptions::default(), s2, Some(on_listen))
    });
    let addr = rx
        .recv_timeout(Duration::from_secs(30))
        .map_err(|_| anyhow!("the daemon did not start"))?;
    Ok(Running { addr, stop, thread })
}

impl Running {
    fn finish(self) -> anyhow::Result<ServeReport> {
        self.stop.stop();
        self.thread
            .join()
            .map_err(|_| anyhow!("the daemon thread panicked"))?
    }
}

fn bench_settings(rate_hz: f64, args: &BenchArgs) -> ServerSettings {
    let mut s = ServerSettings {
        rt_priority: args.rt_priority,
        net_rt_priority: args.net_rt_priority,
        dialect: DialectKind::Moog6dof2000e,
        udp: vec![SocketAddr::from(([127, 0, 0, 1], 0))],
        metrics_interval_s: 0.0,
        shutdown_timeout_s: 5.0,
        ..ServerSettings::default()
    };
    s.moog.power_up_s = 0.2;
    s.moog.engage_s = 0.5;
    s.moog.park_s = 0.5;
    s.moog.watchdog_s = 0.5;
    s.moog.frame_rate_hz = rate_hz;
    s
}

/// A Moog host on a blocking socket.
struct Host {
    sock: UdpSocket,
    neutral_heave: f32,
}

impl Host {
    fn new(server: SocketAddr) -> anyhow::Result<Host> {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        sock.connect(server)?;
        sock.set_read_timeout(Some(Duration::from_millis(200)))?;
        Ok(Host {
            sock,
            neutral_heave: -0.2286,
        })
    }

    fn neutral(&self) -> [f32; 6] {
        [0.0, 0.0, self.neutral_heave, 0.0, 0.0, 0.0]
    }

    /// Send one command, wait for its feedback; `None` on a timeout.
    fn exchange(&self, mcw: Mcw, values: [f32; 6]) -> anyhow::Result<Option<(Feedback, f64)>> {
        let bytes = Command::new(mcw, values).to_bytes();
        let t0 = Instant::now();
        self.sock.send(&bytes)?;
        let mut buf = [0u8; 128];
        match self.sock.recv(&mut buf) {
            Ok(n) => {
                let us = t0.elapsed().as_secs_f64() * 1e6;
                let fb = vmp_protocol::moog::parse_feedback(&buf[..n])
                    .map_err(|e| anyhow!("bad feedback: {e}"))?;
                Ok(Some((fb, us)))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Drive the base from power-up to ENGAGED (60 Hz-ish frames).
    fn engage(&self) -> anyhow::Result<()> {
        let t0 = Instant::now();
        let mut sent_engage = false;
        while t0.elapsed() < Duration::from_secs(20) {
            let state = self
                .exchange(Mcw::NewPosition, self.neutral())?
                .map(|(fb, _)| MachineState::from_code(fb.status));
            match state {
                Some(MachineState::Engaged) => return Ok(()),
                Some(MachineState::Idle) if !sent_engage => {
                    self.exchange(Mcw::DofMode, self.neutral())?;
                    self.exchange(Mcw::Engage, self.neutral())?;
                    sent_engage = true;
                }
                _ => {}
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        bail!("the base did not reach ENGAGED in 20 s")
    }
}

/// Sleep until `t` (coarse; the client's own pacing).
fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}

/// Stream a slow sine (heave ±20 mm at 0.5 Hz, roll ±0.05 rad at 0.3 Hz) at `rate` for
/// `secs`, calling `each` after each exchange.
fn stream(
    host: &Host,
    rate: f64,
    secs: f64,
    mut each: impl FnMut(Option<f64>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let period = Duration::from_secs_f64(1.0 / rate);
    let n = (secs * rate).round() as u64;
    let t0 = Instant::now();
    for k in 0..n {
        let t = k as f64 / rate;
        let mut v = host.neutral();
        v[2] += (0.02 * (std::f64::consts::TAU * 0.5 * t).sin()) as f32;
        v[0] = (0.05 * (std::f64::consts::TAU * 0.3 * t).sin()) as f32;
        let r = host.exchange(Mcw::NewPosition, v)?;
        each(r.map(|(_, us)| us))?;
        sleep_until(t0 + period * (k as u32 + 1));
    }
    Ok(())
}

/// Run the benchmark and print its figures.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let platform = match &args.config {
        Some(p) => config::load(p)?,
        None => config::parse(config::builtin::T3R3, "built-in config/t3r3.toml")?,
    };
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
    let load_before = loadavg();
    println!(
        "bench-serve: {} ({} actuators, {} Hz physics), {cores} cores, load average before {load_before}; \
         SCHED_FIFO physics {} network {} (0: off)",
        platform.name(),
        platform.actuator_count(),
        platform.file.controller.rate_hz,
        args.rt_priority,
        args.net_rt_priority
    );

    // Echo baseline.
    let echo = UdpSocket::bind("127.0.0.1:0")?;
    let echo_addr = echo.local_addr()?;
    let net_prio = args.net_rt_priority;
    std::thread::spawn(move || {
        if net_prio > 0 {
            let _ = super::worker::realtime(net_prio);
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
        if let Err(e) = super::worker::realtime(net_prio) {
            println!("client thread: SCHED_FIFO refused ({e})");
        }
    }

    // Latency phase.
    println!("latency phase: 100 commands/s for {duration} s …");
    let srv = start(&platform, bench_settings(100.0, args))?;
    let host = Host::new(srv.addr)?;
    host.engage().context("engaging the base")?;
    let mut daemon = Samples::default();
    let mut echo_rtt = Samples::default();
    let (mut lost_d, mut lost_e) = (0u64, 0u64);
    let ping = [0u8; 32];
    let mut buf = [0u8; 64];
    stream(&host, 100.0, duration, |r| {
        match r {
            Some(us) => daemon.0.push(us),
            None => lost_d += 1,
        }
        let t0 = Instant::now();
        pinger.send(&ping)?;
        match pinger.recv(&mut buf) {
            Ok(_) => echo_rtt.0.push(t0.elapsed().as_secs_f64() * 1e6),
            Err(_) => lost_e += 1,
        }
        Ok(())
    })?;
    let rep = srv.finish()?;
    let _ = pinger.send(&[0xff]);

    // Memory phase.
    println!("memory phase: 500 commands/s for {} s …", args.mem_duration);
    let srv = start(&platform, bench_settings(500.0, args))?;
    let host = Host::new(srv.addr)?;
    host.engage().context("engaging the base")?;
    let rss0 = rss_kib();
    let mut lost_m = 0u64;
    stream(&host, 500.0, args.mem_duration, |r| {
        if r.is_none() {
            lost_m += 1;
        }
        Ok(())
    })?;
    let rss1 = rss_kib();
    let rep_m = srv.finish()?;

    let w = &rep.worker;
    println!("{}", echo_rtt.line("udp echo (baseline)", lost_e));
    println!("{}", daemon.line("daemon command→feedback", lost_d));
    println!(
        "added round trip       p50 {:>7.1} µs  p99 {:>7.1} µs   (target: p99 ≤ 200 µs over the echo)",
        daemon.q(0.5) - echo_rtt.q(0.5),
        daemon.q(0.99) - echo_rtt.q(0.99)
    );
    println!(
        "tick lateness          n {:>6}  p50 {:>7.1} µs  p99 {:>7.1} µs  max {:>8.1} µs  overruns {}   (target: p99 ≤ 100 µs, 0 overruns)",
        w.lateness.count(),
        w.lateness.quantile_us(0.5),
        w.lateness.quantile_us(0.99),
        w.lateness.max_us(),
        w.overruns
    );
    println!(
        "physics step           p50 {:>7.1} µs  p99 {:>7.1} µs  max {:>8.1} µs",
        w.step.quantile_us(0.5),
        w.step.quantile_us(0.99),
        w.step.max_us()
    );
    let kib = |x: Option<u64>| {
        x.map(|v| format!("{:.1} MiB", v as f64 / 1024.0))
            .unwrap_or("?".into())
    };
    println!(
        "memory at 500 cmd/s    RSS {} after engaging, {} after {} s ({} commands, {} lost; {} overruns, tick p99 {:.1} µs)",
        kib(rss0),
        kib(rss1),
        args.mem_duration,
        (args.mem_duration * 500.0).round(),
        lost_m,
        rep_m.worker.overruns,
        rep_m.worker.lateness.quantile_us(0.99)
    );
    println!("load average after {}", loadavg());
    if net_prio > 0 {
        let _ = super::worker::realtime(0);
    }
    Ok(())
}
