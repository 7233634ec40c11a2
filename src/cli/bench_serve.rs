//! `vmp bench-serve`: the daemon's round trip, tick lateness and memory on this machine.

use std::path::PathBuf;
use std::process::ExitCode;

use vmp::bench::{BenchDialect, BenchSettings, FloodKind};
use vmp::config::Pacing;
use vmp::shadow::relay;

use super::shadow::ForwardArg;

/// `vmp bench-serve`: arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct BenchArgs {
    /// Wire dialect the daemon speaks and the benchmark host uses.
    #[arg(long, value_enum, default_value_t = BenchDialectArg::Vmp)]
    dialect: BenchDialectArg,
    /// Duration of the latency phase (s).
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// 60 s latency phase (overrides --duration).
    #[arg(long)]
    long: bool,
    /// With `--dialect output-string`: frames a second (1000: the fastest SimTools/FlyPT output
    /// period).
    #[arg(long, default_value_t = 1000.0)]
    string_rate: f64,
    /// Duration of the memory phase at 500 commands/s (s).
    #[arg(long, default_value_t = 10.0)]
    mem_duration: f64,
    /// Run the physics thread under SCHED_FIFO at this priority (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    rt_priority: u8,
    /// Run the network thread under SCHED_FIFO at this priority (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    net_rt_priority: u8,
    /// How the physics thread waits for a tick (the `pacing` setting).
    #[arg(long, value_enum, default_value_t = PacingArg::Sleep)]
    pacing: PacingArg,
    /// The worker's spin window before each tick with sleep pacing (µs; default: the
    /// `spin_us` default).
    #[arg(long)]
    spin_us: Option<u64>,
    /// Lock the process's memory (the `lock_memory` setting; implied by --rt-priority).
    #[arg(long)]
    lock_memory: bool,
    /// Pin the physics thread (and the pacer baseline) to this CPU.
    #[arg(long)]
    physics_cpu: Option<usize>,
    /// Skip the pacer baseline phase.
    #[arg(long)]
    no_baseline: bool,
    /// Platform file (default: the built-in T3R3). Its [server] table is ignored.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run the latency phase a second time with the live view on and this many pages reading
    /// its stream (`vmp::web::client::LiveClients`), and print both (0: once, no live view).
    #[arg(long, default_value_t = 0)]
    live_pages: usize,
    /// The stream rate those pages ask for (Hz).
    #[arg(long, default_value_t = 30)]
    live_hz: u32,
    /// Measure a flood from another peer instead: a no-flood baseline, then this kind
    /// (`garbage`, `valid`, `small` or `all`).
    #[arg(long, value_enum)]
    flood: Option<FloodKindArg>,
    /// Datagrams per second of the flood (default: garbage 85000, valid 130000, small 150000).
    #[arg(long)]
    flood_rate: Option<f64>,
    /// Duration of each flood phase (s).
    #[arg(long, default_value_t = 10.0)]
    flood_duration: f64,
    /// The daemon's `udp_receive_buffer` (bytes; default: the setting's default). 212992 is
    /// the usual kernel default, the daemon's before issue 11.
    #[arg(long)]
    udp_receive_buffer: Option<usize>,
    /// The daemon's `udp_peer_rate_hz` (0: no budget; default: the setting's default).
    #[arg(long)]
    udp_peer_rate_hz: Option<f64>,
    /// Measure instead what `vmp shadow` adds: a host straight to a daemon and a host through
    /// a shadow to a second daemon, interleaved in the same run ([`shadow`]).
    #[arg(long)]
    through_shadow: bool,
    /// With --through-shadow: the shadow's `--spin-us`.
    #[arg(long, default_value_t = relay::DEFAULT_SPIN.as_micros() as u64)]
    shadow_spin_us: u64,
    /// With --through-shadow: commands a second to each of the two hosts, 1..=1000 (more
    /// round trips a run: the p99 of 3000 sits among the machine's rare stalls, and moves by
    /// tens of µs from run to run on its own).
    #[arg(long, default_value_t = 100.0)]
    shadow_rate: f64,
    /// With --through-shadow: also a third host straight to a third daemon, in the same
    /// rotation: the "added" figures of two direct paths (an A/A control), which is what the
    /// comparison reads on this machine when nothing is added.
    #[arg(long)]
    control: bool,
    /// With --through-shadow: the shadow's queue to its model (1: nearly every copy dropped,
    /// the relay measured without the model's work).
    #[arg(long, default_value_t = 65_536)]
    shadow_queue: usize,
    /// With --through-shadow: the shadow's `--rt-priority` (its relay threads under
    /// SCHED_FIFO).
    #[arg(long, default_value_t = 0, value_name = "N",
          value_parser = clap::value_parser!(u8).range(0..=99))]
    shadow_rt_priority: u8,
    /// With --through-shadow: the shadow's `--cpu` (its relay threads pinned there, its model
    /// kept off it).
    #[arg(long, value_name = "N")]
    shadow_cpu: Option<usize>,
    /// With --through-shadow: the shadow's `--busy-poll`.
    #[arg(long)]
    shadow_busy_poll: bool,
    /// With --through-shadow: the settings of a low-latency shadow, for every thread on the
    /// path: the shadow's relay under SCHED_FIFO 50 on one CPU (`--shadow-cpu`, default 0),
    /// each daemon's network thread under SCHED_FIFO 40 on that CPU and its physics thread
    /// under SCHED_FIFO 50 on another, the benchmark's host thread under SCHED_FIFO 60 on the
    /// first (non-zero options given explicitly win). With --shadow-busy-poll the relay polls
    /// at normal priority on the other CPU instead.
    #[arg(long)]
    low_latency: bool,
    /// With --through-shadow: who forwards the shadow's traffic, `relay` (its threads) or
    /// `kernel` (an nftables table, the shadow watching through a packet tap: as
    /// `vmp shadow --forward kernel`; root). With `kernel` the --shadow-* relay options do not
    /// apply, --low-latency sets the daemons and the host only.
    #[arg(long, value_enum, default_value_t = ForwardArg::Relay)]
    forward: ForwardArg,
}

