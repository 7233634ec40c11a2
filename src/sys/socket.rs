//! Sockets: options, `recvmmsg` batches with the kernel's drop counter, the ICMP error queue.
//!
//! - Receive buffers: [`size_receive_buffer`] asks for `SO_RCVBUFFORCE` where the process may
//!   (CAP_NET_ADMIN: past `net.core.rmem_max`), else `SO_RCVBUF`, and reads back what the
//!   kernel granted; [`enable_drop_counter`] makes every datagram carry the socket's drop
//!   counter (`SO_RXQ_OVFL`), which a [`Batch`] reads.
//! - ICMP errors on an unconnected UDP socket: Linux drops them unless the socket asked for
//!   them. With `IP_RECVERR` (`IPV6_RECVERR`) set ([`enable_icmp_errors`]), each one is queued
//!   on the socket's error queue, and the next `recv` or `send` on the socket fails once with
//!   its errno (`ECONNREFUSED` for a port unreachable: [`is_icmp_report`]). The queue says which
//!   datagram it was about: its `msg_name` is the address that datagram went to.
//!   [`drain_icmp_errors`] reads the queue empty (non-blocking) and returns those addresses.
//!   Elsewhere than Linux nothing is enabled and nothing is found.

use std::net::SocketAddr;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, RawFd};

/// The largest datagram a [`Batch`] reads (a UDP payload is at most 65 507 bytes).
const RECV_BUF: usize = 65_536;
/// Datagrams read per `recvmmsg` call. The buffers are allocated once and only the pages a
/// datagram touches become resident.
pub const RECV_BATCH: usize = 32;

/// Set a socket option to a plain value.
fn set_opt<T>(
    fd: BorrowedFd<'_>,
    level: libc::c_int,
    name: libc::c_int,
    v: &T,
) -> std::io::Result<()> {
    // SAFETY: `v` is a live value of the size given; the descriptor is open (borrowed).
    super::cvt(unsafe {
        libc::setsockopt(
            fd.as_raw_fd(),
            level,
            name,
            (v as *const T).cast(),
            std::mem::size_of::<T>() as libc::socklen_t,
        )
    })?;
    Ok(())
}

/// Read an integer socket option.
fn get_int(fd: BorrowedFd<'_>, level: libc::c_int, name: libc::c_int) -> std::io::Result<i32> {
    let mut value: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: getsockopt into an int we own, its length passed and returned.
    super::cvt(unsafe {
        libc::getsockopt(
            fd.as_raw_fd(),
            level,
            name,
            (&mut value as *mut libc::c_int).cast(),
            &mut len,
        )
    })?;
    Ok(value)
}

/// Size a socket's receive buffer: `SO_RCVBUFFORCE` where the process may, else `SO_RCVBUF`
/// (capped by `net.core.rmem_max`); returns what the kernel granted (bytes, as
/// `getsockopt(SO_RCVBUF)` reports it: twice the size asked, the kernel's bookkeeping
/// overhead included).
pub fn size_receive_buffer(sock: BorrowedFd<'_>, bytes: usize) -> std::io::Result<usize> {
    let want = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    if set_opt(sock, libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, &want).is_err() {
        set_opt(sock, libc::SOL_SOCKET, libc::SO_RCVBUF, &want)?;
    }
    let got = get_int(sock, libc::SOL_SOCKET, libc::SO_RCVBUF)?;
    Ok(usize::try_from(got).unwrap_or(0))
}

/// Ask for the socket's send buffer to be `bytes` (capped by `net.core.wmem_max`).
pub fn set_send_buffer(sock: BorrowedFd<'_>, bytes: i32) -> std::io::Result<()> {
    set_opt(sock, libc::SOL_SOCKET, libc::SO_SNDBUF, &bytes)
}

/// Have every datagram carry the socket's drop counter (`SO_RXQ_OVFL`).
pub fn enable_drop_counter(sock: BorrowedFd<'_>) -> std::io::Result<()> {
    set_opt(
        sock,
        libc::SOL_SOCKET,
        libc::SO_RXQ_OVFL,
        &(1 as libc::c_int),
    )
}

/// Ask for kernel receive timestamps in ns (`SO_TIMESTAMPNS`).
pub(super) fn enable_timestamps_ns(sock: BorrowedFd<'_>) -> std::io::Result<()> {
    set_opt(
        sock,
        libc::SOL_SOCKET,
        libc::SO_TIMESTAMPNS,
        &(1 as libc::c_int),
    )
}

/// One ICMP error: the datagram sent to `to` was refused or could not be delivered.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Unreachable {
    pub to: SocketAddr,
    /// The errno the error stands for (`ECONNREFUSED`: port unreachable; `EHOSTUNREACH`,
    /// `ENETUNREACH`, …).
    pub errno: i32,
}

