//! The default benchmark (neither `--flood` nor `--through-shadow`): the pacer and echo
//! baselines, the latency phase (a second time with `--live-pages`), the memory phase.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use super::client::{stream, Client, Exchange};
use super::{
    bench_settings, loadavg, rss_kib, start, BenchDialect, BenchError, BenchSettings, Samples,
};
use crate::config::server::{Pacing, ServerSettings};
use crate::config::Platform;
use crate::server::{worker, ServeReport};
use crate::sys::sched;

/// One line of lateness figures: count, p50/p99/max, overruns and the stalls they came in.
pub(super) fn lateness_line(
    label: &str,
    h: &worker::Histogram,
    o: worker::Overruns,
    note: &str,
) -> String {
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
) -> Result<Latency, BenchError> {
    if pages > 0 {
        settings.http = Some(SocketAddr::from(([127, 0, 0, 1], 0)));
    }
    let srv = start(platform, settings)?;
    let mut host = Client::connect(args.dialect, srv.addr, platform.actuator_count(), 100.0)?;
    host.engage().map_err(|source| BenchError::Engage {
        whom: "the platform",
        source,
    })?;
    let clients = match srv.http {
        Some(a) if pages > 0 => Some(
            crate::web::client::LiveClients::open(a, pages, args.live_hz)
                .map_err(BenchError::LivePages)?,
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
    let mut ping_echo = || -> Result<(), BenchError> {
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

/// Run the default benchmark and print its figures.
pub(super) fn run(platform: &Platform, args: &BenchSettings) -> Result<(), BenchError> {
    let duration = if args.long { 60.0 } else { args.duration };
    if !(duration.is_finite()
        && duration > 0.0
        && args.mem_duration.is_finite()
        && args.mem_duration > 0.0)
    {
        return Err(BenchError::NotPositive { what: "durations" });
    }
    let settings = bench_settings(100.0, args);
    settings.validate().map_err(BenchError::Settings)?;
    print_header(platform, args, &settings);
    if settings.locks_memory() {
        // As `vmp serve` does (here for the pacer baseline too).
        if let Err(e) = sched::lock_memory() {
            println!("memory not locked ({e})");
        }
    }
    let pacer = pacer_phase(platform, args, &settings, duration)?;
    let pinger = echo_baseline(args.net_rt_priority)?;
    // With --net-rt-priority the client (this thread) and the echo run at that priority too,
    // so the baseline and the daemon are measured under the same scheduling.
    let net_prio = args.net_rt_priority;
    if net_prio > 0 {
        if let Err(e) = sched::realtime(net_prio) {
            println!("client thread: SCHED_FIFO refused ({e})");
        }
    }

    // Latency phase, then (--live-pages) the same with live pages open.
    println!("latency phase: 100 commands/s for {duration} s …");
    let bare = latency_phase(platform, settings.clone(), args, duration, &pinger, 0)?;
    let live = if args.live_pages > 0 {
        println!(
            "latency phase with {} live pages at {} Hz: 100 commands/s for {duration} s …",
            args.live_pages, args.live_hz
        );
        Some(latency_phase(
            platform,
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
    let memory = memory_phase(platform, args)?;

    if let Some(p) = &pacer {
        println!(
            "{}",
            lateness_line("pacer alone (baseline)", &p.lateness, p.overruns, "")
        );
    }
    bare.print(args.dialect, "");
    if let Some(l) = &live {
        print_live(args, &bare, l);
    }
    memory.print(args);
    println!("load average after {}", loadavg());
    if net_prio > 0 {
        let _ = sched::realtime(0);
    }
    Ok(())
}

/// The first line: what is measured, on what, under which scheduling.
fn print_header(platform: &Platform, args: &BenchSettings, settings: &ServerSettings) {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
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
}

/// Pacing baseline: an empty loop paced as the worker, on its own (none with --no-baseline).
fn pacer_phase(
    platform: &Platform,
    args: &BenchSettings,
    settings: &ServerSettings,
    duration: f64,
) -> Result<Option<worker::PacerReport>, BenchError> {
    if args.no_baseline {
        return Ok(None);
    }
    println!("pacer baseline: an empty 1 kHz loop paced as the worker, for {duration} s …");
    let r = worker::pacer_baseline(
        Duration::from_secs_f64(1.0 / platform.file.controller.rate_hz),
        Duration::from_secs_f64(duration),
        settings.worker_config(),
    )?;
    for n in &r.notes {
        println!("{n}");
    }
    Ok(Some(r))
}

/// The echo baseline: a thread on loopback that sends every datagram back (until a lone
/// 0xff), at `net_prio` under SCHED_FIFO when > 0; the socket that pings it.
pub(super) fn echo_baseline(net_prio: u8) -> Result<UdpSocket, BenchError> {
    let echo = UdpSocket::bind("127.0.0.1:0")?;
    let echo_addr = echo.local_addr()?;
    std::thread::spawn(move || {
        if net_prio > 0 {
            let _ = sched::realtime(net_prio);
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
    Ok(pinger)
}

/// The phase with live pages next to the bare one.
fn print_live(args: &BenchSettings, bare: &Latency, l: &Latency) {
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

/// What the memory phase measured.
struct Memory {
    /// RSS after engaging, at the end, and at every tenth of the phase.
    rss0: Option<u64>,
    rss1: Option<u64>,
    series: Vec<Option<u64>>,
    lost: u64,
    notes: String,
    report: ServeReport,
}

/// A second serve at 500 commands/s for `--mem-duration` s, the RSS read along.
fn memory_phase(platform: &Platform, args: &BenchSettings) -> Result<Memory, BenchError> {
    println!("memory phase: 500 commands/s for {} s …", args.mem_duration);
    let srv = start(platform, bench_settings(500.0, args))?;
    let mut host_m = Client::connect(args.dialect, srv.addr, platform.actuator_count(), 500.0)?;
    host_m.engage().map_err(|source| BenchError::Engage {
        whom: "the platform",
        source,
    })?;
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
    let report = srv.finish()?;
    Ok(Memory {
        rss0,
        rss1,
        series: rss_series,
        lost: lost_m,
        notes: host_m.notes(),
        report,
    })
}

impl Memory {
    fn print(&self, args: &BenchSettings) {
        let kib = |x: Option<u64>| {
            x.map(|v| format!("{:.1} MiB", v as f64 / 1024.0))
                .unwrap_or("?".into())
        };
        println!(
            "memory at 500 cmd/s    RSS {} after engaging, {} after {} s ({} commands, {} lost{}; {} overruns, tick p99 {:.1} µs)",
            kib(self.rss0),
            kib(self.rss1),
            args.mem_duration,
            (args.mem_duration * 500.0).round(),
            self.lost,
            self.notes,
            self.report.worker.overruns.count,
            self.report.worker.lateness.quantile_us(0.99)
        );
        let series: Vec<String> = self
            .series
            .iter()
            .map(|r| {
                r.map(|v| format!("{:.1}", v as f64 / 1024.0))
                    .unwrap_or("?".into())
            })
            .collect();
        println!(
            "memory RSS every tenth (MiB): {}; rules broken by the bench host {} (the report lists at most {} of each rule with their bytes)",
            series.join(" "),
            self.report.violations,
            crate::config::server::default_report_limit()
        );
    }
}
