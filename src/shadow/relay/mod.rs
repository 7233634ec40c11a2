//! The relay: dedicated OS threads on blocking sockets (or a pseudo-terminal and a serial
//! device) that forward every byte unchanged, first, and only then hand a timestamped copy to
//! the model side through a bounded queue ([`Tap`]) that never blocks them: when the queue is
//! full the copy is dropped and counted ([`RelayCounters::tap_drops`]).
//!
//! - [`udp`]: one listening socket per configured address; one upstream socket (and its
//!   reading thread) per host source address, so the real controller sees distinct hosts as
//!   distinct peers.
//! - [`tcp`]: one upstream connection per accepted host connection, two pump threads each.
//! - [`serial`]: a published pseudo-terminal in front of a serial device (SMC3).
//!
//! Every thread polls its stop flag at least every [`POLL`]; a blocking read that times out
//! costs the relayed traffic nothing (a datagram wakes the read at once).

pub mod serial;
pub mod tcp;
pub mod udp;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

use vmp_protocol::Peer;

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
    /// Datagrams from new sources beyond [`udp::MAX_UPSTREAMS`], not relayed.
    pub sources_refused: AtomicU64,
    /// TCP connections accepted, and those closed because the real side could not be reached.
    pub tcp_connections: AtomicU64,
    pub tcp_upstream_failures: AtomicU64,
}

impl RelayCounters {
    pub fn get(c: &AtomicU64) -> u64 {
        c.load(Ordering::Relaxed)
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
        let t_ns = self.now_ns();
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
