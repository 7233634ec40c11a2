//! The passive tap: an `AF_PACKET` socket (`SOCK_DGRAM`, IPv4: each read starts at the IP
//! header) with kernel timestamps (`SO_TIMESTAMPNS`), a 4 MiB receive buffer and a socket
//! filter that lets through only UDP and TCP packets from or to the shadow's ports (and IP
//! fragments after the first, which carry no port: counted and skipped). One thread reads
//! it, and it is never woken by a packet: it sleeps [`DRAIN_EVERY`], then reads everything
//! the kernel queued without blocking, so its wake-ups come at its own times, not on the
//! traffic's path. Each packet's time is its kernel timestamp (when it crossed the
//! interface) on the shadow's clock. The kernel's drops (a full buffer) are read from
//! `PACKET_STATISTICS` and counted (`kernel_drops`).
//!
//! [`Sink`] turns a captured packet into the relay's [`crate::shadow::relay::TapEvent`]s; it
//! is free of sockets, for the tests.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use vmp_protocol::Peer;

use super::packet::{parse, Parsed, Proto};
use super::stream::{StreamEvent, Streams};
use super::{Classifier, KernelError, View};
use crate::shadow::relay::Tap;
use crate::sys::packet::BpfInsn;

/// How long the tap thread sleeps between two drains.
pub const DRAIN_EVERY: Duration = Duration::from_millis(1);

/// The tap thread's nice value (as the model thread's: below everything on the path).
pub const TAP_NICE: i32 = 10;

/// The socket's receive buffer, bytes.
pub const RCVBUF: usize = 4 << 20;

/// How often the kernel's drop count is read (it is reset by each read).
const STATS_EVERY: Duration = Duration::from_millis(100);

/// Captured packets → the model side's events, counted.
pub struct Sink {
    classifier: Classifier,
    streams: Streams,
    tap: Tap,
    out: Vec<StreamEvent>,
}

impl Sink {
    pub fn new(classifier: Classifier, tap: Tap) -> Sink {
        Sink {
            classifier,
            streams: Streams::default(),
            tap,
            out: Vec::new(),
        }
    }

    /// One captured packet (from its IPv4 header), seen at `view`, at `t_ns` (shadow clock).
    pub fn packet(&mut self, bytes: &[u8], view: View, t_ns: u64) {
        let c = &self.tap.counters;
        let p = match parse(bytes) {
            Parsed::Packet(p) => p,
            Parsed::Fragment | Parsed::FirstFragment => {
                c.tap_fragments.fetch_add(1, Ordering::Relaxed);
                return;
            }
            Parsed::OtherProtocol => return,
            Parsed::Malformed(_) => {
                c.tap_malformed.fetch_add(1, Ordering::Relaxed);
                return;
            }
        };
        let Some((dir, peer)) = self.classifier.classify(&p, view) else {
            return;
        };
        match (p.proto, p.tcp) {
            (Proto::Udp, _) => {
                self.tap
                    .forwarded(t_ns, dir, Peer::Udp(SocketAddr::V4(peer)), p.payload)
            }
            (Proto::Tcp, Some(h)) => {
                let before = self.streams.opened;
                let gaps = self.streams.segment(peer, dir, h, p.payload, &mut self.out);
                c.tcp_gaps.fetch_add(gaps, Ordering::Relaxed);
                c.tcp_connections
                    .fetch_add(self.streams.opened - before, Ordering::Relaxed);
                let peer = Peer::Tcp(SocketAddr::V4(peer));
                for ev in self.out.drain(..) {
                    match ev {
                        StreamEvent::Data(d, b) => self.tap.forwarded(t_ns, d, peer, &b),
                        StreamEvent::Closed => self.tap.closed_at(t_ns, peer),
                    }
                }
            }
            (Proto::Tcp, None) => {}
        }
    }
}

