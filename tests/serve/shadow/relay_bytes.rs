//! Every byte passes unchanged both ways: host → shadow → spy → daemon, and the host gets
//! exactly what the daemon sent, in order (Moog UDP, vmp UDP and TCP, SMC3 TCP).

use std::io::{Read, Write};
use std::net::{TcpStream, UdpSocket};
use std::time::Duration;

use vmp_protocol::vmp::wire::{self as vw, Frame, Message};

use super::{moog_config, vmp_config, Proc, Spy};
use crate::serve_common::{command, tmpdir, NEUTRAL, NEW_POSITION};

/// Until `done` says so or `secs` pass (the spy logs a moment after it forwards).
pub(super) fn settle(secs: f64, done: impl Fn() -> bool) {
    let t0 = std::time::Instant::now();
    while !done() && t0.elapsed().as_secs_f64() < secs {
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub(super) fn udp_host(server: std::net::SocketAddr) -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.connect(server).expect("connect");
    s.set_read_timeout(Some(Duration::from_millis(500)))
        .expect("timeout");
    s
}

pub(super) fn recv(s: &UdpSocket) -> Option<Vec<u8>> {
    let mut buf = [0u8; 9000];
    s.recv(&mut buf).ok().map(|n| buf[..n].to_vec())
}

#[test]
fn moog_udp_bytes_pass_unchanged_both_ways() {
    moog_udp_bytes("shadow-moog-bytes", &[]);
}

/// The same with the relay polling its sockets in a loop on one CPU.
#[test]
fn moog_udp_bytes_pass_unchanged_with_busy_polling() {
    let cpu = super::tuning::a_cpu().to_string();
    moog_udp_bytes("shadow-moog-bytes-busy", &["--busy-poll", "--cpu", &cpu]);
}

fn moog_udp_bytes(name: &str, extra: &[&str]) {
    let dir = tmpdir(name);
    let cfg = moog_config(&dir, "moog.toml", None);
    let daemon = Proc::serve(&cfg, &["udp"]);
    let spy = Spy::udp(daemon.udp.expect("udp"));
    let mut args = vec!["--listen", "127.0.0.1:0", "--quiet"];
    args.extend_from_slice(extra);
    let shadow = Proc::shadow(&cfg, &spy.addr.to_string(), &args, &["udp"]);
    let host = udp_host(shadow.udp.expect("udp"));
    let (mut sent, mut got) = (Vec::new(), Vec::new());
    for k in 0..12 {
        let bytes = if k == 5 {
            // Garbage: relayed unchanged too (the base answers its commanding host with the
            // invalid-frame fault).
            b"not a Moog command".to_vec()
        } else {
            command(NEW_POSITION, NEUTRAL).to_vec()
        };
        host.send(&bytes).expect("send");
        sent.push(bytes);
        got.push(recv(&host).expect("the real base's feedback, through the shadow"));
        std::thread::sleep(Duration::from_millis(16));
    }
    settle(5.0, || {
        spy.went(false).len() >= got.len() && spy.went(true).len() >= sent.len()
    });
    assert_eq!(spy.went(true), sent, "what reached the daemon");
    assert_eq!(
        spy.went(false),
        got,
        "what the host got is what the daemon sent"
    );
    assert!(got.iter().all(|g| g.len() == 40));
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A vmp host's exchange on raw bytes: the message, and after a challenge its validate and
/// the message again; every datagram sent and received.
pub(super) fn vmp_exchange(
    host: &UdpSocket,
    seq: &mut u32,
    msg: Message,
    sent: &mut Vec<Vec<u8>>,
    got: &mut Vec<Vec<u8>>,
) -> vw::Frame {
    for _ in 0..3 {
        *seq += 1;
        let bytes = Frame::new(*seq, u64::from(*seq) * 1000, msg.clone()).emit();
        host.send(&bytes).expect("send");
        sent.push(bytes);
        let r = recv(host).expect("a reply through the shadow");
        got.push(r.clone());
        let f = vw::parse(&r).expect("a vmp message");
        let Message::Challenge { token, .. } = f.message else {
            return f;
        };
        *seq += 1;
        let v = Frame::new(*seq, 0, Message::Validate { token }).emit();
        host.send(&v).expect("send");
        sent.push(v);
        got.push(recv(host).expect("validate's feedback"));
    }
    panic!("challenged three times");
}

#[test]
fn vmp_udp_bytes_pass_unchanged_both_ways() {
    vmp_udp_bytes("shadow-vmp-udp-bytes", &[]);
}

/// The same with the relay polling its sockets in a loop (unpinned).
#[test]
fn vmp_udp_bytes_pass_unchanged_with_busy_polling() {
    vmp_udp_bytes("shadow-vmp-udp-bytes-busy", &["--busy-poll"]);
}

fn vmp_udp_bytes(name: &str, extra: &[&str]) {
    let dir = tmpdir(name);
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    let spy = Spy::udp(daemon.udp.expect("udp"));
    let mut args = vec!["--listen", "127.0.0.1:0", "--quiet"];
    args.extend_from_slice(extra);
    let shadow = Proc::shadow(&cfg, &spy.addr.to_string(), &args, &["udp", "tcp"]);
    let host = udp_host(shadow.udp.expect("udp"));
    let (mut sent, mut got, mut seq) = (Vec::new(), Vec::new(), 0u32);
    let d = vmp_exchange(&host, &mut seq, Message::Describe, &mut sent, &mut got);
    assert!(matches!(d.message, Message::Description(_)), "{d:?}");
    for m in [Message::Poll, Message::Engage, Message::Poll, Message::Poll] {
        vmp_exchange(&host, &mut seq, m, &mut sent, &mut got);
    }
    // Garbage from the host: relayed unchanged (the daemon answers it or not, as it likes).
    host.send(b"\x00garbage").expect("send");
    sent.push(b"\x00garbage".to_vec());
    while let Some(r) = recv(&host) {
        got.push(r);
    }
    settle(5.0, || {
        spy.went(false).len() >= got.len() && spy.went(true).len() >= sent.len()
    });
    assert_eq!(spy.went(true), sent);
    assert_eq!(spy.went(false), got);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn vmp_tcp_bytes_pass_unchanged_both_ways() {
    let dir = tmpdir("shadow-vmp-tcp-bytes");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    let spy = Spy::tcp(daemon.tcp.expect("tcp"));
    let rep = dir.join("tcp.json");
    let shadow = Proc::shadow(
        &cfg,
        &spy.addr.to_string(),
        &[
            "--listen",
            "127.0.0.1:0",
            "--quiet",
            "--report",
            rep.to_str().expect("utf-8"),
        ],
        &["udp", "tcp"],
    );
    let mut host = TcpStream::connect(shadow.tcp.expect("tcp")).expect("connect");
    host.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    let (mut sent, mut got) = (Vec::new(), Vec::new());
    let mut asm = vw::Reassembler::new();
    let mut buf = [0u8; 9000];
    for (k, m) in [
        Message::Describe,
        Message::Poll,
        Message::Engage,
        Message::Poll,
    ]
    .into_iter()
    .enumerate()
    {
        let bytes = Frame::new(k as u32 + 1, 0, m).emit_framed();
        host.write_all(&bytes).expect("write");
        sent.extend_from_slice(&bytes);
        // One whole reply per message.
        loop {
            let n = host.read(&mut buf).expect("a reply through the shadow");
            assert!(n > 0, "closed");
            got.extend_from_slice(&buf[..n]);
            if !asm.push(&buf[..n]).is_empty() {
                break;
            }
        }
    }
    let joined = |v: Vec<Vec<u8>>| v.concat();
    settle(5.0, || {
        joined(spy.went(false)).len() >= got.len() && joined(spy.went(true)).len() >= sent.len()
    });
    assert_eq!(joined(spy.went(true)), sent);
    assert_eq!(joined(spy.went(false)), got);
    drop(host);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    // The model side read both streams: the host's four messages, the daemon's feedback
    // (the describe's description is no feedback).
    let r = super::read_report(&rep);
    assert_eq!(r["host_undecodable"], 0, "{r:#}");
    assert_eq!(r["real_decoded"]["feedback"], 3, "{r:#}");
    assert_eq!(r["real_decoded"]["other"], 1, "{r:#}");
    assert_eq!(r["relay"]["tcp_connections"], 1, "{r:#}");
}

#[test]
fn smc3_tcp_bytes_pass_unchanged_both_ways() {
    let dir = tmpdir("shadow-smc3-tcp-bytes");
    let cfg = super::serial::smc3_config(&dir, "smc3.toml", "real-tty");
    let daemon = Proc::serve(&cfg, &["tcp", "serial"]);
    let spy = Spy::tcp(daemon.tcp.expect("tcp"));
    let shadow = Proc::shadow(
        &cfg,
        &spy.addr.to_string(),
        &["--listen", "127.0.0.1:0", "--quiet"],
        &["tcp"],
    );
    let mut host = TcpStream::connect(shadow.tcp.expect("tcp")).expect("connect");
    host.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    let mut got = Vec::new();
    let mut sent = Vec::new();
    for ask in [&b"[ver]"[..], b"[rdA]", b"[rdB]", b"[rdD]", b"[rda]"] {
        host.write_all(ask).expect("write");
        sent.extend_from_slice(ask);
        let mut r = [0u8; 5];
        host.read_exact(&mut r).expect("5 bytes back");
        got.extend_from_slice(&r);
    }
    assert_eq!(&got[..5], b"[v\x00\x46]");
    settle(5.0, || {
        spy.went(false).concat().len() >= got.len() && spy.went(true).concat().len() >= sent.len()
    });
    assert_eq!(spy.went(true).concat(), sent);
    assert_eq!(spy.went(false).concat(), got);
    drop(host);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
}
