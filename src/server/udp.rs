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
use std::os::fd::AsRawFd;
use std::rc::Rc;

use tokio::io::Interest;
use tokio::net::UdpSocket;
use tokio::sync::Notify;

use super::driver::Shared;
use super::udp_errors::{self, Unreachable};
use super::ServeError;

/// Most UDP peers whose receiving socket is remembered (when listening on several).
const MAX_ROUTES: usize = 4096;
/// The largest datagram read (a UDP payload is at most 65 507 bytes).
const RECV_BUF: usize = 65_536;
/// Datagrams read per `recvmmsg` call. The buffers are allocated once and only the pages a
/// datagram touches become resident.
pub const RECV_BATCH: usize = 32;

/// What binding one socket gave.
#[derive(Debug)]
pub struct Bound {
    pub socket: std::net::UdpSocket,
    /// The receive buffer the kernel granted (bytes, as `getsockopt(SO_RCVBUF)` reports it:
    /// twice the size asked, the kernel's bookkeeping overhead included).
    pub receive_buffer: usize,
}

fn setsockopt_int(fd: i32, level: i32, name: i32, value: i32) -> std::io::Result<()> {
    // SAFETY: setsockopt with a pointer to an int we own, of its size.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            level,
            name,
            (&value as *const i32).cast(),
            std::mem::size_of::<i32>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

fn getsockopt_int(fd: i32, level: i32, name: i32) -> std::io::Result<i32> {
    let mut value: i32 = 0;
    let mut len = std::mem::size_of::<i32>() as libc::socklen_t;
    // SAFETY: getsockopt into an int we own, its length passed and returned.
    let rc =
        unsafe { libc::getsockopt(fd, level, name, (&mut value as *mut i32).cast(), &mut len) };
    if rc == 0 {
        Ok(value)
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Size a socket's receive buffer: `SO_RCVBUFFORCE` where the daemon may (CAP_NET_ADMIN: past
/// `net.core.rmem_max`), else `SO_RCVBUF` (capped by it); returns what the kernel granted.
pub fn size_receive_buffer(s: &std::net::UdpSocket, bytes: usize) -> std::io::Result<usize> {
    let fd = s.as_raw_fd();
    let want = i32::try_from(bytes).unwrap_or(i32::MAX);
    if setsockopt_int(fd, libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, want).is_err() {
        setsockopt_int(fd, libc::SOL_SOCKET, libc::SO_RCVBUF, want)?;
    }
    let got = getsockopt_int(fd, libc::SOL_SOCKET, libc::SO_RCVBUF)?;
    Ok(usize::try_from(got).unwrap_or(0))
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
            // ICMP errors name the peer that does not receive (`udp_errors`).
            udp_errors::enable(&s, a.is_ipv6()).map_err(option("enable IP_RECVERR"))?;
            let got = size_receive_buffer(&s, receive_buffer)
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
            setsockopt_int(s.as_raw_fd(), libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1)
                .map_err(option("ask for the drop counter"))?;
            Ok(Bound {
                socket: s,
                receive_buffer: got,
            })
        })
        .collect()
}

/// The buffers of one `recvmmsg` call: [`RECV_BATCH`] datagrams, their source addresses and
/// their control messages (the drop counter).
pub struct Batch {
    bufs: Vec<Vec<u8>>,
    addrs: Vec<libc::sockaddr_storage>,
    controls: Vec<[u64; 8]>,
    iovs: Vec<libc::iovec>,
    hdrs: Vec<libc::mmsghdr>,
}

/// One datagram of a [`Batch`].
pub struct Datagram<'a> {
    pub from: SocketAddr,
    pub data: &'a [u8],
    /// The socket's drop counter when this datagram was queued (`SO_RXQ_OVFL`).
    pub drops: Option<u32>,
}

impl Batch {
    pub fn new() -> Batch {
        Batch {
            bufs: (0..RECV_BATCH).map(|_| vec![0u8; RECV_BUF]).collect(),
            // SAFETY: sockaddr_storage is plain old data; all zeroes is a valid value.
            addrs: vec![unsafe { std::mem::zeroed() }; RECV_BATCH],
            controls: vec![[0u64; 8]; RECV_BATCH],
            iovs: Vec::with_capacity(RECV_BATCH),
            hdrs: Vec::with_capacity(RECV_BATCH),
        }
    }

    /// One non-blocking `recvmmsg` on `fd`: the number of datagrams read (≥ 1), or the error
    /// (`WouldBlock` when none waits).
    pub fn recv(&mut self, fd: i32) -> std::io::Result<usize> {
        self.iovs.clear();
        self.hdrs.clear();
        for b in self.bufs.iter_mut() {
            self.iovs.push(libc::iovec {
                iov_base: b.as_mut_ptr().cast(),
                iov_len: b.len(),
            });
        }
        for i in 0..RECV_BATCH {
            // SAFETY: msghdr is plain old data; all zeroes is a valid (empty) value.
            let mut h: libc::msghdr = unsafe { std::mem::zeroed() };
            h.msg_name = (&mut self.addrs[i] as *mut libc::sockaddr_storage).cast();
            h.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            h.msg_iov = &mut self.iovs[i];
            h.msg_iovlen = 1;
            h.msg_control = self.controls[i].as_mut_ptr().cast();
            h.msg_controllen = std::mem::size_of::<[u64; 8]>();
            self.hdrs.push(libc::mmsghdr {
                msg_hdr: h,
                msg_len: 0,
            });
        }
        // SAFETY: every header points into buffers this batch owns and keeps alive for the
        // call, with their true lengths; the kernel writes at most those.
        let n = unsafe {
            libc::recvmmsg(
                fd,
                self.hdrs.as_mut_ptr(),
                RECV_BATCH as libc::c_uint,
                libc::MSG_DONTWAIT,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            Ok(n as usize)
        }
    }

    /// Datagram `i` of the last [`Batch::recv`]; `None` for an address family that is not IP.
    pub fn get(&self, i: usize) -> Option<Datagram<'_>> {
        let h = self.hdrs.get(i)?;
        let from = udp_errors::socket_addr(&self.addrs[i], h.msg_hdr.msg_namelen)?;
        let len = (h.msg_len as usize).min(RECV_BUF);
        Some(Datagram {
            from,
            data: &self.bufs[i][..len],
            drops: drop_counter(&h.msg_hdr),
        })
    }
}

impl Default for Batch {
    fn default() -> Self {
        Batch::new()
    }
}

/// The `SO_RXQ_OVFL` control message of a received header.
fn drop_counter(h: &libc::msghdr) -> Option<u32> {
    // SAFETY: the CMSG_* macros walk the control buffer the kernel filled, within the length
    // it set; the data of an SO_RXQ_OVFL message is one u32 (read unaligned).
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(h);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SO_RXQ_OVFL {
                return Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
            }
            c = libc::CMSG_NXTHDR(h, c);
        }
    }
    None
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

    /// The ICMP errors queued on every socket ([`udp_errors::drain`]).
    pub fn unreachable(&self) -> Vec<Unreachable> {
        self.sockets
            .iter()
            .flat_map(|s| udp_errors::drain(s.as_raw_fd()))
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