/// Open the tap for the classifier's ports and start its thread (on `cpus` only, if given:
/// off the traffic's CPU).
pub fn spawn(
    classifier: Classifier,
    tap: Tap,
    cpus: Option<Vec<usize>>,
) -> Result<JoinHandle<()>, KernelError> {
    #[cfg(target_os = "linux")]
    {
        let ports = super::ports(&classifier);
        let sock = linux::Socket::open(&ports).map_err(KernelError::Tap)?;
        std::thread::Builder::new()
            .name("shadow-tap".into())
            .spawn(move || {
                if let Some(cpus) = cpus {
                    if let Err(e) = crate::sys::sched::restrict_to(&cpus) {
                        tracing::warn!(
                            "shadow: the tap thread not kept off the traffic's CPU ({e})"
                        );
                    }
                }
                linux::run(sock, Sink::new(classifier, tap))
            })
            .map_err(KernelError::Tap)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (classifier, tap, cpus);
        Err(KernelError::NotLinux)
    }
}

/// The classic BPF program of the tap's filter: IPv4 UDP or TCP with a source or destination
/// port among `ports`, or a fragment after the first; everything else is not queued.
pub fn filter(ports: &[u16]) -> Vec<BpfInsn> {
    // Opcodes (linux/filter.h).
    const LDB_ABS: u16 = 0x30;
    const LDH_ABS: u16 = 0x28;
    const LDXB_MSH: u16 = 0xb1;
    const LDH_IND: u16 = 0x48;
    const JEQ: u16 = 0x15;
    const JSET: u16 = 0x45;
    const RET: u16 = 0x06;
    // The program, with jumps to ACCEPT and DROP as placeholders resolved at the end.
    enum J {
        Next,
        Accept,
        Drop,
        Skip(u8),
    }
    let mut prog: Vec<(u16, J, J, u32)> = vec![
        (LDB_ABS, J::Next, J::Next, 9), // protocol
        (JEQ, J::Skip(1), J::Next, 17),
        (JEQ, J::Next, J::Drop, 6),
        (LDH_ABS, J::Next, J::Next, 6), // flags and fragment offset
        (JSET, J::Accept, J::Next, 0x1fff), // a later fragment
        (LDXB_MSH, J::Next, J::Next, 0), // x = the IP header's length
    ];
    for off in [0u32, 2] {
        prog.push((LDH_IND, J::Next, J::Next, off));
        for &p in ports {
            prog.push((JEQ, J::Accept, J::Next, u32::from(p)));
        }
    }
    let drop_at = prog.len();
    let accept_at = drop_at + 1;
    let mut out = Vec::with_capacity(prog.len() + 2);
    for (i, (code, jt, jf, k)) in prog.into_iter().enumerate() {
        let rel = |j: J| -> u8 {
            let to = match j {
                J::Next => i + 1,
                J::Skip(n) => i + 1 + usize::from(n),
                J::Accept => accept_at,
                J::Drop => drop_at,
            };
            // Jumps are forward and short (a few ports): they fit.
            (to - i - 1).min(255) as u8
        };
        out.push((code, rel(jt), rel(jf), k));
    }
    out.push((RET, 0, 0, 0));
    out.push((RET, 0, 0, 0x0004_0000));
    out
}

#[cfg(target_os = "linux")]
mod linux {
    use std::sync::atomic::Ordering;
    use std::time::Instant;

    use super::{filter, Sink, DRAIN_EVERY, RCVBUF, STATS_EVERY, TAP_NICE};
    use crate::shadow::kernel::View;
    use crate::sys::packet::{Direction, PacketTap};
    use crate::sys::resource::realtime_ns;

    pub struct Socket {
        tap: PacketTap,
    }

    impl Socket {
        /// The socket, its filter attached before it is bound (so nothing unfiltered is
        /// queued), its buffer and timestamps set.
        pub fn open(ports: &[u16]) -> std::io::Result<Socket> {
            Ok(Socket {
                tap: PacketTap::open(&filter(ports), RCVBUF)?,
            })
        }
    }

    pub fn run(sock: Socket, mut sink: Sink) {
        // Below everything on the traffic's path: normal scheduling whatever its parent had,
        // niced.
        let _ = crate::sys::sched::realtime(0);
        crate::sys::sched::nice_thread(TAP_NICE);
        let mut buf = vec![0u8; 65_536];
        let mut last_stats = Instant::now();
        loop {
            let stopping = sink.tap.stopped();
            if !stopping {
                std::thread::sleep(DRAIN_EVERY);
            }
            drain(&sock, &mut sink, &mut buf);
            if stopping || last_stats.elapsed() >= STATS_EVERY {
                last_stats = Instant::now();
                let d = sock.tap.drops();
                if d > 0 {
                    sink.tap
                        .counters
                        .kernel_drops
                        .fetch_add(d, Ordering::Relaxed);
                }
            }
            if stopping {
                break;
            }
        }
    }

