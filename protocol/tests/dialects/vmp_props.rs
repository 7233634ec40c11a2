//! Property tests of the vmp dialect: no input panics, emit → parse round trips for every
//! message, and TCP framing is independent of how the stream is split.

use proptest::prelude::*;
use vmp_protocol::vmp::fuzzing::{self, drain, fuzz_peer, Outputs};
use vmp_protocol::vmp::testkit::fixture_dialect;
use vmp_protocol::vmp::wire::{
    self, ActuatorDescription, ActuatorFeedback, Description, ErrorCode, ErrorReply, Feedback,
    Frame, KindCode, Message, Reassembled, Reassembler, WireState,
};
use vmp_protocol::vmp::VmpSettings;
use vmp_protocol::{Dialect, Instant};

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e6f64..1e6,
        Just(0.0),
        Just(-0.0),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE)
    ]
}

fn arr<const N: usize>() -> impl Strategy<Value = [f64; N]> {
    prop::collection::vec(finite(), N).prop_map(|v| {
        let mut a = [0.0; N];
        a.copy_from_slice(&v);
        a
    })
}

/// Any description (names within the 255-byte limit), with or without the sensing point.
fn description() -> impl Strategy<Value = Description> {
    let desc_act = (any::<u8>(), arr::<6>()).prop_map(|(k, v)| ActuatorDescription {
        kind: KindCode::from(k),
        min: v[0],
        max: v[1],
        max_speed: v[2],
        max_effort: v[3],
        neutral: v[4],
        park: v[5],
    });
    (
        (
            any::<u32>(),
            any::<u64>(),
            any::<u8>(),
            any::<u8>(),
            any::<u32>(),
        ),
        (arr::<3>(), arr::<3>(), arr::<12>(), arr::<6>()),
        "\\PC{0,80}",
        prop::collection::vec(desc_act, 0..=64),
        prop::option::of(arr::<3>()),
    )
        .prop_map(
            |((es, et, dof, fa, wd), (rates, steps, reach, park), name, acts, sensor)| {
                let mut r = [[0.0; 2]; 6];
                for (i, x) in r.iter_mut().enumerate() {
                    *x = [reach[2 * i], reach[2 * i + 1]];
                }
                // Names longer than 255 bytes are cut on emit; keep them within the limit here.
                let mut name = name;
                while name.len() > 255 {
                    name.pop();
                }
                Description {
                    echo_seq: es,
                    echo_time: et,
                    dof,
                    free_axes: fa,
                    controller_rate_hz: rates[0],
                    command_rate_hz: rates[1],
                    stream_max_hz: rates[2],
                    watchdog_ms: wd,
                    max_step: steps[0],
                    max_step_linear: steps[1],
                    max_step_angular: steps[2],
                    reach: r,
                    park_pose: park,
                    name,
                    actuators: acts,
                    sensor_position: sensor,
                    // Revision 4's field, only after the sensing point; with and without.
                    validation_lifetime_ms: sensor.and((wd % 2 == 0).then_some(wd / 2 + 100)),
                }
            },
        )
}

fn message() -> impl Strategy<Value = Message> {
    let fb_act = (finite(), finite(), finite(), finite(), any::<u8>()).prop_map(
        |(target, position, speed, effort, flags)| ActuatorFeedback {
            target,
            position,
            speed,
            effort,
            flags,
        },
    );
    let feedback = (
        (
            any::<u32>(),
            any::<u64>(),
            any::<u8>(),
            any::<u8>(),
            any::<u32>(),
            finite(),
        ),
        (arr::<6>(), arr::<6>(), arr::<3>(), arr::<3>()),
        prop::collection::vec(fb_act, 0..=64),
    )
        .prop_map(|((es, et, st, fl, fa, t), (p, tw, sf, av), acts)| {
            Message::Feedback(Feedback {
                echo_seq: es,
                echo_time: et,
                state: WireState::from(st),
                flags: fl,
                faults: fa,
                sim_time: t,
                pose: p,
                twist: tw,
                specific_force: sf,
                angular_velocity: av,
                actuators: acts,
            })
        });
    let description = description().prop_map(Message::Description);
    let error = (
        any::<u32>(),
        any::<u64>(),
        any::<u8>(),
        any::<u8>(),
        any::<u16>(),
    )
        .prop_map(|(es, et, c, r, a)| {
            Message::Error(ErrorReply {
                echo_seq: es,
                echo_time: et,
                code: ErrorCode::from(c),
                refers_to: r,
                arg: a,
            })
        });
    prop_oneof![
        prop::collection::vec(finite(), 0..=64).prop_map(Message::Targets),
        arr::<6>().prop_map(Message::Pose),
        Just(Message::Engage),
        Just(Message::Park),
        Just(Message::Reset),
        any::<u16>().prop_map(|rate_hz| Message::Subscribe { rate_hz }),
        Just(Message::Unsubscribe),
        Just(Message::Describe),
        Just(Message::Poll),
        any::<u64>().prop_map(|token| Message::Validate { token }),
        feedback,
        description,
        error,
        (any::<u32>(), any::<u64>())
            .prop_map(|(echo_seq, token)| Message::Challenge { echo_seq, token }),
    ]
}

