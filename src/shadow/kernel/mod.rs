//! `vmp shadow --forward kernel`: the kernel forwards the traffic, the shadow only watches.
//!
//! ```text
//!  host ──▶ kernel: nftables DNAT listen → real ──▶ real controller   (no user-space hop)
//!  host ◀── kernel: the reply un-NATed          ◀── real controller
//!               │ AF_PACKET tap (copies, kernel timestamps), drained every ~1 ms
//!               ▼
//!          tap thread: IPv4/UDP/TCP parsed, TCP reassembled → the same TapEvents as the relay
//! ```
//!
//! - `nft`: the table (`table ip vmp_shadow_<first listen port>`), installed at start,
//!   deleted on every exit path but SIGKILL (then the next start replaces it).
//! - `capture`: the `AF_PACKET` socket and its thread, which sleeps ~1 ms and then drains
//!   what the kernel queued without blocking (its wake-ups are not on the traffic's path).
//! - `packet`: checked views of the headers; `stream`: the TCP reassembly.
//!
//! Linux only; it needs `CAP_NET_ADMIN` (the table) and `CAP_NET_RAW` (the tap), and `nft`.
//! IPv4 only (the table is an `ip` one).

pub(crate) mod capture;
pub(crate) mod nft;
pub(crate) mod packet;
pub(crate) mod stream;

use std::net::{SocketAddr, SocketAddrV4};

use packet::{Packet, Proto};

use crate::shadow::relay::Dir;

/// Why the kernel path cannot start.
#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    #[error("--forward kernel works on Linux only (use --forward relay)")]
    NotLinux,
    #[error("--forward kernel needs CAP_NET_ADMIN (the nftables table) and CAP_NET_RAW (the packet tap); missing: {0} (run it as root, or `setcap cap_net_admin,cap_net_raw+ep` on the binary)")]
    Capabilities(String),
    #[error("--forward kernel forwards UDP and TCP; a serial --real ({0}) is relayed by the user-space relay (--forward relay)")]
    Serial(String),
    #[error("--forward kernel: {0} is not IPv4 (the nftables table is an `ip` one)")]
    NotIpv4(SocketAddr),
    #[error("--forward kernel: listen address {0} has port 0: the kernel forwards a fixed port, give one (--listen ADDR:PORT or the [server] table)")]
    PortZero(SocketAddr),
    #[error("--forward kernel: {proto} {addr} is in use on this machine ({err}): the kernel would take that port's traffic from whoever has it; choose a free port")]
    Busy {
        proto: &'static str,
        addr: SocketAddr,
        err: std::io::Error,
    },
    #[error("--forward kernel: --real {0} is not on this machine, so the kernel must route for it, and net.ipv4.ip_forward is {1}: set it with `sysctl -w net.ipv4.ip_forward=1`")]
    IpForward(SocketAddr, String),
    #[error("--forward kernel: a listen address on loopback ({0}) with --real {1} on another machine needs net.ipv4.conf.all.route_localnet = 1 (now {2}): set it with `sysctl -w net.ipv4.conf.all.route_localnet=1`")]
    RouteLocalnet(SocketAddr, SocketAddr, String),
    #[error("--forward kernel: {0} tunes the user-space relay's threads, and the kernel path has none (the tap thread is niced, off the traffic's path; --cpu N keeps it and the model off CPU N): drop it, or use --forward relay")]
    Tuning(&'static str),
    #[error("cannot run `nft` ({0}): --forward kernel needs nftables (Debian/Ubuntu: `apt-get install nftables`)")]
    NoNft(std::io::Error),
    #[error("nft -f - refused the shadow's table ({status}): {stderr}")]
    Nft { status: String, stderr: String },
    #[error("cannot open the packet tap: {0}")]
    Tap(std::io::Error),
}

/// `CAP_NET_ADMIN` and `CAP_NET_RAW` in the effective set, from `/proc/self/status`; the
/// names of those missing.
pub fn missing_capabilities() -> Vec<&'static str> {
    const NET_ADMIN: u32 = 12;
    const NET_RAW: u32 = 13;
    let eff = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .unwrap_or(0);
    let mut missing = Vec::new();
    if eff & (1 << NET_ADMIN) == 0 {
        missing.push("CAP_NET_ADMIN");
    }
    if eff & (1 << NET_RAW) == 0 {
        missing.push("CAP_NET_RAW");
    }
    missing
}

