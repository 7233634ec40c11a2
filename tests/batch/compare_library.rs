//! `vmp::batch::compare` through its library API: the figures on signals whose answer is known
//! in closed form.

use std::f64::consts::PI;

use vmp::batch::compare::{compare, CompareError, CompareOptions};
use vmp::recording::Recording;

/// A smooth multi-sine (0.31, 0.73 and 1.9 Hz), peak-to-peak about 2.8.
fn s(t: f64) -> f64 {
    0.8 * (2.0 * PI * 0.31 * t).sin()
        + 0.5 * (2.0 * PI * 0.73 * t + 0.4).sin()
        + 0.2 * (2.0 * PI * 1.9 * t + 1.1).sin()
}

/// Upper bound of |s''|: Σ amplitude · ω².
fn s2_max() -> f64 {
    [(0.8, 0.31), (0.5, 0.73), (0.2, 1.9)]
        .iter()
        .map(|(a, f): &(f64, f64)| a * (2.0 * PI * f).powi(2))
        .sum()
}

/// `rate` Hz from 0 to `duration` s; times computed as k / rate so that different rates share
/// bit-identical times where they coincide.
fn times(rate: f64, duration: f64) -> Vec<f64> {
    let n = (duration * rate).round() as usize;
    (0..=n).map(|k| k as f64 / rate).collect()
}

fn recording(names: &[&str], t: Vec<f64>, f: impl Fn(usize, f64) -> f64) -> Recording {
    let columns = (0..names.len())
        .map(|c| t.iter().map(|&x| f(c, x)).collect())
        .collect();
    Recording::new(names.iter().map(|n| n.to_string()).collect(), t, columns).unwrap()
}

#[test]
fn a_recording_against_itself_is_zero_everywhere() {
    let a = recording(&["p", "q", "tau1"], times(1000.0, 10.0), |c, t| {
        s(t + c as f64)
            + if c == 2 {
                10.0 * ((t * 1e3).round() % 2.0)
            } else {
                0.0
            }
    });
    let r = compare(&a, &a, &CompareOptions::default()).unwrap();
    assert_eq!(r.channels.len(), 3);
    for c in &r.channels {
        assert_eq!(c.nrmse_pct, Some(0.0), "{}", c.name);
        assert_eq!(c.max_abs_diff, 0.0);
        assert_eq!(c.offset, 0.0);
        let d = c.delay.unwrap();
        assert_eq!(d.seconds, 0.0, "{}", c.name);
        assert!((d.correlation - 1.0).abs() < 1e-12);
        assert!(!d.at_limit);
    }
    assert_eq!(r.channels[2].smoothing_s, Some(0.010));
    assert_eq!(r.channels[0].smoothing_s, None);
    assert_eq!(r.worst, Some(0));
    assert_eq!(r.overlap.samples, 10_001);
}

/// B(t) = A(t − 37 ms) + 0.05.
///
/// Delay tolerance: at 1 kHz 37 ms is a whole lag and the correlation peak is symmetric, so
/// only rounding moves it (1 µs allowed). At 100 Hz it is 3.7 samples and the parabola's bias
/// for this spectrum is about Δ²·E[ω⁴]/E[ω²]/12 ≈ 6e-4 samples (≈ 6 µs); 100 µs allowed.
/// The offset is 0.05 plus the mean of s(t − d) − s(t) over the overlap, computed here from s.
#[test]
fn known_delay_and_offset_are_reported() {
    let d = 0.037;
    let c0 = 0.05;
    for (rate, tol) in [(1000.0, 1e-6), (100.0, 1e-4)] {
        let t = times(rate, 20.0);
        let a = recording(&["p"], t.clone(), |_, t| s(t));
        let b = recording(&["p"], t.clone(), |_, t| s(t - d) + c0);
        let r = compare(&a, &b, &CompareOptions::default()).unwrap();
        let ch = &r.channels[0];
        let delay = ch.delay.unwrap();
        assert!(
            (delay.seconds - d).abs() < tol,
            "{rate} Hz: delay {} vs {d}",
            delay.seconds
        );
        assert!(delay.correlation > 0.9999 && !delay.at_limit);
        let expected_offset = c0 + t.iter().map(|&x| s(x - d) - s(x)).sum::<f64>() / t.len() as f64;
        assert!(
            (ch.offset - expected_offset).abs() < 1e-12,
            "{} vs {expected_offset}",
            ch.offset
        );
        // The other way round the delay changes sign.
        let r = compare(&b, &a, &CompareOptions::default()).unwrap();
        let back = r.channels[0].delay.unwrap().seconds;
        assert!((back + d).abs() < tol, "{rate} Hz: reverse delay {back}");
    }
}

