//! `vmp shadow`: a transparent relay between a host and a real controller, with the model
//! running beside it and compared with the real feedback, channel by channel.
//!
//! ```text
//!  host ──▶ relay thread ──▶ real controller        (every byte unchanged, forwarded first)
//!  host ◀── relay thread ◀── real controller
//!               │ copy, timestamped (ns since start), bounded queue: full → dropped, counted
//!               ▼
//!          model thread: the dialect + Sim in simulated time (ticked up to each event's t),
//!          the real replies decoded with the dialect's wire code, compared, recorded
//! ```
//!
//! - [`relay`]: the transports (UDP, TCP, a pseudo-terminal in front of a serial device).
//! - [`model`]: the shadow's copy of the dialect and the physics, driven by the timestamps.
//! - [`decode`]: the real controller's replies → [`decode::Observation`]s.
//! - [`record`]: the rows of both sides (`--record`), in memory and in files.
//! - [`report`]: the sliding window, silences and disagreements, the final report.
//!
//! It never invents a reply: the host only ever gets the real controller's bytes, and the
//! model's transmits are discarded.
//!
//! # The recording (`--record R.csv`): the contract
//!
//! One row per decoded real feedback, header first, numbers in their shortest round-trip form,
//! every cell a finite number (a row with a NaN or infinite decoded value is skipped and
//! counted, as is a row whose `t` is before the previous one's; of two rows with the same `t`,
//! the later is kept):
//!
//! - `t`, s: for the vmp dialect the real controller's simulated time from the feedback
//!   (offset 36: its own clock, immune to network jitter); for Moog and SMC3 the shadow's
//!   clock at the reply's arrival, since the shadow started.
//! - `target1..N`: for vmp the target in force from the feedback's actuator records; for Moog
//!   and SMC3 the shadow model dialect's demand in force at that instant.
//! - measured, vmp frame, SI units: vmp: `thetam1..N` (measured positions), `omega1..N`,
//!   `tau1..N`, `x,y,z,roll,pitch,yaw`; Moog: `x,y,z,roll,pitch,yaw` (the feedback's DOF
//!   values converted from the Moog frame to the vmp frame, relative to home); SMC3:
//!   `thetam1..N` (rad, the pot feedback through the model's scale).
//! - `state` last (vmp: the wire state 0 parked … 4 fault; Moog: the status word's machine
//!   state code). SMC3 frames carry no state: no `state` column.
//!
//! `R.model.csv` beside it (`run.csv` → `run.model.csv`) has the same columns from the
//! shadow's model at the same rows (the same `t`): `vmp compare R.csv R.model.csv`, `vmp view
//! R.csv --config F` and `vmp fit --config F --recording R.csv --free …` read both.

pub mod decode;
pub mod kernel;
pub mod model;
pub mod record;
pub mod relay;
pub mod report;

use std::collections::HashMap;
use std::io::Write as _;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::Arc;
use std::time::Duration;

use vmp_protocol::Peer;

use crate::batch::compare::{self, CompareOptions};
use crate::config::{self, Platform};
use crate::server::{DialectKind, ServerSettings};
use crate::sys::sched;
use crate::sys::signal::Signals;
use decode::{DecodeCounts, Decoder};
use model::{Model, ModelDialect};
use record::{Layout, Recorder};
use relay::{Dir, RelayCounters, Tap, TapEvent};
use report::{Delays, Watch, Window};

/// Who forwards the traffic between the host and the real controller.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum Forward {
    /// The shadow's own relay threads, in user space (every transport).
    #[default]
    Relay,
    /// The kernel (an nftables DNAT table), the shadow watching through a packet tap: no
    /// user-space hop on the path (Linux, UDP and TCP, CAP_NET_ADMIN + CAP_NET_RAW).
    Kernel,
}

impl Forward {
    pub fn name(self) -> &'static str {
        match self {
            Forward::Relay => "relay",
            Forward::Kernel => "kernel",
        }
    }
}

/// `vmp shadow`: its settings, one per flag of `vmp shadow --help` (which says what each does).
#[derive(Debug, Clone)]
pub struct ShadowSettings {
    /// The platform file (`[server]`: the dialect and the addresses to listen on).
    pub config: PathBuf,
    /// The real controller: HOST:PORT, or the path of a serial device.
    pub real: String,
    /// ADDR:PORTs (or a pty path) to listen on instead of the `[server]` addresses.
    pub listen: Vec<String>,
    /// Both sides recorded here and beside it (`R.model.csv`).
    pub record: Option<PathBuf>,
    /// The final report as JSON.
    pub report: Option<PathBuf>,
    /// The sliding window of the per-second line, s.
    pub window: f64,
    /// Capacity of the queue from the relay to the model, events.
    pub queue: usize,
    /// No per-second line.
    pub quiet: bool,
    /// How long the real controller had been running when the shadow started, s.
    pub model_boot: Option<f64>,
    /// UDP: how long the relay polls for a reply after forwarding, µs.
    pub spin_us: u64,
    /// The relay threads' SCHED_FIFO priority (0: normal scheduling).
    pub rt_priority: u8,
    /// The CPU the relay threads are pinned to (the model and tap kept off it).
    pub cpu: Option<usize>,
    /// UDP: poll the sockets in a loop, never sleeping.
    pub busy_poll: bool,
    /// Who forwards the traffic.
    pub forward: Forward,
}