fn v4(a: SocketAddr) -> Result<SocketAddrV4, KernelError> {
    match a {
        SocketAddr::V4(v) => Ok(v),
        SocketAddr::V6(_) => Err(KernelError::NotIpv4(a)),
    }
}

fn sysctl(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unreadable".into())
}

/// Nothing may be bound at `addr` for `proto`: a bind, then the socket closed.
fn check_free(proto: Proto, addr: SocketAddr) -> Result<(), KernelError> {
    let r = match proto {
        Proto::Udp => std::net::UdpSocket::bind(addr).map(drop),
        Proto::Tcp => std::net::TcpListener::bind(addr).map(drop),
    };
    r.map_err(|err| KernelError::Busy {
        proto: proto.name(),
        addr,
        err,
    })
}

/// A loopback port free for both UDP and TCP just now (bound, then released): where the
/// kernel path can listen for a benchmark or a test, the kernel having no socket to pick one.
pub fn free_loopback_port() -> std::io::Result<u16> {
    for _ in 0..100 {
        let u = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let port = u.local_addr()?.port();
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return Ok(port);
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AddrInUse,
        "no loopback port free for both UDP and TCP",
    ))
}

/// What the kernel path is given.
#[derive(Clone, Debug)]
pub struct Plan {
    pub rules: nft::Rules,
    pub table: String,
    pub classifier: Classifier,
}

impl Plan {
    /// Check everything that can be checked before the table goes in: the platform, the
    /// capabilities, the addresses, the ports free, the sysctls a remote real needs.
    pub fn new(
        real: SocketAddr,
        udp: &[SocketAddr],
        tcp: &[SocketAddr],
    ) -> Result<Plan, KernelError> {
        if !cfg!(target_os = "linux") {
            return Err(KernelError::NotLinux);
        }
        let missing = missing_capabilities();
        if !missing.is_empty() {
            return Err(KernelError::Capabilities(missing.join(" and ")));
        }
        let r = v4(real)?;
        let mut listens = Vec::new();
        for (proto, addrs) in [(Proto::Udp, udp), (Proto::Tcp, tcp)] {
            for &a in addrs {
                let l = v4(a)?;
                if l.port() == 0 {
                    return Err(KernelError::PortZero(a));
                }
                check_free(proto, a)?;
                listens.push((proto, l));
            }
        }
        let first = listens.first().map(|(_, l)| l.port()).unwrap_or(0);
        let local = nft::is_local(*r.ip());
        if !local {
            let fwd = sysctl("/proc/sys/net/ipv4/ip_forward");
            if fwd != "1" {
                return Err(KernelError::IpForward(real, fwd));
            }
            if let Some((_, l)) = listens.iter().find(|(_, l)| l.ip().is_loopback()) {
                let rl = sysctl("/proc/sys/net/ipv4/conf/all/route_localnet");
                if rl != "1" {
                    return Err(KernelError::RouteLocalnet(SocketAddr::V4(*l), real, rl));
                }
            }
            if listens.iter().any(|(_, l)| l.ip().is_unspecified())
                && sysctl("/proc/sys/net/ipv4/conf/all/route_localnet") != "1"
            {
                tracing::warn!(
                    "shadow: hosts on this machine's loopback will not reach {real} through \
                     the kernel path without net.ipv4.conf.all.route_localnet = 1"
                );
            }
        }
        let rules = nft::Rules {
            listens: listens.clone(),
            real: r,
            masquerade: !local,
        };
        Ok(Plan {
            table: nft::table_name(first),
            classifier: Classifier {
                real: r,
                listens,
                real_local: local,
            },
            rules,
        })
    }
}

/// Where a captured packet was seen.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum View {
    /// On loopback (once, after the output hooks: addresses post-NAT).
    Lo,
    /// Received on a network interface (before the prerouting hooks: pre-NAT).
    In,
    /// Sent on a network interface (after the postrouting hooks: post-NAT).
    Out,
}

/// Which tapped packets are the shadow's traffic, which way, and whose.
///
/// Each datagram is taken at one place only. With the real controller on this machine, the
/// host side: a request on loopback to the real address (post-NAT), or from another machine
/// to a listen address (pre-NAT); a reply from a listen address (post-NAT, on loopback or out
/// of an interface). With a remote one, the real side: a request out of an interface to the
/// real address, a reply in from it (the peer is then the masqueraded address, the same for
/// both directions of a flow).
#[derive(Clone, Debug)]
pub struct Classifier {
    pub real: SocketAddrV4,
    pub listens: Vec<(Proto, SocketAddrV4)>,
    pub real_local: bool,
}