/// A at 1 kHz and B at 100 Hz of the same signal: the only difference is B's linear
/// interpolation, at most Δ²/8·max|s''| = 5.3e-4 for Δ = 10 ms, i.e. < 0.02 % of the range.
#[test]
fn different_sample_rates_give_near_zero() {
    let bound = 0.01_f64.powi(2) / 8.0 * s2_max();
    let fine = recording(&["p"], times(1000.0, 20.0), |_, t| s(t));
    let coarse = recording(&["p"], times(100.0, 20.0), |_, t| s(t));

    let r = compare(&fine, &coarse, &CompareOptions::default()).unwrap();
    let c = &r.channels[0];
    assert!(c.max_abs_diff <= bound, "{} > {bound}", c.max_abs_diff);
    assert!(c.nrmse_pct.unwrap() < 100.0 * bound / c.peak_to_peak_a);
    assert!(c.nrmse_pct.unwrap() < 0.02);
    assert!(c.offset.abs() <= bound);
    assert!(c.delay.unwrap().seconds.abs() < 1e-4, "{:?}", c.delay);

    // A coarse, B fine: B is sampled exactly at A's times, nothing is left.
    let r = compare(&coarse, &fine, &CompareOptions::default()).unwrap();
    assert_eq!(r.channels[0].nrmse_pct, Some(0.0));
    assert_eq!(r.overlap.samples, 2001);
}

#[test]
fn nrmse_of_a_known_error() {
    // p = sin(2πt) over whole periods, B adds 0.04·sin(2π·5t): RMS 0.04/√2 over range 2.
    let t = times(1000.0, 10.0);
    let a = recording(&["p"], t.clone(), |_, t| (2.0 * PI * t).sin());
    let b = recording(&["p"], t, |_, t| {
        (2.0 * PI * t).sin() + 0.04 * (2.0 * PI * 5.0 * t).sin()
    });
    let r = compare(&a, &b, &CompareOptions::default()).unwrap();
    let c = &r.channels[0];
    // Σ sin²(10π k/1000) over k = 0..=10000 is 5000 (50 whole periods; the last sample is 0).
    let expected = 100.0 * 0.04 * (5000.0_f64 / 10001.0).sqrt() / 2.0;
    assert!((c.nrmse_pct.unwrap() - expected).abs() < 1e-9, "{c:?}");
    assert!((c.max_abs_diff - 0.04).abs() < 1e-12);
    // At one of the peaks of |0.04 sin(10πt)| (they are all equal up to rounding).
    let at = (0.04 * (2.0 * PI * 5.0 * c.max_abs_diff_t).sin()).abs();
    assert!(at > 0.04 - 1e-9, "{}", c.max_abs_diff_t);
}

#[test]
fn flat_channels_are_not_scored_and_never_worst() {
    let t = times(100.0, 5.0);
    let a = recording(&["x", "p", "yaw"], t.clone(), |c, t| match c {
        0 => 0.0,
        1 => s(t),
        _ => 1e-18 * t,
    });
    let b = recording(&["x", "p", "yaw"], t, |c, t| match c {
        0 => 0.3,
        1 => s(t) + 0.01,
        _ => 0.0,
    });
    let r = compare(&a, &b, &CompareOptions::default()).unwrap();
    let x = r.channel("x").unwrap();
    assert!(x.is_flat() && x.delay.is_none());
    assert!((x.offset - 0.3).abs() < 1e-15 && (x.max_abs_diff - 0.3).abs() < 1e-15);
    assert!(r.channel("yaw").unwrap().is_flat());
    assert_eq!(r.worst_channel().unwrap().name, "p");

    // Only flat channels: no worst.
    let opts = CompareOptions {
        channels: Some(vec!["x".into(), "yaw".into()]),
        ..CompareOptions::default()
    };
    assert_eq!(compare(&a, &b, &opts).unwrap().worst, None);
}

/// Torque chatter of ±10 N·m tick to tick in A only: the default 10 ms average on `tau*`
/// removes it; without smoothing it dominates the NRMSE.
#[test]
fn torque_chatter_is_smoothed_by_default() {
    let t = times(1000.0, 10.0);
    let clean = |t: f64| 50.0 * s(t);
    let a = recording(&["tau1", "theta1"], t.clone(), |c, x| {
        let k = (x * 1e3).round() as i64;
        if c == 0 {
            clean(x) + if k % 2 == 0 { 10.0 } else { -10.0 }
        } else {
            s(x)
        }
    });
    let b = recording(
        &["tau1", "theta1"],
        t,
        |c, x| if c == 0 { clean(x) } else { s(x) },
    );
    let smoothed = compare(&a, &b, &CompareOptions::default()).unwrap();
    let raw = compare(
        &a,
        &b,
        &CompareOptions {
            smooth_channels: vec!["none".into()],
            ..CompareOptions::default()
        },
    )
    .unwrap();
    let ps = smoothed.channel("tau1").unwrap().nrmse_pct.unwrap();
    let pr = raw.channel("tau1").unwrap().nrmse_pct.unwrap();
    // Raw: RMS ≈ 10 over a range of ≈ 140 + 20.
    assert!(pr > 5.0, "{pr}");
    // Smoothed: the window shrinks to nothing at the two end samples, which keep their ±10;
    // everywhere else a whole number of ticks on either side averages the chatter to 0.
    let ptp = smoothed.channel("tau1").unwrap().peak_to_peak_a;
    let edges_only = 100.0 * (2.0 * 100.0 / 10_001.0_f64).sqrt() / ptp;
    assert!(
        (ps - edges_only).abs() < 1e-3 * edges_only,
        "{ps} vs {edges_only}"
    );
    assert_eq!(smoothed.channel("theta1").unwrap().smoothing_s, None);
    // Smoothing every channel with `*` leaves identical channels identical.
    let all = compare(
        &a,
        &b,
        &CompareOptions {
            smooth_channels: vec!["*".into()],
            ..CompareOptions::default()
        },
    )
    .unwrap();
    assert_eq!(all.channel("theta1").unwrap().nrmse_pct, Some(0.0));
}