    /// Everything queued, without blocking.
    fn drain(sock: &Socket, sink: &mut Sink, buf: &mut [u8]) {
        // The two clocks now: a packet's kernel time (CLOCK_REALTIME) is put on the shadow's
        // (monotonic) clock by its age, so a step of the wall clock between drains moves
        // nothing.
        let (mono_now, real_now) = (sink.tap.now_ns() as i128, realtime_ns());
        // An error (EAGAIN: all read; anything else: tried again at the next drain) ends it.
        while let Ok(c) = sock.tap.recv(buf) {
            if c.len > buf.len() {
                // Cut short by our buffer (no IPv4 packet is this long).
                sink.tap
                    .counters
                    .tap_malformed
                    .fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let view = match (c.direction, c.loopback) {
                (Direction::Incoming, true) => View::Lo,
                (Direction::Incoming, false) => View::In,
                (Direction::Outgoing, false) => View::Out,
                // Loopback's own outgoing copy (if a kernel shows one), broadcasts, others'.
                _ => continue,
            };
            let t = match c.stamp_ns {
                Some(rt) => mono_now - (real_now - rt),
                None => sink.tap.now_ns() as i128,
            };
            sink.packet(&buf[..c.len], view, t.max(0) as u64);
        }
    }
}

#[cfg(test)]
mod tests {
    use std::net::SocketAddrV4;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;

    use super::super::packet::tests::{ipv4, tcp, udp};
    use super::super::packet::{PROTO_TCP, PROTO_UDP};
    use super::*;
    use crate::shadow::relay::{Dir, RelayCounters, TapEvent};

    const LO: [u8; 4] = [127, 0, 0, 1];

    fn sink() -> (Sink, std::sync::mpsc::Receiver<TapEvent>) {
        let (tap, rx) = Tap::new(
            64,
            std::time::Instant::now(),
            Arc::new(AtomicBool::new(false)),
        );
        (Sink::new(super::super::tests::loopback(), tap), rx)
    }

    #[test]
    fn udp_and_tcp_packets_become_the_relays_events_and_garbage_is_counted() {
        let (mut s, rx) = sink();
        let host: SocketAddr = SocketAddr::V4("127.0.0.1:40000".parse::<SocketAddrV4>().unwrap());
        s.packet(
            &ipv4(PROTO_UDP, LO, LO, 0, 5, &udp(40000, 7500, b"cmd")),
            View::Lo,
            10,
        );
        s.packet(
            &ipv4(PROTO_UDP, LO, LO, 0, 5, &udp(7501, 40000, b"fb")),
            View::Lo,
            20,
        );
        // TCP: SYN, data in two segments out of order, the host's FIN.
        s.packet(
            &ipv4(PROTO_TCP, LO, LO, 0, 5, &tcp(40000, 7500, 99, 0x02, 0, b"")),
            View::Lo,
            30,
        );
        s.packet(
            &ipv4(
                PROTO_TCP,
                LO,
                LO,
                0,
                5,
                &tcp(40000, 7500, 103, 0x18, 0, b"def"),
            ),
            View::Lo,
            40,
        );
        s.packet(
            &ipv4(
                PROTO_TCP,
                LO,
                LO,
                0,
                5,
                &tcp(40000, 7500, 100, 0x18, 0, b"abc"),
            ),
            View::Lo,
            50,
        );
        s.packet(
            &ipv4(
                PROTO_TCP,
                LO,
                LO,
                0,
                5,
                &tcp(40000, 7500, 106, 0x11, 0, b""),
            ),
            View::Lo,
            60,
        );
        // Garbage, a later fragment, a packet of nobody's.
        s.packet(b"\x45\x00garbage", View::Lo, 70);
        s.packet(&ipv4(PROTO_UDP, LO, LO, 0x0001, 5, b"frag"), View::Lo, 80);
        s.packet(
            &ipv4(PROTO_UDP, LO, LO, 0, 5, &udp(1, 2, b"x")),
            View::Lo,
            90,
        );
        let evs: Vec<TapEvent> = rx.try_iter().collect();
        let simple: Vec<(u64, Option<Dir>, Peer, Vec<u8>)> = evs
            .into_iter()
            .map(|e| match e {
                TapEvent::Data {
                    t_ns,
                    dir,
                    peer,
                    bytes,
                } => (t_ns, Some(dir), peer, bytes),
                TapEvent::Closed { t_ns, peer } => (t_ns, None, peer, vec![]),
            })
            .collect();
        assert_eq!(
            simple,
            vec![
                (10, Some(Dir::HostToReal), Peer::Udp(host), b"cmd".to_vec()),
                (20, Some(Dir::RealToHost), Peer::Udp(host), b"fb".to_vec()),
                (50, Some(Dir::HostToReal), Peer::Tcp(host), b"abc".to_vec()),
                (50, Some(Dir::HostToReal), Peer::Tcp(host), b"def".to_vec()),
                (60, None, Peer::Tcp(host), vec![]),
            ]
        );
        let c = &s.tap.counters;
        let g = RelayCounters::get;
        assert_eq!((g(&c.host_chunks), g(&c.host_bytes)), (3, 9));
        assert_eq!((g(&c.real_chunks), g(&c.real_bytes)), (1, 2));
        assert_eq!(g(&c.tap_malformed), 1);
        assert_eq!(g(&c.tap_fragments), 1);
        assert_eq!(g(&c.tcp_connections), 1);
    }

