//! What the output-string dialect shows an observer of its host's frames
//! (`Dialect::decoded`, the live view's axes): each axis's number on the wire, its value and
//! what it commands after reversal and dead band, the frames' rate, and its counters in words.

use vmp_protocol::output_string::fuzzing::fixture_dialect;
use vmp_protocol::output_string::{AxisMap, OutputStringSettings, OutputType, PoseAxis};
use vmp_protocol::{Dialect, Instant, Peer};

#[test]
fn the_decoded_axes_and_the_frame_rate_follow_the_frames() {
    let settings = OutputStringSettings {
        template: Some("X<Axis1a>,<Axis2a>;".into()),
        bits: Some(12),
        output: Some(OutputType::Decimal),
        period_ms: 10.0,
        axes: vec![
            AxisMap {
                channel: "Axis1a".into(),
                actuator: Some(1),
                pose: None,
                ends: None,
                range: None,
                reverse: false,
                dead_band: 0.0,
            },
            AxisMap {
                channel: "Axis2a".into(),
                actuator: Some(2),
                pose: None,
                ends: None,
                range: None,
                reverse: true,
                dead_band: 0.0,
            },
        ],
        ..OutputStringSettings::default()
    };
    let mut d = fixture_dialect(settings, 2).expect("settings");
    let before = d.decoded().expect("the output-string dialect decodes");
    assert_eq!(before.axes.len(), 2);
    assert!(before.axes[0].raw.is_nan() && before.axes[0].value.is_nan());
    // 12 bits: centre 2047, +1 at 4095 (2047 + 2048); a value of +0.5 is 3071.
    for k in 0..11u64 {
        let (a, b) = if k < 10 { (2047, 2047) } else { (3071, 1023) };
        let frame = format!("X{a},{b};");
        // Every 10 ms but one interval of 14 ms: the jitter is not zero.
        let ms = 10 * k + if k >= 5 { 4 } else { 0 };
        d.handle_stream(
            Instant::from_millis(100 + ms),
            Peer::Serial(0),
            frame.as_bytes(),
        );
        while d.poll_event().is_some() {}
        while d.poll_demand().is_some() {}
    }
    let v = d.decoded().expect("decoded");
    let (a1, a2) = (&v.axes[0], &v.axes[1]);
    assert_eq!(
        (a1.channel.as_str(), a2.channel.as_str()),
        ("Axis1a", "Axis2a")
    );
    assert_eq!(
        (a1.meaning, a1.index, a1.name.as_str()),
        ("actuator", 1, "actuator 1")
    );
    assert_eq!(a1.raw, 3071.0);
    assert!((a1.value - 0.5).abs() < 1e-9, "{a1:?}");
    // The fixture's actuators travel ±1 rad about 0: half the travel is 0.5 rad.
    assert!((a1.fraction - 0.5).abs() < 1e-9 && (a1.target - 0.5).abs() < 1e-9);
    // 1023 is −(2047 − 1023)/2047; reversed, that much the other way.
    let v2 = -(2047.0 - 1023.0) / 2047.0;
    assert_eq!(a2.raw, 1023.0);
    assert!(
        (a2.value - v2).abs() < 1e-9 && (a2.fraction + v2).abs() < 1e-9,
        "{a2:?}"
    );
    assert_eq!(v.intervals, 10);
    // Ten intervals over 104 ms.
    assert!((v.rate_hz - 1000.0 / 10.4).abs() < 1e-6, "{}", v.rate_hz);
    assert!(v.jitter_ms > 1.0 && v.max_interval_ms == 14.0, "{v:?}");
    assert_eq!(v.period_ms, 10.0);
    let count = |name: &str| v.counters.iter().find(|c| c.0 == name).map(|c| c.1);
    assert_eq!(count("frames decoded"), Some(11));
    assert_eq!(count("frames applied"), Some(11));
    assert_eq!(count("frames that began and broke"), Some(0));
    assert!(
        v.counters.iter().all(|(n, _)| !n.contains('_')),
        "words, not names"
    );
}

#[test]
fn a_pose_axis_is_named_and_scaled_by_its_range() {
    let settings = OutputStringSettings {
        template: Some("X<Axis1a>;".into()),
        bits: Some(12),
        output: Some(OutputType::Decimal),
        axes: vec![AxisMap {
            channel: "Axis1a".into(),
            actuator: None,
            pose: Some(PoseAxis::Heave),
            ends: None,
            range: Some([-0.04, 0.08]),
            reverse: false,
            dead_band: 0.5,
        }],
        ..OutputStringSettings::default()
    };
    let mut d = fixture_dialect(settings, 3).expect("settings");
    // +0.75: beyond the dead band of 0.5, half of the rest, so half of +0.08 m.
    d.handle_stream(Instant::from_millis(5), Peer::Serial(0), b"X3583;");
    let a = &d.decoded().expect("decoded").axes[0];
    assert_eq!((a.meaning, a.index, a.name.as_str()), ("pose", 2, "heave"));
    assert!((a.value - 0.75).abs() < 1e-9, "{a:?}");
    assert!(
        (a.fraction - 0.5).abs() < 1e-9 && (a.target - 0.04).abs() < 1e-9,
        "{a:?}"
    );
}