impl Classifier {
    fn is_listen(&self, proto: Proto, a: SocketAddrV4) -> bool {
        self.listens.iter().any(|&(p, l)| {
            p == proto && l.port() == a.port() && (l.ip().is_unspecified() || l.ip() == a.ip())
        })
    }

    fn real_speaks(&self, proto: Proto) -> bool {
        self.listens.iter().any(|&(p, _)| p == proto)
    }

    /// The direction and the host-side peer of `p`, seen at `view`; None: not ours.
    pub fn classify(&self, p: &Packet<'_>, view: View) -> Option<(Dir, SocketAddrV4)> {
        let to_real = p.dst == self.real && self.real_speaks(p.proto);
        let from_real = p.src == self.real && self.real_speaks(p.proto);
        if self.real_local {
            match view {
                View::Lo if to_real => Some((Dir::HostToReal, p.src)),
                View::In if self.is_listen(p.proto, p.dst) => Some((Dir::HostToReal, p.src)),
                View::Lo | View::Out if self.is_listen(p.proto, p.src) => {
                    Some((Dir::RealToHost, p.dst))
                }
                _ => None,
            }
        } else {
            match view {
                View::Out if to_real => Some((Dir::HostToReal, p.src)),
                View::In if from_real => Some((Dir::RealToHost, p.dst)),
                _ => None,
            }
        }
    }
}

/// The ports the tap's socket filter lets through (the listen ports and the real one).
pub fn ports(c: &Classifier) -> Vec<u16> {
    let mut v: Vec<u16> = c.listens.iter().map(|(_, l)| l.port()).collect();
    v.push(c.real.port());
    v.sort_unstable();
    v.dedup();
    v
}

/// The kernel path in words, for the log and the benchmark.
pub fn describe(plan: &Plan, off_cpu: Option<usize>) -> String {
    let ls: Vec<String> = plan
        .rules
        .listens
        .iter()
        .map(|(p, l)| format!("{} {l}", p.name()))
        .collect();
    format!(
        "kernel: nftables table ip {} (DNAT {} → {}{}), AF_PACKET tap drained every {} ms at nice {}{}",
        plan.table,
        ls.join(", "),
        plan.rules.real,
        if plan.rules.masquerade {
            ", masquerade"
        } else {
            ""
        },
        capture::DRAIN_EVERY.as_millis(),
        capture::TAP_NICE,
        off_cpu
            .map(|c| format!(", the tap and the model off CPU {c}"))
            .unwrap_or_default()
    )
}

#[cfg(test)]
mod tests {
    use super::packet::tests::{ipv4, tcp, udp};
    use super::packet::{parse, Parsed, PROTO_TCP, PROTO_UDP};
    use super::*;

    fn classify(c: &Classifier, bytes: &[u8], view: View) -> Option<(Dir, SocketAddrV4)> {
        let Parsed::Packet(p) = parse(bytes) else {
            panic!("{:?}", parse(bytes))
        };
        c.classify(&p, view)
    }

    const HOST: [u8; 4] = [127, 0, 0, 1];

    /// The shadow on loopback as observed by hand: `dnat to 127.0.0.1:7500` for UDP and TCP
    /// 127.0.0.1:7501 (also the capture tests' classifier).
    pub(crate) fn loopback() -> Classifier {
        Classifier {
            real: "127.0.0.1:7500".parse().unwrap(),
            listens: vec![
                (Proto::Udp, "127.0.0.1:7501".parse().unwrap()),
                (Proto::Tcp, "127.0.0.1:7501".parse().unwrap()),
            ],
            real_local: true,
        }
    }

