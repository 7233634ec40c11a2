//! `vmp serve` with the output-string dialect (protocol/output-string.md): the shipped seat
//! mover (config/output-string-2dof.toml) driven over its pseudo-terminal, TCP and UDP at once,
//! and the shipped T3R3 on nullCAT (config/t3r3-nullcat.toml) over UDP. The frames are written
//! here from the facts of the format (the number for v at 10 or 16 bits), not by the crate;
//! the targets reached are read from the `--record` file.

use crate::serve_common;

use serve_common::{root, tmpdir, Daemon};
use std::io::Write;
use std::net::{TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The number for v ∈ [−1, 1] at `bits` (not 14), rounded half to even.
pub fn number(v: f64, bits: u32) -> u64 {
    let half = (1u64 << (bits - 1)) as f64;
    let r = if v > 0.0 {
        v * half + half - 1.0
    } else {
        (half - 1.0) * (1.0 + v)
    };
    r.round_ties_even() as u64
}

/// The SMC3-style frame `[A…][B…]` for two values, 10-bit binary.
fn seat_frame(a: f64, b: f64) -> Vec<u8> {
    let mut f = b"[A".to_vec();
    f.extend_from_slice(&(number(a, 10) as u16).to_be_bytes());
    f.extend_from_slice(b"][B");
    f.extend_from_slice(&(number(b, 10) as u16).to_be_bytes());
    f.push(b']');
    f
}

/// A shipped file with its `[server]` made test-unique: the given replacements, metrics off.
fn shipped(file: &str, dir: &Path, swaps: &[(&str, String)]) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("config").join(file)).expect("config");
    for (from, to) in swaps {
        assert!(text.contains(from), "{file}: `{from}` changed");
        text = text.replace(from, to);
    }
    text = text.replace("[server]\n", "[server]\nmetrics_interval_s = 0.0\n");
    let path = dir.join(file);
    std::fs::write(&path, text).expect("write config");
    path
}

/// The recording's rows as (targets, measured) of `n` actuators.
fn recording(path: &Path, n: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let text = std::fs::read_to_string(path).expect("recording");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: String| head.iter().position(|h| *h == name).expect("column");
    let t: Vec<usize> = (1..=n).map(|i| col(format!("target{i}"))).collect();
    let m: Vec<usize> = (1..=n).map(|i| col(format!("theta{i}"))).collect();
    lines
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            (
                t.iter().map(|&i| v[i]).collect(),
                m.iter().map(|&i| v[i]).collect(),
            )
        })
        .collect()
}

/// Some row holds `want` as its targets and, by the last such row, every actuator is within
/// `tol` of its target.
fn reached(rows: &[(Vec<f64>, Vec<f64>)], want: &[f64], tol: f64, what: &str) {
    let held: Vec<_> = rows
        .iter()
        .filter(|(t, _)| t.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9))
        .collect();
    let (_, m) = held
        .last()
        .unwrap_or_else(|| panic!("{what}: the targets {want:?} never took effect"));
    for (k, (x, w)) in m.iter().zip(want).enumerate() {
        assert!(
            (x - w).abs() <= tol,
            "{what}: actuator {} at {x}, target {w}",
            k + 1
        );
    }
}

fn send_for(secs: f64, period: Duration, mut send: impl FnMut()) {
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs_f64() < secs {
        send();
        std::thread::sleep(period);
    }
}

