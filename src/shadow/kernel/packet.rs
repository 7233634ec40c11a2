//! IPv4, UDP and TCP headers of a captured packet, read through checked views: any input is
//! either a [`Packet`] or a [`Malformed`] reason, never a panic (every length is checked
//! before it is used, every slice taken with `get`).

use std::net::{Ipv4Addr, SocketAddrV4};

/// IP protocol numbers.
pub const PROTO_TCP: u8 = 6;
pub const PROTO_UDP: u8 = 17;

/// The transport of a packet.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum Proto {
    Udp,
    Tcp,
}

impl Proto {
    pub fn name(self) -> &'static str {
        match self {
            Proto::Udp => "udp",
            Proto::Tcp => "tcp",
        }
    }
}

/// The TCP header fields the reassembly needs.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct TcpHeader {
    pub seq: u32,
    pub syn: bool,
    pub fin: bool,
    pub rst: bool,
}

/// A parsed packet: addresses, ports and the payload (a view into the captured bytes).
#[derive(Debug, PartialEq, Eq)]
pub struct Packet<'a> {
    pub proto: Proto,
    pub src: SocketAddrV4,
    pub dst: SocketAddrV4,
    /// TCP only.
    pub tcp: Option<TcpHeader>,
    pub payload: &'a [u8],
}

/// Why a captured packet is not a [`Packet`].
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Malformed {
    /// Shorter than its headers say, or than a header.
    Short,
    /// Not IPv4, or an IHL below 5.
    BadIpHeader,
    /// A total length below the header's or beyond the captured bytes.
    BadLength,
    /// A TCP data offset below 5 words or beyond the segment.
    BadTcpHeader,
    /// A UDP length field that does not fit the IP payload.
    BadUdpLength,
}

/// What a captured packet is.
#[derive(Debug, PartialEq, Eq)]
pub enum Parsed<'a> {
    Packet(Packet<'a>),
    /// A fragment after the first (no transport header): counted, skipped.
    Fragment,
    /// IPv4 but neither UDP nor TCP (the filter lets none through; kept for safety).
    OtherProtocol,
    /// A first fragment of a fragmented datagram (its payload is incomplete): counted, skipped.
    FirstFragment,
    Malformed(Malformed),
}

fn be16(b: &[u8], at: usize) -> Option<u16> {
    let s = b.get(at..at + 2)?;
    Some(u16::from_be_bytes([s[0], s[1]]))
}

fn be32(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at + 4)?;
    Some(u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
}

fn addr(b: &[u8], at: usize) -> Option<Ipv4Addr> {
    let s = b.get(at..at + 4)?;
    Some(Ipv4Addr::new(s[0], s[1], s[2], s[3]))
}

