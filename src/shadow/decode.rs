//! The real controller's replies, decoded with the dialect's own wire code.
//!
//! - vmp: [`vw::parse`] of each datagram (TCP: each message the [`vw::Reassembler`] of that
//!   connection yields); a `Feedback` gives the pose, the actuator records (target in force,
//!   measured position, speed, effort), the state, the faults and the controller's simulated
//!   time. Other controller messages (challenge, description, error) are well-formed but carry
//!   no feedback.
//! - Moog 6DOF2000E: [`parse_feedback`]; in DOF (or MDA) mode its six floats are the pose in
//!   the Moog frame, converted to the vmp frame relative to home with the platform file's heave
//!   convention ([`moog_to_vmp`]); in length mode there is no pose (counted, no row).
//! - SMC3: the firmware's [`FrameParser`] on each stream; a `[A f t]` frame (and B, C) gives
//!   motor M's pot feedback / 4, turned into an angle with the model's scale at the middle of
//!   the 4 counts it stands for (4f + 1.5). A row is decoded
//!   once every actuator has reported a position, then at each position frame, the others
//!   held at their last value.

use std::collections::HashMap;

use vmp_protocol::moog::frame::moog_to_vmp;
use vmp_protocol::moog::wire::status;
use vmp_protocol::moog::{parse_feedback, MoogSettings};
use vmp_protocol::smc3::{FrameParser, MotorScale, Parsed, Reply};
use vmp_protocol::vmp::wire::{self as vw, Message, Reassembled};
use vmp_protocol::{Peer, Pose};

/// What one real feedback says (the fields its dialect carries).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    /// vmp: the controller's simulated time (feedback offset 36), s.
    pub sim_time: Option<f64>,
    /// vmp: the target in force per actuator.
    pub targets: Option<Vec<f64>>,
    /// Measured positions (vmp, SMC3), speeds and efforts (vmp).
    pub measured: Option<Vec<f64>>,
    pub speed: Option<Vec<f64>>,
    pub effort: Option<Vec<f64>>,
    /// vmp frame, relative to home (vmp, Moog).
    pub pose: Option<Pose>,
    /// The state code (on [`super::model::ModelDialect::state_code`]'s scale; SMC3: none, its
    /// frames carry no state) and fault bits.
    pub state: Option<u32>,
    pub faults: u32,
}

/// Counts of the real side's bytes that did not decode.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct DecodeCounts {
    /// Messages that carried a feedback.
    pub feedback: u64,
    /// Well-formed messages without a feedback (vmp challenges, descriptions, errors; SMC3
    /// replies to reads).
    pub other: u64,
    /// Datagrams, messages or frames that are not well-formed.
    pub undecodable: u64,
    /// Moog feedback in length mode (no pose to compare).
    pub length_mode: u64,
}

/// The decoder of one dialect, with its per-stream state.
pub enum Decoder {
    Vmp {
        streams: HashMap<Peer, vw::Reassembler>,
    },
    Moog {
        heave_neutral: f64,
    },
    Smc3 {
        streams: HashMap<Peer, FrameParser>,
        scale: Vec<MotorScale>,
        last: Vec<Option<f64>>,
    },
}

/// Streams a decoder keeps state for at most (further ones are decoded without history).
const MAX_STREAMS: usize = 1024;

impl Decoder {
    pub fn vmp() -> Decoder {
        Decoder::Vmp {
            streams: HashMap::new(),
        }
    }
    pub fn moog(s: &MoogSettings) -> Decoder {
        Decoder::Moog {
            heave_neutral: s.heave_neutral(),
        }
    }
    pub fn smc3(scale: &[MotorScale]) -> Decoder {
        Decoder::Smc3 {
            streams: HashMap::new(),
            scale: scale.to_vec(),
            last: vec![None; scale.len()],
        }
    }

    /// A host's stream closed: forget its reassembly state.
    pub fn closed(&mut self, peer: &Peer) {
        match self {
            Decoder::Vmp { streams } => {
                streams.remove(peer);
            }
            Decoder::Smc3 { streams, .. } => {
                streams.remove(peer);
            }
            Decoder::Moog { .. } => {}
        }
    }