/// The seat mover over its pty, then TCP, then UDP (each host commands once the previous has
/// been silent for the watchdog): every transport's targets are reached; garbage and a torn
/// frame between them move nothing and are in the conformance report.
#[test]
fn the_seat_mover_follows_the_string_over_pty_tcp_and_udp() {
    let dir = tmpdir("output-string-seat");
    let link = dir.join("seat-tty");
    let config = shipped(
        "output-string-2dof.toml",
        &dir,
        &[
            (
                "serial = [\"/tmp/vmp-output-string\"]",
                format!("serial = [\"{}\"]", link.display()),
            ),
            (
                "tcp = [\"127.0.0.1:7420\"]",
                "tcp = [\"127.0.0.1:0\"]".into(),
            ),
            (
                "udp = [\"127.0.0.1:7420\"]",
                "udp = [\"127.0.0.1:0\"]".into(),
            ),
            ("http = \"127.0.0.1:7480\"", "http = \"off\"".into()),
            ("watchdog_ms = 1000", "watchdog_ms = 200".into()),
        ],
    );
    let rec = dir.join("rec.csv");
    let report = dir.join("report.json");
    let d = Daemon::start_streams(
        &config,
        &[
            "--record",
            rec.to_str().expect("path"),
            "--conformance-report",
            report.to_str().expect("path"),
        ],
    );
    let serial = d.serial.clone().expect("serial link");
    let tcp = d.tcp.expect("tcp");
    // The platform's limits: ±75° (docs in the config), so a target is v × 1.309 rad.
    let end = 75f64.to_radians();
    let tick = Duration::from_millis(10);

    let mut pty = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&serial)
        .expect("open the pty");
    // 64 kB of garbage first: nothing moves.
    let mut x: u32 = 7;
    let garbage: Vec<u8> = (0..65_536)
        .map(|_| {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (x >> 16) as u8
        })
        .collect();
    pty.write_all(&garbage).expect("write garbage");
    let f = seat_frame(0.3, -0.2);
    // A torn frame, then the string at 100 Hz.
    pty.write_all(&f[..6]).expect("write");
    send_for(1.2, tick, || pty.write_all(&f).expect("write frame"));
    std::thread::sleep(Duration::from_millis(400));

    let mut conn = TcpStream::connect(tcp).expect("connect");
    let g = seat_frame(-0.25, 0.2);
    send_for(1.2, tick, || conn.write_all(&g).expect("write frame"));
    std::thread::sleep(Duration::from_millis(400));

    let udp = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let h = seat_frame(0.1, 0.3);
    send_for(1.2, tick, || {
        udp.send_to(&h, d.udp).expect("send");
    });

    d.signal(libc::SIGTERM);
    let (st, err) = d.wait(Duration::from_secs(30));
    assert!(st.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    let rows = recording(&rec, 2);
    // Before the first good frame the targets are the power-up ones: the garbage moved nothing.
    let first = rows
        .iter()
        .position(|(t, _)| (t[0] - 0.3 * end).abs() < 1e-2)
        .expect("the pty's targets");
    assert!(
        rows[..first].iter().all(|(t, _)| t == &rows[0].0),
        "something moved the targets before the first good frame"
    );
    // The values the wire carries: v = (n − 511)/512 above the centre, −(511 − n)/511 below.
    let v = |a: f64| {
        let n = number(a, 10) as f64;
        if n > 511.0 {
            (n - 511.0) / 512.0
        } else {
            -(511.0 - n) / 511.0
        }
    };
    let tol = 0.5f64.to_radians();
    reached(&rows, &[v(0.3) * end, v(-0.2) * end], tol, "pty");
    reached(&rows, &[v(-0.25) * end, v(0.2) * end], tol, "tcp");
    reached(&rows, &[v(0.1) * end, v(0.3) * end], tol, "udp");

    let report = std::fs::read_to_string(&report).expect("report");
    assert!(report.contains("output-string.malformed-frame"), "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The T3R3 on nullCAT's text lines over UDP: all six cranks reach their targets; a line with
/// a value beyond what 16 bits hold is refused and in the conformance report.
#[test]
fn the_t3r3_follows_nullcat_lines_over_udp() {
    let dir = tmpdir("output-string-nullcat");
    let config = shipped(
        "t3r3-nullcat.toml",
        &dir,
        &[
            (
                "udp = [\"127.0.0.1:4444\"]",
                "udp = [\"127.0.0.1:0\"]".into(),
            ),
            ("http = \"127.0.0.1:7480\"", "http = \"off\"".into()),
        ],
    );
    let rec = dir.join("rec.csv");
    let report = dir.join("report.json");
    let d = Daemon::start(
        &config,
        &[
            "--record",
            rec.to_str().expect("path"),
            "--conformance-report",
            report.to_str().expect("path"),
        ],
    );
    let udp = UdpSocket::bind("127.0.0.1:0").expect("bind");
    // Every crank the same: a pure heave, which the closed chain can follow.
    let vals = [0.1; 6];
    let line = |vals: &[f64]| {
        let mut s = "NULLCAT".to_string();
        for &v in vals {
            s.push_str(&format!(",{}", number(v, 16)));
        }
        s.push('\n');
        s
    };
    let l = line(&vals);
    udp.send_to(b"NULLCAT,70000,0,0,0,0,0\n", d.udp)
        .expect("send");
    send_for(1.5, Duration::from_millis(10), || {
        udp.send_to(l.as_bytes(), d.udp).expect("send");
    });
    d.signal(libc::SIGTERM);
    let (st, err) = d.wait(Duration::from_secs(30));
    assert!(st.success(), "{err}");

    // The T3R3's cranks: ±75° travel, home 0 (config/t3r3.toml).
    let end = 75f64.to_radians();
    let v = |a: f64| {
        let n = number(a, 16) as f64;
        if n > 32767.0 {
            (n - 32767.0) / 32768.0
        } else {
            -(32767.0 - n) / 32767.0
        }
    };
    let want: Vec<f64> = vals.iter().map(|&a| v(a) * end).collect();
    reached(&recording(&rec, 6), &want, 0.5f64.to_radians(), "nullcat");
    let report = std::fs::read_to_string(&report).expect("report");
    assert!(report.contains("output-string.out-of-range"), "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}
