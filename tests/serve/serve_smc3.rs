//! `vmp serve` with the SMC3 dialect (protocol/smc3.md) on a pseudo-terminal and on raw TCP, at
//! once: the shipped configurations (config/smc3-2dof.toml, config/t1r2-smc3.toml) with the pty
//! path and the TCP port made test-unique, driven by the published Python client (`smc3` 0.1.1
//! from PyPI, through tests/py/smc3_client_check.py) and by raw bytes.

use crate::serve_common;

use serve_common::{root, tmpdir, vmp};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use vmp::config::ServerSettings;

const VERSION_REPLY: [u8; 5] = *b"[v\x00\x46]";
/// The scale of both shipped files: pot 0 and 1023 at ∓1.62710 rad.
const SPAN_RAD: f64 = 2.0 * 1.62710;

/// A shipped platform file with its `[server]` made test-unique: the pty symlink in `dir`,
/// TCP on 127.0.0.1:0, no metrics line.
fn shipped_config(file: &str, dir: &Path) -> (PathBuf, PathBuf) {
    let text = std::fs::read_to_string(root().join("config").join(file)).expect("shipped config");
    let link = dir.join("smc3-tty");
    let serial = "serial = [\"/tmp/vmp-smc3\"]";
    let tcp = "tcp = [\"127.0.0.1:7410\"]";
    assert!(
        text.contains(serial) && text.contains(tcp),
        "{file}: [server] changed"
    );
    let text = text
        .replace(serial, &format!("serial = [\"{}\"]", link.display()))
        .replace(tcp, "tcp = [\"127.0.0.1:0\"]\nmetrics_interval_s = 0.0");
    let path = dir.join(file);
    std::fs::write(&path, text).expect("write config");
    (path, link)
}

struct Smc3Daemon {
    child: Option<Child>,
    tcp: SocketAddr,
    link: PathBuf,
    slave: PathBuf,
    stderr_path: PathBuf,
}

