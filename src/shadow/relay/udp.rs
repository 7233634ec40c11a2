//! The UDP relay: one thread per listening socket, serving both directions. Each host source
//! address gets an upstream socket of its own, connected to the real controller (so the real
//! controller sees distinct hosts as distinct peers); the controller's datagrams on it go back
//! to that host from the listening socket (so the host sees replies from the address it sent
//! to). Forward first, then the copy to the model side.
//!
//! The thread waits in `poll(2)` on the listening socket and every upstream socket. After it
//! forwards a host's datagram it does not go back to sleep at once: it polls its sockets
//! without blocking, for at most `spin` (or until the next datagram from the controller), so
//! that the reply, which follows within a fraction of a millisecond, finds it running rather
//! than asleep (a thread woken from `poll` costs tens of µs on a loaded machine, more than the
//! whole relay). `spin` 0 turns that off.

use std::collections::HashMap;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vmp_protocol::Peer;

use super::{Dir, Tap, POLL};

/// Host sources given an upstream socket at most; datagrams from further new sources are not
/// relayed (counted in [`super::RelayCounters::sources_refused`]).
pub const MAX_UPSTREAMS: usize = 256;

/// The default of `spin`: none. On the loaded 2-vCPU development machine a 500 µs spin made
/// the added round trip worse (p50 +396 µs against +136 µs without, `vmp bench-serve
/// --through-shadow --shadow-spin-us 500|0`): the spinning thread took the CPU the daemon
/// needed to answer. A machine with a core to spare may differ.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(0);

/// The largest datagram relayed (bigger ones are truncated by the kernel, as for any reader
/// with this buffer: no UDP payload over IPv4 exceeds it).
const BUF: usize = 65_536;

/// Bind every listening address (port 0 picks one), before any thread starts.
pub fn bind_all(addrs: &[SocketAddr]) -> anyhow::Result<Vec<UdpSocket>> {
    use anyhow::Context;
    addrs
        .iter()
        .map(|a| UdpSocket::bind(a).with_context(|| format!("cannot bind udp {a}")))
        .collect()
}

/// Start the relay of `listen` to `real`.
pub fn spawn(
    listen: UdpSocket,
    real: SocketAddr,
    spin: Duration,
    tap: Tap,
) -> io::Result<JoinHandle<()>> {
    listen.set_nonblocking(true)?;
    std::thread::Builder::new()
        .name("shadow-udp".into())
        .spawn(move || Relay::new(listen, real, spin, tap).run())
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
    tap: Tap,
    /// Per host source, the index of its upstream in `ups`.
    by_host: HashMap<SocketAddr, usize>,
    ups: Vec<(SocketAddr, UdpSocket)>,
    fds: Vec<libc::pollfd>,
    buf: Vec<u8>,
}

impl Relay {
    fn new(listen: UdpSocket, real: SocketAddr, spin: Duration, tap: Tap) -> Relay {
        let fds = vec![libc::pollfd {
            fd: listen.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        }];
        Relay {
            listen,
            real,
            spin,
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
            let spinning = spin_until.is_some_and(|t| Instant::now() < t);
            if !spinning {
                spin_until = None;
                self.wait(POLL);
            }
            if self.relay_hosts() && !self.spin.is_zero() {
                spin_until = Some(Instant::now() + self.spin);
            }
            if self.relay_real() {
                spin_until = None;
            }
        }
    }

    /// Block in `poll` on every socket, at most `timeout`.
    fn wait(&mut self, timeout: Duration) {
        // SAFETY: poll on pollfds we own, of their number; the sockets outlive the call.
        unsafe {
            libc::poll(
                self.fds.as_mut_ptr(),
                self.fds.len() as libc::nfds_t,
                timeout.as_millis() as libc::c_int,
            );
        }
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
    /// one.
    fn relay_real(&mut self) -> bool {
        let mut any = false;
        for i in 0..self.ups.len() {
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
                self.fds.push(libc::pollfd {
                    fd: u.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                });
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
