//! Bad input: a `--real` that cannot be resolved or opened, a transport the dialect does not
//! speak, a real controller that sends garbage or goes silent.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::{moog_config, read_report, Proc};
use crate::serve_common::{command, tmpdir, vmp, NEUTRAL, NEW_POSITION};

/// `vmp shadow ARGS…` that must refuse to start: its stderr.
fn refused(args: &[&str]) -> String {
    let out = vmp()
        .arg("shadow")
        .args(args)
        .output()
        .expect("vmp shadow runs");
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn a_real_that_cannot_be_resolved_or_opened_or_spoken_is_refused() {
    let dir = tmpdir("shadow-refused");
    let moog = moog_config(&dir, "moog.toml", None);
    let m = moog.to_str().expect("utf-8");
    let err = refused(&["--config", m, "--real", "no port here"]);
    assert!(err.contains("cannot resolve"), "{err}");
    let err = refused(&["--config", m, "--real", "300.1.2.3:991"]);
    assert!(err.contains("cannot resolve"), "{err}");
    // A device path for a network dialect.
    let err = refused(&["--config", m, "--real", "/dev/ttyUSB9"]);
    assert!(err.contains("smc3"), "{err}");
    // A device that is not there.
    let smc3 = super::serial::smc3_config(&dir, "smc3.toml", "tty");
    let s = smc3.to_str().expect("utf-8");
    let err = refused(&["--config", s, "--real", "/nonexistent/ttyUSB0"]);
    assert!(err.contains("cannot open the real device"), "{err}");
    // A listen address that is not one.
    let err = refused(&["--config", m, "--real", "127.0.0.1:9", "--listen", "here"]);
    assert!(err.contains("--listen"), "{err}");
    // An unknown dialect: the platform file's own error, with its line.
    let text = std::fs::read_to_string(&moog).expect("read");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        text.replace("dialect = \"moog-6dof2000e\"", "dialect = \"moog-9000\""),
    )
    .expect("write");
    let err = refused(&[
        "--config",
        bad.to_str().expect("utf-8"),
        "--real",
        "127.0.0.1:9",
    ]);
    assert!(
        err.contains("bad.toml:") && err.contains("dialect"),
        "{err}"
    );
}

/// A stand-in for a real base that answers every datagram with garbage, except for
/// `quiet` after the `after`-th datagram, when it answers nothing.
fn garbage_real(after: u64, quiet: Duration, stop: Arc<AtomicBool>) -> std::net::SocketAddr {
    let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .expect("timeout");
    let addr = sock.local_addr().expect("addr");
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        let mut k = 0u64;
        let mut quiet_since: Option<Instant> = None;
        while !stop.load(Ordering::Relaxed) {
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                continue;
            };
            k += 1;
            if k == after {
                quiet_since = Some(Instant::now());
            }
            if quiet_since.is_some_and(|q| q.elapsed() < quiet) {
                continue;
            }
            // 40 bytes that are no feedback (a wrong length), and a short one.
            let reply: Vec<u8> = if k % 2 == 0 {
                (0..n as u8).map(|b| b ^ 0x5a).collect()
            } else {
                b"\xffgarbage".to_vec()
            };
            let _ = sock.send_to(&reply, from);
        }
    });
    addr
}

#[test]
fn a_real_side_that_sends_garbage_then_goes_silent_is_reported_and_relayed_unchanged() {
    let dir = tmpdir("shadow-silent");
    let cfg = moog_config(&dir, "moog.toml", None);
    let stop = Arc::new(AtomicBool::new(false));
    let real = garbage_real(20, Duration::from_millis(1800), stop.clone());
    let rep = dir.join("silent.json");
    let shadow = Proc::shadow(
        &cfg,
        &real.to_string(),
        &[
            "--listen",
            "127.0.0.1:0",
            "--report",
            rep.to_str().expect("utf-8"),
        ],
        &["udp"],
    );
    let host = UdpSocket::bind("127.0.0.1:0").expect("bind");
    host.connect(shadow.udp.expect("udp")).expect("connect");
    host.set_read_timeout(Some(Duration::from_millis(15)))
        .expect("timeout");
    let t0 = Instant::now();
    let (mut got, mut sent) = (Vec::new(), 0u64);
    let mut buf = [0u8; 2048];
    // 50 Hz for 3.5 s: 20 answered, ~1.8 s of silence, then answered again; one datagram of
    // garbage from the host too.
    let mut k = 0u64;
    while t0.elapsed() < Duration::from_millis(3500) {
        let bytes = if k == 3 {
            b"host garbage".to_vec()
        } else {
            command(NEW_POSITION, NEUTRAL).to_vec()
        };
        host.send(&bytes).expect("send");
        sent += 1;
        if let Ok(n) = host.recv(&mut buf) {
            got.push(buf[..n].to_vec());
        }
        k += 1;
        crate::serve_common::pace(t0, k - 1, 50.0);
    }
    let (status, _, err) = shadow.stop();
    stop.store(true, Ordering::Relaxed);
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // The garbage reached the host unchanged.
    assert!(got.iter().any(|g| g == b"\xffgarbage"), "{got:?}");
    let r = read_report(&rep);
    assert_eq!(r["relay"]["host_chunks"].as_u64(), Some(sent), "{r:#}");
    assert!(
        r["real_decoded"]["undecodable"].as_u64().unwrap_or(0) >= 20,
        "{r:#}"
    );
    assert_eq!(r["real_decoded"]["feedback"].as_u64(), Some(0), "{r:#}");
    assert!(r["host_undecodable"].as_u64().unwrap_or(0) >= 1, "{r:#}");
    assert_eq!(r["silent"], true, "{r:#}");
    let silent: Vec<&serde_json::Value> = r["episodes"]
        .as_array()
        .expect("episodes")
        .iter()
        .filter(|e| e["kind"] == "silent")
        .collect();
    assert_eq!(silent.len(), 1, "{r:#}");
    let (from, to) = (
        silent[0]["from_s"].as_f64().expect("from"),
        silent[0]["to_s"].as_f64().expect("it ended"),
    );
    // The 20th datagram went at about 0.4 s; the base answered again 1.8 s later.
    assert!(from > 0.2 && from < 1.5, "{r:#}");
    assert!(to - from > 1.0 && to - from < 3.0, "{r:#}");
    assert!(err.contains("no reply from the real controller"), "{err}");
    assert!(err.contains("REAL SILENT since"), "{err}");
    // Nothing decoded: the report says so instead of a table.
    assert!(r["compare_error"].is_string(), "{r:#}");
}
