//! The UDP relay: one thread per listening socket, serving both directions. Each host source
//! address gets an upstream socket of its own, connected to the real controller (so the real
//! controller sees distinct hosts as distinct peers); the controller's datagrams on it go back
//! to that host from the listening socket (so the host sees replies from the address it sent
//! to). Forward first, then the copy to the model side.
//!
//! The thread waits in `poll(2)` on the listening socket and every upstream socket, and reads
//! only the sockets `poll` found readable. After it forwards a host's datagram it can keep
//! polling its sockets without blocking, for at most `spin` (or until the next datagram from
//! the controller), so that the reply finds it running rather than asleep; with
//! [`Tuning::busy_poll`] it never blocks at all. Both cost a CPU while they poll.
use std::collections::HashMap;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vmp_protocol::Peer;

use super::{Dir, Tap, Tuning, POLL};
use crate::shadow::ShadowError;
use crate::sys::poll::{PollSet, Wait};

/// Host sources given an upstream socket at most; datagrams from further new sources are not
/// relayed (counted in [`super::RelayCounters::sources_refused`]).
pub const MAX_UPSTREAMS: usize = 256;

/// The default of `spin`: none. On the loaded 2-vCPU development machine a 500 µs spin made
/// the added round trip worse (p50 +396 µs against +136 µs without, `vmp bench-serve
/// --through-shadow --shadow-spin-us 500|0`): the spinning thread took the CPU the daemon
/// needed to answer. What removes the wake-up's cost there is not spinning but keeping the
/// hops on one CPU under SCHED_FIFO ([`Tuning`]: `--rt-priority`, `--cpu`): a wake-up on the
/// same CPU is a context switch, ~5–15 µs (`docs/shadow.md`, "Latency").
pub const DEFAULT_SPIN: Duration = Duration::from_micros(0);

/// The largest datagram relayed (bigger ones are truncated by the kernel, as for any reader
/// with this buffer: no UDP payload over IPv4 exceeds it).
const BUF: usize = 65_536;

/// Bind every listening address (port 0 picks one), before any thread starts.
pub fn bind_all(addrs: &[SocketAddr]) -> Result<Vec<UdpSocket>, ShadowError> {
    addrs
        .iter()
        .map(|a| {
            UdpSocket::bind(a).map_err(|source| ShadowError::Bind {
                proto: "udp",
                addr: *a,
                source,
            })
        })
        .collect()
}

/// Start the relay of `listen` to `real`.
pub fn spawn(
    listen: UdpSocket,
    real: SocketAddr,
    spin: Duration,
    tuning: Tuning,
    tap: Tap,
) -> io::Result<JoinHandle<()>> {
    listen.set_nonblocking(true)?;
    std::thread::Builder::new()
        .name("shadow-udp".into())
        .spawn(move || {
            tuning.apply("the UDP relay thread", tuning.busy_poll, &tap.counters);
            Relay::new(listen, real, spin, tuning.busy_poll, tap).run()
        })
}

fn upstream_socket(real: SocketAddr) -> io::Result<UdpSocket> {
    let local: SocketAddr = if real.is_ipv6() {
        SocketAddr::from((std::net::Ipv6Addr::UNSPECIFIED, 0))
    } else {
        SocketAddr::from((std::net::Ipv4Addr::UNSPECIFIED, 0))
    };
    let s = UdpSocket::bind(local)?;
    s.connect(real)?;
    s.set_nonblocking(true)?;
    Ok(s)
}

struct Relay {
    listen: UdpSocket,
    real: SocketAddr,
    spin: Duration,
    /// Never block: poll every socket in a loop.
    busy: bool,
    tap: Tap,
    /// Per host source, the index of its upstream in `ups`.
    by_host: HashMap<SocketAddr, usize>,
    ups: Vec<(SocketAddr, UdpSocket)>,
    fds: PollSet,
    buf: Vec<u8>,
}