impl Smc3Daemon {
    /// Start `vmp serve --config CONFIG` and wait for its `listening tcp` and `listening
    /// serial` lines.
    fn start(config: &Path) -> Smc3Daemon {
        let stderr_path = config.with_extension("stderr.log");
        let stderr = std::fs::File::create(&stderr_path).expect("stderr file");
        let mut child = vmp()
            .arg("serve")
            .arg("--config")
            .arg(config)
            .stdout(Stdio::piped())
            .stderr(Stdio::from(stderr))
            .spawn()
            .expect("vmp serve starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(a) = line.strip_prefix("listening ") {
                    let _ = tx.send(a.trim().to_string());
                }
            }
        });
        let (mut tcp, mut serial) = (None, None);
        while tcp.is_none() || serial.is_none() {
            let Ok(line) = rx.recv_timeout(Duration::from_secs(60)) else {
                let _ = child.kill();
                let err = std::fs::read_to_string(&stderr_path).unwrap_or_default();
                panic!("vmp serve did not print its `listening` lines: {err}");
            };
            if let Some(a) = line.strip_prefix("tcp ") {
                tcp = Some(a.parse::<SocketAddr>().expect("a socket address"));
            } else if let Some(a) = line.strip_prefix("serial ") {
                let (link, slave) = a.split_once(" -> ").expect("`serial LINK -> SLAVE`");
                serial = Some((PathBuf::from(link), PathBuf::from(slave)));
            } else {
                panic!("unexpected listener: {line}");
            }
        }
        let (link, slave) = serial.expect("serial");
        Smc3Daemon {
            child: Some(child),
            tcp: tcp.expect("tcp"),
            link,
            slave,
            stderr_path,
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// Still running (not crashed).
    fn assert_alive(&mut self) {
        let c = self.child.as_mut().expect("running");
        assert!(
            c.try_wait().expect("try_wait").is_none(),
            "vmp serve exited: {}",
            self.stderr()
        );
        assert!(!self.stderr().contains("panicked"), "{}", self.stderr());
    }

    /// SIGTERM: park, exit 0, link removed.
    fn stop(mut self) -> String {
        let mut c = self.child.take().expect("running");
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(c.id() as i32, libc::SIGTERM);
        }
        let t0 = Instant::now();
        loop {
            if let Some(st) = c.try_wait().expect("try_wait") {
                let err = self.stderr();
                assert!(st.success(), "exit {st:?}: {err}");
                assert!(
                    std::fs::symlink_metadata(&self.link).is_err(),
                    "the pty link is removed on exit"
                );
                return err;
            }
            if t0.elapsed() > Duration::from_secs(20) {
                let _ = c.kill();
                panic!("vmp serve did not stop: {}", self.stderr());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Smc3Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A byte stream a host speaks SMC3 over: the pty's slave or a TCP connection.
trait Link: Read + Write {
    fn fd(&self) -> i32;
}
impl Link for std::fs::File {
    fn fd(&self) -> i32 {
        self.as_raw_fd()
    }
}
impl Link for TcpStream {
    fn fd(&self) -> i32 {
        self.as_raw_fd()
    }
}

fn open_pty(link: &Path) -> std::fs::File {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(link)
        .unwrap_or_else(|e| panic!("open {}: {e}", link.display()))
}

fn open_tcp(addr: SocketAddr) -> TcpStream {
    let s = TcpStream::connect(addr).expect("connect");
    s.set_nodelay(true).expect("nodelay");
    s.set_nonblocking(true).expect("nonblocking");
    s
}

/// Wait until `fd` is readable, at most `timeout`.
fn readable(fd: i32, timeout: Duration) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll(2) on one pollfd we own.
    let n = unsafe { libc::poll(&mut p, 1, timeout.as_millis() as i32) };
    n > 0 && p.revents & libc::POLLIN != 0
}

/// How long a reply may take before the test calls it lost. Only bounds a hang: a loaded CI
/// machine (2 cores, tests in parallel) can stall the daemon for a good part of a second.
const REPLY_DEADLINE: Duration = Duration::from_secs(5);

/// How long (wall time) a motor may take to reach a target a few hundred counts away; it needs
/// well under a second of simulated time.
const MOVE_DEADLINE: Duration = Duration::from_secs(10);

/// Exactly `n` bytes, or panic after `timeout`.
fn read_n(l: &mut dyn Link, n: usize, timeout: Duration) -> Vec<u8> {
    let t0 = Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while out.len() < n {
        let left = timeout.saturating_sub(t0.elapsed());
        assert!(
            !left.is_zero() && readable(l.fd(), left),
            "only {} of {n} bytes within {timeout:?}: {out:02x?}",
            out.len()
        );
        match l.read(&mut buf[..n - out.len()]) {
            Ok(0) => panic!("closed"),
            Ok(k) => out.extend_from_slice(&buf[..k]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    out
}

/// Everything that arrives until `quiet` passes without a byte.
fn drain(l: &mut dyn Link, quiet: Duration) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; 65536];
    while readable(l.fd(), quiet) {
        match l.read(&mut buf) {
            Ok(0) => break,
            Ok(k) => out.extend_from_slice(&buf[..k]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    out
}

fn write_all(l: &mut dyn Link, mut bytes: &[u8]) {
    let t0 = Instant::now();
    while !bytes.is_empty() {
        match l.write(bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                assert!(t0.elapsed() < Duration::from_secs(20), "write stalled");
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => panic!("write: {e}"),
        }
    }
}

/// Send a frame and read the 5-byte reply, timing it.
fn ask(l: &mut dyn Link, frame: &[u8; 5]) -> ([u8; 5], Duration) {
    let t0 = Instant::now();
    write_all(l, frame);
    let r = read_n(l, 5, REPLY_DEADLINE);
    (r.try_into().expect("5 bytes"), t0.elapsed())
}

fn target(motor: u8, counts: u16) -> [u8; 5] {
    let [hi, lo] = counts.to_be_bytes();
    [b'[', motor, hi, lo, b']']
}

/// `[rdA]` → (feedback, target) in counts/4.
fn position(l: &mut dyn Link) -> (u8, u8) {
    let (r, _) = ask(l, b"[rdA]");
    assert_eq!((r[0], r[1], r[4]), (b'[', b'A', b']'), "{r:02x?}");
    (r[2], r[3])
}

/// Stream a target for motor 1 every 20 ms until its feedback/4 is within 3 of target/4 (12
/// counts, 2.2°: the loaded seat settles within that).
fn reach(l: &mut dyn Link, counts: u16, within: Duration) -> Duration {
    let t0 = Instant::now();
    loop {
        write_all(l, &target(b'A', counts));
        let (f, t) = position(l);
        assert_eq!(t, (counts / 4) as u8, "target echoed");
        if (i32::from(f) - i32::from(t)).abs() <= 3 {
            return t0.elapsed();
        }
        assert!(
            t0.elapsed() < within,
            "motor 1 not at {counts} within {within:?} (feedback {})",
            u32::from(f) * 4
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Deterministic bytes (xorshift64), without `]`, so no accidental valid frame changes the
/// rig's parameters: the flood is all skipped bytes and broken frames.
fn garbage(n: usize, mut seed: u64) -> Vec<u8> {
    (0..n)
        .map(|_| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            match (seed >> 24) as u8 {
                b']' => b'[',
                b => b,
            }
        })
        .collect()
}

#[test]
fn t1r2_smc3_platform_is_the_t1r2() {
    use vmp::config;
    let read = |f: &str| std::fs::read_to_string(root().join("config").join(f)).unwrap();
    let mut a = config::parse(&read("t1r2-smc3.toml"), "t1r2-smc3")
        .unwrap()
        .file;
    let mut b = config::parse(&read("t1r2.toml"), "t1r2").unwrap().file;
    assert!(a.server.is_some() && b.server.is_none());
    a.server = None;
    b.server = None;
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

#[test]
fn smc3_server_settings() {
    // The shipped files: smc3 on one pty and TCP 7410, no UDP.
    for (f, motors) in [("smc3-2dof.toml", 2), ("t1r2-smc3.toml", 3)] {
        let text = std::fs::read_to_string(root().join("config").join(f)).unwrap();
        let s = ServerSettings::from_platform_toml(&text, f).unwrap();
        assert_eq!(s.dialect.name(), "smc3");
        assert_eq!(s.serial, vec![PathBuf::from("/tmp/vmp-smc3")]);
        assert_eq!(s.tcp, vec!["127.0.0.1:7410".parse().unwrap()]);
        assert!(s.udp.is_empty());
        assert_eq!(s.smc3.scale.len(), motors, "{f}");
    }
    // Defaults of the dialect: TCP 7410, no UDP, no serial; given addresses are kept.
    let s = ServerSettings::from_platform_toml("[server]\ndialect = \"smc3\"\n", "f").unwrap();
    assert_eq!(s.tcp, vec!["127.0.0.1:7410".parse().unwrap()]);
    assert!(s.udp.is_empty() && s.serial.is_empty());
    let s = ServerSettings::from_platform_toml(
        "[server]\ndialect = \"smc3\"\ntcp = []\nserial = [\"/tmp/x\"]\n",
        "f",
    )
    .unwrap();
    assert!(s.tcp.is_empty() && s.udp.is_empty());
    // Other dialects keep 7400.
    let s = ServerSettings::from_platform_toml("[server]\n", "f").unwrap();
    assert_eq!(s.tcp, vec!["127.0.0.1:7400".parse().unwrap()]);
    // Refused: nothing to listen on, moog on a pty, a path twice, unknown smc3 keys.
    for (text, key) in [
        (
            "[server]\ndialect = \"smc3\"\ntcp = []\nserial = []\n",
            "udp",
        ),
        (
            "[server]\ndialect = \"moog-6dof2000e\"\nserial = [\"/tmp/x\"]\n",
            "serial",
        ),
        (
            "[server]\ndialect = \"smc3\"\nserial = [\"/tmp/x\", \"/tmp/x\"]\n",
            "twice",
        ),
        ("[server.smc3]\nwatchdog = 3\n", "watchdog"),
        // A byte-stream dialect on UDP would answer forged sources (protocol/smc3.md, Link).
        (
            "[server]\ndialect = \"smc3\"\nudp = [\"127.0.0.1:0\"]\n",
            "no UDP addresses",
        ),
    ] {
        let e = ServerSettings::from_platform_toml(text, "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{text}: {e}");
    }
}

/// Settings the platform refuses (a scale entry per actuator) stop the daemon at start with the
/// dialect's error, before any pty is left behind.
#[test]
fn smc3_scale_of_the_wrong_length_is_refused_at_start() {
    let dir = tmpdir("smc3-badscale");
    let (path, link) = shipped_config("smc3-2dof.toml", &dir);
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replace(
        "  { at_0 = -1.62710, at_1023 = 1.62710 },   # motor 2\n",
        "  { at_0 = -1.62710, at_1023 = 1.62710 },\n  { at_0 = -1.0, at_1023 = 1.0 },\n",
    );
    std::fs::write(&path, text).unwrap();
    let out = vmp()
        .args(["serve", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("`server.smc3.scale`") && err.contains("scale has 3 entries"),
        "{err}"
    );
    assert!(std::fs::symlink_metadata(&link).is_err());
}

/// Run tests/py/smc3_client_check.py (the published `smc3` client) against `device_args`;
/// returns its output after checking every check passed and the speed it saw.
fn python_client(device_args: &[&str], motors: usize, no_load_speed: f64) -> String {
    let setup = std::process::Command::new(root().join("tests/py/setup-venv.sh"))
        .output()
        .expect("tests/py/setup-venv.sh runs");
    assert!(
        setup.status.success(),
        "venv: {}",
        String::from_utf8_lossy(&setup.stderr)
    );
    let python = String::from_utf8_lossy(&setup.stdout).trim().to_string();
    let out = std::process::Command::new(&python)
        .arg(root().join("tests/py/smc3_client_check.py"))
        .args(device_args)
        .args(["--motors", &motors.to_string(), "--move-time", "1.0"])
        .args(["--span-rad", &SPAN_RAD.to_string()])
        .output()
        .expect("the check script runs");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{text}");
    assert!(out.status.success(), "client check failed:\n{text}\n{err}");
    for check in [
        "version",
        "parameters A",
        "parameter write",
        "targets A",
        "monitoring on",
        "monitoring off",
        "cut-off trips",
        "cut-off latched",
        "enable after cut-off",
        "enable all",
    ] {
        assert!(
            text.contains(&format!("PASS {check}:")),
            "{check} not passed:\n{text}"
        );
    }
    // The speed the client saw, per motor: nonzero, below the motors' no-load speed.
    let speeds: Vec<f64> = text
        .lines()
        .filter(|l| l.starts_with("PASS targets"))
        .map(|l| {
            let s = l.split("(~").nth(1).expect("speed in rad/s");
            s.split(' ').next().unwrap().parse::<f64>().unwrap()
        })
        .collect();
    assert_eq!(speeds.len(), motors, "{text}");
    for v in &speeds {
        assert!(
            *v > 0.2 && *v < no_load_speed,
            "speed {v} rad/s (no-load {no_load_speed}):\n{text}"
        );
    }
    eprintln!("speeds seen by the client (rad/s): {speeds:?}");
    text
}

/// The T1R2 with three SMC3 motors, the client on the pty.
#[test]
fn python_client_on_the_pty_t1r2() {
    let dir = tmpdir("smc3-py-pty");
    let (path, link) = shipped_config("t1r2-smc3.toml", &dir);
    let mut d = Smc3Daemon::start(&path);
    assert_eq!(d.link, link);
    assert_eq!(std::fs::read_link(&link).unwrap(), d.slave);
    python_client(&["--port", link.to_str().unwrap()], 3, 8.0);
    d.assert_alive();
    let err = d.stop();
    assert!(err.contains("platform parked"), "{err}");
}

/// The 2-DoF seat mover, the client on raw TCP (pyserial `socket://`).
#[test]
fn python_client_on_tcp_2dof() {
    let dir = tmpdir("smc3-py-tcp");
    let (path, _) = shipped_config("smc3-2dof.toml", &dir);
    let mut d = Smc3Daemon::start(&path);
    let tcp = d.tcp.to_string();
    python_client(&["--tcp", &tcp], 2, 5.5);
    d.assert_alive();
    d.stop();
}

/// Raw bytes on the pty and TCP at once: exact replies, one commanding host, garbage, half
/// frames, a 1 MB flood and a host that does not read; the daemon keeps answering promptly
/// and the physics keeps moving.
#[test]
fn raw_bytes_on_the_pty_and_tcp() {
    let dir = tmpdir("smc3-raw");
    let (path, link) = shipped_config("smc3-2dof.toml", &dir);
    let mut d = Smc3Daemon::start(&path);
    let mut pty = open_pty(&link);
    let mut tcp = open_tcp(d.tcp);

    // [ver] → [v 0x00 0x46], exactly, on both.
    assert_eq!(ask(&mut pty, b"[ver]").0, VERSION_REPLY);
    assert_eq!(ask(&mut tcp, b"[ver]").0, VERSION_REPLY);

    // The pty host commands; TCP's targets are ignored, its reads served.
    let t = reach(&mut pty, 620, MOVE_DEADLINE);
    eprintln!("motor 1 reached 620 in {t:?}");
    write_all(&mut tcp, &target(b'A', 300));
    let (_, tt) = position(&mut tcp);
    assert_eq!(u16::from(tt), 620 / 4, "a second host does not command");

    // Garbage and a half frame: the half frame swallows the next [ver] (the firmware's
    // reassembly); the one after is answered, nothing else.
    write_all(&mut pty, b"\x00\xffhello]]][rd");
    write_all(&mut pty, b"[ver]");
    write_all(&mut pty, b"[ver]");
    let got = drain(&mut pty, Duration::from_secs(1));
    assert_eq!(got, VERSION_REPLY, "{got:02x?}");

    // A 1 MB flood of garbage on each, while motor 1 moves: the daemon reads it all.
    write_all(&mut pty, &target(b'A', 400));
    let t0 = Instant::now();
    let flood_pty = {
        let mut p = pty.try_clone().unwrap();
        std::thread::spawn(move || write_all(&mut p, &garbage(1 << 20, 1)))
    };
    let flood_tcp = {
        let mut s = tcp.try_clone().unwrap();
        std::thread::spawn(move || write_all(&mut s, &garbage(1 << 20, 2)))
    };
    flood_pty.join().unwrap();
    flood_tcp.join().unwrap();
    let flood = t0.elapsed();
    eprintln!("2 MB of garbage taken in {flood:?}");
    assert!(drain(&mut pty, Duration::from_millis(100)).is_empty());
    assert!(drain(&mut tcp, Duration::from_millis(100)).is_empty());
    // A frame after the flood: the first `[ver]` may be eaten by a `[` at the flood's end
    // (taken as a half frame, as the firmware would); one of two is answered, promptly.
    write_all(&mut pty, b"[ver][ver]");
    let t1 = Instant::now();
    let r = read_n(&mut pty, 5, REPLY_DEADLINE);
    let answered = t1.elapsed();
    assert_eq!(r, VERSION_REPLY);
    drain(&mut pty, Duration::from_millis(100));
    write_all(&mut tcp, b"[ver][ver]");
    assert_eq!(read_n(&mut tcp, 5, REPLY_DEADLINE), VERSION_REPLY);
    drain(&mut tcp, Duration::from_millis(100));
    eprintln!("[ver] after the flood answered in {answered:?}");
    // … and the physics went on: motor 1 is at (or reaches) 400.
    reach(&mut pty, 400, MOVE_DEADLINE);

    // A host that floods reads and does not read its replies: replies are dropped whole
    // (never cut), the daemon does not block, TCP is answered meanwhile.
    let reads: Vec<u8> = b"[rdA]".repeat(40_000);
    write_all(&mut pty, &reads);
    let (r, dt) = ask(&mut tcp, b"[ver]");
    assert_eq!(r, VERSION_REPLY);
    assert!(dt < REPLY_DEADLINE, "blocked by the unread pty: {dt:?}");
    eprintln!("TCP answered in {dt:?} while the pty host did not read");
    std::thread::sleep(Duration::from_millis(300));
    let got = drain(&mut pty, Duration::from_millis(200));
    assert!(
        got.len() % 5 == 0 && got.len() >= 5 && got.len() < reads.len(),
        "{} bytes",
        got.len()
    );
    assert!(
        got.chunks(5)
            .all(|f| f[0] == b'[' && f[1] == b'A' && f[4] == b']'),
        "frames intact"
    );
    eprintln!(
        "unread host: {} of 40000 replies arrived, the rest dropped",
        got.len() / 5
    );
    assert_eq!(ask(&mut pty, b"[ver]").0, VERSION_REPLY, "in sync after");

    // The pty host closes the port: it no longer commands, TCP takes over.
    drop(pty);
    std::thread::sleep(Duration::from_millis(100));
    let t = reach(&mut tcp, 560, MOVE_DEADLINE);
    eprintln!("TCP host took over and reached 560 in {t:?}");
    // A new host on the pty is a new connection: answered, and nothing stale waits for it.
    let mut pty = open_pty(&link);
    assert!(drain(&mut pty, Duration::from_millis(100)).is_empty());
    assert_eq!(ask(&mut pty, b"[ver]").0, VERSION_REPLY);
    write_all(&mut pty, &target(b'A', 200));
    let (_, tt) = position(&mut pty);
    assert_eq!(u16::from(tt), 560 / 4, "TCP commands now");

    d.assert_alive();
    let err = d.stop();
    assert!(!err.contains("panicked"), "{err}");
}

/// CPU time (s) the daemon's network thread (the main thread: the tokio runtime) used so far.
fn main_thread_cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/stat")).expect("stat");
    // Fields after the command name (which is in parentheses): utime is the 12th, stime 13th.
    let rest = &stat[stat.rfind(')').expect("comm") + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    ticks / hz
}

/// A closed pty reads EIO and is "readable" for ever: the daemon must poll it on a timer, not
/// spin on it. Its network thread stays nearly idle with the port closed, before and after a
/// host used it.
#[test]
fn a_closed_pty_is_polled_not_spun() {
    let dir = tmpdir("smc3-idle");
    let (path, link) = shipped_config("smc3-2dof.toml", &dir);
    let mut d = Smc3Daemon::start(&path);
    let pid = d.child.as_ref().unwrap().id();
    let busy = |what: &str| {
        let (c0, t0) = (main_thread_cpu_s(pid), Instant::now());
        std::thread::sleep(Duration::from_millis(1500));
        let share = (main_thread_cpu_s(pid) - c0) / t0.elapsed().as_secs_f64();
        eprintln!("network thread {what}: {:.1} % of a core", share * 100.0);
        share
    };
    assert!(busy("before any host") < 0.3);
    for _ in 0..3 {
        let mut pty = open_pty(&link);
        assert_eq!(ask(&mut pty, b"[ver]").0, VERSION_REPLY);
        drop(pty);
    }
    std::thread::sleep(Duration::from_millis(100));
    assert!(busy("after the host closed the port") < 0.3);
    let mut pty = open_pty(&link);
    assert_eq!(
        ask(&mut pty, b"[ver]").0,
        VERSION_REPLY,
        "a new host is served"
    );
    d.assert_alive();
}

/// `[rdZ]`: PID iterations since the last read (4000 per simulated second with divider 1).
fn loop_count(l: &mut dyn Link) -> u16 {
    let (r, _) = ask(l, b"[rdZ]");
    assert_eq!((r[0], r[1], r[4]), (b'[', b'Z', b']'), "{r:02x?}");
    u16::from_be_bytes([r[2], r[3]])
}

/// Regression: on config/smc3-2dof.toml a step of motor 1 from pot 512 to 224 overshot by 62
/// counts (22 %), sat 24 counts past the target and crept back over 3 s: the integral wound
/// up while the motor slewed near its no-load speed, and the loop braked too late. With the
/// conditional anti-windup and the retuned gains of the shipped file, the same step over the
/// pty overshoots by at most 10 % and is within ±8 counts from 1 s on (simulated time, counted
/// with `[rdZ]`, so a slow machine does not matter). Feedback is read as `[rdA]` gives it,
/// counts/4: f ≥ 49 means ≥ 196 counts (≤ 28 past 224); 54 ≤ f ≤ 57 means 216…231.
#[test]
fn seat_mover_step_512_to_224_settles_without_windup_overshoot() {
    let dir = tmpdir("smc3-step");
    let (path, link) = shipped_config("smc3-2dof.toml", &dir);
    let mut d = Smc3Daemon::start(&path);
    let mut pty = open_pty(&link);
    // At the power-up centre and at rest.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        write_all(&mut pty, &target(b'A', 512));
        position(&mut pty);
        std::thread::sleep(Duration::from_millis(10));
    }
    let (f0, _) = position(&mut pty);
    assert!((i32::from(f0) * 4 - 512).abs() <= 8, "not at 512: {f0}");
    loop_count(&mut pty);
    write_all(&mut pty, &target(b'A', 224));
    let mut sim_s = 0.0;
    let mut trace = Vec::new();
    while sim_s < 2.0 {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the simulation stalled"
        );
        sim_s += f64::from(loop_count(&mut pty)) / 4000.0;
        let (f, t) = position(&mut pty);
        assert_eq!(t, 224 / 4, "target echoed");
        let (f2, _) = {
            let (r, _) = ask(&mut pty, b"[rdB]");
            (r[2], r[3])
        };
        trace.push((sim_s, f, f2));
        std::thread::sleep(Duration::from_millis(5));
    }
    let lowest = trace.iter().map(|s| s.1).min().expect("samples");
    let settled = trace
        .iter()
        .rev()
        .find(|s| !(54..=57).contains(&s.1))
        .map_or(0.0, |s| s.0);
    eprintln!(
        "512 → 224: lowest feedback {}…{} counts, outside 216…231 until {settled:.3} s",
        u32::from(lowest) * 4,
        u32::from(lowest) * 4 + 3
    );
    assert!(
        lowest >= 49,
        "overshoot past 10 %: feedback/4 {lowest}: {trace:?}"
    );
    for &(t, f, f2) in &trace {
        if t >= 1.0 {
            assert!(
                (54..=57).contains(&f),
                "at {t:.3} s feedback/4 {f}: {trace:?}"
            );
        }
        // Motor 2 holds the centre while motor 1 moves the seat (the seat's roll loads it:
        // up to 15 counts in `vmp run`).
        assert!(
            (i32::from(f2) * 4 - 512).abs() <= 24,
            "motor 2 at {f2}: {trace:?}"
        );
    }
    d.assert_alive();
    d.stop();
}

/// Issue 15.4: a second daemon given the same pty symlink replaced the link without a word and
/// removed it when it exited, leaving the first daemon's host nothing to open. Now it refuses
/// to start, naming the process that serves the link (its lock file `LINK.lock`), and the first
/// daemon keeps its link; a lock left by a process that died is taken over.
#[test]
fn a_second_daemon_on_the_same_pty_link_refuses_to_start() {
    let dir = tmpdir("smc3-lock");
    let (path, link) = shipped_config("smc3-2dof.toml", &dir);
    let lock = PathBuf::from(format!("{}.lock", link.display()));
    // The lock file holds the pid of the daemon that started.
    let start_holding = || {
        let d = Smc3Daemon::start(&path);
        let pid = d.child.as_ref().expect("running").id();
        let held = std::fs::read_to_string(&lock).expect("the lock file");
        assert_eq!(held.trim(), pid.to_string());
        (d, pid)
    };
    let (mut first, pid) = start_holding();

    let second = vmp()
        .arg("serve")
        .arg("--config")
        .arg(&path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("vmp serve starts");
    let out = second.wait_with_output().expect("the second daemon exits");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("process {pid}")), "{err}");
    assert!(err.contains(&link.display().to_string()), "{err}");

    // The first daemon still owns its link and answers on it.
    assert_eq!(
        std::fs::read_link(&link).expect("the link is still there"),
        first.slave
    );
    let mut pty = open_pty(&link);
    assert_eq!(ask(&mut pty, b"[ver]").0, VERSION_REPLY);
    drop(pty);
    first.assert_alive();
    first.stop();
    assert!(!lock.exists(), "the lock goes with the daemon");

    // A stale lock (its process is gone, it holds no flock) is taken over.
    let mut dead = std::process::Command::new("true").spawn().expect("true");
    let dead_pid = dead.id();
    dead.wait().expect("true exits");
    std::fs::write(&lock, format!("{dead_pid}\n")).expect("a stale lock");
    let (mut again, _) = start_holding();
    again.assert_alive();
    again.stop();
}
