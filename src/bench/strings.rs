//! `vmp bench-serve --dialect output-string`: how long a motion program's frame takes to reach
//! the physics, over UDP, TCP and the pty, next to an echo over the same transport.
//!
//! Per transport, a fresh daemon with the platform's output string (`--config`, else the
//! built-in T3R3 with the FlyPT 6-DoF string): the host sends the start string, then one frame
//! per millisecond (the fastest SimTools/FlyPT output period; `--string-rate`) for
//! `--duration` s, a small sine on every axis. The host does not read replies (it is open
//! loop, as motion programs are), so the time is measured in two parts:
//!
//! - **in the daemon**: from the moment the network thread had the frame's last byte to the
//!   start of the physics tick that put its targets in force (`WorkerReport::demand_age`;
//!   by design between one and [`DEMAND_DELAY_TICKS`](crate::server::worker::DEMAND_DELAY_TICKS) ticks, so that the tick a
//!   setpoint takes effect is fixed);
//! - **before it**: half the round trip of a frame-sized message through a bare echo on the
//!   same transport (a UDP socket, a TCP connection, a pty pair), timed next to the frames.
//!
//! Printed per transport: frames sent, frames the daemon turned into demands (equal when the
//! decoder keeps up), the frames it refused, both parts' p50/p99/max, their sum (the p99 of
//! the sum is bounded by the sum of the p99s) against two controller ticks, and the worker's
//! tick lateness.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use vmp_protocol::output_string::{Resolved, CHANNELS};

use super::latency::{echo_baseline, lateness_line};
use super::{bench_settings, loadavg, start, BenchError, BenchSettings, Samples};
use crate::config::server::DialectKind;
use crate::config::{platform_info, Platform};
use crate::server::ServeReport;
use crate::sys::pty::{make_raw_if_tty, open_terminal, Pty};

/// The transports measured, in order.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Transport {
    Udp,
    Tcp,
    Pty,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Udp => "udp",
            Transport::Tcp => "tcp",
            Transport::Pty => "pty",
        }
    }
}

/// The host's side of one transport: where frames go.
enum Link {
    Udp(UdpSocket, SocketAddr),
    Tcp(TcpStream),
    Pty(std::fs::File),
}

impl Link {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Link::Udp(s, to) => s.send_to(bytes, *to).map(|_| ()),
            Link::Tcp(s) => s.write_all(bytes),
            Link::Pty(f) => f.write_all(bytes),
        }
    }
}

/// A bare echo on one transport and the host's end of it: every byte sent comes back.
struct Echo {
    link: Link,
    /// The UDP case reads its echo from the same socket.
    buf: Vec<u8>,
    /// Kept open for the echo thread (the pty pair's master).
    _pty: Option<std::sync::Arc<Pty>>,
}

impl Echo {
    fn open(t: Transport) -> Result<Echo, BenchError> {
        match t {
            Transport::Udp => {
                // The default benchmark's echo (it stops at a lone 0xff, sent on drop).
                let s = echo_baseline(0)?;
                let at = s.peer_addr()?;
                Ok(Echo {
                    link: Link::Udp(s, at),
                    buf: vec![0; 2048],
                    _pty: None,
                })
            }
            Transport::Tcp => {
                let l = TcpListener::bind("127.0.0.1:0")?;
                let at = l.local_addr()?;
                std::thread::spawn(move || {
                    if let Ok((mut c, _)) = l.accept() {
                        let _ = c.set_nodelay(true);
                        let mut b = [0u8; 2048];
                        while let Ok(n) = c.read(&mut b) {
                            if n == 0 || c.write_all(&b[..n]).is_err() {
                                break;
                            }
                        }
                    }
                });
                let s = TcpStream::connect(at)?;
                s.set_nodelay(true)?;
                s.set_read_timeout(Some(Duration::from_millis(200)))?;
                Ok(Echo {
                    link: Link::Tcp(s),
                    buf: vec![0; 2048],
                    _pty: None,
                })
            }
            Transport::Pty => {
                let pty = std::sync::Arc::new(Pty::open(None)?);
                let slave = open_terminal(pty.slave_path(), true)?;
                make_raw_if_tty(slave.as_fd())?;
                let master = pty.clone();
                std::thread::spawn(move || echo_pty(&master));
                Ok(Echo {
                    link: Link::Pty(slave),
                    buf: vec![0; 2048],
                    _pty: Some(pty),
                })
            }
        }
    }

    /// One round trip of `msg` (µs), `None` when it did not all come back in time.
    fn ping(&mut self, msg: &[u8]) -> Result<Option<f64>, BenchError> {
        let t0 = Instant::now();
        self.link.send(msg)?;
        let mut got = 0;
        while got < msg.len() {
            let n = match &mut self.link {
                Link::Udp(s, _) => s.recv(&mut self.buf),
                Link::Tcp(s) => s.read(&mut self.buf),
                Link::Pty(f) => f.read(&mut self.buf),
            };
            match n {
                Ok(0) => return Ok(None),
                Ok(n) => got += n,
                // The pty end is non-blocking: spin until the deadline.
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(_) => return Ok(None),
            }
            if t0.elapsed() > Duration::from_millis(200) {
                return Ok(None);
            }
        }
        Ok(Some(t0.elapsed().as_secs_f64() * 1e6))
    }
}

