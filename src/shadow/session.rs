//! A running shadow ([`Session`]): its endpoints bound, its relay and model threads started,
//! and its end; [`run`], `vmp shadow` itself.

use std::io::Write as _;
use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::model::Model;
use super::relay::{RelayCounters, Tap};
use super::settings::{check_tuning, listen_for, Forward, Listen, Real, ShadowSettings};
use super::side::ModelSide;
use super::{kernel, relay, ShadowError};
use crate::config::{self, Platform};
use crate::sys::signal::Signals;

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

        let mut e = Endpoints::default();
        let mut table = None;
        let mut forwarding = tuning.describe(args.spin_us);
        let opened = match (&real, &plan) {
            (Real::Addr(_), Some(plan)) => e.kernel(plan, &tap, &model_cpus, &stop).map(|t| {
                table = Some(t);
                forwarding = kernel::describe(plan, tuning.cpu);
            }),
            (Real::Addr(addr), None) => e.relay(*addr, &listen, args, &tuning, &tap),
            (Real::Device(path), _) => e.serial(path, &listen, &tuning, &tap),
        };
        opened?;
        let Endpoints {
            threads,
            lines,
            listening,
            udp,
            tcp,
        } = e;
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

/// What a shadow listens on, and the threads that relay it.
#[derive(Default)]
struct Endpoints {
    threads: Vec<std::thread::JoinHandle<()>>,
    /// The `listening …` lines, and the same as `proto:addr`.
    lines: Vec<String>,
    listening: Vec<String>,
    udp: Vec<SocketAddr>,
    tcp: Vec<SocketAddr>,
}

impl Endpoints {
    fn listen(&mut self, proto: &str, a: SocketAddr) {
        self.lines.push(format!("listening {proto} {a}"));
        self.listening.push(format!("{proto}:{a}"));
    }

    /// `--forward kernel`: the tap first, then the nftables table (no forwarded packet goes
    /// unseen); a table that cannot be installed stops the tap (`stop`) and waits for it.
    fn kernel(
        &mut self,
        plan: &kernel::Plan,
        tap: &Tap,
        model_cpus: &Option<Vec<usize>>,
        stop: &AtomicBool,
    ) -> Result<kernel::nft::Table, ShadowError> {
        self.threads.push(kernel::capture::spawn(
            plan.classifier.clone(),
            tap.clone(),
            model_cpus.clone(),
        )?);
        let table = match kernel::nft::Table::install(&plan.table, &plan.rules) {
            Ok(t) => t,
            Err(e) => {
                stop.store(true, Ordering::Relaxed);
                for t in self.threads.drain(..) {
                    let _ = t.join();
                }
                return Err(e.into());
            }
        };
        for (proto, l) in &plan.rules.listens {
            let a = SocketAddr::V4(*l);
            self.listen(proto.name(), a);
            match proto {
                kernel::packet::Proto::Udp => self.udp.push(a),
                kernel::packet::Proto::Tcp => self.tcp.push(a),
            }
        }
        Ok(table)
    }

    /// The relay to the real controller at `addr`: a thread per UDP socket and TCP listener.
    fn relay(
        &mut self,
        addr: SocketAddr,
        listen: &Listen,
        args: &ShadowSettings,
        tuning: &relay::Tuning,
        tap: &Tap,
    ) -> Result<(), ShadowError> {
        for s in relay::udp::bind_all(&listen.udp)? {
            let a = s.local_addr()?;
            self.listen("udp", a);
            self.udp.push(a);
            let spin = Duration::from_micros(args.spin_us);
            self.threads.push(relay::udp::spawn(
                s,
                addr,
                spin,
                tuning.clone(),
                tap.clone(),
            )?);
        }
        for l in relay::tcp::bind_all(&listen.tcp)? {
            let a = l.local_addr()?;
            self.listen("tcp", a);
            self.tcp.push(a);
            self.threads
                .push(relay::tcp::spawn(l, addr, tuning.clone(), tap.clone())?);
        }
        Ok(())
    }

    /// The serial device at `path`: a pseudo-terminal per link in front of it.
    fn serial(
        &mut self,
        path: &std::path::Path,
        listen: &Listen,
        tuning: &relay::Tuning,
        tap: &Tap,
    ) -> Result<(), ShadowError> {
        for (i, link) in listen.serial.iter().enumerate() {
            let device = relay::serial::open_device(path)?;
            let pty = relay::serial::open_pty(link)?;
            self.lines.push(format!(
                "listening serial {} -> {}",
                link.display(),
                pty.slave_path().display()
            ));
            self.listening.push(format!("serial:{}", link.display()));
            self.threads.extend(relay::serial::spawn(
                pty,
                device,
                i as u32,
                tuning,
                tap.clone(),
            )?);
        }
        Ok(())
    }
}