/// Parse a packet that starts at its IPv4 header (an `AF_PACKET`/`SOCK_DGRAM` read).
pub fn parse(b: &[u8]) -> Parsed<'_> {
    use Malformed::*;
    let Some(&v_ihl) = b.first() else {
        return Parsed::Malformed(Short);
    };
    if v_ihl >> 4 != 4 {
        return Parsed::Malformed(BadIpHeader);
    }
    let ihl = usize::from(v_ihl & 0x0f) * 4;
    if ihl < 20 {
        return Parsed::Malformed(BadIpHeader);
    }
    if b.len() < ihl {
        return Parsed::Malformed(Short);
    }
    let (Some(total), Some(frag), Some(&proto), Some(src), Some(dst)) =
        (be16(b, 2), be16(b, 6), b.get(9), addr(b, 12), addr(b, 16))
    else {
        return Parsed::Malformed(Short);
    };
    let total = usize::from(total);
    if total < ihl || total > b.len() {
        return Parsed::Malformed(BadLength);
    }
    // Ethernet padding beyond the total length is not the packet's.
    let Some(l4) = b.get(ihl..total) else {
        return Parsed::Malformed(BadLength);
    };
    if frag & 0x1fff != 0 {
        return Parsed::Fragment;
    }
    let more_fragments = frag & 0x2000 != 0;
    let pair = |sp: u16, dp: u16| (SocketAddrV4::new(src, sp), SocketAddrV4::new(dst, dp));
    match proto {
        PROTO_UDP => {
            if more_fragments {
                return Parsed::FirstFragment;
            }
            let (Some(sp), Some(dp), Some(len)) = (be16(l4, 0), be16(l4, 2), be16(l4, 4)) else {
                return Parsed::Malformed(Short);
            };
            let len = usize::from(len);
            if len < 8 || len > l4.len() {
                return Parsed::Malformed(BadUdpLength);
            }
            let Some(payload) = l4.get(8..len) else {
                return Parsed::Malformed(BadUdpLength);
            };
            let (src, dst) = pair(sp, dp);
            Parsed::Packet(Packet {
                proto: Proto::Udp,
                src,
                dst,
                tcp: None,
                payload,
            })
        }
        PROTO_TCP => {
            if more_fragments {
                return Parsed::FirstFragment;
            }
            let (Some(sp), Some(dp), Some(seq), Some(&off), Some(&flags)) = (
                be16(l4, 0),
                be16(l4, 2),
                be32(l4, 4),
                l4.get(12),
                l4.get(13),
            ) else {
                return Parsed::Malformed(Short);
            };
            let hlen = usize::from(off >> 4) * 4;
            if hlen < 20 || hlen > l4.len() {
                return Parsed::Malformed(BadTcpHeader);
            }
            let Some(payload) = l4.get(hlen..) else {
                return Parsed::Malformed(BadTcpHeader);
            };
            let (src, dst) = pair(sp, dp);
            Parsed::Packet(Packet {
                proto: Proto::Tcp,
                src,
                dst,
                tcp: Some(TcpHeader {
                    seq,
                    fin: flags & 0x01 != 0,
                    syn: flags & 0x02 != 0,
                    rst: flags & 0x04 != 0,
                }),
                payload,
            })
        }
        _ => Parsed::OtherProtocol,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An IPv4 header of `ihl` words (options zeroed), protocol `proto`, around `l4`.
    pub fn ipv4(proto: u8, src: [u8; 4], dst: [u8; 4], frag: u16, ihl: u8, l4: &[u8]) -> Vec<u8> {
        let hl = usize::from(ihl) * 4;
        let total = (hl + l4.len()) as u16;
        let mut b = vec![0u8; hl];
        b[0] = 0x40 | ihl;
        b[2..4].copy_from_slice(&total.to_be_bytes());
        b[6..8].copy_from_slice(&frag.to_be_bytes());
        b[8] = 64;
        b[9] = proto;
        b[12..16].copy_from_slice(&src);
        b[16..20].copy_from_slice(&dst);
        b.extend_from_slice(l4);
        b
    }

    pub fn udp(sp: u16, dp: u16, payload: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&sp.to_be_bytes());
        b.extend_from_slice(&dp.to_be_bytes());
        b.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(payload);
        b
    }

    /// A TCP segment with `opt_words` words of options (NOPs); `flags` as on the wire.
    pub fn tcp(sp: u16, dp: u16, seq: u32, flags: u8, opt_words: u8, payload: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&sp.to_be_bytes());
        b.extend_from_slice(&dp.to_be_bytes());
        b.extend_from_slice(&seq.to_be_bytes());
        b.extend_from_slice(&0u32.to_be_bytes());
        b.push((5 + opt_words) << 4);
        b.push(flags);
        b.extend_from_slice(&[0xff, 0xff, 0, 0, 0, 0]);
        b.extend(std::iter::repeat_n(1u8, usize::from(opt_words) * 4));
        b.extend_from_slice(payload);
        b
    }

    const A: [u8; 4] = [127, 0, 0, 1];
    const B: [u8; 4] = [10, 0, 0, 2];

    #[test]
    fn a_udp_datagram_parses_to_its_addresses_and_payload() {
        let p = ipv4(PROTO_UDP, A, B, 0x4000, 5, &udp(5000, 991, b"hello"));
        let Parsed::Packet(pk) = parse(&p) else {
            panic!("{:?}", parse(&p))
        };
        assert_eq!(pk.proto, Proto::Udp);
        assert_eq!(pk.src, "127.0.0.1:5000".parse().unwrap());
        assert_eq!(pk.dst, "10.0.0.2:991".parse().unwrap());
        assert_eq!(pk.payload, b"hello");
        assert_eq!(pk.tcp, None);
        // IP options (IHL 7): the UDP header is found after them.
        let p = ipv4(PROTO_UDP, A, B, 0, 7, &udp(1, 2, b"xy"));
        assert!(matches!(
            parse(&p),
            Parsed::Packet(Packet { payload: b"xy", .. })
        ));
        // Ethernet padding after the total length is not payload.
        let mut p = ipv4(PROTO_UDP, A, B, 0, 5, &udp(1, 2, b"ab"));
        p.extend_from_slice(&[0; 10]);
        assert!(matches!(
            parse(&p),
            Parsed::Packet(Packet { payload: b"ab", .. })
        ));
    }

    #[test]
    fn a_tcp_segment_parses_with_its_options_skipped_and_its_flags() {
        let p = ipv4(PROTO_TCP, A, B, 0, 5, &tcp(40000, 991, 7, 0x18, 3, b"data"));
        let Parsed::Packet(pk) = parse(&p) else {
            panic!()
        };
        assert_eq!(pk.payload, b"data");
        assert_eq!(
            pk.tcp,
            Some(TcpHeader {
                seq: 7,
                syn: false,
                fin: false,
                rst: false
            })
        );
        let p = ipv4(PROTO_TCP, A, B, 0, 5, &tcp(1, 2, 9, 0x13, 0, b""));
        let Parsed::Packet(pk) = parse(&p) else {
            panic!()
        };
        let h = pk.tcp.unwrap();
        assert!(h.syn && h.fin && !h.rst);
    }

    #[test]
    fn fragments_are_told_apart_and_garbage_is_malformed_never_a_panic() {
        // A later fragment (offset ≠ 0), a first one (more fragments).
        let p = ipv4(PROTO_UDP, A, B, 0x0010, 5, b"later bytes");
        assert_eq!(parse(&p), Parsed::Fragment);
        let p = ipv4(PROTO_UDP, A, B, 0x2000, 5, &udp(1, 2, b"head"));
        assert_eq!(parse(&p), Parsed::FirstFragment);
        // ICMP.
        assert_eq!(
            parse(&ipv4(1, A, B, 0, 5, &[8, 0, 0, 0])),
            Parsed::OtherProtocol
        );
        use Malformed::*;
        assert_eq!(parse(&[]), Parsed::Malformed(Short));
        assert_eq!(parse(&[0x45, 0, 0]), Parsed::Malformed(Short));
        assert_eq!(parse(&[0x60; 40]), Parsed::Malformed(BadIpHeader));
        // IHL 4 (16 bytes): below the minimum.
        let mut p = ipv4(PROTO_UDP, A, B, 0, 5, &udp(1, 2, b"x"));
        p[0] = 0x44;
        assert_eq!(parse(&p), Parsed::Malformed(BadIpHeader));
        // IHL 15 on a 29-byte packet.
        p[0] = 0x4f;
        assert_eq!(parse(&p), Parsed::Malformed(Short));
        // Total length beyond the bytes, and below the header.
        let mut p = ipv4(PROTO_UDP, A, B, 0, 5, &udp(1, 2, b"x"));
        p[2..4].copy_from_slice(&200u16.to_be_bytes());
        assert_eq!(parse(&p), Parsed::Malformed(BadLength));
        p[2..4].copy_from_slice(&10u16.to_be_bytes());
        assert_eq!(parse(&p), Parsed::Malformed(BadLength));
        // A UDP header cut short; a UDP length beyond the payload, and below 8.
        let p = ipv4(PROTO_UDP, A, B, 0, 5, &[0, 1, 0, 2]);
        assert_eq!(parse(&p), Parsed::Malformed(Short));
        let mut u = udp(1, 2, b"abc");
        u[4..6].copy_from_slice(&100u16.to_be_bytes());
        assert_eq!(
            parse(&ipv4(PROTO_UDP, A, B, 0, 5, &u)),
            Parsed::Malformed(BadUdpLength)
        );
        u[4..6].copy_from_slice(&3u16.to_be_bytes());
        assert_eq!(
            parse(&ipv4(PROTO_UDP, A, B, 0, 5, &u)),
            Parsed::Malformed(BadUdpLength)
        );
        // TCP: a header cut short; options that run past the segment; a data offset of 4.
        let t = tcp(1, 2, 3, 0x10, 0, b"");
        assert_eq!(
            parse(&ipv4(PROTO_TCP, A, B, 0, 5, &t[..12])),
            Parsed::Malformed(Short)
        );
        let t = tcp(1, 2, 3, 0x10, 4, b"");
        assert_eq!(
            parse(&ipv4(PROTO_TCP, A, B, 0, 5, &t[..30])),
            Parsed::Malformed(BadTcpHeader)
        );
        let mut t = tcp(1, 2, 3, 0x10, 0, b"zz");
        t[12] = 4 << 4;
        assert_eq!(
            parse(&ipv4(PROTO_TCP, A, B, 0, 5, &t)),
            Parsed::Malformed(BadTcpHeader)
        );
        // Every prefix and a few thousand pseudo-random buffers: an answer, no panic.
        let good = ipv4(PROTO_TCP, A, B, 0, 6, &tcp(1, 2, 3, 0x18, 2, b"payload"));
        for n in 0..good.len() {
            let _ = parse(&good[..n]);
        }
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for _ in 0..5000 {
            let mut b = good.clone();
            for _ in 0..4 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let i = (x as usize) % b.len();
                b[i] = (x >> 32) as u8;
            }
            let _ = parse(&b);
        }
    }
}
