//! Bodies of the fuzz targets in `fuzz/` (cargo-fuzz on nightly, or the stable replay binary
//! and test over the corpus). Every target is a plain function of `&[u8]` that must never
//! panic; the checks inside panic when an invariant breaks. Other dialects add targets the same
//! way: a function here (or in their module) driving their `Dialect` with [`drive_records`].
//!
//! Record format of the datagram target (also produced by [`encode_records`]):
//! `[op u8][len u16 LE][payload; len]`, repeated. `op & 3` is the peer (0..4), `op >> 2 & 3`
//! the kind: 0 datagram, 1 advance `len` ms and run due timeouts, 2 plant snapshot (the
//! fixture's; a payload of ≥ 48 bytes replaces the measured positions by 6 f64 LE), 3
//! shutdown. A truncated last record takes what is left.

use super::testkit::{fixture_dialect, fixture_info, fixture_plant, Input};
use super::{wire, VmpSettings};
use crate::{Dialect, Event, Instant, Peer, Stats, Transmit};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};

/// The i-th fuzz peer (10.0.0.(i+1):5000), over UDP or TCP.
pub fn fuzz_peer(i: u8, stream: bool) -> Peer {
    let a = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(10, 0, 0, 1 + (i & 3))), 5000);
    if stream {
        Peer::Tcp(a)
    } else {
        Peer::Udp(a)
    }
}

/// Everything a dialect produced, for comparisons and invariant checks.
#[derive(Debug, Default, PartialEq)]
pub struct Outputs {
    pub transmits: Vec<Transmit>,
    pub demands: Vec<Vec<f64>>,
    pub events: Vec<Event>,
    pub stats: Stats,
}

/// Drain a dialect into `out`.
pub fn drain(d: &mut dyn Dialect, out: &mut Outputs) {
    while let Some(t) = d.poll_transmit() {
        out.transmits.push(t);
    }
    while let Some(x) = d.poll_demand() {
        out.demands.push(x.targets);
    }
    while let Some(e) = d.poll_event() {
        out.events.push(e);
    }
    out.stats = d.stats();
}

/// Drive any dialect with records (see the module doc). `stream` selects TCP peers.
pub fn drive_records(d: &mut dyn Dialect, data: &[u8], stream: bool, out: &mut Outputs) {
    let mut now = Instant::ZERO;
    let mut rest = data;
    while let Some((&op, tail)) = rest.split_first() {
        let (len, tail) = match tail {
            [a, b, t @ ..] => (u16::from_le_bytes([*a, *b]) as usize, t),
            _ => (tail.len(), &tail[tail.len()..]),
        };
        let take = len.min(tail.len());
        let (payload, next) = tail.split_at(take);
        rest = next;
        let peer = fuzz_peer(op & 3, stream);
        match (op >> 2) & 3 {
            0 if stream => d.handle_stream(now, peer, payload),
            0 => d.handle_datagram(now, peer, payload),
            1 => {
                let target = now.add_nanos(len as u64 * 1_000_000);
                let mut guard = 0;
                while let Some(t) = d.poll_timeout() {
                    if t > target || guard > 100_000 {
                        break;
                    }
                    guard += 1;
                    now = t.max(now);
                    d.handle_timeout(now);
                    drain(d, out);
                }
                assert!(guard <= 100_000, "poll_timeout does not advance");
                now = target;
            }
            2 => {
                let mut p = fixture_plant();
                p.time = now.as_secs_f64();
                if payload.len() >= 48 {
                    p.measured = payload[..48]
                        .chunks(8)
                        .map(|c| {
                            let mut a = [0u8; 8];
                            a.copy_from_slice(c);
                            f64::from_le_bytes(a)
                        })
                        .collect();
                }
                d.handle_plant(now, &p);
            }
            _ => d.shutdown(now),
        }
        drain(d, out);
    }
}

