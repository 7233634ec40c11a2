//! `vmp shadow --forward kernel`, black box over loopback: the kernel forwards (an nftables
//! table), the shadow watches through its packet tap. A spy of the test's own stands between
//! the kernel's forwarding and the daemon and logs what crosses it, so that the host's bytes
//! and the daemon's are compared byte for byte; the shadow's report and recording say its
//! model saw the same traffic.
//!
//! These need root (CAP_NET_ADMIN, CAP_NET_RAW) and `nft`: without them they fail, saying
//! what is missing, unless `VMP_NO_KERNEL_TESTS` is set (then they say they were skipped).
//! Every shadow listens on a port picked free just before, so its table
//! (`vmp_shadow_<port>`) is its own when the serve tests run in parallel.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};

use vmp::client::moog::MoogHost;
use vmp_protocol::moog::{Command, Mcw};
use vmp_protocol::vmp::wire::{self as vw, Frame, Message};

use super::deviation::{check_recording_reads, worst_of, BOOT_S};
use super::relay_bytes::{recv, settle, udp_host, vmp_exchange};
use super::{moog_config, poll_until_engaged, read_report, vmp_config, worst_pct, Proc, Spy};
use crate::serve_common::{pace, tmpdir, vmp};

/// Whether the kernel tests run here: false (and a line saying so) with
/// `VMP_NO_KERNEL_TESTS` set; a failure saying what to install or how to run when root or
/// `nft` is missing.
fn kernel_tests() -> bool {
    if std::env::var_os("VMP_NO_KERNEL_TESTS").is_some() {
        eprintln!("skipped: VMP_NO_KERNEL_TESTS is set (the kernel path is not tested)");
        return false;
    }
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    assert!(
        root,
        "the `vmp shadow --forward kernel` tests need root (CAP_NET_ADMIN and CAP_NET_RAW): \
         run them as root, or set VMP_NO_KERNEL_TESTS=1 to skip them"
    );
    let nft = std::process::Command::new("nft").arg("--version").output();
    assert!(
        nft.is_ok_and(|o| o.status.success()),
        "the `vmp shadow --forward kernel` tests need `nft`: install nftables \
         (`apt-get install nftables`), or set VMP_NO_KERNEL_TESTS=1 to skip them"
    );
    true
}

/// A loopback port free for UDP and TCP just now.
fn free_port() -> u16 {
    vmp::shadow::kernel::free_loopback_port().expect("a free loopback port")
}

/// The names of nftables' `ip` tables now.
fn tables() -> String {
    let out = std::process::Command::new("nft")
        .args(["list", "tables"])
        .output()
        .expect("nft runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn has_table(port: u16) -> bool {
    tables()
        .lines()
        .any(|l| l.trim() == format!("table ip vmp_shadow_{port}"))
}

/// `vmp shadow --forward kernel --listen 127.0.0.1:PORT --record NAME.csv --report NAME.json
/// --model-boot BOOT_S` in front of `real`.
fn kernel_shadow(
    cfg: &Path,
    real: SocketAddr,
    port: u16,
    name: &str,
    want: &[&str],
) -> (Proc, std::path::PathBuf, std::path::PathBuf) {
    let dir = cfg.parent().expect("dir");
    let rec = dir.join(format!("{name}.csv"));
    let rep = dir.join(format!("{name}.json"));
    let listen = format!("127.0.0.1:{port}");
    let boot = BOOT_S.to_string();
    let shadow = Proc::shadow(
        cfg,
        &real.to_string(),
        &[
            "--forward",
            "kernel",
            "--listen",
            &listen,
            "--record",
            rec.to_str().expect("utf-8"),
            "--report",
            rep.to_str().expect("utf-8"),
            "--model-boot",
            &boot,
        ],
        want,
    );
    assert!(has_table(port), "the table is in: {}", tables());
    (shadow, rec, rep)
}

/// SIGTERM: exit 0, no panic, the table gone; the report.
fn stop(shadow: Proc, port: u16, rep: &Path) -> serde_json::Value {
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        !has_table(port),
        "the table is gone after the stop: {}",
        tables()
    );
    let r = read_report(rep);
    assert_eq!(r["forward"], "kernel", "{r:#}");
    assert_eq!(r["kernel_tap"]["malformed"], 0, "{r:#}");
    r
}