impl Drop for Echo {
    fn drop(&mut self) {
        if let Link::Udp(s, at) = &self.link {
            let _ = s.send_to(&[0xff], *at);
        }
    }
}

/// The pty echo's thread: the master's bytes back to the master, until the bench's end of the
/// pair has been gone a while (a master with no slave open reads as closed).
fn echo_pty(master: &Pty) {
    use crate::sys::poll::{wait, Wait};
    use crate::sys::pty::ReadOutcome;
    let mut b = [0u8; 2048];
    let mut closed = 0u32;
    loop {
        if !wait(master.as_fd(), Wait::Readable, Duration::from_millis(100)) {
            continue;
        }
        match master.read(&mut b) {
            Ok(ReadOutcome::Data(n)) => {
                closed = 0;
                let mut off = 0;
                while off < n {
                    match master.write(&b[off..n]) {
                        Ok(w) => off += w,
                        Err(_) => return,
                    }
                }
            }
            Ok(ReadOutcome::Closed) => {
                closed += 1;
                if closed > 50 {
                    return;
                }
                std::thread::sleep(crate::sys::pty::CLOSED_POLL);
            }
            Ok(_) => {}
            Err(_) => return,
        }
    }
}

/// What one transport's phase measured.
struct Phase {
    transport: Transport,
    sent: u64,
    echo: Samples,
    lost_echo: u64,
    report: ServeReport,
}

/// The platform of the benchmark: the given one when it speaks an output string, else the
/// built-in T3R3 with the FlyPT string.
pub(super) fn platform(p: Platform) -> Result<Platform, BenchError> {
    if p.server.dialect == DialectKind::OutputString {
        return Ok(p);
    }
    Ok(crate::config::parse(
        crate::config::builtin::T3R3_FLYPT,
        "built-in config/t3r3-flypt.toml",
    )?)
}

/// Run the benchmark and print its figures.
pub(super) fn run(platform: &Platform, args: &BenchSettings) -> Result<(), BenchError> {
    let resolved = platform
        .server
        .output_string
        .resolve(&platform_info(platform))
        .map_err(|e| BenchError::OutputString(e.to_string()))?;
    let rate = args.string_rate;
    if !(args.duration.is_finite() && args.duration > 0.0 && rate.is_finite() && rate > 0.0) {
        return Err(BenchError::NotPositive {
            what: "--duration and --string-rate",
        });
    }
    let ticks_ms = 1e3 / platform.file.controller.rate_hz;
    println!(
        "bench-serve: output string on {} ({} actuators, {} Hz physics), {} frames/s for {} s per transport, {} cores, load average before {}",
        platform.name(),
        platform.actuator_count(),
        platform.file.controller.rate_hz,
        rate,
        args.duration,
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        loadavg()
    );
    let mut phases = Vec::new();
    for t in [Transport::Udp, Transport::Tcp, Transport::Pty] {
        if t != Transport::Udp && !resolved.frames_streams() {
            println!(
                "{}: the string has no literal to frame a byte stream by: skipped",
                t.name()
            );
            continue;
        }
        println!("{}: {} s of frames …", t.name(), args.duration);
        phases.push(phase(platform, args, &resolved, t)?);
    }
    for p in &phases {
        print_phase(p, rate, ticks_ms);
    }
    println!("load average after {}", loadavg());
    Ok(())
}

