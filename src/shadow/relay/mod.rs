//! The relay: dedicated OS threads on blocking sockets (or a pseudo-terminal and a serial
//! device) that forward every byte unchanged, first, and only then hand a timestamped copy to
//! the model side through a bounded queue ([`Tap`]) that never blocks them: when the queue is
//! full the copy is dropped and counted ([`RelayCounters::tap_drops`]).
//!
//! - `udp`: one listening socket per configured address; one upstream socket (and its
//!   reading thread) per host source address, so the real controller sees distinct hosts as
//!   distinct peers.
//! - `tcp`: one upstream connection per accepted host connection, two pump threads each.
//! - `serial`: a published pseudo-terminal in front of a serial device (SMC3).
//!
//! Every thread polls its stop flag at least every [`POLL`]; a blocking read that times out
//! costs the relayed traffic nothing (a datagram wakes the read at once).
//!
//! [`Tuning`] is how the relay threads are scheduled (`vmp shadow --rt-priority`, `--cpu`,
//! `--busy-poll`): each thread applies it first thing, and a refusal of the kernel is a
//! warning (the thread runs on at normal priority, unpinned), as for the daemon's threads.

pub(crate) mod serial;
pub(crate) mod tcp;
pub(crate) mod udp;

pub use udp::DEFAULT_SPIN;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use vmp_protocol::Peer;

// The benchmark keeps its threads where the relay's are.

/// How often a relay thread looks at its stop flag while nothing arrives.
pub const POLL: Duration = Duration::from_millis(50);

/// Which way bytes went.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Dir {
    /// From the host to the real controller.
    HostToReal,
    /// From the real controller to the host.
    RealToHost,
}

/// A copy of relayed traffic for the model side, stamped with the shadow's monotonic clock
/// (ns since the shadow started) at the moment the relay read it.
#[derive(Clone, Debug)]
pub enum TapEvent {
    /// Bytes that were forwarded. `peer` is the host's side (its UDP source, its TCP
    /// connection's remote address, or the serial line's index).
    Data {
        t_ns: u64,
        dir: Dir,
        peer: Peer,
        bytes: Vec<u8>,
    },
    /// The host's stream (TCP connection, serial port) closed.
    Closed { t_ns: u64, peer: Peer },
}

/// What the relay threads count (relaxed atomics: figures, not synchronisation).
#[derive(Debug, Default)]
pub struct RelayCounters {
    /// Datagrams or stream chunks relayed host → real, and their bytes.
    pub host_chunks: AtomicU64,
    pub host_bytes: AtomicU64,
    /// Datagrams or stream chunks relayed real → host, and their bytes.
    pub real_chunks: AtomicU64,
    pub real_bytes: AtomicU64,
    /// Copies the model side did not get because its queue was full.
    pub tap_drops: AtomicU64,
    /// Sends that failed (the datagram or chunk is lost, as on a wire).
    pub send_errors: AtomicU64,
    /// UDP host sources given an upstream socket of their own.
    pub upstreams: AtomicU64,
    /// Datagrams from new sources beyond `udp::MAX_UPSTREAMS`, not relayed.
    pub sources_refused: AtomicU64,
    /// TCP connections accepted, and those closed because the real side could not be reached.
    pub tcp_connections: AtomicU64,
    pub tcp_upstream_failures: AtomicU64,
    /// `--forward kernel`: packets the kernel dropped before the tap read them (its buffer
    /// full), tapped packets that did not parse, IP fragments (skipped), TCP gaps (bytes the
    /// tap never saw, given up; see `kernel::stream`).
    pub kernel_drops: AtomicU64,
    pub tap_malformed: AtomicU64,
    pub tap_fragments: AtomicU64,
    pub tcp_gaps: AtomicU64,
    /// What the kernel refused of the [`Tuning`] (each text once).
    pub refused: Mutex<Vec<String>>,
}

impl RelayCounters {
    pub fn get(c: &AtomicU64) -> u64 {
        c.load(Ordering::Relaxed)
    }