/// `a` ends with `b`.
fn ends_with(a: &[Vec<u8>], b: &[Vec<u8>], what: &str) {
    assert!(a.len() >= b.len(), "{what}: {} of {}", a.len(), b.len());
    assert!(a[a.len() - b.len()..] == *b, "{what}: the bytes differ");
}

/// Small moves on every axis (m, rad).
fn motion(t: f64) -> [f64; 6] {
    const F: [f64; 6] = [0.5, 0.6, 0.7, 0.55, 0.65, 0.45];
    std::array::from_fn(|i| 0.02 * (t * F[i] * std::f64::consts::TAU).sin())
}

/// A vmp session through the kernel path, compared: more than 250 rows, the positions and the
/// pose within 1 % NRMSE, and the recording read by `vmp compare`, `vmp fit` and `vmp view`.
fn vmp_compared(r: &serde_json::Value, transport: &str, rec: &Path, cfg: &Path) {
    let pct = worst_of(r, &["thetam", "x", "y", "z", "roll", "pitch", "yaw"]);
    eprintln!(
        "kernel path, vmp {transport}: positions and pose {pct} %, {}",
        r["worst_channel"]
    );
    assert!(r["rows"].as_u64().unwrap_or(0) > 250, "{r:#}");
    assert!(pct < 1.0, "{r:#}");
    check_recording_reads(rec, cfg, "thetam1");
}

