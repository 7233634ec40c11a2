//! `vmp bench-serve --through-shadow`: what `vmp shadow` adds to a host's round trip.
//!
//! Two daemons in this process, alike (the benchmark's settings, `--dialect`), and a shadow
//! ([`crate::shadow::Session`], its model running as in `vmp shadow`) in front of the second.
//! Two hosts, one straight to the first daemon, one through the shadow to the second, send
//! the same commands at 100 Hz (`--shadow-rate`) for `--duration` s, interleaved (the direct one first on even
//! commands, second on odd ones, so both see the same load and wake-ups). Printed: both round
//! trips (p50, p99, max, lost), the p50 and p99 the shadow adds (target: p99 ≤ 50 µs) and the
//! quantiles of the per-command difference (through − direct, the two back to back), the
//! copies the shadow's model did not get (queue drops), its worst channel, and the load
//! average before and after.
//!
//! The setup line says where every thread on the path ran and at which priority: by default
//! everything at normal scheduling, unpinned; `--shadow-rt-priority`, `--shadow-cpu`,
//! `--shadow-busy-poll` set the shadow's relay as `vmp shadow --rt-priority/--cpu/--busy-poll`
//! do, `--rt-priority`, `--net-rt-priority`, `--physics-cpu` the daemons'; `--low-latency`
//! puts every thread on the path under SCHED_FIFO on one CPU ([`Setup`]).
//!
//! `--forward kernel`: the shadow as `vmp shadow --forward kernel` (an nftables table on a
//! loopback port picked free, its tap feeding the model; root): there is no relay thread, so
//! `--shadow-rt-priority`, `--shadow-busy-poll` and `--shadow-spin-us` are refused,
//! `--shadow-cpu` keeps the tap and model threads off that CPU, and `--low-latency` places the
//! daemons' and the host's threads and keeps the shadow's off the path's CPU. The setup line names the table and the tap; the shadow's line adds the
//! tap's kernel drops and malformed packets.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::{bench_settings, loadavg, start_on, BenchError, BenchSettings, Client, Samples};
use crate::config::server::ServerSettings;
use crate::config::Platform;
use crate::shadow::relay::Tuning;
use crate::shadow::{Forward, Session, ShadowSettings};
use crate::sys::sched;

/// Where the threads on the path run and at which priority.
struct Setup {
    shadow: Tuning,
    /// The daemons' network threads pinned here.
    net_cpu: Option<usize>,
    /// The benchmark's host thread: SCHED_FIFO priority (0: normal), CPU.
    host_rt: u8,
    host_cpu: Option<usize>,
}

/// The host thread's priority under `--low-latency`: above the relay (50), which is above the
/// daemons' network threads (40), so that along the path each thread blocks before the next
/// one runs, and on the way back each reply preempts its sender.
const HOST_RT: u8 = 60;
const RELAY_RT: u8 = 50;
const NET_RT: u8 = 40;
const PHYSICS_RT: u8 = 50;

