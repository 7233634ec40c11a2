//! `vmp shadow`: a relay between a host and a real controller, the model compared beside it.

use std::path::PathBuf;
use std::process::ExitCode;

use vmp::shadow::{relay, Forward, ShadowSettings};

/// `vmp shadow`: arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct ShadowArgs {
    /// The platform file; its `[server]` table gives the dialect and the addresses to listen
    /// on, as for `vmp serve`.
    #[arg(long)]
    config: PathBuf,
    /// The real controller: HOST:PORT (UDP and TCP, as the dialect speaks), or the path of a
    /// serial device (SMC3: `/dev/ttyUSB0`).
    #[arg(long)]
    real: String,
    /// Listen here instead of the `[server]` addresses (repeatable): an ADDR:PORT for UDP and
    /// TCP, a path for the published pseudo-terminal when `--real` is a device.
    #[arg(long)]
    listen: Vec<String>,
    /// Record both sides: the real feedback here, the model's beside it (`R.model.csv`).
    #[arg(long, value_name = "R.csv")]
    record: Option<PathBuf>,
    /// Write the final report as JSON here.
    #[arg(long, value_name = "R.json")]
    report: Option<PathBuf>,
    /// The sliding window of the per-second line, s.
    #[arg(long, default_value_t = 10.0)]
    window: f64,
    /// Capacity of the queue from the relay to the model, events.
    #[arg(long, default_value_t = 65_536)]
    queue: usize,
    /// No per-second line.
    #[arg(long)]
    quiet: bool,
    /// How long the real controller had been running when the shadow started, s: the model
    /// runs this long before the first byte (it powers up and settles parked, as the real one
    /// did). 0 (the default): the controller started with the shadow, as in a test; a real
    /// machine switched on a while ago: its power-up and settling time (a few s).
    #[arg(long, value_name = "S")]
    model_boot: Option<f64>,
    /// UDP: how long the relay keeps polling for the controller's reply after it forwarded a
    /// host's datagram, µs, instead of sleeping until woken (0: sleep at once).
    #[arg(long, default_value_t = relay::DEFAULT_SPIN.as_micros() as u64)]
    spin_us: u64,
    /// Run every relay thread under SCHED_FIFO at this priority, 1..=99 (needs CAP_SYS_NICE;
    /// refused: a warning, normal priority). 0: normal scheduling.
    #[arg(long, default_value_t = 0, value_name = "N",
          value_parser = clap::value_parser!(u8).range(0..=i64::from(relay::MAX_RT_PRIORITY)))]
    rt_priority: u8,
    /// Pin every relay thread to this CPU (the one the traffic arrives on: the NIC's
    /// interrupts; on loopback the host's) and keep the model thread off it. With
    /// `--forward kernel`: keep the tap and model threads off it.
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// UDP: poll the sockets in a loop, never sleeping (a CPU at 100 %: with --cpu, for a
    /// machine with a core to spare).
    #[arg(long)]
    busy_poll: bool,
    /// Who forwards the traffic: `relay` (the shadow's threads) or `kernel` (an nftables
    /// table `vmp_shadow_<first listen port>`, the shadow watching through a packet tap;
    /// Linux, UDP and TCP, needs CAP_NET_ADMIN and CAP_NET_RAW; `docs/shadow.md`).
    #[arg(long, value_enum, default_value_t = ForwardArg::Relay)]
    forward: ForwardArg,
}

super::value_enum! {
    /// Who forwards the traffic between the host and the real controller.
    ForwardArg => Forward {
        /// The shadow's own relay threads, in user space (every transport).
        Relay = "relay",
        /// The kernel (an nftables DNAT table), the shadow watching through a packet tap: no
        /// user-space hop on the path (Linux, UDP and TCP, CAP_NET_ADMIN + CAP_NET_RAW).
        Kernel = "kernel",
    }
}

impl ShadowArgs {
    /// The settings these arguments stand for.
    fn options(&self) -> ShadowSettings {
        ShadowSettings {
            config: self.config.clone(),
            real: self.real.clone(),
            listen: self.listen.clone(),
            record: self.record.clone(),
            report: self.report.clone(),
            window: self.window,
            queue: self.queue,
            quiet: self.quiet,
            model_boot: self.model_boot,
            spin_us: self.spin_us,
            rt_priority: self.rt_priority,
            cpu: self.cpu,
            busy_poll: self.busy_poll,
            forward: self.forward.into(),
        }
    }
}

pub fn run(args: &ShadowArgs) -> anyhow::Result<ExitCode> {
    super::human_log();
    Ok(vmp::shadow::run(&args.options())?)
}
