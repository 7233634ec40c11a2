//! A packet tap: an `AF_PACKET` socket (`SOCK_DGRAM`, IPv4: each read starts at the IP
//! header) with a classic BPF filter attached before it is bound (so nothing unfiltered is
//! queued), a large receive buffer, kernel timestamps (`SO_TIMESTAMPNS`) and the kernel's drop
//! count (`PACKET_STATISTICS`). Linux only; root (CAP_NET_RAW).

use std::io;
use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd};

const SOL_PACKET: libc::c_int = 263;
const PACKET_STATISTICS: libc::c_int = 6;
const PACKET_HOST: u8 = 0;
const PACKET_OUTGOING: u8 = 4;
const ETH_P_IP: u16 = 0x0800;

/// One instruction of a classic BPF program: (code, jump if true, jump if false, k).
pub type BpfInsn = (u16, u8, u8, u32);

#[repr(C)]
#[derive(Default)]
struct TpacketStats {
    tp_packets: u32,
    tp_drops: u32,
}

/// Which way a captured packet went, as the kernel classed it.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Addressed to this host.
    Incoming,
    /// Sent by this host.
    Outgoing,
    /// Broadcast, multicast, or another host's.
    Other,
}

/// What one [`PacketTap::recv`] read.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Captured {
    /// The packet's length; more than the buffer when it was cut short.
    pub len: usize,
    pub direction: Direction,
    /// Seen on the loopback interface.
    pub loopback: bool,
    /// When it crossed the interface (`CLOCK_REALTIME`, ns), if the kernel said.
    pub stamp_ns: Option<i128>,
}

/// An open `AF_PACKET` tap.
#[derive(Debug)]
pub struct PacketTap {
    fd: OwnedFd,
    lo: i32,
}