impl Setup {
    /// The setup asked for; `settings` (the daemons') completed under `--low-latency`.
    fn new(args: &BenchSettings, settings: &mut ServerSettings) -> Setup {
        let ll = args.low_latency;
        let busy = args.shadow_busy_poll;
        let allowed = sched::allowed_cpus().unwrap_or_default();
        let first = allowed.first().copied().unwrap_or(0);
        // The CPU of the path (the host, the daemons' network threads, the relay): the
        // relay's own unless it busy-polls.
        let path_cpu = ll.then_some(match args.shadow_cpu {
            Some(c) if !busy => c,
            _ => first,
        });
        let other_cpu = allowed
            .iter()
            .copied()
            .find(|&c| Some(c) != path_cpu)
            .or(path_cpu);
        if ll {
            if settings.rt_priority == 0 {
                settings.rt_priority = PHYSICS_RT;
            }
            if settings.net_rt_priority == 0 {
                settings.net_rt_priority = NET_RT;
            }
            if settings.physics_cpu.is_none() {
                settings.physics_cpu = other_cpu;
            }
        }
        // A busy-polling relay under SCHED_FIFO would keep the daemons' network threads
        // from their CPU: under --low-latency it polls at normal priority on the other CPU
        // (the "core to spare"), unless told otherwise.
        let shadow_rt = match args.shadow_rt_priority {
            0 if ll && !busy => RELAY_RT,
            p => p,
        };
        let shadow_cpu = match args.shadow_cpu {
            None if ll && busy => other_cpu,
            None => path_cpu,
            c => c,
        };
        // The kernel path has no relay threads to place.
        let kernel = args.forward == Forward::Kernel;
        Setup {
            // The kernel path: its tap and model kept off the path's CPU.
            shadow: if kernel {
                Tuning {
                    cpu: args.shadow_cpu.or(path_cpu),
                    ..Tuning::default()
                }
            } else {
                Tuning {
                    rt_priority: shadow_rt,
                    cpu: shadow_cpu,
                    busy_poll: busy,
                }
            },
            net_cpu: if ll { path_cpu } else { None },
            host_rt: if ll { HOST_RT } else { 0 },
            host_cpu: if ll { path_cpu } else { None },
        }
    }

    /// The daemons' and the host's part in words (the relay's is the shadow's own).
    fn describe(&self, s: &ServerSettings) -> String {
        let sched = |p: u8, cpu: Option<usize>| {
            let p = match p {
                0 => "normal scheduling".to_string(),
                p => format!("SCHED_FIFO {p}"),
            };
            match cpu {
                Some(c) => format!("{p} on CPU {c}"),
                None => format!("{p}, unpinned"),
            }
        };
        format!(
            "daemons: physics {} ({:?} pacing), network {}; host {}",
            sched(s.rt_priority, s.physics_cpu),
            s.pacing,
            sched(s.net_rt_priority, self.net_cpu),
            sched(self.host_rt, self.host_cpu)
        )
    }

    /// Put the calling (host) thread where it belongs; the refusals.
    fn enter_host(&self) -> Vec<String> {
        let mut notes = Vec::new();
        if let Some(cpu) = self.host_cpu {
            if let Err(e) = sched::pin_to_cpu(cpu) {
                notes.push(format!("host not pinned to CPU {cpu} ({e})"));
            }
        }
        if self.host_rt > 0 {
            if let Err(e) = sched::realtime(self.host_rt) {
                notes.push(format!("SCHED_FIFO refused for the host ({e})"));
            }
        }
        notes
    }
}

