//! `vmp bench-serve --flood KIND`: what a flood from another peer costs the commanding host
//! (issues 11.1 and 15.3), with a no-flood baseline in the same run.
//!
//! Per phase a fresh daemon (as the latency phase: UDP on loopback, the dialect measured), the
//! host engages and then commands at 100 Hz for `--flood-duration` s, each command's reply
//! awaited ([`crate::client::REPLY_TIMEOUT`], 200 ms; none is a loss). The baseline phase runs
//! without a flood; each flood phase with one thread sending, from one socket of its own, as
//! paced as it can at the kind's rate (in 1 ms slots):
//!
//! - `garbage`: random bytes of random length 0–1472 (≈ 85 000/s);
//! - `valid`: well-formed messages of the dialect (vmp `poll`, Moog NEW POSITION at neutral)
//!   from a peer that does not command (≈ 130 000/s);
//! - `small`: 16 random bytes (≈ 150 000/s).
//!
//! Printed per phase: the flood's achieved rate, the host's commands, losses and longest run of
//! losses, refusals, its round trip p50/p99/max, the daemon's CPU (its threads: the process's
//! CPU time less this benchmark's host and flood threads, over the phase's wall time), and the
//! daemon's own counts (kernel receive drops, datagrams over a budget, faults, rate rules
//! broken).

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use vmp_protocol::moog::{Command, Mcw};
use vmp_protocol::vmp::wire::{Frame, Message};

use super::{start, stream, BenchDialect, BenchError, BenchSettings, Client, Exchange, Samples};
use crate::config::Platform;
use crate::sys::resource::{self, Who};

/// What the flooding peer sends.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum FloodKind {
    /// Random bytes, random length 0–1472.
    Garbage,
    /// Well-formed messages of the dialect from a peer that does not command.
    Valid,
    /// 16 random bytes.
    Small,
    /// Each of the above in turn.
    All,
}

impl FloodKind {
    fn name(self) -> &'static str {
        match self {
            FloodKind::Garbage => "garbage 0-1472 B",
            FloodKind::Valid => "valid messages",
            FloodKind::Small => "garbage 16 B",
            FloodKind::All => "all",
        }
    }

    /// The rate for the kind (datagrams/s).
    fn default_rate(self) -> f64 {
        match self {
            FloodKind::Garbage => 85_000.0,
            FloodKind::Valid => 130_000.0,
            FloodKind::Small | FloodKind::All => 150_000.0,
        }
    }
}

/// CPU time of the calling thread or of the process, s (NaN if it cannot be read).
fn cpu_s(who: Who) -> f64 {
    resource::cpu_seconds(who).unwrap_or(f64::NAN)
}

/// A small deterministic generator (xorshift64*) for the flood's bytes.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn fill(&mut self, b: &mut [u8]) {
        for c in b.chunks_mut(8) {
            let v = self.next().to_le_bytes();
            c.copy_from_slice(&v[..c.len()]);
        }
    }
}

/// What the flood thread did.
struct FloodReport {
    sent: u64,
    secs: f64,
    cpu_s: f64,
}

/// Send `kind` to `server` at `rate` datagrams/s until `stop`.
fn flood(
    kind: FloodKind,
    dialect: BenchDialect,
    server: SocketAddr,
    rate: f64,
    stop: Arc<AtomicBool>,
) -> Result<FloodReport, BenchError> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut buf = vec![0u8; 1472];
    let t0 = Instant::now();
    let cpu0 = cpu_s(Who::Thread);
    let mut sent = 0u64;
    let mut seq = 0u32;
    let moog = Command::new(Mcw::NewPosition, [0.0, 0.0, -0.2286, 0.0, 0.0, 0.0]).to_bytes();
    while !stop.load(Ordering::Relaxed) {
        // The datagrams due by now (at most 10 ms' worth at once, so a stall is not repaid).
        let due = (t0.elapsed().as_secs_f64() * rate) as u64;
        let burst = due.saturating_sub(sent).min((rate * 0.01) as u64 + 1);
        if burst == 0 {
            std::thread::sleep(Duration::from_micros(500));
            continue;
        }
        for _ in 0..burst {
            let len = match kind {
                FloodKind::Garbage => {
                    let n = (rng.next() % 1473) as usize;
                    rng.fill(&mut buf[..n]);
                    n
                }
                FloodKind::Small | FloodKind::All => {
                    rng.fill(&mut buf[..16]);
                    16
                }
                FloodKind::Valid => match dialect {
                    BenchDialect::Moog6dof2000e => {
                        buf[..moog.len()].copy_from_slice(&moog);
                        moog.len()
                    }
                    // Refused before any flood runs ([`BenchError::OpenLoop`]).
                    BenchDialect::OutputString => 0,
                    BenchDialect::Vmp => {
                        seq = seq.wrapping_add(1);
                        let f = Frame::new(seq, u64::from(seq), Message::Poll).emit();
                        buf[..f.len()].copy_from_slice(&f);
                        f.len()
                    }
                },
            };
            // A full queue on loopback drops at the receiver; an error here is the sender's own.
            let _ = sock.send_to(&buf[..len], server);
            sent += 1;
        }
    }
    Ok(FloodReport {
        sent,
        secs: t0.elapsed().as_secs_f64(),
        cpu_s: cpu_s(Who::Thread) - cpu0,
    })
}