impl ShadowSettings {
    /// The kernel path has no relay threads to tune: the first relay option given (`--cpu`
    /// keeps its meaning there: the CPU the traffic is on, the shadow's threads kept off it).
    fn relay_option_given(&self) -> Option<&'static str> {
        if self.rt_priority != 0 {
            Some("--rt-priority")
        } else if self.busy_poll {
            Some("--busy-poll")
        } else if self.spin_us != 0 {
            Some("--spin-us")
        } else {
            None
        }
    }

    /// The relay threads' scheduling.
    pub fn tuning(&self) -> relay::Tuning {
        relay::Tuning {
            rt_priority: self.rt_priority,
            cpu: self.cpu,
            busy_poll: self.busy_poll,
        }
    }
}

/// Why a shadow cannot start, or could not finish its report.
#[derive(Debug, thiserror::Error)]
pub enum ShadowError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Kernel(#[from] kernel::KernelError),
    #[error(transparent)]
    Serial(#[from] relay::serial::SerialError),
    /// The `[server.smc3]` settings do not fit the platform.
    #[error("{origin}: [server.smc3]: {message}")]
    Smc3 { origin: String, message: String },
    #[error("{0}: the output-string controller never answers its host: vmp shadow has nothing to compare")]
    OpenLoop(String),
    #[error("cannot bind {proto} {addr}")]
    Bind {
        proto: &'static str,
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot create the recording {path}")]
    CreateRecording {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("--model-boot {0}: must be a finite number >= 0")]
    ModelBoot(f64),
    #[error("cannot start the model thread")]
    ModelThread(#[source] std::io::Error),
    #[error("the model thread panicked")]
    ModelPanicked,
    #[error("cannot block SIGINT/SIGTERM: {0}")]
    BlockSignals(std::io::Error),
    #[error("encoding the report")]
    EncodeReport(#[source] serde_json::Error),
    /// The recording failed while the shadow ran (its message).
    #[error("{0}")]
    Recording(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("--real {0:?}: cannot resolve it as HOST:PORT: {1}")]
    Resolve(String, std::io::Error),
    #[error("--real {0:?}: resolves to no address")]
    NoAddress(String),
    #[error("--real {path}: a serial device is for the smc3 dialect; {dialect} speaks over the network (give HOST:PORT)")]
    SerialNotSpoken { path: String, dialect: &'static str },
    #[error("--listen {0:?}: not an ADDR:PORT")]
    BadListen(String),
    #[error("nothing to listen on: the [server] table of {0} lists no {1} (or give --listen)")]
    NothingToListen(String, &'static str),
    #[error("--rt-priority {0}: expected 0..=99")]
    RtPriority(u8),
    #[error("--cpu {cpu}: this process may run on CPUs {allowed} only")]
    Cpu { cpu: usize, allowed: String },
}

/// Check the relay's tuning before anything starts; the CPUs the model thread may use (every
/// CPU the process may run on but the relay's), when the relay is pinned.
fn check_tuning(t: &relay::Tuning) -> Result<Option<Vec<usize>>, ShadowError> {
    if t.rt_priority > relay::MAX_RT_PRIORITY {
        return Err(ShadowError::RtPriority(t.rt_priority));
    }
    let Some(cpu) = t.cpu else {
        return Ok(None);
    };
    let allowed = sched::allowed_cpus().unwrap_or_default();
    if !allowed.contains(&cpu) {
        let list: Vec<String> = allowed.iter().map(|c| c.to_string()).collect();
        return Err(ShadowError::Cpu {
            cpu,
            allowed: if list.is_empty() {
                "(unknown)".into()
            } else {
                list.join(",")
            },
        });
    }
    let others: Vec<usize> = allowed.into_iter().filter(|&c| c != cpu).collect();
    // One CPU only: the model shares it (it is niced).
    Ok((!others.is_empty()).then_some(others))
}

/// The real controller.
#[derive(Clone, Debug, PartialEq)]
pub enum Real {
    Addr(SocketAddr),
    Device(PathBuf),
}

impl Real {
    /// A path (starts with `/` or `.`) is a device; anything else is resolved as HOST:PORT.
    pub fn parse(s: &str) -> Result<Real, ShadowError> {
        if s.starts_with('/') || s.starts_with('.') {
            return Ok(Real::Device(PathBuf::from(s)));
        }
        let mut it = s
            .to_socket_addrs()
            .map_err(|e| ShadowError::Resolve(s.to_string(), e))?;
        it.next()
            .map(Real::Addr)
            .ok_or_else(|| ShadowError::NoAddress(s.to_string()))
    }
}

/// What to listen on.
struct Listen {
    udp: Vec<SocketAddr>,
    tcp: Vec<SocketAddr>,
    serial: Vec<PathBuf>,
}

fn listen_for(
    real: &Real,
    settings: &ServerSettings,
    args: &ShadowSettings,
    origin: &str,
) -> Result<Listen, ShadowError> {
    let kind = settings.dialect;
    match real {
        Real::Device(p) => {
            if kind != DialectKind::Smc3 {
                return Err(ShadowError::SerialNotSpoken {
                    path: p.display().to_string(),
                    dialect: kind.name(),
                });
            }
            let serial: Vec<PathBuf> = if args.listen.is_empty() {
                settings.serial.clone()
            } else {
                args.listen.iter().map(PathBuf::from).collect()
            };
            if serial.is_empty() {
                return Err(ShadowError::NothingToListen(origin.into(), "serial path"));
            }
            Ok(Listen {
                udp: vec![],
                tcp: vec![],
                serial,
            })
        }
        Real::Addr(_) => {
            let (mut udp, mut tcp) = (settings.udp.clone(), settings.tcp.clone());
            if !args.listen.is_empty() {
                let addrs = args
                    .listen
                    .iter()
                    .map(|s| s.parse().map_err(|_| ShadowError::BadListen(s.clone())))
                    .collect::<Result<Vec<SocketAddr>, _>>()?;
                udp = if kind == DialectKind::Smc3 {
                    vec![]
                } else {
                    addrs.clone()
                };
                tcp = if kind == DialectKind::Moog6dof2000e {
                    vec![]
                } else {
                    addrs
                };
            }
            if udp.is_empty() && tcp.is_empty() {
                return Err(ShadowError::NothingToListen(
                    origin.into(),
                    "udp or tcp address",
                ));
            }
            Ok(Listen {
                udp,
                tcp,
                serial: vec![],
            })
        }
    }
}

/// `vmp shadow`: start, announce, run until SIGINT/SIGTERM, report.
pub fn run(args: &ShadowSettings) -> Result<ExitCode, ShadowError> {
    let platform = config::load(&args.config)?;
    // Before any thread starts (they inherit the mask).
    let signals = Signals::block().map_err(|e| ShadowError::BlockSignals(e.into()))?;
    let session = Session::start(&platform, args)?;
    {
        let mut out = std::io::stdout().lock();
        for l in &session.lines {
            writeln!(out, "{l}")?;
        }
        out.flush()?;
    }
    while !session.stopped() {
        if signals.wait(Duration::from_millis(100)) || session.model_thread.is_finished() {
            session.stop.store(true, Ordering::Relaxed);
        }
    }
    session.finish(true)?;
    Ok(ExitCode::SUCCESS)
}

/// A running shadow: its relay threads, its model thread, what it listens on.
pub struct Session {
    args: ShadowSettings,
    platform: Platform,
    stop: Arc<AtomicBool>,
    /// How the traffic is forwarded, in words.
    forwarding: String,
    /// `--forward kernel`: the nftables table, deleted when this is dropped (every exit
    /// path but SIGKILL).
    table: Option<kernel::nft::Table>,
    threads: Vec<std::thread::JoinHandle<()>>,
    model_thread: std::thread::JoinHandle<ModelSide>,
    counters: Arc<RelayCounters>,
    epoch: std::time::Instant,
    listening: Vec<String>,
    /// The `listening …` lines `vmp shadow` prints.
    pub lines: Vec<String>,
    /// The bound UDP and TCP addresses.
    pub udp: Vec<SocketAddr>,
    pub tcp: Vec<SocketAddr>,
}

impl Session {
    /// Bind or open every endpoint, then start the relay and the model (`args.config` is not
    /// read: `platform` is the file).
    pub fn start(platform: &Platform, args: &ShadowSettings) -> Result<Session, ShadowError> {
        let settings = platform.server.clone();
        let real = Real::parse(&args.real)?;
        let listen = listen_for(&real, &settings, args, &platform.origin)?;
        let tuning = args.tuning();
        let model_cpus = check_tuning(&tuning)?;
        // The kernel path: everything checked before anything starts.
        let plan = match (args.forward, &real) {
            (Forward::Relay, _) => None,
            (Forward::Kernel, Real::Device(p)) => {
                return Err(kernel::KernelError::Serial(p.display().to_string()).into())
            }
            (Forward::Kernel, Real::Addr(addr)) => {
                if let Some(opt) = args.relay_option_given() {
                    return Err(kernel::KernelError::Tuning(opt).into());
                }
                Some(kernel::Plan::new(*addr, &listen.udp, &listen.tcp)?)
            }
        };
        // The model first: a dialect whose settings do not fit is an error before any bind.
        let model = Model::new(&settings, platform)?;

        let stop = Arc::new(AtomicBool::new(false));
        let epoch = std::time::Instant::now();
        let (tap, rx) = Tap::new(args.queue, epoch, stop.clone());

        let mut threads = Vec::new();
        let (mut lines, mut listening, mut udp, mut tcp) = (vec![], vec![], vec![], vec![]);
        let mut table = None;
        let mut forwarding = tuning.describe(args.spin_us);
        match (&real, &plan) {
            (Real::Addr(_), Some(plan)) => {
                // The tap first, then the table: no forwarded packet goes unseen.
                threads.push(kernel::capture::spawn(
                    plan.classifier.clone(),
                    tap.clone(),
                    model_cpus.clone(),
                )?);
                table = Some(
                    match kernel::nft::Table::install(&plan.table, &plan.rules) {
                        Ok(t) => t,
                        Err(e) => {
                            stop.store(true, Ordering::Relaxed);
                            for t in threads {
                                let _ = t.join();
                            }
                            return Err(e.into());
                        }
                    },
                );
                for (proto, l) in &plan.rules.listens {
                    let (p, a) = (proto.name(), SocketAddr::V4(*l));
                    lines.push(format!("listening {p} {a}"));
                    listening.push(format!("{p}:{a}"));
                    match proto {
                        kernel::packet::Proto::Udp => udp.push(a),
                        kernel::packet::Proto::Tcp => tcp.push(a),
                    }
                }
                forwarding = kernel::describe(plan, tuning.cpu);
            }
            (Real::Addr(addr), None) => {
                for s in relay::udp::bind_all(&listen.udp)? {
                    let a = s.local_addr()?;
                    lines.push(format!("listening udp {a}"));
                    listening.push(format!("udp:{a}"));
                    udp.push(a);
                    let spin = Duration::from_micros(args.spin_us);
                    threads.push(relay::udp::spawn(
                        s,
                        *addr,
                        spin,
                        tuning.clone(),
                        tap.clone(),
                    )?);
                }
                for l in relay::tcp::bind_all(&listen.tcp)? {
                    let a = l.local_addr()?;
                    lines.push(format!("listening tcp {a}"));
                    listening.push(format!("tcp:{a}"));
                    tcp.push(a);
                    threads.push(relay::tcp::spawn(l, *addr, tuning.clone(), tap.clone())?);
                }
            }
            (Real::Device(path), _) => {
                for (i, link) in listen.serial.iter().enumerate() {
                    let device = relay::serial::open_device(path)?;
                    let pty = relay::serial::open_pty(link)?;
                    lines.push(format!(
                        "listening serial {} -> {}",
                        link.display(),
                        pty.slave_path().display()
                    ));
                    listening.push(format!("serial:{}", link.display()));
                    threads.extend(relay::serial::spawn(
                        pty,
                        device,
                        i as u32,
                        &tuning,
                        tap.clone(),
                    )?);
                }
            }
        }
        tracing::info!(
            "shadowing {} at {} with the {} dialect; the model: {} ({}); forward {}: {}",
            args.real,
            listening.join(", "),
            settings.dialect.name(),
            platform.name(),
            platform.origin,
            args.forward.name(),
            forwarding
        );

        let counters = tap.counters.clone();
        drop(tap);
        let side = match ModelSide::new(model, &settings, platform, args) {
            Ok(s) => s,
            Err(e) => {
                stop.store(true, Ordering::Relaxed);
                for t in threads {
                    let _ = t.join();
                }
                return Err(e);
            }
        };
        let model_thread = {
            let stop = stop.clone();
            let counters = counters.clone();
            std::thread::Builder::new()
                .name("shadow-model".into())
                .spawn(move || side.run(rx, &stop, &counters, epoch, model_cpus))
                .map_err(ShadowError::ModelThread)?
        };
        Ok(Session {
            args: args.clone(),
            platform: platform.clone(),
            stop,
            forwarding,
            table,
            threads,
            model_thread,
            counters,
            epoch,
            listening,
            lines,
            udp,
            tcp,
        })
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Queue copies the model side did not get so far.
    pub fn queue_drops(&self) -> u64 {
        RelayCounters::get(&self.counters.tap_drops)
    }

    /// The relay's scheduling in words (or the kernel path's setup).
    pub fn relay_settings(&self) -> String {
        self.forwarding.clone()
    }

    /// `--forward kernel`: the nftables table's name.
    pub fn table_name(&self) -> Option<&str> {
        self.table.as_ref().map(|t| t.name.as_str())
    }

    /// What the kernel refused of it so far (`--rt-priority`, `--cpu`).
    pub fn relay_refusals(&self) -> Vec<String> {
        self.counters.refusals()
    }

    /// Stop, let the model handle what was queued, write the recording and the report (and
    /// the `vmp compare` table on stdout when `table`); the report as JSON.
    pub fn finish(mut self, table: bool) -> Result<serde_json::Value, ShadowError> {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads {
            let _ = t.join();
        }
        // The kernel's forwarding ends with the shadow (the Drop would do it too, later).
        drop(self.table.take());
        let side = self
            .model_thread
            .join()
            .map_err(|_| ShadowError::ModelPanicked)?;
        let duration_s = self.epoch.elapsed().as_secs_f64();
        side.finish(
            &self.args,
            &self.platform,
            &self.listening,
            &self.counters,
            duration_s,
            table,
        )
    }
}

/// Everything the model thread owns.
struct ModelSide {
    kind: DialectKind,
    model: Model,
    decoder: Decoder,
    recorder: Recorder,
    window: Window,
    watch: Watch,
    delays: Delays,
    counts: DecodeCounts,
    /// The last host bytes per peer not answered yet (for the reply delay).
    last_host: HashMap<Peer, u64>,
    /// Per host: when its latest command was relayed (ns; the time of a Moog row).
    latest_host: HashMap<Peer, u64>,
    /// SMC3: the host asked for something that is answered (a read, monitoring on).
    smc3_expects: bool,
    quiet: bool,
    /// Row indices (into the layout's names) of the measured channels.
    measured: Vec<usize>,
    /// vmp: the model's time − the real controller's time, ns, the smallest seen.
    offset_ns: Option<i64>,
    /// The model's time is the shadow's plus this ([`ShadowSettings::model_boot`]).
    boot_ns: u64,
}

/// How often the model thread takes what the relay queued.
const MODEL_POLL: Duration = Duration::from_millis(5);

/// The model thread's nice value (relative priority below the relay threads').
const MODEL_NICE: i32 = 10;

/// How long the model side holds an event before it handles it, so that the events of the
/// relay's threads are handled in the order of their timestamps (a reply's copy can reach the
/// queue before the copy of the command it answers: the command's thread forwards first).
const REORDER_NS: u64 = 20_000_000;

/// The events waiting for [`REORDER_NS`], by timestamp (then arrival).
#[derive(Default)]
struct Reorder {
    heap: std::collections::BinaryHeap<std::cmp::Reverse<(u64, u64)>>,
    events: HashMap<u64, TapEvent>,
    seq: u64,
}

impl Reorder {
    fn push(&mut self, ev: TapEvent) {
        let t = match &ev {
            TapEvent::Data { t_ns, .. } | TapEvent::Closed { t_ns, .. } => *t_ns,
        };
        self.seq += 1;
        self.heap.push(std::cmp::Reverse((t, self.seq)));
        self.events.insert(self.seq, ev);
    }

    /// The earliest event stamped before `t_ns`.
    fn pop_before(&mut self, t_ns: u64) -> Option<TapEvent> {
        let std::cmp::Reverse((t, seq)) = *self.heap.peek()?;
        if t >= t_ns {
            return None;
        }
        self.heap.pop();
        self.events.remove(&seq)
    }
}

/// Peers whose last host bytes are remembered for the reply delay at most.
const MAX_DELAY_PEERS: usize = 4096;

impl ModelSide {
    fn new(
        model: Model,
        settings: &ServerSettings,
        platform: &Platform,
        args: &ShadowSettings,
    ) -> Result<ModelSide, ShadowError> {
        let kind = settings.dialect;
        let n = platform.actuator_count();
        let decoder = match &model.dialect {
            ModelDialect::Vmp(_) => Decoder::vmp(),
            ModelDialect::Moog(d) => Decoder::moog(d.settings()),
            ModelDialect::Smc3(d) => Decoder::smc3(d.scale()),
        };
        let layout = Layout::new(kind, n);
        let measured: Vec<usize> = (0..layout.names.len())
            .filter(|&i| layout.measured[i])
            .collect();
        let names = measured.iter().map(|&i| layout.names[i].clone()).collect();
        let recorder = Recorder::new(layout, args.record.as_deref())?;
        let boot_s = match args.model_boot {
            Some(b) if b.is_finite() && b >= 0.0 => b,
            Some(b) => return Err(ShadowError::ModelBoot(b)),
            None => 0.0,
        };
        let boot_ns = (boot_s * 1e9).round() as u64;
        let mut model = model;
        model.advance(boot_ns);
        let window_s = if args.window.is_finite() && args.window > 0.0 {
            args.window
        } else {
            10.0
        };
        Ok(ModelSide {
            kind,
            model,
            decoder,
            recorder,
            window: Window::new(names, window_s),
            watch: Watch::default(),
            delays: Delays::default(),
            counts: DecodeCounts::default(),
            last_host: HashMap::new(),
            latest_host: HashMap::new(),
            smc3_expects: false,
            quiet: args.quiet,
            measured,
            offset_ns: None,
            boot_ns,
        })
    }

    fn run(
        mut self,
        rx: Receiver<TapEvent>,
        stop: &AtomicBool,
        counters: &RelayCounters,
        epoch: std::time::Instant,
        cpus: Option<Vec<usize>>,
    ) -> ModelSide {
        // The relay's threads come first for the CPU: the model catches up (its queue holds
        // the copies), the traffic must not wait: normal scheduling whatever its parent had,
        // niced.
        let _ = sched::realtime(0);
        sched::nice_thread(MODEL_NICE);
        // Off the relay's CPU (`--cpu`).
        if let Some(cpus) = cpus {
            if let Err(e) = sched::restrict_to(&cpus) {
                tracing::warn!("shadow: the model thread not kept off the relay's CPU ({e})");
            }
        }
        let mut next_line = Duration::from_secs(1);
        let mut obs = Vec::new();
        let mut order = Reorder::default();
        let mut disconnected = false;
        loop {
            // Polled, not woken: a relay thread's send never wakes this one (no futex wake on
            // the relay's path), and the model's work comes in batches at its own times.
            std::thread::sleep(MODEL_POLL);
            loop {
                match rx.try_recv() {
                    Ok(ev) => order.push(ev),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        disconnected = true;
                        break;
                    }
                }
            }
            let now_ns = epoch.elapsed().as_nanos() as u64;
            while let Some(ev) = order.pop_before(now_ns.saturating_sub(REORDER_NS)) {
                self.event(ev, &mut obs);
            }
            if stop.load(Ordering::Relaxed) || disconnected {
                // What the relay queued before it stopped.
                while let Ok(ev) = rx.try_recv() {
                    order.push(ev);
                }
                while let Some(ev) = order.pop_before(u64::MAX) {
                    self.event(ev, &mut obs);
                }
                break;
            }
            let now = epoch.elapsed();
            if now >= next_line {
                next_line = now + Duration::from_secs(1);
                if !self.quiet {
                    self.line(now.as_secs_f64(), counters);
                }
            }
        }
        self
    }

    fn event(&mut self, ev: TapEvent, obs: &mut Vec<decode::Observation>) {
        let boot = self.boot_ns;
        match ev {
            TapEvent::Data {
                t_ns,
                dir: Dir::HostToReal,
                peer,
                bytes,
            } => {
                self.model.host_bytes(t_ns + boot, peer, &bytes);
                if self.expects_reply(&bytes) {
                    self.watch.host(t_ns);
                    if self.last_host.len() < MAX_DELAY_PEERS || self.last_host.contains_key(&peer)
                    {
                        self.last_host.entry(peer).or_insert(t_ns);
                        self.latest_host.insert(peer, t_ns);
                    }
                }
            }
            TapEvent::Data {
                t_ns,
                dir: Dir::RealToHost,
                peer,
                bytes,
            } => {
                self.model.advance(t_ns + boot);
                self.watch.reply(t_ns);
                if let Some(h) = self.last_host.remove(&peer) {
                    self.delays.push(t_ns.saturating_sub(h) as f64 * 1e-3);
                }
                // Moog: one feedback per command, so the row is timed by the command it
                // answers (relayed once, where the arrival adds the reply's own jitter).
                let answered = self.latest_host.remove(&peer);
                obs.clear();
                self.decoder
                    .real_bytes(t_ns, peer, &bytes, &mut self.counts, obs);
                let t = t_ns as f64 * 1e-9;
                let t_row = match (self.kind, answered) {
                    (DialectKind::Moog6dof2000e, Some(h)) => h as f64 * 1e-9,
                    _ => t,
                };
                for o in obs.iter() {
                    self.observe(t, t_row, o);
                }
            }
            TapEvent::Closed { t_ns, peer } => {
                self.model.host_closed(t_ns + boot, peer);
                self.decoder.closed(&peer);
                self.last_host.remove(&peer);
                self.latest_host.remove(&peer);
            }
        }
    }

    /// Whether these host bytes call for an answer (every vmp and Moog message does; an SMC3
    /// host is answered only for reads and while monitoring is on).
    fn expects_reply(&mut self, bytes: &[u8]) -> bool {
        if self.kind != DialectKind::Smc3 {
            return true;
        }
        let has = |pat: &[u8]| bytes.windows(pat.len()).any(|w| w == pat);
        if has(b"[mo0]") {
            self.smc3_expects = false;
        } else if has(b"[mo1]") || has(b"[mo2]") || has(b"[mo3]") {
            self.smc3_expects = true;
        }
        self.smc3_expects || has(b"[rd") || has(b"[ver]")
    }

    /// A decoded feedback that arrived at `t_arrival`, recorded at `t_row` (s).
    fn observe(&mut self, t_arrival: f64, t_row: f64, o: &decode::Observation) {
        let model_state = self.model.dialect.state_code();
        let model_faults = self.model.dialect.faults();
        if let Some(rs) = o.state {
            let kind = self.kind;
            self.watch.compare_state(
                t_arrival,
                (rs, o.faults),
                (model_state, model_faults),
                |c| model::state_name(kind, c),
            );
        }
        // vmp: the real controller's own time says which of its ticks the feedback shows;
        // the model's tick grid is put on the real one's, and the model's snapshot of the
        // same tick is compared. Elsewhere: the model's latest, at the arrival.
        let snap = if self.model.failed.is_some() {
            None
        } else if let Some(t_real) = o.sim_time.filter(|t| t.is_finite() && *t >= 0.0) {
            let arrival = (t_arrival * 1e9).round() as i64 + self.boot_ns as i64;
            let lag = arrival - (t_real * 1e9).round() as i64;
            if self.offset_ns.is_none_or(|o| lag < o) {
                // The smallest lag seen: the feedback that left right after its tick.
                self.offset_ns = Some(lag);
                self.model.align(lag);
            }
            let at = (t_real * 1e9).round() as i64 + self.offset_ns.unwrap_or(lag);
            self.model.snapshot_at(at.max(0) as u64).copied()
        } else {
            self.model.snapshot().copied()
        };
        let target = self.model.demand_targets().to_vec();
        if let Some((t, real, model)) = self.recorder.row(
            o,
            t_row,
            snap.as_ref().map(|s| (s, target.as_slice(), model_state)),
        ) {
            let pick = |row: &[f64]| self.measured.iter().map(|&i| row[i]).collect::<Vec<_>>();
            let (r, m) = (pick(&real), pick(&model));
            self.window.push(t, r, m);
        }
    }

    fn line(&mut self, now_s: f64, counters: &RelayCounters) {
        let host = RelayCounters::get(&counters.host_chunks);
        if host == 0 && self.recorder.rows == 0 {
            return;
        }
        let mut s = format!("vmp shadow: {now_s:.1} s: ");
        match self.window.worst() {
            Some(w) => {
                s += &format!(
                    "worst {} NRMSE {:.3} % over {} s",
                    w.channel, w.nrmse_pct, self.window.span_s
                )
            }
            None => s += "no channel moving yet",
        }
        match self.delays.take_recent_p50() {
            Some(d) => s += &format!("; reply delay p50 {d:.0} µs"),
            None => s += "; no reply this second",
        }
        s += &format!(
            "; {} rows, {} host messages, {} dropped",
            self.recorder.rows,
            host,
            RelayCounters::get(&counters.tap_drops)
        );
        if let Some(from) = self.watch.is_silent() {
            s += &format!("; REAL SILENT since {from:.3} s");
        }
        if let Some(e) = self.watch.open_disagreement() {
            s += &format!(
                "; {} since {:.3} s: {}",
                e.kind.to_uppercase(),
                e.from_s,
                e.detail
            );
        }
        if let Some(f) = &self.model.failed {
            s += &format!("; MODEL FAILED {f}");
        }
        eprintln!("{s}");
    }

    fn finish(
        mut self,
        args: &ShadowSettings,
        platform: &Platform,
        listening: &[String],
        counters: &RelayCounters,
        duration_s: f64,
        print_table: bool,
    ) -> Result<serde_json::Value, ShadowError> {
        self.recorder.finish();
        let names = self.recorder.layout.names.clone();
        // Every channel but the state code (its transitions are in the episodes).
        let opts = CompareOptions {
            channels: Some(names.iter().filter(|n| *n != "state").cloned().collect()),
            ..CompareOptions::default()
        };
        let (real_label, model_label) = match &self.recorder.paths {
            Some((r, m)) => (
                format!("real controller ({})", r.display()),
                format!("shadow model ({})", m.display()),
            ),
            None => ("real controller".to_string(), "shadow model".to_string()),
        };
        let a = self.recorder.real.recording(&names);
        let b = self.recorder.model.recording(&names);
        let (table, cmp) = match (&a, &b) {
            (Some(a), Some(b)) => match compare::compare(a, b, &opts) {
                Ok(r) => (
                    compare::render_table((&real_label, &model_label), (a, b), &opts, &r, None),
                    Ok(r),
                ),
                Err(e) => (format!("no comparison: {e}\n"), Err(e.to_string())),
            },
            _ => (
                "no comparison: no real feedback was decoded\n".to_string(),
                Err("no real feedback was decoded".to_string()),
            ),
        };
        if print_table {
            print!("{table}");
            let _ = std::io::stdout().flush();
        }

        let g = RelayCounters::get;
        let episodes = &self.watch.episodes;
        let doc = serde_json::json!({
            "dialect": self.kind.name(),
            "platform": platform.name(),
            "config": platform.origin,
            "real": args.real,
            "listening": listening,
            "duration_s": duration_s,
            "forward": args.forward.name(),
            "kernel_tap": (args.forward == Forward::Kernel).then(|| serde_json::json!({
                "kernel_drops": g(&counters.kernel_drops),
                "malformed": g(&counters.tap_malformed),
                "fragments": g(&counters.tap_fragments),
                "tcp_gaps": g(&counters.tcp_gaps),
            })),
            "relay_settings": {
                "rt_priority": args.rt_priority,
                "cpu": args.cpu,
                "busy_poll": args.busy_poll,
                "spin_us": args.spin_us,
                "refused": counters.refusals(),
            },
            "relay": {
                "host_chunks": g(&counters.host_chunks),
                "host_bytes": g(&counters.host_bytes),
                "real_chunks": g(&counters.real_chunks),
                "real_bytes": g(&counters.real_bytes),
                "queue_drops": g(&counters.tap_drops),
                "send_errors": g(&counters.send_errors),
                "udp_upstreams": g(&counters.upstreams),
                "udp_sources_refused": g(&counters.sources_refused),
                "tcp_connections": g(&counters.tcp_connections),
                "tcp_upstream_failures": g(&counters.tcp_upstream_failures),
            },
            "host_undecodable": self.model.decode_errors(),
            "real_decoded": self.counts,
            "model": {
                "failed": self.model.failed,
                "demand_errors": self.model.demand_errors,
                "simulated_s": self.model.sim_time(),
                "boot_s": self.boot_ns as f64 * 1e-9,
                "state": model::state_name(self.kind, self.model.dialect.state_code()),
            },
            "rows": self.recorder.rows,
            "rows_skipped": self.recorder.skipped,
            "record": self.recorder.paths.as_ref().map(|(r, m)| serde_json::json!({
                "real": r.display().to_string(),
                "model": m.display().to_string(),
            })),
            "reply_delay": self.delays.summary(),
            "silent": episodes.iter().any(|e| e.kind == "silent"),
            "episodes": episodes,
            "worst_channel": cmp.as_ref().ok().and_then(|r| r.worst_channel()).map(|c| serde_json::json!({
                "name": c.name,
                "nrmse_pct": c.nrmse_pct,
            })),
            "compare": match &cmp {
                Ok(r) => serde_json::to_value(r).unwrap_or(serde_json::Value::Null),
                Err(_) => serde_json::Value::Null,
            },
            "compare_error": cmp.as_ref().err(),
        });
        for e in episodes {
            let to = e
                .to_s
                .map_or("the end".to_string(), |t| format!("{t:.3} s"));
            tracing::warn!(
                "shadow: {} from {:.3} s to {to}: {}",
                e.kind,
                e.from_s,
                e.detail
            );
        }
        tracing::info!(
            "shadow: {:.3} s, {} rows, {} host chunks relayed, {} real chunks, {} queue drops, {} undecodable from the host, {} from the real side",
            duration_s,
            self.recorder.rows,
            g(&counters.host_chunks),
            g(&counters.real_chunks),
            g(&counters.tap_drops),
            self.model.decode_errors(),
            self.counts.undecodable
        );
        if let Some(path) = &args.report {
            let text =
                serde_json::to_string_pretty(&doc).map_err(ShadowError::EncodeReport)? + "\n";
            write_file(path, &text)?;
        }
        if let Some(e) = &self.recorder.error {
            return Err(ShadowError::Recording(e.clone()));
        }
        Ok(doc)
    }
}

fn write_file(path: &Path, text: &str) -> Result<(), ShadowError> {
    std::fs::write(path, text).map_err(|source| ShadowError::Write {
        path: path.display().to_string(),
        source,
    })
}