impl PacketTap {
    /// Open the tap with `filter` attached, a receive buffer of `rcvbuf` bytes
    /// (`SO_RCVBUFFORCE` where allowed, else `SO_RCVBUF`) and timestamps, bound to IPv4 on
    /// every interface.
    pub fn open(filter: &[BpfInsn], rcvbuf: usize) -> io::Result<PacketTap> {
        // SAFETY: socket(2) with constant arguments; the fd is owned at once.
        let raw = super::cvt(unsafe {
            libc::socket(libc::AF_PACKET, libc::SOCK_DGRAM | libc::SOCK_CLOEXEC, 0)
        })?;
        // SAFETY: a fresh descriptor nobody else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let mut code: Vec<libc::sock_filter> = filter
            .iter()
            .map(|&(code, jt, jf, k)| libc::sock_filter { code, jt, jf, k })
            .collect();
        let prog = libc::sock_fprog {
            len: libc::c_ushort::try_from(code.len())
                .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "filter too long"))?,
            filter: code.as_mut_ptr(),
        };
        // SAFETY: `prog` points at `code`, which outlives the call; the kernel copies it.
        super::cvt(unsafe {
            libc::setsockopt(
                fd.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_ATTACH_FILTER,
                (&prog as *const libc::sock_fprog).cast(),
                std::mem::size_of::<libc::sock_fprog>() as libc::socklen_t,
            )
        })?;
        super::socket::size_receive_buffer(fd.as_fd(), rcvbuf)?;
        super::socket::enable_timestamps_ns(fd.as_fd())?;
        // SAFETY: a zeroed sockaddr_ll is valid; bind reads its size.
        let rc = unsafe {
            let mut sll: libc::sockaddr_ll = std::mem::zeroed();
            sll.sll_family = libc::AF_PACKET as libc::c_ushort;
            sll.sll_protocol = ETH_P_IP.to_be();
            sll.sll_ifindex = 0;
            libc::bind(
                fd.as_raw_fd(),
                (&sll as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t,
            )
        };
        super::cvt(rc)?;
        // SAFETY: a NUL-terminated name.
        let lo = unsafe { libc::if_nametoindex(c"lo".as_ptr()) } as i32;
        Ok(PacketTap { fd, lo })
    }

    /// The kernel's drops since the last call (0 if they cannot be read).
    pub fn drops(&self) -> u64 {
        let mut st = TpacketStats::default();
        let mut len = std::mem::size_of::<TpacketStats>() as libc::socklen_t;
        // SAFETY: getsockopt into a struct of the size given.
        let rc = unsafe {
            libc::getsockopt(
                self.fd.as_raw_fd(),
                SOL_PACKET,
                PACKET_STATISTICS,
                (&mut st as *mut TpacketStats).cast(),
                &mut len,
            )
        };
        if rc == 0 {
            u64::from(st.tp_drops)
        } else {
            0
        }
    }

    /// Read one queued packet into `buf`, without blocking (`WouldBlock` when none waits).
    pub fn recv(&self, buf: &mut [u8]) -> io::Result<Captured> {
        // SAFETY: all-zero is a valid sockaddr_ll and msghdr; the pointers set below (our
        // address, our buffer, our u64-aligned control buffer, as cmsghdr needs) outlive the
        // call, each with its true size.
        let mut from: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        let mut ctl = [0u64; 16];
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        // SAFETY: as above.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_name = (&mut from as *mut libc::sockaddr_ll).cast();
        msg.msg_namelen = std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t;
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = ctl.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&ctl) as _;
        // SAFETY: msg describes buffers that live until the call returns.
        let n = unsafe {
            libc::recvmsg(
                self.fd.as_raw_fd(),
                &mut msg,
                libc::MSG_DONTWAIT | libc::MSG_TRUNC,
            )
        };
        let len = usize::try_from(n).map_err(|_| io::Error::last_os_error())?;
        let mut stamp_ns = None;
        // SAFETY: the cmsg macros walk the control buffer recvmsg filled, within
        // msg_controllen; the timestamp is read unaligned from its cmsg's data.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                    let ts: libc::timespec = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast());
                    stamp_ns = Some(super::timespec_ns(&ts));
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        let direction = match from.sll_pkttype {
            PACKET_HOST => Direction::Incoming,
            PACKET_OUTGOING => Direction::Outgoing,
            _ => Direction::Other,
        };
        Ok(Captured {
            len,
            direction,
            loopback: from.sll_ifindex == self.lo,
            stamp_ns,
        })
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// BPF: accept every packet (`ret #0xffff`).
    const ACCEPT_ALL: [BpfInsn; 1] = [(0x06, 0, 0, 0xffff)];

    /// A UDP datagram on loopback is seen, from its IPv4 header, with a kernel timestamp near
    /// now; with nothing queued, `WouldBlock`. Needs CAP_NET_RAW: skipped without it.
    #[test]
    fn a_loopback_datagram_is_captured_with_its_timestamp() {
        let tap = match PacketTap::open(&ACCEPT_ALL, 1 << 20) {
            Ok(t) => t,
            Err(e) if e.kind() == io::ErrorKind::PermissionDenied => {
                eprintln!("skipped: no CAP_NET_RAW ({e})");
                return;
            }
            Err(e) => panic!("cannot open the tap: {e}"),
        };
        let mut buf = vec![0u8; 65_536];
        while tap.recv(&mut buf).is_ok() {}
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let payload = b"vmp-packet-tap-test";
        s.send_to(payload, s.local_addr().unwrap()).unwrap();
        let t0 = std::time::Instant::now();
        let found = loop {
            match tap.recv(&mut buf) {
                Ok(c) if buf[..c.len.min(buf.len())].ends_with(payload) => break Some(c),
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    if t0.elapsed() > std::time::Duration::from_secs(2) {
                        break None;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                Err(e) => panic!("{e}"),
            }
        };
        let c = found.expect("the datagram was captured");
        assert_eq!(buf[0] >> 4, 4, "starts at the IPv4 header");
        assert!(c.loopback);
        let stamp = c.stamp_ns.expect("a kernel timestamp");
        assert!((crate::sys::resource::realtime_ns() - stamp).abs() < 2_000_000_000);
        let _ = tap.drops();
    }
}
