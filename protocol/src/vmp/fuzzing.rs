//! Bodies of the vmp fuzz targets in `fuzz/` (cargo-fuzz with libFuzzer, or the stable replay
//! binary and test over the corpus). The record format, [`Outputs`] and the driver are the
//! dialect-independent ones of [`crate::fuzzing`]; this module adds the vmp fixture's harness
//! and checks.
//!
//! Records of the datagram target (see [`crate::fuzzing`], also produced by
//! [`encode_records`]): `op & 3` is the peer (0..4, UDP, or TCP for the stream variant), kinds
//! 0 datagram, 1 advance `len` ms, 2 plant snapshot (the fixture's; a payload of ≥ 48 bytes
//! replaces the measured positions by 6 f64 LE), 3 shutdown.

use super::testkit::{fixture_dialect, fixture_info, fixture_plant, Input};
use super::{wire, VmpSettings};
use crate::fuzzing::{self as common, push_advance, push_input, Harness};
use crate::{Dialect, Instant, Peer, PlantState};

pub use crate::fuzzing::{drain, fuzz_peer, Outputs};

/// The vmp fixture's harness: peers [`fuzz_peer`] over UDP or TCP, the fixture plant,
/// control = shutdown.
struct VmpHarness {
    stream: bool,
    /// Bytes the stranger (UDP peer [`STRANGER`]) sent and was sent so far.
    stranger_in: usize,
    stranger_out: usize,
}

impl Harness for VmpHarness {
    type D = dyn Dialect;
    fn peer(&self, op: u8) -> Peer {
        fuzz_peer(op & 3, self.stream)
    }
    fn plant(&self, now: Instant, payload: &[u8]) -> PlantState {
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
        p
    }
    /// The stranger is never sent more bytes in all than it sent (vmp.md 2.1).
    fn check(
        &mut self,
        _d: &Self::D,
        _now: Instant,
        rec: &common::Record<'_>,
        step: &Outputs,
        _before: &crate::Stats,
    ) {
        let stranger = fuzz_peer(STRANGER, false);
        if rec.kind() == common::KIND_INPUT && self.peer(rec.op) == stranger {
            self.stranger_in += rec.payload.len();
        }
        for t in step.transmits.iter().filter(|t| t.peer == stranger) {
            self.stranger_out += t.payload.len();
        }
        assert!(
            self.stranger_out <= self.stranger_in,
            "an unproved source was sent {} bytes for {}",
            self.stranger_out,
            self.stranger_in
        );
    }
}

/// Drive any dialect with records (see the module doc) and the vmp fixture's plant. `stream`
/// selects TCP peers.
pub fn drive_records(
    d: &mut (dyn Dialect + 'static),
    data: &[u8],
    stream: bool,
    out: &mut Outputs,
) {
    let mut h = VmpHarness {
        stream,
        stranger_in: 0,
        stranger_out: 0,
    };
    common::drive_records(&mut h, d, data, out);
}

/// The datagram target's peers 0, 1 and 2 start with their address proved (so the fuzzer
/// reaches every state); peer 3 is a stranger that never can be (it would have to guess a
/// 64-bit token): everything it gets must be a 16-byte challenge or a 32-byte revision
/// notice (`error bad_version`, §2.2), never more bytes in all than it sent.
const STRANGER: u8 = 3;

/// Invariants of the vmp fixture's outputs: every transmit parses as a controller message,
/// every demand is finite and within the actuator limits; the stranger (UDP peer 3) gets
/// nothing but challenges and revision notices (the harness checks it is never sent more
/// bytes than it sent).
pub fn check_vmp_outputs(out: &Outputs) {
    let info = fixture_info();
    let stranger = fuzz_peer(STRANGER, false);
    for t in &out.transmits {
        if t.peer == stranger {
            let allowed = wire::parse(&t.payload).is_ok_and(|f| match f.message {
                wire::Message::Challenge { .. } => t.payload.len() == wire::challenge_field::LEN,
                wire::Message::Error(e) => e.code == wire::ErrorCode::BadVersion,
                _ => false,
            });
            assert!(
                allowed,
                "an unproved source got {} bytes: {:02x?}",
                t.payload.len(),
                t.payload
            );
        }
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
    common::check_demands_in_limits(&info, out);
}

fn settings() -> VmpSettings {
    VmpSettings {
        engage_time_s: 0.05,
        park_time_s: 0.05,
        validation_lifetime_ms: 3_600_000,
        ..VmpSettings::default()
    }
}

/// Fuzz target `vmp_datagram`: records over UDP.
pub fn vmp_datagram(data: &[u8]) {
    let mut d = fixture_dialect(settings());
    for k in 0..STRANGER {
        d.mark_proved(Instant::ZERO, fuzz_peer(k, false));
    }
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

/// Encode vector inputs as datagram-target records (time steps kept, each with its `len`
/// bytes as the format has them; stream inputs skipped).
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
                push_input(&mut out, (idx & 3) as u8, 0, bytes);
            }
            Input::At(ms) => {
                let dt = ms.saturating_sub(now_ms);
                now_ms = now_ms.max(*ms);
                push_advance(&mut out, dt);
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