impl Relay {
    fn new(listen: UdpSocket, real: SocketAddr, spin: Duration, busy: bool, tap: Tap) -> Relay {
        let mut fds = PollSet::new();
        fds.push(listen.as_fd(), Wait::Readable);
        Relay {
            listen,
            real,
            spin,
            busy,
            tap,
            by_host: HashMap::new(),
            ups: Vec::new(),
            fds,
            buf: vec![0u8; BUF],
        }
    }

    fn run(mut self) {
        // Until when to keep polling without blocking (a reply is due).
        let mut spin_until: Option<Instant> = None;
        while !self.tap.stopped() {
            // Awake (busy polling, or a reply due): try every socket, no poll(2).
            let awake = self.busy || spin_until.is_some_and(|t| Instant::now() < t);
            if awake {
                std::hint::spin_loop();
            } else {
                spin_until = None;
                if !self.wait(POLL) {
                    continue;
                }
            }
            // Only the sockets poll(2) found readable (every one when awake).
            let hosts = awake || self.fds.ready(0);
            if hosts && self.relay_hosts() && !self.spin.is_zero() {
                spin_until = Some(Instant::now() + self.spin);
            }
            if self.relay_real(!awake) {
                spin_until = None;
            }
        }
    }

    /// Block in `poll` on every socket, at most `timeout`; true if one is readable (or has
    /// an error to read).
    fn wait(&mut self, timeout: Duration) -> bool {
        // The sockets outlive the set: both are the relay's for its whole life.
        self.fds.wait(timeout)
    }

    /// Forward every datagram waiting from the hosts; true if there was one.
    fn relay_hosts(&mut self) -> bool {
        let mut any = false;
        loop {
            let (n, src) = match self.listen.recv_from(&mut self.buf) {
                Ok(x) => x,
                // WouldBlock: done. Anything else (an ICMP error for an earlier reply to a
                // host that went away): the socket stays usable, look again next time.
                Err(_) => return any,
            };
            let t = self.tap.now_ns();
            any = true;
            let Some(i) = self.upstream(src) else {
                continue;
            };
            let data = &self.buf[..n];
            if self.ups[i].1.send(data).is_err() {
                self.tap.send_error();
            }
            self.tap.forwarded(t, Dir::HostToReal, Peer::Udp(src), data);
        }
    }

    /// Send every datagram waiting from the controller back to its host; true if there was
    /// one. With `ready_only`, only the upstreams the last poll(2) found readable.
    fn relay_real(&mut self, ready_only: bool) -> bool {
        let mut any = false;
        for i in 0..self.ups.len() {
            // fds[0] is the listening socket; upstream i is fds[i + 1]. One made since the
            // poll has revents 0: its first datagram wakes the next poll.
            if ready_only && !self.fds.ready(i + 1) {
                continue;
            }
            // Until WouldBlock, or ECONNREFUSED (the controller's port is closed: ICMP).
            while let Ok(n) = self.ups[i].1.recv(&mut self.buf) {
                let t = self.tap.now_ns();
                any = true;
                let host = self.ups[i].0;
                let data = &self.buf[..n];
                if self.listen.send_to(data, host).is_err() {
                    self.tap.send_error();
                }
                self.tap
                    .forwarded(t, Dir::RealToHost, Peer::Udp(host), data);
            }
        }
        any
    }

    /// The upstream of host `src`, made on its first datagram.
    fn upstream(&mut self, src: SocketAddr) -> Option<usize> {
        if let Some(&i) = self.by_host.get(&src) {
            return Some(i);
        }
        if self.ups.len() >= MAX_UPSTREAMS {
            self.tap
                .counters
                .sources_refused
                .fetch_add(1, Ordering::Relaxed);
            return None;
        }
        match upstream_socket(self.real) {
            Ok(u) => {
                self.fds.push(u.as_fd(), Wait::Readable);
                self.ups.push((src, u));
                self.by_host.insert(src, self.ups.len() - 1);
                self.tap.counters.upstreams.fetch_add(1, Ordering::Relaxed);
                Some(self.ups.len() - 1)
            }
            Err(e) => {
                tracing::warn!("shadow: no upstream socket for {src}: {e}");
                self.tap.send_error();
                None
            }
        }
    }
}

pub(super) fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
    )
}