    /// A little interpreter of the filter's instructions, enough for its own opcodes.
    fn run_filter(prog: &[(u16, u8, u8, u32)], p: &[u8]) -> u32 {
        let (mut a, mut x, mut pc) = (0u32, 0u32, 0usize);
        let byte = |i: usize| p.get(i).copied().map(u32::from);
        let half = |i: usize| Some((byte(i)? << 8) | byte(i + 1)?);
        loop {
            let (code, jt, jf, k) = prog[pc];
            pc += 1;
            match code {
                0x30 => match byte(k as usize) {
                    Some(v) => a = v,
                    None => return 0,
                },
                0x28 => match half(k as usize) {
                    Some(v) => a = v,
                    None => return 0,
                },
                0xb1 => match byte(k as usize) {
                    Some(v) => x = 4 * (v & 0xf),
                    None => return 0,
                },
                0x48 => match half((x + k) as usize) {
                    Some(v) => a = v,
                    None => return 0,
                },
                0x15 => pc += usize::from(if a == k { jt } else { jf }),
                0x45 => pc += usize::from(if a & k != 0 { jt } else { jf }),
                0x06 => return k,
                _ => panic!("opcode {code:#x}"),
            }
        }
    }

    #[test]
    fn the_socket_filter_passes_the_shadows_ports_and_later_fragments_only() {
        let prog = filter(&[7500, 7501]);
        let yes = |p: &[u8]| run_filter(&prog, p) > 0;
        assert!(yes(&ipv4(PROTO_UDP, LO, LO, 0, 5, &udp(40000, 7500, b"c"))));
        assert!(yes(&ipv4(PROTO_UDP, LO, LO, 0, 5, &udp(7501, 40000, b"c"))));
        assert!(yes(&ipv4(
            PROTO_TCP,
            LO,
            LO,
            0,
            7,
            &tcp(40000, 7501, 1, 2, 0, b"")
        )));
        assert!(!yes(&ipv4(PROTO_UDP, LO, LO, 0, 5, &udp(40000, 53, b"c"))));
        assert!(!yes(&ipv4(
            PROTO_TCP,
            LO,
            LO,
            0,
            5,
            &tcp(1, 2, 1, 2, 0, b"")
        )));
        assert!(!yes(&ipv4(1, LO, LO, 0, 5, &udp(7500, 7500, b"icmp"))));
        assert!(yes(&ipv4(PROTO_UDP, LO, LO, 0x0002, 5, b"later fragment")));
    }
}