super::value_enum! {
    /// The dialect `vmp bench-serve` measures.
    BenchDialectArg => BenchDialect {
        /// vmp's own protocol (`protocol/vmp.md`).
        Vmp = "vmp",
        /// The Moog 6DOF2000E real-time Ethernet interface.
        Moog6dof2000e = "moog-6dof2000e",
        /// A motion program's output string: frame → physics over UDP, TCP and the pty.
        OutputString = "output-string",
    }
}

super::value_enum! {
    /// What the flooding peer sends.
    FloodKindArg => FloodKind {
        /// Random bytes, random length 0–1472.
        Garbage = "garbage",
        /// Well-formed messages of the dialect from a peer that does not command.
        Valid = "valid",
        /// 16 random bytes.
        Small = "small",
        /// Each of the above in turn.
        All = "all",
    }
}

super::value_enum! {
    /// How the physics thread waits for its next tick.
    PacingArg => Pacing {
        /// Sleep until `spin_us` before the deadline, then spin: the thread leaves its CPU free
        /// between ticks. The wake-up is as late as the OS (and, in a VM, the hypervisor waking an
        /// idle virtual CPU) makes it.
        Sleep = "sleep",
        /// Spin through the whole period, never sleep: the thread holds one CPU at 100 %, and no
        /// wake-up latency reaches the tick. Under SCHED_FIFO the kernel's real-time throttling
        /// (`kernel.sched_rt_runtime_us`, 95 % by default) stops a thread that never sleeps for
        /// 50 ms every second: use it with `rt_priority = 0`, or set that sysctl to -1.
        Busy = "busy",
    }
}

impl BenchArgs {
    /// The settings these arguments stand for.
    fn options(&self) -> BenchSettings {
        BenchSettings {
            dialect: self.dialect.into(),
            duration: self.duration,
            long: self.long,
            string_rate: self.string_rate,
            mem_duration: self.mem_duration,
            rt_priority: self.rt_priority,
            net_rt_priority: self.net_rt_priority,
            pacing: self.pacing.into(),
            spin_us: self.spin_us,
            lock_memory: self.lock_memory,
            physics_cpu: self.physics_cpu,
            no_baseline: self.no_baseline,
            config: self.config.clone(),
            live_pages: self.live_pages,
            live_hz: self.live_hz,
            flood: self.flood.map(Into::into),
            flood_rate: self.flood_rate,
            flood_duration: self.flood_duration,
            udp_receive_buffer: self.udp_receive_buffer,
            udp_peer_rate_hz: self.udp_peer_rate_hz,
            through_shadow: self.through_shadow,
            shadow_spin_us: self.shadow_spin_us,
            shadow_rate: self.shadow_rate,
            control: self.control,
            shadow_queue: self.shadow_queue,
            shadow_rt_priority: self.shadow_rt_priority,
            shadow_cpu: self.shadow_cpu,
            shadow_busy_poll: self.shadow_busy_poll,
            low_latency: self.low_latency,
            forward: self.forward.into(),
        }
    }
}

pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    super::human_log();
    vmp::bench::run(&args.options())?;
    Ok(ExitCode::SUCCESS)
}
