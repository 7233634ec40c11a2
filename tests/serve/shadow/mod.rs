//! `vmp shadow`, black box over loopback: a second `vmp serve` daemon plays the real
//! controller, a host talks to it through the shadow (and, for the byte checks, through a spy
//! of the test's own between the shadow and the daemon, which logs what crosses it).

pub(crate) mod deviation;
mod errors;
mod kernel;
mod relay_bytes;
mod serial;
mod tuning;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use crate::serve_common::{root, vmp};

/// The shipped Moog base with a test `[server]`: loopback port 0, fast timings, no live view;
/// `plate_mass` replaces the payload's 600 kg when given.
pub fn moog_config(dir: &Path, name: &str, plate_mass: Option<f64>) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/moog-6dof2000e.toml")).expect("moog");
    let at = text.find("\n[server]\n").expect("a [server] table");
    let mut body = text[..at].to_string();
    if let Some(m) = plate_mass {
        assert!(
            body.contains("\nmass = 600.0\n"),
            "the plate's mass line changed"
        );
        body = body.replacen("\nmass = 600.0\n", &format!("\nmass = {m:.1}\n"), 1);
    }
    let server = "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\ntcp = []\n\
                  http = \"off\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\n\n\
                  [server.moog]\npower_up_s = 0.3\nengage_s = 0.4\npark_s = 0.4\nwatchdog_s = 0.5\n";
    let path = dir.join(name);
    std::fs::write(&path, format!("{body}\n{server}")).expect("write config");
    path
}

/// The T3R3 behind the vmp dialect on loopback UDP and TCP (port 0), no live view;
/// `plate_mass` replaces its 200 kg when given.
pub fn vmp_config(dir: &Path, name: &str, plate_mass: Option<f64>) -> PathBuf {
    let mut body = std::fs::read_to_string(root().join("config/t3r3.toml")).expect("t3r3");
    if let Some(m) = plate_mass {
        assert!(
            body.contains("\nmass = 200.0\n"),
            "the plate's mass line changed"
        );
        body = body.replacen("\nmass = 200.0\n", &format!("\nmass = {m:.1}\n"), 1);
    }
    let server = "[server]\ndialect = \"vmp\"\nudp = [\"127.0.0.1:0\"]\ntcp = [\"127.0.0.1:0\"]\n\
                  http = \"off\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\n";
    let path = dir.join(name);
    std::fs::write(&path, format!("{body}\n{server}")).expect("write config");
    path
}

/// A `vmp serve` or `vmp shadow` child with what it announced.
pub struct Proc {
    child: Option<Child>,
    pub udp: Option<SocketAddr>,
    pub tcp: Option<SocketAddr>,
    /// `listening serial LINK -> SLAVE`.
    pub serial: Option<(PathBuf, PathBuf)>,
    /// Every stdout line after the `listening` ones.
    out: Arc<Mutex<Vec<String>>>,
    pub stderr_path: PathBuf,
}

impl Proc {
    /// `vmp ARGS…`, waiting for the `listening` lines of the kinds in `want` ("udp", "tcp",
    /// "serial").
    pub fn start(args: &[&str], want: &[&str], stderr_path: PathBuf) -> Proc {
        Proc::start_cmd(vmp(), args, want, stderr_path)
    }