/// Run `--through-shadow` and print its figures.
pub fn run(platform: &Platform, args: &BenchSettings) -> Result<(), BenchError> {
    let duration = if args.long { 60.0 } else { args.duration };
    if !(duration.is_finite() && duration > 0.0) {
        return Err(BenchError::NotPositive { what: "--duration" });
    }
    let rate = args.shadow_rate;
    if !(rate.is_finite() && (1.0..=1000.0).contains(&rate)) {
        return Err(BenchError::ShadowRate(rate));
    }
    let mut settings = bench_settings(rate, args);
    // One host engages while the other waits: the watchdogs must outlast that.
    settings.vmp.watchdog_ms = 10_000;
    settings.moog.watchdog_s = 10.0;
    let setup = Setup::new(args, &mut settings);
    settings.validate().map_err(BenchError::Settings)?;
    // Every CPU the process may use, for the host thread to get back at the end.
    let allowed = sched::allowed_cpus().unwrap_or_default();
    let n = platform.actuator_count();
    println!(
        "bench-serve --through-shadow: dialect {}, {} ({n} actuators), load average before {}",
        args.dialect.kind().name(),
        platform.name(),
        loadavg()
    );
    let direct = start_on(platform, settings.clone(), setup.net_cpu)?;
    let behind = start_on(platform, settings.clone(), setup.net_cpu)?;
    let twin = if args.control {
        Some(start_on(platform, settings.clone(), setup.net_cpu)?)
    } else {
        None
    };
    let mut p = platform.clone();
    p.server = settings;
    let shadow = start_shadow(&p, args, &setup, behind.addr)?;
    let Some(&shadow_addr) = shadow.udp.first() else {
        return Err(BenchError::NoShadowUdp);
    };
    let mut hosts = Hosts {
        direct: Client::connect(args.dialect, direct.addr, n, rate)?,
        shadow: Client::connect(args.dialect, shadow_addr, n, rate)?,
        twin: match &twin {
            Some(t) => Some(Client::connect(args.dialect, t.addr, n, rate)?),
            None => None,
        },
    };
    let engage = |h: &mut Client, whom| {
        h.engage()
            .map_err(|source| BenchError::Engage { whom, source })
    };
    engage(&mut hosts.direct, "directly")?;
    engage(&mut hosts.shadow, "through the shadow")?;
    if let Some(h) = hosts.twin.as_mut() {
        engage(h, "the control")?;
    }
    // Last: every thread started so far inherited the main thread's normal scheduling.
    let host_notes = setup.enter_host();

    println!("latency phase: {rate} commands/s to each host for {duration} s …");
    let m = measure(&mut hosts, rate, duration)?;
    if setup.host_rt > 0 {
        let _ = sched::realtime(0);
    }
    if setup.host_cpu.is_some() && !allowed.is_empty() {
        let _ = sched::restrict_to(&allowed);
    }
    let drops = shadow.queue_drops();
    let mut refused = shadow.relay_refusals();
    refused.extend(host_notes);
    let report = shadow.finish(false)?;
    direct.finish()?;
    behind.finish()?;
    if let Some(t) = twin {
        t.finish()?;
    }
    m.print(&hosts, &report, drops);
    if !refused.is_empty() {
        println!("REFUSED by the kernel: {}", refused.join("; "));
    }
    println!("load average after {}", loadavg());
    Ok(())
}

/// The shadow in front of the daemon at `real`, as `setup` places it; its setup line printed.
fn start_shadow(
    p: &Platform,
    args: &BenchSettings,
    setup: &Setup,
    real: SocketAddr,
) -> Result<Session, BenchError> {
    if args.forward == Forward::Kernel
        && (args.shadow_rt_priority != 0 || args.shadow_busy_poll || args.shadow_spin_us != 0)
    {
        return Err(BenchError::KernelRelayOptions);
    }
    let listen = match args.forward {
        Forward::Relay => "127.0.0.1:0".to_string(),
        Forward::Kernel => format!("127.0.0.1:{}", crate::shadow::kernel::free_loopback_port()?),
    };
    let sargs = ShadowSettings {
        config: PathBuf::from(&p.origin),
        real: real.to_string(),
        listen: vec![listen],
        record: None,
        report: None,
        window: 10.0,
        queue: args.shadow_queue,
        quiet: true,
        model_boot: None,
        spin_us: args.shadow_spin_us,
        rt_priority: setup.shadow.rt_priority,
        cpu: setup.shadow.cpu,
        busy_poll: setup.shadow.busy_poll,
        forward: args.forward,
    };
    let shadow = Session::start(p, &sargs)?;
    println!(
        "setup: {}; shadow forward {}: {}; shadow model: nice 10{}",
        setup.describe(&p.server),
        args.forward.name(),
        shadow.relay_settings(),
        setup
            .shadow
            .cpu
            .map(|c| format!(", off CPU {c}"))
            .unwrap_or_default()
    );
    Ok(shadow)
}

/// The hosts: straight to a daemon, through the shadow to a second, and (`--control`)
/// straight to a third.
struct Hosts {
    direct: Client,
    shadow: Client,
    twin: Option<Client>,
}