    /// The refusals so far.
    pub fn refusals(&self) -> Vec<String> {
        self.refused.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

/// How the relay threads are scheduled.
///
/// On the 2-vCPU development machine one hop through a thread that sleeps costs a context
/// switch (~5–15 µs) when the thread it wakes runs on the same CPU, ~50 µs when it must be
/// woken on the other one (an inter-processor interrupt through the hypervisor); and a thread
/// under normal scheduling can wait milliseconds behind other jobs for its CPU. `rt_priority`
/// removes the waiting (the relay preempts every normal thread), `cpu` keeps the hops on one
/// CPU: the one the traffic arrives on (the NIC's interrupts; on loopback, the host's).
/// `docs/shadow.md` ("Latency") has the figures.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Tuning {
    /// 1..=99: every relay thread under SCHED_FIFO at this priority; 0: normal scheduling.
    pub rt_priority: u8,
    /// Pin every relay thread to this CPU (and keep the model thread off it).
    pub cpu: Option<usize>,
    /// UDP: never sleep, poll the sockets in a loop (a CPU at 100 %: for a machine with a
    /// core to spare, with `cpu`).
    pub busy_poll: bool,
}

/// The highest SCHED_FIFO priority (Linux).
pub const MAX_RT_PRIORITY: u8 = 99;

impl Tuning {
    /// Set the calling thread up (`what` names it in the warnings): pin, then the policy.
    /// Each refusal is logged once and kept in `counters` for the report.
    pub fn apply(&self, what: &str, busy: bool, counters: &RelayCounters) {
        use crate::sys::sched::{pin_to_cpu, realtime, rt_throttled};
        let mut notes = Vec::new();
        if let Some(cpu) = self.cpu {
            if let Err(e) = pin_to_cpu(cpu) {
                notes.push(format!("{what} not pinned to CPU {cpu} ({e})"));
            }
        }
        if self.rt_priority > 0 {
            match realtime(self.rt_priority) {
                Err(e) => notes.push(format!(
                    "SCHED_FIFO refused ({e}): {what} at normal priority"
                )),
                Ok(()) if busy && rt_throttled() => notes.push(format!(
                    "{what}: busy polling under SCHED_FIFO with kernel.sched_rt_runtime_us \
                     != -1: the kernel will stop it for 50 ms every second (use --rt-priority 0 \
                     with --busy-poll, or set the sysctl to -1)"
                )),
                Ok(()) => {}
            }
        }
        if notes.is_empty() {
            return;
        }
        let Ok(mut seen) = counters.refused.lock() else {
            return;
        };
        for n in notes {
            if !seen.contains(&n) {
                tracing::warn!("shadow: {n}");
                seen.push(n);
            }
        }
    }

    /// The settings in words, for the benchmark and the log.
    pub fn describe(&self, spin_us: u64) -> String {
        let policy = match self.rt_priority {
            0 => "normal scheduling".to_string(),
            p => format!("SCHED_FIFO {p}"),
        };
        let cpu = self
            .cpu
            .map(|c| format!(" on CPU {c}"))
            .unwrap_or_else(|| ", unpinned".into());
        let wait = if self.busy_poll {
            "busy polling".to_string()
        } else if spin_us > 0 {
            format!("poll(2), spinning {spin_us} µs after a host datagram")
        } else {
            "poll(2)".to_string()
        };
        format!("{policy}{cpu}, {wait}")
    }
}

/// The sending end of the model side's queue, shared by every relay thread.
#[derive(Clone)]
pub struct Tap {
    tx: SyncSender<TapEvent>,
    epoch: std::time::Instant,
    pub counters: Arc<RelayCounters>,
    pub stop: Arc<AtomicBool>,
}

impl Tap {
    /// A queue of `capacity` events; the receiving end goes to the model thread.
    pub fn new(
        capacity: usize,
        epoch: std::time::Instant,
        stop: Arc<AtomicBool>,
    ) -> (Tap, Receiver<TapEvent>) {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        let tap = Tap {
            tx,
            epoch,
            counters: Arc::new(RelayCounters::default()),
            stop,
        };
        (tap, rx)
    }

    /// The shadow's clock: ns since it started.
    pub fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Count forwarded bytes and offer their copy; never waits.
    pub fn forwarded(&self, t_ns: u64, dir: Dir, peer: Peer, bytes: &[u8]) {
        let c = &self.counters;
        let (chunks, total) = match dir {
            Dir::HostToReal => (&c.host_chunks, &c.host_bytes),
            Dir::RealToHost => (&c.real_chunks, &c.real_bytes),
        };
        chunks.fetch_add(1, Ordering::Relaxed);
        total.fetch_add(bytes.len() as u64, Ordering::Relaxed);
        self.offer(TapEvent::Data {
            t_ns,
            dir,
            peer,
            bytes: bytes.to_vec(),
        });
    }

    /// The host's stream closed.
    pub fn closed(&self, peer: Peer) {
        self.closed_at(self.now_ns(), peer);
    }

    /// The host's stream closed at `t_ns`.
    pub fn closed_at(&self, t_ns: u64, peer: Peer) {
        self.offer(TapEvent::Closed { t_ns, peer });
    }

    fn offer(&self, ev: TapEvent) {
        match self.tx.try_send(ev) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => {}
            Err(TrySendError::Full(_)) => {
                self.counters.tap_drops.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    pub fn send_error(&self) {
        self.counters.send_errors.fetch_add(1, Ordering::Relaxed);
    }
}