#[test]
fn kernel_path_vmp_udp_passes_the_daemons_bytes_and_the_model_compares() {
    if !kernel_tests() {
        return;
    }
    let dir = tmpdir("shadow-kernel-vmp-udp");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    std::thread::sleep(Duration::from_secs(BOOT_S));
    let spy = Spy::udp(daemon.udp.expect("udp"));
    let port = free_port();
    let (shadow, rec, rep) = kernel_shadow(&cfg, spy.addr, port, "vmp", &["udp", "tcp"]);
    assert_eq!(
        shadow.udp,
        Some(SocketAddr::from(([127, 0, 0, 1], port))),
        "it announces the port the kernel forwards"
    );
    let host = udp_host(shadow.udp.expect("udp"));
    let (mut sent, mut got, mut seq) = (Vec::new(), Vec::new(), 0u32);
    let d = vmp_exchange(&host, &mut seq, Message::Describe, &mut sent, &mut got);
    assert!(matches!(d.message, Message::Description(_)), "{d:?}");
    vmp_exchange(&host, &mut seq, Message::Engage, &mut sent, &mut got);
    poll_until_engaged(|m| vmp_exchange(&host, &mut seq, m, &mut sent, &mut got));
    let t0 = Instant::now();
    for k in 0..300u64 {
        let m = Message::Pose(motion(k as f64 / 100.0));
        vmp_exchange(&host, &mut seq, m, &mut sent, &mut got);
        pace(t0, k, 100.0);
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
    let r = stop(shadow, port, &rep);
    // The model saw every datagram each way, once.
    assert_eq!(r["relay"]["host_chunks"], sent.len() as u64, "{r:#}");
    assert_eq!(r["relay"]["real_chunks"], got.len() as u64, "{r:#}");
    assert_eq!(r["host_undecodable"], 0, "{r:#}");
    vmp_compared(&r, "UDP", &rec, &cfg);
}

#[test]
fn kernel_path_vmp_tcp_passes_the_daemons_bytes_and_the_model_compares() {
    if !kernel_tests() {
        return;
    }
    let dir = tmpdir("shadow-kernel-vmp-tcp");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    std::thread::sleep(Duration::from_secs(BOOT_S));
    let spy = Spy::tcp(daemon.tcp.expect("tcp"));
    let port = free_port();
    let (shadow, rec, rep) = kernel_shadow(&cfg, spy.addr, port, "tcp", &["udp", "tcp"]);
    let mut s = TcpStream::connect(shadow.tcp.expect("tcp")).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    s.set_nodelay(true).expect("nodelay");
    let (mut sent, mut got) = (Vec::new(), Vec::new());
    let mut asm = vw::Reassembler::new();
    let mut seq = 0u32;
    let mut exchange = |m: Message, sent: &mut Vec<u8>, got: &mut Vec<u8>| -> vw::Frame {
        seq += 1;
        let bytes = Frame::new(seq, u64::from(seq), m).emit_framed();
        s.write_all(&bytes).expect("write");
        sent.extend_from_slice(&bytes);
        let mut buf = [0u8; 9000];
        loop {
            let n = s.read(&mut buf).expect("a reply through the kernel");
            assert!(n > 0, "closed");
            got.extend_from_slice(&buf[..n]);
            if let Some(vw::Reassembled::Message(m)) = asm.push(&buf[..n]).into_iter().last() {
                return vw::parse(&m).expect("a vmp message");
            }
        }
    };
    exchange(Message::Describe, &mut sent, &mut got);
    exchange(Message::Engage, &mut sent, &mut got);
    poll_until_engaged(|m| exchange(m, &mut sent, &mut got));
    let t0 = Instant::now();
    for k in 0..300u64 {
        exchange(Message::Pose(motion(k as f64 / 100.0)), &mut sent, &mut got);
        pace(t0, k, 100.0);
    }
    let joined = |v: Vec<Vec<u8>>| v.concat();
    settle(5.0, || {
        joined(spy.went(false)).len() >= got.len() && joined(spy.went(true)).len() >= sent.len()
    });
    assert!(joined(spy.went(true)) == sent, "what reached the daemon");
    assert!(
        joined(spy.went(false)) == got,
        "what the host got is what the daemon sent"
    );
    // The host closes: the model side is told (and the connection counted).
    drop(s);
    std::thread::sleep(Duration::from_millis(200));
    let r = stop(shadow, port, &rep);
    assert_eq!(r["relay"]["host_bytes"], sent.len() as u64, "{r:#}");
    assert_eq!(r["relay"]["real_bytes"], got.len() as u64, "{r:#}");
    assert_eq!(r["relay"]["tcp_connections"], 1, "{r:#}");
    assert_eq!(r["kernel_tap"]["tcp_gaps"], 0, "{r:#}");
    assert_eq!(r["host_undecodable"], 0, "{r:#}");
    assert_eq!(r["real_decoded"]["undecodable"], 0, "{r:#}");
    vmp_compared(&r, "TCP", &rec, &cfg);
}

#[test]
fn kernel_path_moog_udp_passes_the_bases_bytes_replaces_a_stale_table_and_compares() {
    if !kernel_tests() {
        return;
    }
    let dir = tmpdir("shadow-kernel-moog");
    let cfg = moog_config(&dir, "moog.toml", None);
    let daemon = Proc::serve(&cfg, &["udp"]);
    std::thread::sleep(Duration::from_secs(BOOT_S));
    let spy = Spy::udp(daemon.udp.expect("udp"));
    let port = free_port();
    // A table of the name left by a shadow that was killed: replaced.
    let stale = format!("table ip vmp_shadow_{port} {{\n  chain stale {{\n  }}\n}}\n");
    let mut nft = std::process::Command::new("nft")
        .args(["-f", "-"])
        .stdin(std::process::Stdio::piped())
        .spawn()
        .expect("nft");
    nft.stdin
        .take()
        .expect("stdin")
        .write_all(stale.as_bytes())
        .expect("write");
    assert!(nft.wait().expect("nft").success());
    let (shadow, rec, rep) = kernel_shadow(&cfg, spy.addr, port, "moog", &["udp"]);
    let listed = std::process::Command::new("nft")
        .args(["list", "table", "ip", &format!("vmp_shadow_{port}")])
        .output()
        .expect("nft");
    let listed = String::from_utf8_lossy(&listed.stdout);
    assert!(
        !listed.contains("stale") && listed.contains("dnat to"),
        "{listed}"
    );

    let host =
        MoogHost::with_timeout(shadow.udp.expect("udp"), Duration::from_millis(500)).expect("host");
    host.engage(60.0)
        .expect("ENGAGED through the kernel's forwarding");
    // Then every command and feedback on raw bytes.
    use vmp_protocol::moog::frame::vmp_to_moog;
    let neutral_heave = f64::from(host.neutral()[2]);
    let (mut sent, mut got) = (Vec::new(), Vec::new());
    let t0 = Instant::now();
    for k in 0..180u64 {
        let v = vmp_to_moog(&motion(k as f64 / 60.0), neutral_heave).map(|x| x as f32);
        let bytes = Command::new(Mcw::NewPosition, v).to_bytes().to_vec();
        host.socket().send(&bytes).expect("send");
        sent.push(bytes);
        got.push(recv(host.socket()).expect("the base's feedback through the kernel"));
        pace(t0, k, 60.0);
    }
    settle(5.0, || {
        spy.went(false).len() > got.len() && spy.went(true).len() > sent.len()
    });
    ends_with(&spy.went(true), &sent, "what reached the base");
    ends_with(
        &spy.went(false),
        &got,
        "what the host got is what the base sent",
    );
    assert!(got.iter().all(|g| g.len() == 40));
    let r = stop(shadow, port, &rep);
    assert_eq!(
        r["relay"]["host_chunks"],
        spy.went(true).len() as u64,
        "{r:#}"
    );
    assert_eq!(
        r["relay"]["real_chunks"],
        spy.went(false).len() as u64,
        "{r:#}"
    );
    let pct = worst_pct(&r);
    eprintln!(
        "kernel path, Moog UDP: worst {pct} %, {}",
        r["worst_channel"]
    );
    assert!(r["rows"].as_u64().unwrap_or(0) > 150, "{r:#}");
    assert!(pct < 1.0, "{r:#}");
    assert_eq!(r["silent"], false, "{r:#}");
    check_recording_reads(&rec, &cfg, "x");
}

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
fn kernel_path_refuses_a_busy_port_a_serial_real_port_0_no_capabilities_and_relay_options() {
    if !kernel_tests() {
        return;
    }
    let dir = tmpdir("shadow-kernel-refused");
    let cfg = moog_config(&dir, "moog.toml", None);
    let c = cfg.to_str().expect("utf-8");
    // A port some socket has: refused, and no table left behind.
    let busy = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    let b = busy.local_addr().expect("addr");
    let bs = b.to_string();
    let k = ["--forward", "kernel"];
    let mut args = vec!["--config", c, "--real", "127.0.0.1:9", "--listen", &bs];
    args.extend_from_slice(&k);
    let err = refused(&args);
    assert!(err.contains(&format!("udp {b} is in use")), "{err}");
    assert!(!has_table(b.port()), "{}", tables());
    // Port 0: the kernel forwards a fixed port.
    let mut args = vec![
        "--config",
        c,
        "--real",
        "127.0.0.1:9",
        "--listen",
        "127.0.0.1:0",
    ];
    args.extend_from_slice(&k);
    let err = refused(&args);
    assert!(err.contains("port 0"), "{err}");
    // A serial real controller: the pty relay's.
    let smc3 = super::serial::smc3_config(&dir, "smc3.toml", "tty");
    let s = smc3.to_str().expect("utf-8");
    let mut args = vec!["--config", s, "--real", "/dev/ttyUSB9"];
    args.extend_from_slice(&k);
    let err = refused(&args);
    assert!(
        err.contains("serial --real") && err.contains("--forward relay"),
        "{err}"
    );
    // Without the capabilities (root drops them for this run: setpriv, util-linux): refused,
    // naming both.
    let out = std::process::Command::new("setpriv")
        .args(["--bounding-set", "-net_admin,-net_raw", "--"])
        .arg(env!("CARGO_BIN_EXE_vmp"))
        .args(["shadow", "--config", c, "--real", "127.0.0.1:9", "--listen"])
        .arg(format!("127.0.0.1:{}", free_port()))
        .args(k)
        .output()
        .expect("setpriv runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("missing: CAP_NET_ADMIN and CAP_NET_RAW"),
        "{err}"
    );
    // The relay's own tuning means nothing here.
    let free = format!("127.0.0.1:{}", free_port());
    for opt in [
        &["--rt-priority", "50"][..],
        &["--busy-poll"],
        &["--spin-us", "100"],
    ] {
        let mut args = vec!["--config", c, "--real", "127.0.0.1:9", "--listen", &free];
        args.extend_from_slice(&k);
        args.extend_from_slice(opt);
        let err = refused(&args);
        assert!(
            err.contains(opt[0]) && err.contains("--forward relay"),
            "{err}"
        );
    }
}