/// The round trips of each host, their losses, and per command through − direct.
#[derive(Default)]
struct Measured {
    d: Samples,
    s: Samples,
    c: Samples,
    paired: Samples,
    lost_d: u64,
    lost_s: u64,
    lost_c: u64,
}

/// `rate` commands a second to each host for `duration` s, the hosts' order alternating
/// (rotating with the control) so that none is always first after the sleep.
fn measure(hosts: &mut Hosts, rate: f64, duration: f64) -> Result<Measured, BenchError> {
    let mut m = Measured::default();
    let total = (duration * rate).round() as u64;
    let t0 = Instant::now();
    for k in 0..total {
        let t = k as f64 / rate;
        let one = |h: &mut Client, out: &mut Samples, lost: &mut u64| -> Result<(), BenchError> {
            match h.command(t)? {
                Some(us) => out.0.push(us),
                None => *lost += 1,
            }
            Ok(())
        };
        let (nd, ns) = (m.d.0.len(), m.s.0.len());
        if let Some(h) = hosts.twin.as_mut() {
            // Three in rotation: each first, second and third in turn.
            for slot in 0..3 {
                match (k + slot) % 3 {
                    0 => one(&mut hosts.direct, &mut m.d, &mut m.lost_d)?,
                    1 => one(&mut hosts.shadow, &mut m.s, &mut m.lost_s)?,
                    _ => one(h, &mut m.c, &mut m.lost_c)?,
                }
            }
        } else if k % 2 == 0 {
            one(&mut hosts.direct, &mut m.d, &mut m.lost_d)?;
            one(&mut hosts.shadow, &mut m.s, &mut m.lost_s)?;
        } else {
            one(&mut hosts.shadow, &mut m.s, &mut m.lost_s)?;
            one(&mut hosts.direct, &mut m.d, &mut m.lost_d)?;
        }
        if let (Some(a), Some(b)) = (m.d.0.get(nd), m.s.0.get(ns)) {
            m.paired.0.push(b - a);
        }
        let due = t0 + Duration::from_secs_f64((k + 1) as f64 / rate);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
    Ok(m)
}

impl Measured {
    /// The figures, with the shadow's `report` and its queue `drops`.
    fn print(&self, hosts: &Hosts, report: &serde_json::Value, drops: u64) {
        let (d, s, c) = (&self.d, &self.s, &self.c);
        println!("{}", d.line("direct to a daemon", self.lost_d));
        println!("{}", s.line("through the shadow", self.lost_s));
        println!(
            "added by the shadow    p50 {:>7.1} µs  p99 {:>7.1} µs   (target: p99 ≤ 50 µs)",
            s.q(0.5) - d.q(0.5),
            s.q(0.99) - d.q(0.99)
        );
        if hosts.twin.is_some() {
            println!(
                "{}",
                c.line("control: a second daemon, direct", self.lost_c)
            );
            println!(
                "control (A/A: direct − direct) p50 {:>7.1} µs  p99 {:>7.1} µs   (what \"added\" reads when nothing is added)",
                c.q(0.5) - d.q(0.5),
                c.q(0.99) - d.q(0.99)
            );
        }
        println!(
            "paired (through − direct, same k) p50 {:>7.1} µs  p90 {:>7.1} µs  p99 {:>7.1} µs",
            self.paired.q(0.5),
            self.paired.q(0.9),
            self.paired.q(0.99)
        );
        let tap = match &report["kernel_tap"] {
            serde_json::Value::Null => String::new(),
            t => format!(
                ", tap: {} kernel drops, {} malformed",
                t["kernel_drops"], t["malformed"]
            ),
        };
        println!(
            "shadow: {} rows compared, worst {} {} %, {} queue drops{tap}{}{}",
            report["rows"],
            report["worst_channel"]["name"],
            report["worst_channel"]["nrmse_pct"],
            drops,
            hosts.direct.notes(),
            hosts.shadow.notes()
        );
    }
}