    #[test]
    fn a_local_real_is_seen_at_the_hosts_side_once_each_way() {
        // As observed on loopback with `dnat to 127.0.0.1:7500` for 127.0.0.1:7501.
        let c = loopback();
        let host: SocketAddrV4 = "127.0.0.1:40000".parse().unwrap();
        let req = ipv4(PROTO_UDP, HOST, HOST, 0, 5, &udp(40000, 7500, b"cmd"));
        assert_eq!(classify(&c, &req, View::Lo), Some((Dir::HostToReal, host)));
        let rep = ipv4(PROTO_UDP, HOST, HOST, 0, 5, &udp(7501, 40000, b"fb"));
        assert_eq!(classify(&c, &rep, View::Lo), Some((Dir::RealToHost, host)));
        let syn = ipv4(
            PROTO_TCP,
            HOST,
            HOST,
            0,
            5,
            &tcp(40000, 7500, 1, 0x02, 0, b""),
        );
        assert_eq!(classify(&c, &syn, View::Lo), Some((Dir::HostToReal, host)));
        // A host on another machine, before the DNAT.
        let far = [10, 0, 0, 9];
        let req = ipv4(PROTO_UDP, far, [10, 0, 0, 1], 0, 5, &udp(5000, 7501, b"c"));
        assert_eq!(c.classify(&parse_ok(&req), View::In).map(|x| x.0), None);
        // Unrelated traffic: not ours.
        let other = ipv4(PROTO_UDP, HOST, HOST, 0, 5, &udp(40000, 9999, b"x"));
        assert_eq!(classify(&c, &other, View::Lo), None);
        // The real controller's own replies before the un-NAT never show on loopback; if one
        // did (src = real), it is not taken twice.
        let raw = ipv4(PROTO_UDP, HOST, HOST, 0, 5, &udp(7500, 40000, b"fb"));
        assert_eq!(classify(&c, &raw, View::Lo), None);
    }

    fn parse_ok(b: &[u8]) -> Packet<'_> {
        match parse(b) {
            Parsed::Packet(p) => p,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_listen_on_every_address_takes_a_remote_host_before_the_dnat() {
        let c = Classifier {
            real: "127.0.0.1:7500".parse().unwrap(),
            listens: vec![(Proto::Udp, "0.0.0.0:991".parse().unwrap())],
            real_local: true,
        };
        let req = ipv4(
            PROTO_UDP,
            [10, 0, 0, 9],
            [10, 0, 0, 1],
            0,
            5,
            &udp(5000, 991, b"c"),
        );
        let far: SocketAddrV4 = "10.0.0.9:5000".parse().unwrap();
        assert_eq!(classify(&c, &req, View::In), Some((Dir::HostToReal, far)));
        let rep = ipv4(
            PROTO_UDP,
            [10, 0, 0, 1],
            [10, 0, 0, 9],
            0,
            5,
            &udp(991, 5000, b"f"),
        );
        assert_eq!(classify(&c, &rep, View::Out), Some((Dir::RealToHost, far)));
        // TCP is not forwarded here: a TCP segment to the port is not ours.
        let t = ipv4(
            PROTO_TCP,
            [10, 0, 0, 9],
            [10, 0, 0, 1],
            0,
            5,
            &tcp(5000, 991, 1, 2, 0, b""),
        );
        assert_eq!(classify(&c, &t, View::In), None);
    }

    #[test]
    fn a_remote_real_is_seen_at_its_side_once_each_way() {
        let c = Classifier {
            real: "10.1.2.3:991".parse().unwrap(),
            listens: vec![(Proto::Udp, "0.0.0.0:991".parse().unwrap())],
            real_local: false,
        };
        let masq: SocketAddrV4 = "10.0.0.1:5000".parse().unwrap();
        // The host's datagram came in (pre-NAT, to the listen address): not taken there…
        let inbound = ipv4(
            PROTO_UDP,
            [10, 0, 0, 9],
            [10, 0, 0, 1],
            0,
            5,
            &udp(5000, 991, b"c"),
        );
        assert_eq!(classify(&c, &inbound, View::In), None);
        // … but where it leaves for the real controller.
        let out = ipv4(
            PROTO_UDP,
            [10, 0, 0, 1],
            [10, 1, 2, 3],
            0,
            5,
            &udp(5000, 991, b"c"),
        );
        assert_eq!(classify(&c, &out, View::Out), Some((Dir::HostToReal, masq)));
        let back = ipv4(
            PROTO_UDP,
            [10, 1, 2, 3],
            [10, 0, 0, 1],
            0,
            5,
            &udp(991, 5000, b"f"),
        );
        assert_eq!(classify(&c, &back, View::In), Some((Dir::RealToHost, masq)));
        // The reply going on to the host (un-NATed) is the same datagram: not again.
        let on = ipv4(
            PROTO_UDP,
            [10, 0, 0, 1],
            [10, 0, 0, 9],
            0,
            5,
            &udp(991, 5000, b"f"),
        );
        assert_eq!(classify(&c, &on, View::Out), None);
    }
}
