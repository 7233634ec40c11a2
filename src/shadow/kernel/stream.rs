//! TCP reassembly of the tapped segments, per host connection and direction: the byte
//! stream each side sent, in order, once, as the model side needs it (the kernel forwards the
//! segments themselves; this only reads copies).
//!
//! A SYN sets the next expected byte (ISN + 1); a segment at it is passed on; a retransmission
//! or an overlap is trimmed to what is new; a segment ahead is held (at most
//! [`MAX_HELD_SEGMENTS`] and [`MAX_HELD_BYTES`] a direction) until the bytes before it come.
//! When the holding is full the missing bytes are given up for lost (the tap's buffer
//! overflowed, or it started mid-stream): a *gap*, counted, and the stream goes on from the
//! earliest held segment. A stream first seen without its SYN starts at its first segment.
//! The host's FIN, or an RST either way, closes the connection.

use std::collections::HashMap;
use std::net::SocketAddrV4;

use super::packet::TcpHeader;
use crate::shadow::relay::Dir;

/// Out-of-order segments held per direction at most.
pub const MAX_HELD_SEGMENTS: usize = 32;
/// Bytes held per direction at most.
pub const MAX_HELD_BYTES: usize = 256 * 1024;
/// Connections followed at most (further ones are not followed until some close).
pub const MAX_CONNS: usize = 4096;

/// Sequence numbers compared modulo 2³²: `a - b` as a signed distance.
fn dist(a: u32, b: u32) -> i64 {
    i64::from(a.wrapping_sub(b) as i32)
}

/// One direction of a connection.
#[derive(Debug, Default)]
struct Half {
    /// The next byte expected; None until a SYN or the first segment.
    next: Option<u32>,
    held: Vec<(u32, Vec<u8>)>,
    held_bytes: usize,
}

impl Half {
    fn syn(&mut self, isn: u32) {
        self.next = Some(isn.wrapping_add(1));
        self.held.clear();
        self.held_bytes = 0;
    }

    /// The bytes at `seq`: what is new and in order goes to `out`; the number of gaps.
    fn segment(&mut self, seq: u32, data: &[u8], out: &mut Vec<Vec<u8>>) -> u64 {
        if data.is_empty() {
            return 0;
        }
        let next = *self.next.get_or_insert(seq);
        let d = dist(seq, next);
        if d <= 0 {
            self.take(seq, data, out);
            self.drain(out);
            return 0;
        }
        if self.held.len() >= MAX_HELD_SEGMENTS || self.held_bytes + data.len() > MAX_HELD_BYTES {
            // What is missing is not coming: go on from the earliest byte held (or this one).
            let earliest = self
                .held
                .iter()
                .map(|(s, _)| *s)
                .chain(std::iter::once(seq))
                .min_by_key(|s| dist(*s, next))
                .unwrap_or(seq);
            self.next = Some(earliest);
            self.drain(out);
            // This segment is now in order, or ahead of the new `next`: again.
            return 1 + self.segment(seq, data, out);
        }
        self.held_bytes += data.len();
        self.held.push((seq, data.to_vec()));
        0
    }

    /// Pass on what of `data` (at `seq`, not after `next`) is beyond `next`.
    fn take(&mut self, seq: u32, data: &[u8], out: &mut Vec<Vec<u8>>) {
        let Some(next) = self.next else {
            return;
        };
        let skip = (-dist(seq, next)).max(0) as usize;
        if let Some(new) = data.get(skip..).filter(|n| !n.is_empty()) {
            out.push(new.to_vec());
            self.next = Some(next.wrapping_add(new.len() as u32));
        }
    }

    /// Pass on every held segment that is now in order.
    fn drain(&mut self, out: &mut Vec<Vec<u8>>) {
        while let Some(next) = self.next {
            let Some(i) = self.held.iter().position(|(s, _)| dist(*s, next) <= 0) else {
                return;
            };
            let (seq, data) = self.held.swap_remove(i);
            self.held_bytes -= data.len();
            self.take(seq, &data, out);
        }
    }
}

#[derive(Debug, Default)]
struct Conn {
    up: Half,
    down: Half,
    host_fin: bool,
    real_fin: bool,
    /// Closed was reported.
    closed: bool,
}