fn phase(
    platform: &Platform,
    args: &BenchSettings,
    resolved: &Resolved,
    t: Transport,
) -> Result<Phase, BenchError> {
    let rate = args.string_rate;
    let mut settings = bench_settings(rate, args);
    settings.dialect = DialectKind::OutputString;
    settings.output_string = platform.server.output_string.clone();
    settings.output_string.period_ms = 1e3 / rate;
    let link_path: PathBuf =
        std::env::temp_dir().join(format!("vmp-bench-pty-{}", std::process::id()));
    match t {
        Transport::Udp => {}
        Transport::Tcp => {
            settings.udp = Vec::new();
            settings.tcp = vec![SocketAddr::from(([127, 0, 0, 1], 0))];
        }
        // The daemon keeps its UDP port as well: that is what announces it has started.
        Transport::Pty => settings.serial = vec![link_path.clone()],
    }
    settings.validate().map_err(BenchError::Settings)?;
    let mut echo = Echo::open(t)?;
    let srv = start(platform, settings)?;
    let mut link = match t {
        Transport::Udp => Link::Udp(UdpSocket::bind("127.0.0.1:0")?, srv.addr),
        Transport::Tcp => {
            let s = TcpStream::connect(srv.addr)?;
            s.set_nodelay(true)?;
            Link::Tcp(s)
        }
        Transport::Pty => {
            let f = open_terminal(&link_path, false)?;
            make_raw_if_tty(f.as_fd())?;
            Link::Pty(f)
        }
    };
    if !resolved.start.is_empty() {
        link.send(&resolved.start)?;
    }
    let period = Duration::from_secs_f64(1.0 / rate);
    let n = (args.duration * rate).round() as u64;
    let (mut echo_rtt, mut lost_echo) = (Samples::default(), 0u64);
    let t0 = Instant::now();
    for k in 0..n {
        let frame = resolved
            .template
            .encode(&resolved.encoding, &axes(k as f64 / rate));
        link.send(&frame)?;
        // An echo of the frame's size every tenth frame, right after it: the same wake-ups.
        if k % 10 == 5 {
            match echo.ping(&frame)? {
                Some(us) => echo_rtt.0.push(us),
                None => lost_echo += 1,
            }
        }
        let next = t0 + period * (k as u32 + 1);
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    if !resolved.stop.is_empty() {
        link.send(&resolved.stop)?;
    }
    // Let the last frames reach the physics before the daemon stops.
    std::thread::sleep(Duration::from_millis(50));
    drop(link);
    let report = srv.finish()?;
    Ok(Phase {
        transport: t,
        sent: n,
        echo: echo_rtt,
        lost_echo,
        report,
    })
}

/// The axis values at stream time `t`: a 0.5 Hz sine of 5 % on every axis, phases 60° apart,
/// starting at centre.
fn axes(t: f64) -> [f64; CHANNELS] {
    let mut v = [0.0; CHANNELS];
    for (i, x) in v.iter_mut().enumerate().take(6) {
        let p0 = std::f64::consts::TAU * i as f64 / 6.0;
        *x = 0.05 * ((std::f64::consts::TAU * 0.5 * t + p0).sin() - p0.sin());
    }
    v
}

fn print_phase(p: &Phase, rate: f64, tick_ms: f64) {
    let w = &p.report.worker;
    let c = &p.report.counters;
    let s = &p.report.stats;
    let name = p.transport.name();
    println!(
        "{name}: frames sent {}  decoded {}  demands {} (frames in one read: the latest wins)  bytes skipped {}  refused {}  applied {}  late {}",
        p.sent, s.packets_in, c.demands, s.decode_errors, s.refused_commands, w.demand_age.count(), w.late_demands
    );
    let one_way = |q: f64| p.echo.q(q) / 2.0;
    println!(
        "  {}",
        p.echo.line(&format!("{name} echo round trip"), p.lost_echo)
    );
    let age = &w.demand_age;
    println!(
        "  last byte → physics  n {:>6}  p50 {:>7.1} µs  p99 {:>7.1} µs  max {:>8.1} µs   (in the daemon)",
        age.count(),
        age.quantile_us(0.5),
        age.quantile_us(0.99),
        age.max_us()
    );
    let p50 = age.quantile_us(0.5) + one_way(0.5);
    let p99 = age.quantile_us(0.99) + one_way(0.99);
    let two = 2e3 * tick_ms;
    println!(
        "  frame → physics      p50 {p50:>7.1} µs  p99 ≤ {p99:>7.1} µs (daemon + half the echo)   two ticks {two:.0} µs: {}",
        if p99 <= two { "within" } else { "NOT within" }
    );
    println!(
        "  {}",
        lateness_line("tick lateness", &w.lateness, w.overruns, "")
    );
    if s.packets_in < p.sent {
        println!(
            "  the daemon decoded fewer frames than were sent at {rate} frames/s: it fell behind"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Over each transport every frame sent becomes a demand (the decoder keeps up at 1 kHz
    /// for this short run), the worker times the demands it applies, and the echo beside it
    /// answers every ping. The fields printed come from these.
    #[test]
    fn every_frame_is_decoded_and_timed_on_udp_tcp_and_the_pty() {
        let t3r3 = crate::config::parse(crate::config::builtin::T3R3, "t3r3").unwrap();
        let p = platform(t3r3).unwrap();
        assert_eq!(p.server.dialect, DialectKind::OutputString);
        let resolved = p.server.output_string.resolve(&platform_info(&p)).unwrap();
        let mut a = super::super::tests::args(super::super::BenchDialect::OutputString);
        a.duration = 0.3;
        for t in [Transport::Udp, Transport::Tcp, Transport::Pty] {
            let ph = phase(&p, &a, &resolved, t).unwrap();
            let (w, c) = (&ph.report.worker, &ph.report.counters);
            assert_eq!(ph.sent, 300, "{t:?}");
            // Every frame decoded; frames that came in one read supersede each other (the
            // latest target wins), so there are at most as many demands.
            assert_eq!(
                ph.report.stats.packets_in, ph.sent,
                "{t:?}: frames not decoded"
            );
            assert!(c.demands > 0 && c.demands <= ph.sent + 2, "{t:?}");
            let applied = w.demand_age.count();
            assert!(
                applied > 0 && applied <= c.demands,
                "{t:?}: {applied} timed"
            );
            assert_eq!(ph.lost_echo, 0, "{t:?}");
            assert_eq!(ph.echo.0.len(), 30, "{t:?}");
        }
    }
}