/// Invariants of the vmp fixture's outputs: every transmit parses as a controller message,
/// every demand is finite and within the actuator limits.
pub fn check_vmp_outputs(out: &Outputs) {
    let info = fixture_info();
    for t in &out.transmits {
        let msg = if t.peer.is_stream() {
            let mut r = wire::Reassembler::new();
            let items = r.push(&t.payload);
            assert_eq!(items.len(), 1, "one framed message per transmit");
            assert_eq!(r.pending(), 0);
            match &items[0] {
                wire::Reassembled::Message(m) => m.clone(),
                other => panic!("bad framing {other:?}"),
            }
        } else {
            t.payload.clone()
        };
        let f = wire::parse(&msg);
        assert!(
            f.as_ref()
                .is_ok_and(|f| !f.message.msg_type().is_host_to_controller()),
            "controller sent an invalid message: {f:?}"
        );
    }
    for d in &out.demands {
        assert_eq!(d.len(), info.actuators.len());
        for (v, a) in d.iter().zip(&info.actuators) {
            assert!(
                v.is_finite() && *v >= a.min && *v <= a.max,
                "demand {d:?} out of limits"
            );
        }
    }
}

fn settings() -> VmpSettings {
    VmpSettings {
        engage_time_s: 0.05,
        park_time_s: 0.05,
        ..VmpSettings::default()
    }
}

/// Fuzz target `vmp_datagram`: records over UDP.
pub fn vmp_datagram(data: &[u8]) {
    let mut d = fixture_dialect(settings());
    let mut out = Outputs::default();
    drive_records(&mut d, data, false, &mut out);
    check_vmp_outputs(&out);
}

/// Fuzz target `vmp_stream`: `data[0]` picks a chunk size, the rest is one TCP byte stream.
/// Fed whole and fed in chunks, the outputs must be the same.
pub fn vmp_stream(data: &[u8]) {
    let Some((&seed, bytes)) = data.split_first() else {
        return;
    };
    let peer = fuzz_peer(0, true);
    let now = Instant::from_millis(1);
    let mut a = fixture_dialect(settings());
    a.handle_stream(now, peer, bytes);
    let mut oa = Outputs::default();
    drain(&mut a, &mut oa);
    let mut b = fixture_dialect(settings());
    let mut ob = Outputs::default();
    for chunk in bytes.chunks(seed as usize % 13 + 1) {
        b.handle_stream(now, peer, chunk);
    }
    drain(&mut b, &mut ob);
    assert_eq!(oa, ob, "chunking changed the result");
    check_vmp_outputs(&oa);
}

/// Encode vector inputs as datagram-target records (time steps kept; stream inputs skipped).
pub fn encode_records(inputs: &[Input]) -> Vec<u8> {
    let mut peers: Vec<Peer> = Vec::new();
    let mut out = Vec::new();
    let mut now_ms = 0u64;
    for i in inputs {
        match i {
            Input::Datagram(p, bytes) => {
                let idx = match peers.iter().position(|q| q == p) {
                    Some(k) => k,
                    None => {
                        peers.push(*p);
                        peers.len() - 1
                    }
                };
                out.push((idx & 3) as u8);
                out.extend_from_slice(&(bytes.len().min(u16::MAX as usize) as u16).to_le_bytes());
                out.extend_from_slice(&bytes[..bytes.len().min(u16::MAX as usize)]);
            }
            Input::At(ms) => {
                let dt = ms.saturating_sub(now_ms).min(u16::MAX as u64);
                now_ms = now_ms.max(*ms);
                out.push(1 << 2);
                out.extend_from_slice(&(dt as u16).to_le_bytes());
            }
            Input::Stream(..) => {}
        }
    }
    out
}

/// The stream-target seed of vector inputs: chunk byte 0, then every TCP byte in order, with
/// every datagram framed as a TCP message (so each vector gives a stream seed).
pub fn stream_seed(inputs: &[Input]) -> Option<Vec<u8>> {
    let mut out = vec![0u8];
    for i in inputs {
        match i {
            Input::Stream(_, b) => out.extend_from_slice(b),
            Input::Datagram(_, b) => out.extend_from_slice(&wire::frame_bytes(b)),
            Input::At(_) => {}
        }
    }
    (out.len() > 1).then_some(out)
}