/// What a segment gave.
#[derive(Debug, PartialEq, Eq)]
pub enum StreamEvent {
    Data(Dir, Vec<u8>),
    /// The host's connection closed (its FIN, or an RST either way).
    Closed,
}

/// Every followed connection, by its host-side peer address.
#[derive(Debug, Default)]
pub struct Streams {
    conns: HashMap<SocketAddrV4, Conn>,
    /// Connections followed from the host's SYN, so far.
    pub opened: u64,
}

impl Streams {
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.conns.len()
    }

    #[cfg(test)]
    pub fn is_empty(&self) -> bool {
        self.conns.is_empty()
    }

    /// A segment of `peer`'s connection going `dir`: the events, and the gaps counted.
    pub fn segment(
        &mut self,
        peer: SocketAddrV4,
        dir: Dir,
        h: TcpHeader,
        payload: &[u8],
        out: &mut Vec<StreamEvent>,
    ) -> u64 {
        if h.syn && dir == Dir::HostToReal {
            // A new connection from this address (a SYN's retransmission keeps the state).
            let again = self
                .conns
                .get(&peer)
                .is_some_and(|c| c.up.next == Some(h.seq.wrapping_add(1)));
            if !again {
                if let Some(old) = self.conns.remove(&peer) {
                    if !old.closed {
                        out.push(StreamEvent::Closed);
                    }
                }
            }
        }
        if !self.conns.contains_key(&peer) {
            // Follow it from a SYN, or from its first bytes; a bare ACK or a FIN of a
            // connection not followed says nothing.
            if (!h.syn && payload.is_empty()) || self.conns.len() >= MAX_CONNS {
                return 0;
            }
            if h.syn && dir == Dir::HostToReal {
                self.opened += 1;
            }
            self.conns.insert(peer, Conn::default());
        }
        let Some(c) = self.conns.get_mut(&peer) else {
            return 0;
        };
        let half = match dir {
            Dir::HostToReal => &mut c.up,
            Dir::RealToHost => &mut c.down,
        };
        let mut seq = h.seq;
        if h.syn {
            half.syn(h.seq);
            seq = h.seq.wrapping_add(1);
        }
        let mut chunks = Vec::new();
        let gaps = half.segment(seq, payload, &mut chunks);
        out.extend(chunks.into_iter().map(|b| StreamEvent::Data(dir, b)));
        let closing = h.rst || (h.fin && dir == Dir::HostToReal);
        if h.fin {
            match dir {
                Dir::HostToReal => c.host_fin = true,
                Dir::RealToHost => c.real_fin = true,
            }
        }
        if closing && !c.closed {
            c.closed = true;
            out.push(StreamEvent::Closed);
        }
        if h.rst || (c.host_fin && c.real_fin) {
            self.conns.remove(&peer);
        }
        gaps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hdr(seq: u32, flags: &str) -> TcpHeader {
        TcpHeader {
            seq,
            syn: flags.contains('S'),
            fin: flags.contains('F'),
            rst: flags.contains('R'),
        }
    }

    const P: &str = "127.0.0.1:40000";

    fn run(
        s: &mut Streams,
        dir: Dir,
        seq: u32,
        flags: &str,
        data: &[u8],
    ) -> (Vec<StreamEvent>, u64) {
        let mut out = Vec::new();
        let g = s.segment(P.parse().unwrap(), dir, hdr(seq, flags), data, &mut out);
        (out, g)
    }

    fn data(evs: &[StreamEvent]) -> Vec<u8> {
        evs.iter()
            .filter_map(|e| match e {
                StreamEvent::Data(_, b) => Some(b.clone()),
                _ => None,
            })
            .flatten()
            .collect()
    }

    use Dir::{HostToReal as Up, RealToHost as Down};

    #[test]
    fn in_order_bytes_pass_once_and_retransmissions_and_overlaps_are_trimmed() {
        let mut s = Streams::default();
        let isn = u32::MAX - 3; // the sequence numbers wrap inside the stream
        assert_eq!(run(&mut s, Up, isn, "S", b""), (vec![], 0));
        let (e, _) = run(&mut s, Down, 1000, "SA", b"");
        assert!(e.is_empty());
        let mut got = Vec::new();
        got.extend(data(&run(&mut s, Up, isn.wrapping_add(1), "", b"hello").0));
        // The same segment again, then one that overlaps its end.
        got.extend(data(&run(&mut s, Up, isn.wrapping_add(1), "", b"hello").0));
        got.extend(data(
            &run(&mut s, Up, isn.wrapping_add(4), "", b"lo, world").0,
        ));
        assert_eq!(got, b"hello, world");
        assert_eq!(data(&run(&mut s, Down, 1001, "", b"reply").0), b"reply");
        assert_eq!(s.len(), 1);
    }

    #[test]
    fn segments_ahead_wait_for_the_bytes_before_them() {
        let mut s = Streams::default();
        run(&mut s, Up, 100, "S", b"");
        assert!(run(&mut s, Up, 107, "", b"CCC").0.is_empty());
        assert!(run(&mut s, Up, 104, "", b"BBB").0.is_empty());
        let (e, g) = run(&mut s, Up, 101, "", b"AAA");
        assert_eq!((data(&e), g), (b"AAABBBCCC".to_vec(), 0));
        // Held ones overlapping what came: trimmed.
        assert!(run(&mut s, Up, 112, "", b"EEE").0.is_empty());
        let (e, _) = run(&mut s, Up, 110, "", b"DDEE");
        assert_eq!(data(&e), b"DDEEE");
    }

    #[test]
    fn a_full_holding_gives_the_missing_bytes_up_as_a_gap() {
        let mut s = Streams::default();
        run(&mut s, Up, 0, "S", b"");
        // Byte 1..=10 never comes; 33 segments of one byte after it.
        let mut got = Vec::new();
        let mut gaps = 0;
        for k in 0..=MAX_HELD_SEGMENTS as u32 {
            let (e, g) = run(&mut s, Up, 11 + k, "", &[b'a' + (k % 26) as u8]);
            got.extend(data(&e));
            gaps += g;
        }
        assert_eq!(gaps, 1);
        assert_eq!(got.len(), MAX_HELD_SEGMENTS + 1);
        assert_eq!(got[0], b'a');
        // And on from there.
        let (e, _) = run(&mut s, Up, 11 + MAX_HELD_SEGMENTS as u32 + 1, "", b"!");
        assert_eq!(data(&e), b"!");
    }

    #[test]
    fn the_hosts_fin_or_an_rst_closes_once_and_a_new_syn_is_a_new_connection() {
        let mut s = Streams::default();
        run(&mut s, Up, 10, "S", b"");
        run(&mut s, Down, 50, "SA", b"");
        // The real side's FIN alone does not close the host's connection.
        let (e, _) = run(&mut s, Down, 51, "FA", b"bye");
        assert_eq!(e, vec![StreamEvent::Data(Down, b"bye".to_vec())]);
        // The host's FIN with its last bytes: the bytes, then Closed; both FINs: forgotten.
        let (e, _) = run(&mut s, Up, 11, "FA", b"end");
        assert_eq!(
            e,
            vec![StreamEvent::Data(Up, b"end".to_vec()), StreamEvent::Closed]
        );
        assert!(s.is_empty());
        // The last ACK of a forgotten connection follows nothing.
        assert!(run(&mut s, Up, 15, "A", b"").0.is_empty());
        assert!(s.is_empty());

        // A second connection from the same address, reset by the real side.
        run(&mut s, Up, 500, "S", b"");
        run(&mut s, Up, 500, "S", b""); // its SYN again: the same connection
        assert_eq!(data(&run(&mut s, Up, 501, "", b"x").0), b"x");
        assert_eq!(run(&mut s, Down, 0, "R", b"").0, vec![StreamEvent::Closed]);
        assert!(s.is_empty());
        // A new SYN while one is open: the old one is closed first.
        run(&mut s, Up, 900, "S", b"");
        run(&mut s, Up, 901, "", b"y");
        assert_eq!(run(&mut s, Up, 7000, "S", b"").0, vec![StreamEvent::Closed]);
        assert_eq!(data(&run(&mut s, Up, 7001, "", b"z").0), b"z");
    }

    #[test]
    fn a_stream_seen_without_its_syn_starts_at_its_first_bytes() {
        let mut s = Streams::default();
        assert_eq!(data(&run(&mut s, Down, 12345, "A", b"mid").0), b"mid");
        assert_eq!(data(&run(&mut s, Down, 12348, "A", b"dle").0), b"dle");
        assert_eq!(data(&run(&mut s, Down, 12345, "A", b"mid").0), b"");
    }
}
