//! Helpers of the `vmp serve` black-box tests: start the real binary on loopback (port 0),
//! learn its port from stdout, speak raw Moog 6DOF2000E bytes.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn vmp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vmp"))
}

/// A fresh temporary directory for one test.
pub fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vmp-serve-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Fast Moog timings for tests: power-up 0.3 s, rise 0.4 s, park 0.4 s, watchdog 0.25 s.
pub const FAST_MOOG: &str =
    "[server.moog]\npower_up_s = 0.3\nengage_s = 0.4\npark_s = 0.4\nwatchdog_s = 0.25\n";

/// The T3R3 platform file with `server` appended (a `[server]` table and its sub-tables).
pub fn write_config(dir: &Path, server: &str) -> PathBuf {
    let t3r3 = std::fs::read_to_string(root().join("config/t3r3.toml")).expect("t3r3.toml");
    let path = dir.join("platform.toml");
    std::fs::write(&path, format!("{t3r3}\n{server}")).expect("write config");
    path
}

/// The standard test server table: Moog on 127.0.0.1:0, fast timings, metrics off.
pub fn moog_server(extra: &str) -> String {
    let tcp = if extra.contains("tcp =") {
        ""
    } else {
        "tcp = []\n"
    };
    format!(
        "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\n{tcp}metrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\n{extra}\n{FAST_MOOG}"
    )
}

pub struct Daemon {
    child: Option<Child>,
    pub udp: SocketAddr,
    pub tcp: Option<SocketAddr>,
    /// The live view's address (`listening http`), when waited for.
    pub http: Option<SocketAddr>,
    /// The pseudo-terminal (`listening serial LINK -> SLAVE`): its link.
    pub serial: Option<PathBuf>,
    pub stderr_path: PathBuf,
}

impl Daemon {
    /// Start `vmp serve --config CONFIG ARGS…` and wait for its `listening udp` line.
    pub fn start(config: &Path, args: &[&str]) -> Daemon {
        Daemon::start_with(config, args, false)
    }

    /// Same, also waiting for a `listening tcp` line when `tcp`.
    pub fn start_with(config: &Path, args: &[&str], tcp: bool) -> Daemon {
        Daemon::launch(config, args, tcp, false, None)
    }

    /// Same, also waiting for the live view's `listening http` line (printed last).
    pub fn start_live(config: &Path, args: &[&str]) -> Daemon {
        Daemon::launch(config, args, false, true, None)
    }

    /// Like [`Daemon::start_with`], with the descriptor limit (`ulimit -n`) set to `nofile`.
    pub fn start_limited(config: &Path, args: &[&str], tcp: bool, nofile: Option<u64>) -> Daemon {
        Daemon::launch(config, args, tcp, false, nofile)
    }

    /// Same, waiting for the `listening udp`, `listening tcp` and `listening serial` lines.
    pub fn start_streams(config: &Path, args: &[&str]) -> Daemon {
        Daemon::launch_all(config, args, [true, true, false, true], None)
    }

    fn launch(config: &Path, args: &[&str], tcp: bool, http: bool, nofile: Option<u64>) -> Daemon {
        Daemon::launch_all(config, args, [true, tcp, http, false], nofile)
    }

