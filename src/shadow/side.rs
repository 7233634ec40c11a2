//! The model side: everything the model thread owns ([`ModelSide`]), the reorder buffer of
//! the kernel tap's copies, and the final report.

use std::collections::HashMap;
use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::time::Duration;

use vmp_protocol::Peer;

use super::decode::{DecodeCounts, Decoder};
use super::model::{Model, ModelDialect};
use super::record::{Layout, Recorder};
use super::relay::{Dir, RelayCounters, TapEvent};
use super::report::{Delays, Watch, Window};
use super::settings::{Forward, ShadowSettings};
use super::{decode, model, write_file, ShadowError};
use crate::batch::compare::{self, CompareOptions};
use crate::config::Platform;
use crate::config::{DialectKind, ServerSettings};
use crate::sys::sched;

/// Everything the model thread owns.
pub(super) struct ModelSide {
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
    pub(super) fn new(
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

    pub(super) fn run(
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

    /// The report's JSON (`--report`, and what [`Self::finish`] returns).
    fn report(
        &self,
        args: &ShadowSettings,
        platform: &Platform,
        listening: &[String],
        counters: &RelayCounters,
        duration_s: f64,
        cmp: &Result<compare::Report, String>,
    ) -> serde_json::Value {
        let g = RelayCounters::get;
        let episodes = &self.watch.episodes;
        serde_json::json!({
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
        })
    }

    pub(super) fn finish(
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
        let doc = self.report(args, platform, listening, counters, duration_s, &cmp);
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