impl Unreachable {
    /// The error as the OS names it ("Connection refused (os error 111)").
    pub fn reason(&self) -> String {
        std::io::Error::from_raw_os_error(self.errno).to_string()
    }
}

/// Whether `e` is what a socket reports once for a queued ICMP error.
pub fn is_icmp_report(e: &std::io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::ECONNREFUSED | libc::EHOSTUNREACH | libc::ENETUNREACH | libc::EHOSTDOWN)
    )
}

/// Ask the kernel to queue the socket's ICMP errors (both families on an IPv6 socket, which
/// also carries IPv4-mapped peers).
#[cfg(target_os = "linux")]
pub fn enable_icmp_errors(sock: &std::net::UdpSocket, v6: bool) -> std::io::Result<()> {
    let fd = sock.as_fd();
    let set = |level, name| set_opt(fd, level, name, &(1 as libc::c_int));
    if v6 {
        set(libc::IPPROTO_IPV6, libc::IPV6_RECVERR)?;
        // IPv4-mapped peers of a dual-stack socket: best effort.
        let _ = set(libc::IPPROTO_IP, libc::IP_RECVERR);
        Ok(())
    } else {
        set(libc::IPPROTO_IP, libc::IP_RECVERR)
    }
}

#[cfg(not(target_os = "linux"))]
pub fn enable_icmp_errors(_sock: &std::net::UdpSocket, _v6: bool) -> std::io::Result<()> {
    Ok(())
}

/// Most entries read from one socket's queue in one call (the rest wait for the next).
const MAX_DRAIN: usize = 256;

/// Read the socket's error queue empty (at most [`MAX_DRAIN`] entries), non-blocking: the
/// ICMP errors in it, in order. Entries of other origins (local errors) are read and skipped.
#[cfg(target_os = "linux")]
pub fn drain_icmp_errors(fd: RawFd) -> Vec<Unreachable> {
    let mut found = Vec::new();
    for _ in 0..MAX_DRAIN {
        match recv_error(fd) {
            Some(Some(u)) => found.push(u),
            Some(None) => {}
            None => break,
        }
    }
    found
}

#[cfg(not(target_os = "linux"))]
pub fn drain_icmp_errors(_fd: RawFd) -> Vec<Unreachable> {
    Vec::new()
}

/// One entry of the error queue: `None` when it is empty (or cannot be read), `Some(None)` for
/// an entry that is no ICMP error about a datagram to an address.
#[cfg(target_os = "linux")]
fn recv_error(fd: RawFd) -> Option<Option<Unreachable>> {
    // The payload (the offending datagram's start) is not needed: a small buffer, truncated.
    let mut payload = [0u8; 64];
    let mut iov = libc::iovec {
        iov_base: payload.as_mut_ptr().cast(),
        iov_len: payload.len(),
    };
    // SAFETY: all-zero is a valid sockaddr_storage.
    let mut name: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    // Room for one sock_extended_err with its offender address, aligned for cmsghdr.
    let mut control = [0u64; 32];
    // SAFETY: all-zero is a valid msghdr; the pointers set below outlive the call.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&mut name as *mut libc::sockaddr_storage).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: msg describes buffers that live until the call returns.
    let rc = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_ERRQUEUE | libc::MSG_DONTWAIT) };
    if rc < 0 {
        return None;
    }
    let mut errno = None;
    // SAFETY: the CMSG_* walk stays inside msg_control as the kernel filled it.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            let (level, ty) = ((*c).cmsg_level, (*c).cmsg_type);
            if (level == libc::IPPROTO_IP && ty == libc::IP_RECVERR)
                || (level == libc::IPPROTO_IPV6 && ty == libc::IPV6_RECVERR)
            {
                let e =
                    std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::sock_extended_err>());
                if matches!(
                    e.ee_origin,
                    libc::SO_EE_ORIGIN_ICMP | libc::SO_EE_ORIGIN_ICMP6
                ) {
                    errno = i32::try_from(e.ee_errno).ok();
                }
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Some(
        errno.and_then(|errno| {
            socket_addr(&name, msg.msg_namelen).map(|to| Unreachable { to, errno })
        }),
    )
}