    /// Decode bytes the real controller sent to `peer`; feedback goes to `out`.
    pub fn real_bytes(
        &mut self,
        peer: Peer,
        bytes: &[u8],
        counts: &mut DecodeCounts,
        out: &mut Vec<Observation>,
    ) {
        match self {
            Decoder::Vmp { streams } => {
                if !peer.is_stream() {
                    return vmp_message(bytes, counts, out);
                }
                if !streams.contains_key(&peer) && streams.len() >= MAX_STREAMS {
                    counts.undecodable += 1;
                    return;
                }
                let r = streams.entry(peer).or_default();
                for item in r.push(bytes) {
                    match item {
                        Reassembled::Message(m) => vmp_message(&m, counts, out),
                        Reassembled::TooLong { .. } => counts.undecodable += 1,
                    }
                }
            }
            Decoder::Moog { heave_neutral } => match parse_feedback(bytes) {
                Ok(f) => {
                    counts.feedback += 1;
                    let mode = f.status & status::MODE_MASK;
                    if mode == status::MODE_LENGTH {
                        counts.length_mode += 1;
                        return;
                    }
                    let d = f.values.map(f64::from);
                    out.push(Observation {
                        pose: Some(moog_to_vmp(&d, *heave_neutral)),
                        state: Some(f.status & status::STATE_MASK),
                        faults: f.faults,
                        ..Observation::default()
                    });
                }
                Err(_) => counts.undecodable += 1,
            },
            Decoder::Smc3 {
                streams,
                scale,
                last,
            } => {
                if !streams.contains_key(&peer) && streams.len() >= MAX_STREAMS {
                    counts.undecodable += 1;
                    return;
                }
                let parser = streams.entry(peer).or_default();
                for &b in bytes {
                    let body = match parser.push(b) {
                        None => continue,
                        Some(Parsed::Dropped(_)) => {
                            counts.undecodable += 1;
                            continue;
                        }
                        Some(Parsed::Frame(body)) => body,
                    };
                    let frame = [b'[', body[0], body[1], body[2], b']'];
                    match Reply::parse(&frame) {
                        Ok(Reply::Position {
                            motor, feedback, ..
                        }) => {
                            let i = motor.index();
                            let (Some(sc), Some(slot)) = (scale.get(i), last.get_mut(i)) else {
                                counts.other += 1;
                                continue;
                            };
                            *slot = Some(sc.angle(f64::from(feedback) * 4.0 + 1.5));
                            counts.feedback += 1;
                            if let Some(m) = last.iter().copied().collect::<Option<Vec<f64>>>() {
                                out.push(Observation {
                                    measured: Some(m),
                                    ..Observation::default()
                                });
                            }
                        }
                        Ok(_) => counts.other += 1,
                        Err(_) => counts.undecodable += 1,
                    }
                }
            }
        }
    }
}

fn vmp_message(bytes: &[u8], counts: &mut DecodeCounts, out: &mut Vec<Observation>) {
    match vw::parse(bytes) {
        Ok(frame) => match frame.message {
            Message::Feedback(f) => {
                counts.feedback += 1;
                let a = &f.actuators;
                out.push(Observation {
                    sim_time: Some(f.sim_time),
                    targets: Some(a.iter().map(|x| x.target).collect()),
                    measured: Some(a.iter().map(|x| x.position).collect()),
                    speed: Some(a.iter().map(|x| x.speed).collect()),
                    effort: Some(a.iter().map(|x| x.effort).collect()),
                    pose: Some(f.pose),
                    state: Some(u32::from(u8::from(f.state))),
                    faults: f.faults,
                });
            }
            _ => counts.other += 1,
        },
        Err(_) => counts.undecodable += 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_from_the_real_side_is_counted_not_decoded() {
        let mut counts = DecodeCounts::default();
        let mut out = Vec::new();
        let peer = Peer::Udp("127.0.0.1:9".parse().unwrap());
        for d in [Decoder::vmp(), Decoder::moog(&MoogSettings::default())].iter_mut() {
            d.real_bytes(peer, b"\xff\x00garbage", &mut counts, &mut out);
            d.real_bytes(peer, &[], &mut counts, &mut out);
        }
        assert_eq!(counts.undecodable, 4);
        assert!(out.is_empty());
        let mut d = Decoder::smc3(&[MotorScale {
            at_0: -1.0,
            at_1023: 1.0,
        }]);
        let tcp = Peer::Tcp("127.0.0.1:9".parse().unwrap());
        let mut c = DecodeCounts::default();
        d.real_bytes(tcp, b"[A\x80\x80x", &mut c, &mut out);
        assert_eq!(c.undecodable, 1);
        // A position frame split over two reads, after the broken one.
        d.real_bytes(tcp, b"[A\x80", &mut c, &mut out);
        d.real_bytes(tcp, b"\x10]", &mut c, &mut out);
        assert_eq!(out.len(), 1);
        let m = out[0].measured.clone().unwrap();
        let want = -1.0 + (128.0 * 4.0 + 1.5) / 1023.0 * 2.0;
        assert!((m[0] - want).abs() < 1e-12, "{m:?}");
    }

    #[test]
    fn moog_feedback_decodes_to_the_vmp_frame() {
        let s = MoogSettings::default();
        let mut d = Decoder::moog(&s);
        let mut fb = vmp_protocol::moog::Feedback {
            faults: 0,
            io: 0,
            status: 3 | status::MODE_DOF,
            values: [0.0; 6],
            spare: 0,
        };
        // Heave at neutral, 1 cm lateral (Moog y right → vmp y left).
        fb.values[vmp_protocol::moog::wire::dof::HEAVE] = s.heave_neutral() as f32;
        fb.values[vmp_protocol::moog::wire::dof::LATERAL] = 0.01;
        let mut counts = DecodeCounts::default();
        let mut out = Vec::new();
        let peer = Peer::Udp("127.0.0.1:9".parse().unwrap());
        d.real_bytes(peer, &fb.to_bytes(), &mut counts, &mut out);
        assert_eq!(out.len(), 1);
        let p = out[0].pose.unwrap();
        assert!(p[2].abs() < 1e-7 && (p[1] + 0.01).abs() < 1e-7, "{p:?}");
        assert_eq!(out[0].state, Some(3));
    }
}