/// One phase: a fresh daemon, the host engaged, `secs` of commands at 100 Hz, with or without
/// a flood; one line of figures.
fn phase(
    platform: &Platform,
    args: &BenchSettings,
    kind: Option<(FloodKind, f64)>,
    secs: f64,
) -> Result<String, BenchError> {
    let srv = start(platform, super::bench_settings(100.0, args))?;
    let mut host = Client::connect(args.dialect, srv.addr, platform.actuator_count(), 100.0)?;
    host.engage().map_err(|source| BenchError::Engage {
        whom: "the platform",
        source,
    })?;
    let stop = Arc::new(AtomicBool::new(false));
    let wall0 = Instant::now();
    let (self0, me0) = (cpu_s(Who::Process), cpu_s(Who::Thread));
    let flooder = kind.map(|(k, rate)| {
        let (stop, dialect, addr) = (stop.clone(), args.dialect, srv.addr);
        std::thread::spawn(move || flood(k, dialect, addr, rate, stop))
    });
    let mut rtt = Samples::default();
    let (mut lost, mut run, mut worst_run) = (0u64, 0u64, 0u64);
    stream(&mut host, 100.0, secs, |_, step| {
        if let Exchange::After(r) = step {
            match r {
                Some(us) => {
                    rtt.0.push(us);
                    run = 0;
                }
                None => {
                    lost += 1;
                    run += 1;
                    worst_run = worst_run.max(run);
                }
            }
        }
        Ok(())
    })?;
    stop.store(true, Ordering::Relaxed);
    let fl = match flooder {
        Some(t) => Some(t.join().map_err(|_| BenchError::FloodPanicked)??),
        None => None,
    };
    let wall = wall0.elapsed().as_secs_f64();
    let me = cpu_s(Who::Thread) - me0;
    let daemon_cpu = cpu_s(Who::Process) - self0 - me - fl.as_ref().map_or(0.0, |f| f.cpu_s);
    let rep = srv.finish()?;
    let c = &rep.counters;
    let label = match kind {
        None => "no flood (baseline)".to_string(),
        Some((k, _)) => k.name().to_string(),
    };
    let flood_line = match &fl {
        None => String::new(),
        Some(f) => format!(
            "  flood {:.0}/s ({} sent)",
            f.sent as f64 / f.secs.max(1e-9),
            f.sent
        ),
    };
    Ok(format!(
        "{}  lost run ≤ {worst_run}{}\n{:<22} daemon CPU {:.0} %  receive drops {}  rate limited {}  faults {}  rules broken {}  state changes {}{flood_line}",
        rtt.line(&label, lost),
        host.notes(),
        "",
        100.0 * daemon_cpu / wall,
        c.receive_drops,
        c.rate_limited,
        c.faults,
        rep.violations,
        c.state_changes,
    ))
}

/// Run the flood benchmark: the baseline, then each kind asked for.
pub fn run(platform: &Platform, args: &BenchSettings, kind: FloodKind) -> Result<(), BenchError> {
    let secs = args.flood_duration;
    if !(secs.is_finite() && secs > 0.0) {
        return Err(BenchError::NotPositive {
            what: "--flood-duration",
        });
    }
    if let Some(r) = args.flood_rate {
        if !(r.is_finite() && r > 0.0) {
            return Err(BenchError::NotPositive {
                what: "--flood-rate",
            });
        }
    }
    let settings = super::bench_settings(100.0, args);
    settings.validate().map_err(BenchError::Settings)?;
    let kinds = match kind {
        FloodKind::All => vec![FloodKind::Garbage, FloodKind::Valid, FloodKind::Small],
        k => vec![k],
    };
    println!(
        "flood phases: dialect {}, {} s each, the host commanding at 100 Hz (200 ms reply timeout); \
         udp_receive_buffer {} bytes, udp_peer_rate_hz {}, network SCHED_FIFO {}; load average {}",
        args.dialect.kind().name(),
        secs,
        settings.udp_receive_buffer,
        settings.udp_peer_rate_hz,
        settings.net_rt_priority,
        super::loadavg()
    );
    println!("{}", phase(platform, args, None, secs)?);
    for k in kinds {
        let rate = args.flood_rate.unwrap_or_else(|| k.default_rate());
        println!("{}", phase(platform, args, Some((k, rate)), secs)?);
    }
    println!("load average after {}", super::loadavg());
    Ok(())
}