    /// `wait`: for the udp, tcp, http and serial lines.
    fn launch_all(config: &Path, args: &[&str], wait: [bool; 4], nofile: Option<u64>) -> Daemon {
        let [_, tcp, http, serial] = wait;
        use std::os::unix::process::CommandExt;
        let stderr_path = config.with_extension("stderr.log");
        let stderr = std::fs::File::create(&stderr_path).expect("stderr file");
        let mut cmd = vmp();
        if let Some(n) = nofile {
            // SAFETY: setrlimit is async-signal-safe; the closure touches nothing else.
            unsafe {
                cmd.pre_exec(move || {
                    let r = libc::rlimit {
                        rlim_cur: n,
                        rlim_max: n,
                    };
                    if libc::setrlimit(libc::RLIMIT_NOFILE, &r) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        let mut child = cmd
            .arg("serve")
            .arg("--config")
            .arg(config)
            .args(args)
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
        let (mut udp, mut tcp_addr, mut http_addr, mut link) = (None, None, None, None);
        while udp.is_none()
            || (tcp && tcp_addr.is_none())
            || (http && http_addr.is_none())
            || (serial && link.is_none())
        {
            let line = match rx.recv_timeout(Duration::from_secs(60)) {
                Ok(a) => a,
                Err(_) => {
                    let _ = child.kill();
                    let err = std::fs::read_to_string(&stderr_path).unwrap_or_default();
                    panic!("vmp serve did not print `listening udp`: {err}");
                }
            };
            let (kind, addr) = line.split_once(' ').expect("`listening KIND ADDR`");
            if let Some((l, _slave)) = addr.split_once(" -> ").filter(|_| kind == "serial") {
                link = Some(PathBuf::from(l));
                continue;
            }
            let addr: SocketAddr = addr.parse().expect("a socket address");
            match kind {
                "udp" => udp = Some(addr),
                "tcp" => tcp_addr = Some(addr),
                "http" => http_addr = Some(addr),
                other => panic!("unknown listener kind {other}"),
            }
        }
        Daemon {
            child: Some(child),
            udp: udp.expect("udp"),
            tcp: tcp_addr,
            http: http_addr,
            serial: link,
            stderr_path,
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.as_ref().map(|c| c.id() as i32).unwrap_or(0)
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.pid(), sig);
        }
    }

    /// Wait for the exit (panics after `timeout`); returns the status and stderr.
    pub fn wait(mut self, timeout: Duration) -> (ExitStatus, String) {
        let mut child = self.child.take().expect("running");
        let t0 = Instant::now();
        loop {
            if let Some(st) = child.try_wait().expect("try_wait") {
                let err = std::fs::read_to_string(&self.stderr_path).unwrap_or_default();
                return (st, err);
            }
            if t0.elapsed() > timeout {
                let _ = child.kill();
                let err = std::fs::read_to_string(&self.stderr_path).unwrap_or_default();
                panic!("vmp serve did not exit within {timeout:?}: {err}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// SIGTERM, then wait (20 s at most) for a clean exit; returns stderr.
    pub fn terminate(self) -> String {
        self.signal(libc::SIGTERM);
        let (st, err) = self.wait(Duration::from_secs(20));
        assert!(st.success(), "{err}");
        err
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

// Moog wire, written out here from the spec (protocol/moog-6dof2000e.md §2, §3), not taken from
// the crate: the tests check the bytes.
pub const DISABLE: u32 = 220;
pub const PARK: u32 = 210;
pub const ENGAGE: u32 = 180;
pub const DOF_MODE: u32 = 170;
pub const RESET: u32 = 160;
pub const NEW_POSITION: u32 = 130;

pub const ST_POWER_UP: u32 = 0;
pub const ST_IDLE: u32 = 1;
pub const ST_STANDBY: u32 = 2;
pub const ST_ENGAGED: u32 = 3;
pub const ST_PARKING: u32 = 7;
pub const ST_FAULT2: u32 = 9;

pub const F_ENVELOPE: u32 = 0x0002;
pub const F_WATCHDOG: u32 = 0x0080;
pub const F_INVALID_FRAME: u32 = 0x0100;
pub const F_COMMAND_RANGE: u32 = 0x0200;
pub const IO_BASE_AT_HOME: u32 = 0x01;

/// Wire heave of neutral (settled convention, default).
pub const NEUTRAL_HEAVE: f32 = -0.2286;
pub const NEUTRAL: [f32; 6] = [0.0, 0.0, NEUTRAL_HEAVE, 0.0, 0.0, 0.0];

pub fn command(mcw: u32, v: [f32; 6]) -> [u8; 32] {
    let mut b = [0u8; 32];
    b[0..4].copy_from_slice(&mcw.to_be_bytes());
    for (i, x) in v.iter().enumerate() {
        b[4 + 4 * i..8 + 4 * i].copy_from_slice(&x.to_bits().to_be_bytes());
    }
    b
}

/// A decoded 40-byte feedback datagram.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Fb {
    pub faults: u32,
    pub io: u32,
    pub status: u32,
    pub values: [f32; 6],
    pub spare: u32,
}

impl Fb {
    pub fn state(&self) -> u32 {
        self.status & 0x0f
    }
    pub fn heave(&self) -> f32 {
        self.values[2]
    }
}

pub fn parse_fb(b: &[u8]) -> Fb {
    assert_eq!(b.len(), 40, "feedback must be 40 bytes: {b:02x?}");
    let w = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    Fb {
        faults: w(0),
        io: w(4),
        status: w(8),
        values: std::array::from_fn(|k| f32::from_bits(w(12 + 4 * k))),
        spare: w(36),
    }
}

/// A Moog host: raw bytes and this file's own decoding of the feedback, on the socket of the
/// library's host ([`vmp::client::moog::MoogHost`]), which engages.
pub struct Host {
    pub sock: UdpSocket,
    client: vmp::client::moog::MoogHost,
}

impl Host {
    pub fn new(server: SocketAddr) -> Host {
        let client = vmp::client::moog::MoogHost::with_timeout(server, Duration::from_millis(300))
            .expect("bind");
        let sock = client.socket().try_clone().expect("the host's socket");
        Host { sock, client }
    }

    /// Send raw bytes; the reply datagram's bytes, or None after the read timeout.
    pub fn raw(&self, bytes: &[u8]) -> Option<Vec<u8>> {
        raw(&self.sock, bytes)
    }

    pub fn recv(&self) -> Option<Vec<u8>> {
        recv(&self.sock)
    }

    pub fn send(&self, mcw: u32, v: [f32; 6]) -> Fb {
        let r = self.raw(&command(mcw, v)).expect("a feedback reply");
        parse_fb(&r)
    }

    /// From power-up to ENGAGED at neutral, one command per 60 Hz frame (the library's host).
    /// Returns the frames sent.
    pub fn engage(&self) -> u64 {
        self.client.engage(60.0).expect("ENGAGED")
    }
}

/// Send raw bytes on a connected socket; the reply datagram's bytes, or None after its read
/// timeout.
pub fn raw(sock: &UdpSocket, bytes: &[u8]) -> Option<Vec<u8>> {
    sock.send(bytes).expect("send");
    recv(sock)
}

/// The next datagram's bytes, or None after the socket's read timeout.
pub fn recv(sock: &UdpSocket) -> Option<Vec<u8>> {
    let mut buf = [0u8; 2048];
    match sock.recv(&mut buf) {
        Ok(n) => Some(buf[..n].to_vec()),
        Err(_) => None,
    }
}

/// Pace a loop at `rate` Hz with absolute deadlines from `t0` (the library's clients' pacing).
#[allow(unused_imports)]
pub use vmp::client::pace;

/// A CSV of numbers (the black-box tests' one reader).
pub use crate::common::Table;