#[test]
fn channel_selection_and_unmatched_names() {
    let t = times(100.0, 2.0);
    let a = recording(&["theta1", "theta2", "z", "flags"], t.clone(), |c, t| {
        s(t + c as f64)
    });
    let b = recording(&["z", "theta2", "theta1", "host_x"], t, |c, t| {
        s(t + [2.0, 1.0, 0.0, 9.0][c])
    });
    let r = compare(&a, &b, &CompareOptions::default()).unwrap();
    let names: Vec<&str> = r.channels.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["theta1", "theta2", "z"]);
    assert!(r.channels.iter().all(|c| c.nrmse_pct == Some(0.0)));
    assert_eq!(r.only_in_a, ["flags"]);
    assert_eq!(r.only_in_b, ["host_x"]);

    let only = |p: &[&str]| CompareOptions {
        channels: Some(p.iter().map(|s| s.to_string()).collect()),
        ..CompareOptions::default()
    };
    let r = compare(&a, &b, &only(&["theta*"])).unwrap();
    assert_eq!(r.channels.len(), 2);
    match compare(&a, &b, &only(&["flags"])) {
        Err(CompareError::UnknownChannel {
            missing_in: "B", ..
        }) => {}
        other => panic!("{other:?}"),
    }
    match compare(&a, &b, &only(&["nope"])) {
        Err(e @ CompareError::UnknownChannel { .. }) => {
            assert!(e.to_string().contains("`nope`"), "{e}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn recordings_that_cannot_be_compared() {
    let a = recording(&["p"], times(100.0, 1.0), |_, t| s(t));
    let later = recording(
        &["p"],
        times(100.0, 1.0).iter().map(|t| t + 5.0).collect(),
        |_, t| s(t),
    );
    assert!(matches!(
        compare(&a, &later, &CompareOptions::default()),
        Err(CompareError::NoOverlap { .. })
    ));
    let other = recording(&["q"], times(100.0, 1.0), |_, t| s(t));
    assert!(matches!(
        compare(&a, &other, &CompareOptions::default()),
        Err(CompareError::NoCommonChannels { .. })
    ));
    // Public fields let a caller break the invariants; compare says so instead of panicking.
    let mut broken = a.clone();
    broken.columns[0].pop();
    assert!(matches!(
        compare(&a, &broken, &CompareOptions::default()),
        Err(CompareError::BadRecording { which: "B", .. })
    ));
    let bad = CompareOptions {
        max_delay_s: f64::NAN,
        ..CompareOptions::default()
    };
    assert!(matches!(
        compare(&a, &a, &bad),
        Err(CompareError::InvalidOption(_))
    ));
}

/// Overlap: B covers only the middle of A; only A's samples inside count.
#[test]
fn only_the_overlap_counts() {
    let a = recording(&["p"], times(100.0, 10.0), |_, t| s(t));
    let b = recording(
        &["p"],
        times(1000.0, 4.0).iter().map(|t| t + 3.0005).collect(),
        |_, t| s(t),
    );
    let r = compare(&a, &b, &CompareOptions::default()).unwrap();
    assert_eq!(r.overlap.t_start, 3.0005);
    // A's samples 3.01 ..= 7.00.
    assert_eq!(r.overlap.samples, 400);
    assert!(r.channels[0].nrmse_pct.unwrap() < 0.01);
}

#[test]
fn same_input_same_output() {
    let a = recording(&["p", "tau1"], times(1000.0, 5.0), |c, t| s(t + c as f64));
    let b = recording(&["p", "tau1"], times(250.0, 5.0), |c, t| {
        s(t - 0.011 + c as f64) * 1.01
    });
    let one = compare(&a, &b, &CompareOptions::default()).unwrap();
    let two = compare(&a, &b, &CompareOptions::default()).unwrap();
    assert_eq!(format!("{one:?}"), format!("{two:?}"));
}
