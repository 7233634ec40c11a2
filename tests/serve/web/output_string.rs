//! The live view of an output-string session: the shipped T3R3 on nullCAT
//! (config/t3r3-nullcat.toml) over UDP, its live feed and page while a host sends lines. The
//! feed carries each axis as decoded (its channel, the number on the wire, the value and what
//! it commands), the frame rate against the configured period, and the string's counters in
//! words; a page opened late draws the history the daemon kept.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use super::browser::shot;
use super::cdp::{browser_or_skip, Browser};
use super::daemon::json;
use super::fake::get;
use crate::serve_common::{root, tmpdir, Daemon};
use crate::serve_output_string::number as wire_number;

/// nullCAT's number for v: 16 bits, centre 32767.
fn number(v: f64) -> u64 {
    wire_number(v, 16)
}

#[test]
fn the_live_feed_shows_the_decoded_axes_and_the_frame_rate() {
    let dir = tmpdir("live-output-string");
    let mut text =
        std::fs::read_to_string(root().join("config/t3r3-nullcat.toml")).expect("config");
    for (from, to) in [
        ("udp = [\"127.0.0.1:4444\"]", "udp = [\"127.0.0.1:0\"]"),
        ("http = \"127.0.0.1:7480\"", "http = \"127.0.0.1:0\""),
        ("[server]\n", "[server]\nmetrics_interval_s = 0.0\n"),
    ] {
        assert!(
            text.contains(from),
            "config/t3r3-nullcat.toml: `{from}` changed"
        );
        text = text.replace(from, to);
    }
    let cfg = dir.join("t3r3-nullcat.toml");
    std::fs::write(&cfg, text).expect("write config");
    let d = Daemon::start_live(&cfg, &[]);
    let http = d.http.expect("listening http");
    let udp = UdpSocket::bind("127.0.0.1:0").expect("bind");

    // A pure heave (every crank 0.1 of its travel, which the closed chain follows), a line
    // every 20 ms: 50 frames/s against the 10 ms the file configures.
    let v = 0.1;
    let line = format!("NULLCAT{}\n", format!(",{}", number(v)).repeat(6));
    let t0 = Instant::now();
    let mut sent = 0u32;
    while t0.elapsed() < Duration::from_millis(1500) {
        udp.send_to(line.as_bytes(), d.udp).expect("send");
        sent += 1;
        let next = Duration::from_millis(20) * sent;
        std::thread::sleep(next.saturating_sub(t0.elapsed()));
    }
    let sent_hz = f64::from(sent - 1) / t0.elapsed().as_secs_f64();
    // The feed hands over every 50 ms: wait for the last frames to be in it.
    std::thread::sleep(Duration::from_millis(200));
    let snap = json(http, "/api/snapshot");
    let dec = &snap["status"]["decoded"];
    let axes = dec["axes"].as_array().expect("decoded axes");
    assert_eq!(axes.len(), 6, "{dec}");
    let value = (number(v) as f64 - 32767.0) / 32768.0;
    for (k, a) in axes.iter().enumerate() {
        assert_eq!(a["channel"], format!("Axis{}a", k + 1), "{a}");
        assert_eq!(a["name"], format!("actuator {}", k + 1), "{a}");
        assert_eq!(a["raw"].as_f64(), Some(number(v) as f64), "{a}");
        assert!(
            (a["value"].as_f64().unwrap_or(f64::NAN) - value).abs() < 1e-9,
            "{a}"
        );
        // Crank k's travel is ±75° about home: the target is that fraction of it.
        let target = value * 75f64.to_radians();
        assert!(
            (a["target"].as_f64().unwrap_or(f64::NAN) - target).abs() < 1e-9,
            "{a}"
        );
    }
    let rate = dec["rate_hz"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (rate - sent_hz).abs() < 0.15 * sent_hz,
        "measured {rate} frames/s, sent {sent_hz}: {dec}"
    );
    assert_eq!(dec["period_ms"].as_f64(), Some(10.0), "{dec}");
    let counters: Vec<(String, u64)> =
        serde_json::from_value(dec["counters"].clone()).expect("counters");
    let count = |name: &str| counters.iter().find(|c| c.0 == name).map(|c| c.1);
    assert_eq!(
        count("frames decoded"),
        Some(u64::from(sent)),
        "{counters:?}"
    );
    assert_eq!(
        count("frames that began and broke"),
        Some(0),
        "{counters:?}"
    );

    // The history a page opened now draws: frames sampled at 10 Hz, in order, a second of
    // them at least.
    let history = json(http, "/api/history");
    let t: Vec<f64> = history
        .as_array()
        .expect("frames")
        .iter()
        .filter_map(|f| f["t"].as_f64())
        .collect();
    assert!(t.len() >= 10, "{} frames of history", t.len());
    assert!(t.windows(2).all(|w| w[0] < w[1]), "{t:?}");
    assert!(t[t.len() - 1] - t[0] > 1.0, "{t:?}");
    // The page names the daemon's counters in words, with /metrics' help.
    let scene = json(http, "/api/describe");
    let names = scene["counters"].as_array().expect("counter names");
    let overruns = names
        .iter()
        .find(|c| c["key"] == "overruns")
        .expect("overruns");
    assert!(
        overruns["label"].as_str().is_some_and(|l| l.contains(' ')),
        "{overruns}"
    );
    let metrics = get(http, "/metrics").body;
    let help = overruns["help"].as_str().unwrap_or("?");
    assert!(
        metrics.contains(&format!("# HELP vmp_overruns_total {help}")),
        "{help}"
    );

    if let Some(exe) = browser_or_skip("the_live_feed_shows_the_decoded_axes_and_the_frame_rate") {
        let mut b = Browser::launch(&exe, 1400, 900);
        b.open(&format!("http://{http}/"));
        b.wait_for(
            "document.querySelectorAll('#axes tbody tr').length === 6 && \
             document.getElementById('framerate').textContent.includes('frames/s')",
            Duration::from_secs(20),
            "the decoded axes on the page",
        );
        let row = b.eval("document.querySelector('#axes tbody tr').textContent");
        let row = row.as_str().unwrap_or_default();
        assert!(
            row.starts_with("Axis1a") && row.contains("actuator 1 at"),
            "{row}"
        );
        let counters = b.eval("document.getElementById('input-counters').textContent");
        assert!(
            counters
                .as_str()
                .is_some_and(|c| c.contains("frames decoded")),
            "{counters}"
        );
        b.screenshot(&shot("web-output-string.png"));
    }
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait(Duration::from_secs(30));
    assert!(status.success(), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