    /// [`Proc::start`] with `cmd` as the program (vmp itself, or a wrapper that runs it).
    pub fn start_cmd(
        mut cmd: std::process::Command,
        args: &[&str],
        want: &[&str],
        stderr_path: PathBuf,
    ) -> Proc {
        let stderr = std::fs::File::create(&stderr_path).expect("stderr file");
        let mut child = cmd
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::from(stderr))
            .spawn()
            .expect("vmp starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        let out: Arc<Mutex<Vec<String>>> = Arc::default();
        let out2 = out.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                match line.strip_prefix("listening ") {
                    Some(a) => {
                        let _ = tx.send(a.trim().to_string());
                    }
                    None => out2.lock().expect("lock").push(line),
                }
            }
        });
        let mut p = Proc {
            child: Some(child),
            udp: None,
            tcp: None,
            serial: None,
            out,
            stderr_path,
        };
        let have = |p: &Proc, k: &str| match k {
            "udp" => p.udp.is_some(),
            "tcp" => p.tcp.is_some(),
            "serial" => p.serial.is_some(),
            _ => true,
        };
        while !want.iter().all(|k| have(&p, k)) {
            let Ok(line) = rx.recv_timeout(Duration::from_secs(60)) else {
                panic!("vmp {args:?} did not announce {want:?}: {}", p.stderr());
            };
            let (kind, rest) = line.split_once(' ').expect("`listening KIND ADDR`");
            match kind {
                "udp" => p.udp = Some(rest.parse().expect("address")),
                "tcp" => p.tcp = Some(rest.parse().expect("address")),
                "serial" => {
                    let (l, s) = rest.split_once(" -> ").expect("LINK -> SLAVE");
                    p.serial = Some((PathBuf::from(l), PathBuf::from(s)));
                }
                _ => {}
            }
        }
        p
    }

    /// `vmp serve --config CONFIG`.
    pub fn serve(config: &Path, want: &[&str]) -> Proc {
        let c = config.to_str().expect("utf-8 path");
        Proc::start(
            &["serve", "--config", c],
            want,
            config.with_extension("serve.log"),
        )
    }

    /// `vmp shadow --config CONFIG --real REAL ARGS…`.
    pub fn shadow(config: &Path, real: &str, args: &[&str], want: &[&str]) -> Proc {
        let c = config.to_str().expect("utf-8 path");
        let mut all = vec!["shadow", "--config", c, "--real", real];
        all.extend_from_slice(args);
        Proc::start(&all, want, config.with_extension("shadow.log"))
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// The child's process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).expect("running")
    }

    /// SIGTERM, then the exit status, stdout (after the `listening` lines) and stderr.
    pub fn stop(mut self) -> (ExitStatus, String, String) {
        let mut child = self.child.take().expect("running");
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(child.id() as i32, libc::SIGTERM);
        }
        let t0 = Instant::now();
        let status = loop {
            if let Some(st) = child.try_wait().expect("try_wait") {
                break st;
            }
            if t0.elapsed() > Duration::from_secs(60) {
                let _ = child.kill();
                panic!("did not exit within 60 s after SIGTERM: {}", self.stderr());
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        // The reader thread has the rest of stdout shortly after the exit.
        std::thread::sleep(Duration::from_millis(100));
        let out = self.out.lock().expect("lock").join("\n");
        (status, out, self.stderr())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What crossed a spy, in order: (towards the real controller?, bytes).
pub type SpyLog = Arc<Mutex<Vec<(bool, Vec<u8>)>>>;

/// A logging relay of the test's own between the shadow and the daemon: UDP for one client,
/// or TCP for one connection.
pub struct Spy {
    pub addr: SocketAddr,
    pub log: SpyLog,
    stop: Arc<AtomicBool>,
}

impl Drop for Spy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Spy {
    /// The host side on its own socket, the daemon's on another (so that nothing but the
    /// host's traffic is addressed to `addr`: what the kernel path's tap takes for a host's).
    pub fn udp(upstream: SocketAddr) -> Spy {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sock.set_read_timeout(Some(Duration::from_millis(50)))
            .expect("timeout");
        let up = UdpSocket::bind("127.0.0.1:0").expect("bind");
        up.connect(upstream).expect("connect");
        up.set_read_timeout(Some(Duration::from_millis(50)))
            .expect("timeout");
        let addr = sock.local_addr().expect("addr");
        let log: SpyLog = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let client: Arc<Mutex<Option<SocketAddr>>> = Arc::default();
        let (l, s, c) = (log.clone(), stop.clone(), client.clone());
        let (down, up2) = (
            sock.try_clone().expect("clone"),
            up.try_clone().expect("clone"),
        );
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65_536];
            while !s.load(Ordering::Relaxed) {
                let Ok((n, from)) = sock.recv_from(&mut buf) else {
                    continue;
                };
                let data = buf[..n].to_vec();
                *c.lock().expect("lock") = Some(from);
                let _ = up.send(&data);
                l.lock().expect("lock").push((true, data));
            }
        });
        let (l, s) = (log.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65_536];
            while !s.load(Ordering::Relaxed) {
                let Ok(n) = up2.recv(&mut buf) else {
                    continue;
                };
                let data = buf[..n].to_vec();
                if let Some(to) = *client.lock().expect("lock") {
                    let _ = down.send_to(&data, to);
                }
                l.lock().expect("lock").push((false, data));
            }
        });
        Spy { addr, log, stop }
    }

    pub fn tcp(upstream: SocketAddr) -> Spy {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
        let addr = listener.local_addr().expect("addr");
        let log: SpyLog = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (l, s) = (log.clone(), stop.clone());
        std::thread::spawn(move || {
            let Ok((down, _)) = listener.accept() else {
                return;
            };
            let Ok(up) = TcpStream::connect(upstream) else {
                return;
            };
            let pump = |mut from: TcpStream, mut to: TcpStream, towards: bool| {
                let (l, s) = (l.clone(), s.clone());
                std::thread::spawn(move || {
                    let _ = from.set_read_timeout(Some(Duration::from_millis(50)));
                    let mut buf = vec![0u8; 65_536];
                    while !s.load(Ordering::Relaxed) {
                        match from.read(&mut buf) {
                            Ok(0) => {
                                let _ = to.shutdown(std::net::Shutdown::Write);
                                break;
                            }
                            Ok(n) => {
                                let _ = to.write_all(&buf[..n]);
                                l.lock().expect("lock").push((towards, buf[..n].to_vec()));
                            }
                            Err(_) => continue,
                        }
                    }
                })
            };
            let a = pump(
                down.try_clone().expect("clone"),
                up.try_clone().expect("clone"),
                true,
            );
            let b = pump(up, down, false);
            let _ = a.join();
            let _ = b.join();
        });
        Spy { addr, log, stop }
    }

    /// The bytes that went one way, in order (datagrams as they were; stream chunks joined).
    pub fn went(&self, towards_real: bool) -> Vec<Vec<u8>> {
        self.log
            .lock()
            .expect("lock")
            .iter()
            .filter(|(d, _)| *d == towards_real)
            .map(|(_, b)| b.clone())
            .collect()
    }
}

/// A vmp host, having sent Engage: Poll through `exchange` every 10 ms until a feedback says
/// engaged (20 s at most).
pub fn poll_until_engaged(
    mut exchange: impl FnMut(vmp_protocol::vmp::wire::Message) -> vmp_protocol::vmp::wire::Frame,
) {
    use vmp_protocol::vmp::wire::{Message, WireState};
    let t0 = Instant::now();
    loop {
        if let Message::Feedback(fb) = exchange(Message::Poll).message {
            if fb.state == WireState::Engaged {
                return;
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "not engaged");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The report a shadow wrote.
pub fn read_report(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("the report was written");
    serde_json::from_str(&text).expect("the report is JSON")
}

/// The worst channel's NRMSE % in a report.
pub fn worst_pct(report: &serde_json::Value) -> f64 {
    report["worst_channel"]["nrmse_pct"]
        .as_f64()
        .unwrap_or_else(|| panic!("no worst channel in {report:#}"))
}