/// A host message the fixture controller may see: valid types with arbitrary values.
fn host_message() -> impl Strategy<Value = Vec<u8>> {
    let body = prop_oneof![
        prop::collection::vec(-0.2f64..0.2, 6).prop_map(Message::Targets),
        arr::<6>().prop_map(|p| Message::Pose(p.map(|v| v * 1e-7))),
        Just(Message::Engage),
        Just(Message::Park),
        Just(Message::Reset),
        (0u16..600).prop_map(|rate_hz| Message::Subscribe { rate_hz }),
        Just(Message::Unsubscribe),
        Just(Message::Describe),
        Just(Message::Poll),
        any::<u64>().prop_map(|token| Message::Validate { token }),
    ];
    (any::<u32>(), any::<u64>(), body).prop_map(|(s, t, m)| Frame::new(s, t, m).emit())
}

fn run_stream(chunks: &[&[u8]]) -> Outputs {
    let mut d = fixture_dialect(VmpSettings::default());
    let peer = fuzz_peer(2, true);
    for (i, c) in chunks.iter().enumerate() {
        d.handle_stream(Instant::from_millis(i as u64 / 1000), peer, c);
    }
    let mut out = Outputs::default();
    drain(&mut d, &mut out);
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn emit_parse_round_trip(seq in any::<u32>(), time in any::<u64>(), m in message()) {
        // A challenge's header fields are its echo and token (vmp.md 5.4).
        let f = match m {
            Message::Challenge { echo_seq, token } => Frame::new(echo_seq, token, m),
            m => Frame::new(seq, time, m),
        };
        let bytes = f.emit();
        prop_assert_eq!(bytes.len(), f.buffer_len());
        let back = wire::parse(&bytes);
        prop_assert_eq!(back.as_ref(), Ok(&f));
        // And through TCP framing.
        let mut r = Reassembler::new();
        prop_assert_eq!(r.push(&f.emit_framed()), vec![Reassembled::Message(bytes)]);
    }

    /// The description grows only at its end (vmp.md 5.2): revision 4 is revision 2 (the first
    /// plus the sensing point) plus the proof's lifetime, every earlier field at its old
    /// offset; a first- or second-revision description parses without the later fields;
    /// bytes a later revision appends are ignored; a description cut inside the sensing point
    /// or the lifetime is refused.
    #[test]
    fn a_description_grows_only_at_its_end(
        d in description(),
        lifetime in 100u32..3_600_000,
        tail in prop::collection::vec(any::<u8>(), 1..40),
    ) {
        let now = Description {
            sensor_position: Some(d.sensor_position.unwrap_or([0.25, -0.125, 0.75])),
            validation_lifetime_ms: Some(lifetime),
            ..d.clone()
        };
        let second = Description { validation_lifetime_ms: None, ..now.clone() };
        let first = Description { sensor_position: None, validation_lifetime_ms: None, ..d };
        let emit = |d: &Description| Frame::new(1, 2, Message::Description(d.clone())).emit();
        let (now_bytes, second_bytes, first_bytes) = (emit(&now), emit(&second), emit(&first));
        let f = wire::description_field::SENSOR_LEN;
        let l = wire::description_field::LIFETIME_LEN;
        prop_assert_eq!(second_bytes.len(), first_bytes.len() + f);
        prop_assert_eq!(now_bytes.len(), second_bytes.len() + l);
        prop_assert_eq!(&now_bytes[..second_bytes.len()], &second_bytes[..]);
        prop_assert_eq!(&second_bytes[..first_bytes.len()], &first_bytes[..]);
        let body = |b: &[u8]| wire::parse(b).map(|f| f.message);
        prop_assert_eq!(body(&first_bytes), Ok(Message::Description(first)));
        prop_assert_eq!(body(&second_bytes), Ok(Message::Description(second)));
        let mut longer = now_bytes.clone();
        longer.extend_from_slice(&tail);
        prop_assert_eq!(body(&longer), Ok(Message::Description(now)));
        for (full, cuts) in [(&second_bytes, 1..f), (&now_bytes, 1..l)] {
            for cut in cuts {
                let short = &full[..full.len() - cut];
                prop_assert_eq!(
                    body(short),
                    Err(wire::DecodeError::BadLength {
                        code: 0x82,
                        expected: full.len(),
                        got: short.len(),
                    })
                );
            }
        }
    }

    #[test]
    fn any_bytes_as_datagrams_never_panic(data in prop::collection::vec(any::<u8>(), 0..600)) {
        fuzzing::vmp_datagram(&data);
    }

    #[test]
    fn any_bytes_as_one_datagram_never_panic(data in prop::collection::vec(any::<u8>(), 0..300)) {
        let mut d = fixture_dialect(VmpSettings::default());
        d.handle_datagram(Instant::ZERO, fuzz_peer(0, false), &data);
        let mut out = Outputs::default();
        drain(&mut d, &mut out);
        fuzzing::check_vmp_outputs(&out);
        prop_assert_eq!(out.stats.packets_in, 1);
    }

    #[test]
    fn any_bytes_as_stream_never_panic(data in prop::collection::vec(any::<u8>(), 0..600)) {
        fuzzing::vmp_stream(&data);
    }

    #[test]
    fn valid_message_sequences_keep_invariants(
        msgs in prop::collection::vec((0u8..4, 0u16..30, host_message()), 0..40)
    ) {
        // Records: peer, then a time advance, then the message.
        let mut rec = Vec::new();
        for (peer, dt, m) in msgs {
            rec.push(1 << 2);
            rec.extend_from_slice(&dt.to_le_bytes());
            rec.push(peer);
            rec.extend_from_slice(&(m.len() as u16).to_le_bytes());
            rec.extend_from_slice(&m);
        }
        fuzzing::vmp_datagram(&rec);
    }

    #[test]
    fn stream_split_anywhere_same_as_whole(msgs in prop::collection::vec(host_message(), 1..6)) {
        let mut stream = Vec::new();
        for m in &msgs {
            stream.extend_from_slice(&wire::frame_bytes(m));
        }
        let whole = run_stream(&[&stream]);
        prop_assert_eq!(whole.stats.packets_in, msgs.len() as u64);
        for i in 0..=stream.len() {
            let (a, b) = stream.split_at(i);
            prop_assert_eq!(&run_stream(&[a, b]), &whole, "split at {}", i);
        }
        let bytes: Vec<&[u8]> = stream.chunks(1).collect();
        prop_assert_eq!(&run_stream(&bytes), &whole);
    }
}

/// The byte-by-byte reassembler holds at most one incomplete frame.
#[test]
fn reassembler_is_bounded() {
    let mut r = Reassembler::new();
    let big = vec![0u8; wire::MAX_MESSAGE_LEN];
    let framed = wire::frame_bytes(&big);
    assert!(r.push(&framed[..framed.len() - 1]).is_empty());
    assert_eq!(r.pending(), framed.len() - 1);
    assert_eq!(r.push(&framed[framed.len() - 1..]).len(), 1);
    assert_eq!(r.pending(), 0);
    // One byte over the limit poisons the stream for good.
    let items = r.push(&((wire::MAX_MESSAGE_LEN + 1) as u16).to_le_bytes());
    assert!(matches!(
        items[..],
        [Reassembled::TooLong { len: 8193, .. }]
    ));
    assert!(r.is_poisoned());
    assert!(r.push(&wire::frame_bytes(&[1, 2, 3])).is_empty());
    assert_eq!(r.pending(), 0);
}
