//! The UDP transport: sockets bound before anything starts, one receiving task per socket,
//! replies sent from the socket the peer wrote to.
//!
//! Every datagram goes to [`Driver::on_datagram`] (the allow list, the per-source budgets, the
//! counters and the dialect are the driver's); [`UdpOut`] is the sending half the driver owns.
//!
//! Under a flood (issue 11.1, 15.3) what costs the good host its datagrams is the kernel
//! dropping them at a full receive queue. So each socket gets a large receive buffer
//! (`[server] udp_receive_buffer`, checked with `getsockopt`: a warning when the kernel caps
//! it), is read in batches ([`RECV_BATCH`] datagrams per `recvmmsg` call), and reports the
//! kernel's drop counter with every datagram (`SO_RXQ_OVFL`), which the driver counts
//! (`receive drops`) and uses not to blame a host's rate for datagrams the daemon lost.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::os::fd::{AsFd, AsRawFd};
use std::rc::Rc;

use tokio::io::Interest;
use tokio::net::UdpSocket;
use tokio::sync::Notify;

use super::driver::Shared;
use super::ServeError;
use crate::sys::socket::Batch;
use crate::sys::socket::{self, Unreachable};

/// Most UDP peers whose receiving socket is remembered (when listening on several).
const MAX_ROUTES: usize = 4096;

/// What binding one socket gave.
#[derive(Debug)]
pub struct Bound {
    pub socket: std::net::UdpSocket,
    /// The receive buffer the kernel granted (bytes, as `getsockopt(SO_RCVBUF)` reports it:
    /// twice the size asked, the kernel's bookkeeping overhead included).
    pub receive_buffer: usize,
}

/// Bind every configured address, non-blocking, with a receive buffer of `receive_buffer`
/// bytes and the kernel's drop counter on every datagram (a busy port is an error before
/// anything starts). A buffer the kernel caps is logged as a warning.
pub fn bind_all(addrs: &[SocketAddr], receive_buffer: usize) -> Result<Vec<Bound>, ServeError> {
    addrs
        .iter()
        .map(|a| {
            let option = |what| {
                move |source| ServeError::UdpOption {
                    addr: *a,
                    what,
                    source,
                }
            };
            let s = std::net::UdpSocket::bind(a).map_err(|source| ServeError::Bind {
                proto: "udp",
                addr: *a,
                source,
            })?;
            s.set_nonblocking(true)?;
            // ICMP errors name the peer that does not receive.
            socket::enable_icmp_errors(&s, a.is_ipv6()).map_err(option("enable IP_RECVERR"))?;
            let got = socket::size_receive_buffer(s.as_fd(), receive_buffer)
                .map_err(option("size the receive buffer"))?;
            // The kernel doubles what it is asked (its overhead) and reports that.
            if got / 2 < receive_buffer {
                tracing::warn!(
                    "udp {a}: the kernel capped the receive buffer at {} bytes (asked {receive_buffer}; \
                     raise net.core.rmem_max or give the daemon CAP_NET_ADMIN): a flood may cost \
                     the good host datagrams",
                    got / 2
                );
            }
            socket::enable_drop_counter(s.as_fd())
                .map_err(option("ask for the drop counter"))?;
            Ok(Bound {
                socket: s,
                receive_buffer: got,
            })
        })
        .collect()
}

/// Why a reply did not leave.
#[derive(Debug)]
pub enum SendError {
    /// No socket to send from (no UDP address is configured).
    NoSocket,
    Io(std::io::Error),
}

/// The sending half: the sockets and which one each peer wrote to. Each is a duplicate of the
/// receiving task's socket (one open file, non-blocking), written with plain `sendto`: a
/// reply never waits on tokio's idea of writability (which a reply sent before the reactor's
/// first turn does not have yet).
#[derive(Default)]
pub struct UdpOut {
    sockets: Vec<std::net::UdpSocket>,
    route: HashMap<SocketAddr, usize>,
}

impl UdpOut {
    /// Add a socket; its index is the one its task reports datagrams with.
    pub fn add(&mut self, s: std::net::UdpSocket) -> usize {
        self.sockets.push(s);
        self.sockets.len() - 1
    }

    /// The descriptors of the sockets, by index.
    pub fn fds(&self) -> Vec<i32> {
        self.sockets.iter().map(|s| s.as_raw_fd()).collect()
    }

    /// Remember which socket `from` wrote to (replies leave from it). Bounded, so a flood of
    /// source addresses cannot grow it without limit.
    pub fn note_source(&mut self, socket: usize, from: SocketAddr) {
        if self.sockets.len() > 1 && self.route.get(&from) != Some(&socket) {
            if self.route.len() >= MAX_ROUTES {
                self.route.clear();
            }
            self.route.insert(from, socket);
        }
    }

    /// The ICMP errors queued on every socket ([`socket::drain_icmp_errors`]).
    pub fn unreachable(&self) -> Vec<Unreachable> {
        self.sockets
            .iter()
            .flat_map(|s| socket::drain_icmp_errors(s.as_raw_fd()))
            .collect()
    }

    /// Send one datagram, non-blocking; the bytes sent.
    pub fn send(&self, to: SocketAddr, payload: &[u8]) -> Result<usize, SendError> {
        let i = self.route.get(&to).copied().unwrap_or(0);
        let sock = self.sockets.get(i).ok_or(SendError::NoSocket)?;
        sock.send_to(payload, to).map_err(SendError::Io)
    }
}

/// Hand every socket to the driver and start its task; returns the bound addresses.
pub fn spawn_all(
    driver: &Shared,
    sockets: Vec<Bound>,
    wake: &Rc<Notify>,
) -> Result<Vec<SocketAddr>, ServeError> {
    let mut bound = Vec::new();
    for b in sockets {
        let send = b.socket.try_clone()?;
        let s = UdpSocket::from_std(b.socket)?;
        let addr = s.local_addr()?;
        tracing::info!("udp {addr}: receive buffer {} bytes", b.receive_buffer / 2);
        bound.push(addr);
        let s = Rc::new(s);
        let i = driver.borrow_mut().udp.add(send);
        tokio::task::spawn_local(receive(driver.clone(), s, i, wake.clone()));
    }
    Ok(bound)
}

/// Receive datagrams on one socket for ever, a batch per wake-up; the driver sees each
/// datagram in arrival order within one borrow, then the task yields (the timer task and the
/// other sockets run between batches).
async fn receive(driver: Shared, socket: Rc<UdpSocket>, index: usize, wake: Rc<Notify>) {
    let mut batch = Batch::new();
    let fd = socket.as_raw_fd();
    loop {
        match socket.async_io(Interest::READABLE, || batch.recv(fd)).await {
            Ok(n) => {
                driver.borrow_mut().on_udp_batch(index, &batch, n);
                wake.notify_one();
            }
            // ICMP errors from earlier sends (ECONNREFUSED…) surface here: the driver reads
            // which peer they name; other errors are logged. Then go on.
            Err(e) => {
                driver.borrow_mut().on_udp_recv_error(&e);
                wake.notify_one();
            }
        }
        tokio::task::yield_now().await;
    }
}
