//! SMC3 through a pseudo-terminal: the shadow publishes a pty in front of a "real" serial
//! device (here a `vmp serve` smc3 daemon's pty).

use std::path::{Path, PathBuf};

use crate::serve_common::root;

/// config/smc3-2dof.toml with its pty link in `dir` (named `link`), TCP on port 0, no live
/// view.
pub fn smc3_config(dir: &Path, name: &str, link: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/smc3-2dof.toml")).expect("smc3");
    let serial = "serial = [\"/tmp/vmp-smc3\"]";
    let tcp = "tcp = [\"127.0.0.1:7410\"]";
    let http = "http = \"127.0.0.1:7480\"";
    assert!(text.contains(serial) && text.contains(tcp) && text.contains(http));
    let text = text
        .replace(
            serial,
            &format!("serial = [\"{}\"]", dir.join(link).display()),
        )
        .replace(tcp, "tcp = [\"127.0.0.1:0\"]\nmetrics_interval_s = 0.0")
        .replace(http, "http = \"off\"");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write config");
    path
}

use std::fs::File;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::OpenOptionsExt;
use std::time::{Duration, Instant};

use super::{read_report, Proc};
use crate::serve_common::tmpdir;

/// Open a pseudo-terminal's path as a host opens its serial port (non-blocking reads).
pub(super) fn open_port(path: &Path) -> File {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(path)
        .unwrap_or_else(|e| panic!("open {}: {e}", path.display()))
}

/// `n` bytes from `port` within 5 s.
pub(super) fn read_n(port: &mut File, n: usize) -> Vec<u8> {
    let t0 = Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 256];
    while out.len() < n {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "only {out:?} of {n} bytes"
        );
        let want = (n - out.len()).min(buf.len());
        match port.read(&mut buf[..want]) {
            Ok(k) => out.extend_from_slice(&buf[..k]),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    out
}

pub(super) fn ask(port: &mut File, frame: &[u8]) -> Vec<u8> {
    port.write_all(frame).expect("write");
    read_n(port, 5)
}

#[test]
fn smc3_through_the_shadows_pseudo_terminal_gets_the_daemons_bytes_and_is_recorded() {
    let dir = tmpdir("shadow-smc3-pty");
    let cfg = smc3_config(&dir, "smc3.toml", "real-tty");
    let daemon = Proc::serve(&cfg, &["tcp", "serial"]);
    let (real_link, _) = daemon.serial.clone().expect("the daemon's pty");
    let link = dir.join("shadow-tty");
    let rec = dir.join("smc3.csv");
    let rep = dir.join("smc3.json");
    let shadow = Proc::shadow(
        &cfg,
        real_link.to_str().expect("utf-8"),
        &[
            "--listen",
            link.to_str().expect("utf-8"),
            "--record",
            rec.to_str().expect("utf-8"),
            "--report",
            rep.to_str().expect("utf-8"),
        ],
        &["serial"],
    );
    let (announced, slave) = shadow.serial.clone().expect("the shadow's pty");
    assert_eq!(announced, link);
    assert_eq!(std::fs::read_link(&link).expect("a symlink"), slave);

    let mut port = open_port(&link);
    assert_eq!(ask(&mut port, b"[ver]"), b"[v\x00\x46]");
    // Stored values: the same bytes as the daemon gives over its own TCP port.
    let mut direct = TcpStream::connect(daemon.tcp.expect("tcp")).expect("connect");
    direct
        .set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    for q in [&b"[rdD]"[..], b"[rdE]", b"[rdS]", b"[rdY]"] {
        let through = ask(&mut port, q);
        direct.write_all(q).expect("write");
        let mut d = [0u8; 5];
        direct.read_exact(&mut d).expect("5 bytes");
        assert_eq!(through, d, "{q:?}");
    }
    // Both positions once, then motor 1 monitored for a second: a row per [A f t].
    for q in [&b"[rdA]"[..], b"[rdB]"] {
        let r = ask(&mut port, q);
        assert_eq!((r[0], r[1], r[4]), (b'[', q[3], b']'), "{r:?}");
    }
    // Both motors moving (a 0.5 Hz sine of ±120 counts about the centre) and both read, at
    // 50 Hz, as a host polls them; then motor 1's monitoring stream for a moment (one motor
    // reported: no rows of its own).
    let t0 = Instant::now();
    for k in 0..80u64 {
        let x = (k as f64 / 50.0 * 0.5 * std::f64::consts::TAU).sin();
        for (m, sign) in [(b'A', 1.0), (b'B', -1.0)] {
            let c = (512.0 + sign * 120.0 * x).round() as u16;
            let [hi, lo] = c.to_be_bytes();
            port.write_all(&[b'[', m, hi, lo, b']']).expect("write");
        }
        port.write_all(b"[rdA][rdB]").expect("write");
        let r = read_n(&mut port, 10);
        assert_eq!((r[1], r[6]), (b'A', b'B'), "{r:?}");
        crate::serve_common::pace(t0, k, 50.0);
    }
    port.write_all(b"[mo1]").expect("write");
    let stream = read_n(&mut port, 4 * 10);
    port.write_all(b"[mo0]").expect("write");
    assert!(stream.chunks(5).all(|f| f[0] == b'[' && f[4] == b']'));
    std::thread::sleep(Duration::from_millis(100));
    drop(port);
    let (status, out, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.contains("thetam1"), "{out}");

    let r = read_report(&rep);
    assert_eq!(r["dialect"], "smc3");
    // One row per poll (the two replies of one poll arrive together: one time).
    assert!(r["rows"].as_u64().unwrap_or(0) >= 60, "{r:#}");
    assert_eq!(r["real_decoded"]["undecodable"], 0, "{r:#}");
    let real = crate::common::Table::read(&rec);
    let model = crate::common::Table::read(&dir.join("smc3.model.csv"));
    assert_eq!(
        real.names.join(","),
        "t,target1,target2,thetam1,thetam2",
        "the contract's SMC3 columns"
    );
    assert_eq!(real.rows.len(), model.rows.len());
    super::deviation::check_recording_reads(&rec, &cfg, "thetam1");
    // The real positions (pot counts / 4) against the model's: within the 4 counts a
    // reply's byte stands for (0.0127 rad on this scale) and what the motors move in a few
    // ms (the model's sample is the one at the reply's arrival).
    for (a, b) in real.rows.iter().zip(&model.rows) {
        assert_eq!(a[0], b[0]);
        for c in 3..5 {
            assert!((a[c] - b[c]).abs() < 0.05, "{a:?} {b:?}");
        }
    }
    let moved = real
        .rows
        .iter()
        .map(|r| r[3])
        .fold(f64::NEG_INFINITY, f64::max)
        - real.rows.iter().map(|r| r[3]).fold(f64::INFINITY, f64::min);
    assert!(moved > 0.1, "motor 1 moved {moved} rad");
}