/// The address in `name` (IPv4 or IPv6), if it holds one (also what `recvmmsg` gives a
/// [`Batch`]).
#[cfg(target_os = "linux")]
fn socket_addr(name: &libc::sockaddr_storage, len: libc::socklen_t) -> Option<SocketAddr> {
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddrV4, SocketAddrV6};
    let len = len as usize;
    match libc::c_int::from(name.ss_family) {
        libc::AF_INET if len >= std::mem::size_of::<libc::sockaddr_in>() => {
            // SAFETY: the family says sockaddr_in, and it is that long.
            let a =
                unsafe { &*(name as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                u16::from_be(a.sin_port),
            )))
        }
        libc::AF_INET6 if len >= std::mem::size_of::<libc::sockaddr_in6>() => {
            // SAFETY: the family says sockaddr_in6, and it is that long.
            let a =
                unsafe { &*(name as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(a.sin6_addr.s6_addr),
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            )))
        }
        _ => None,
    }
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
    /// (`WouldBlock` when none waits). The kernel writes only into this batch's own buffers,
    /// whatever `fd` is (a number no longer open is `EBADF`).
    pub fn recv(&mut self, fd: RawFd) -> std::io::Result<usize> {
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
        let from = socket_addr(&self.addrs[i], h.msg_hdr.msg_namelen)?;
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

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// A datagram to a closed port on `local`'s loopback: the error queue names that address
    /// with ECONNREFUSED (port unreachable), and is empty afterwards.
    fn refused_is_named(local: &str) {
        let Ok(closed) = std::net::UdpSocket::bind(local) else {
            eprintln!("skipped: cannot bind {local}");
            return;
        };
        let to = closed.local_addr().expect("address");
        drop(closed);
        let s = std::net::UdpSocket::bind(local).expect("bind");
        enable_icmp_errors(&s, to.is_ipv6()).expect("IP_RECVERR");
        s.send_to(b"x", to).expect("send");
        // The ICMP error is queued by the kernel's loopback; poll (bounded) until it is.
        let t0 = Instant::now();
        let found = loop {
            let f = drain_icmp_errors(s.as_raw_fd());
            if !f.is_empty() || t0.elapsed() > Duration::from_secs(5) {
                break f;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(
            found,
            vec![Unreachable {
                to,
                errno: libc::ECONNREFUSED
            }]
        );
        assert!(drain_icmp_errors(s.as_raw_fd()).is_empty());
    }

    #[test]
    fn a_closed_ipv4_port_is_named_by_the_error_queue() {
        refused_is_named("127.0.0.1:0");
    }

    #[test]
    fn a_closed_ipv6_port_is_named_by_the_error_queue() {
        refused_is_named("[::1]:0");
    }

    /// Datagrams from two peers come out of one batch in order, each with its source and the
    /// socket's drop counter (0: nothing dropped); with none waiting, `WouldBlock`.
    #[test]
    fn a_batch_reads_datagrams_with_their_source_and_the_drop_counter() {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        s.set_nonblocking(true).unwrap();
        enable_drop_counter(s.as_fd()).unwrap();
        let got = size_receive_buffer(s.as_fd(), 1 << 16).unwrap();
        assert!(got >= 1 << 16, "granted {got}");
        let (a, b) = (
            std::net::UdpSocket::bind("127.0.0.1:0").unwrap(),
            std::net::UdpSocket::bind("127.0.0.1:0").unwrap(),
        );
        let to = s.local_addr().unwrap();
        a.send_to(b"one", to).unwrap();
        b.send_to(b"two!", to).unwrap();
        a.send_to(&[7u8; 1500], to).unwrap();
        let mut batch = Batch::new();
        let n = batch.recv(s.as_raw_fd()).unwrap();
        assert_eq!(n, 3);
        let d: Vec<_> = (0..n).map(|i| batch.get(i).unwrap()).collect();
        assert_eq!(
            (d[0].from, d[0].data),
            (a.local_addr().unwrap(), &b"one"[..])
        );
        assert_eq!(
            (d[1].from, d[1].data),
            (b.local_addr().unwrap(), &b"two!"[..])
        );
        assert_eq!(d[2].data, &[7u8; 1500][..]);
        // Nothing was dropped: the kernel adds the counter only once it is not 0.
        assert!(d.iter().all(|d| d.drops.is_none()));
        assert!(batch.get(n).is_none());
        let e = batch.recv(s.as_raw_fd()).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::WouldBlock);
    }

    /// A descriptor that is no socket is the kernel's error, not a crash.
    #[test]
    fn options_on_what_is_no_socket_are_errors() {
        let f = tempfile::tempfile().unwrap();
        assert!(size_receive_buffer(f.as_fd(), 4096).is_err());
        assert!(enable_drop_counter(f.as_fd()).is_err());
        assert!(Batch::new().recv(f.as_raw_fd()).is_err());
        assert!(drain_icmp_errors(f.as_raw_fd()).is_empty());
    }
}
