//! The relay's scheduling (`--rt-priority`, `--cpu`, `--busy-poll`): out of range or
//! impossible, refused before anything starts; given, it takes effect on the relay's threads
//! (their policy and CPU as the kernel reports them in `/proc`; the model thread kept off that
//! CPU), or the kernel's refusal is a warning and the relay runs on. The bytes still pass
//! unchanged (`relay_bytes.rs` has the busy-polling variants).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use vmp_protocol::vmp::wire::{self as vw, Frame, Message};

use super::relay_bytes::{udp_host, vmp_exchange};
use super::{read_report, vmp_config, Proc};
use crate::serve_common::{tmpdir, vmp};

/// A CPU list as the kernel writes it (`0-1`, `0,2-5`).
fn parse_cpu_list(s: &str) -> Vec<usize> {
    let mut v = Vec::new();
    for part in s.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.parse().expect("cpu"), b.parse().expect("cpu"));
                v.extend(a..=b);
            }
            None => v.push(part.parse().expect("cpu")),
        }
    }
    v
}

fn status_field(path: &Path, key: &str) -> Option<String> {
    let s = std::fs::read_to_string(path).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix(key))
        .map(|v| v.trim().to_string())
}

/// The CPUs this test process may run on.
fn our_cpus() -> Vec<usize> {
    parse_cpu_list(
        &status_field(Path::new("/proc/self/status"), "Cpus_allowed_list:")
            .expect("Cpus_allowed_list"),
    )
}

/// A CPU this process may run on (the last one: the first is usually busiest).
pub fn a_cpu() -> usize {
    *our_cpus().last().expect("a CPU")
}

/// The thread ids of `pid` whose name is `name`.
fn threads(pid: u32, name: &str) -> Vec<u32> {
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return vec![];
    };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|tid| {
            std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/comm"))
                .is_ok_and(|c| c.trim() == name)
        })
        .collect()
}

/// (policy, real-time priority) of a thread: fields 41 and 40 of its `stat`.
fn sched(pid: u32, tid: u32) -> (u32, u32) {
    let s = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).expect("stat");
    let rest = &s[s.rfind(')').expect("comm") + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // f[0] is field 3 (state).
    (f[38].parse().expect("policy"), f[37].parse().expect("prio"))
}

fn thread_cpus(pid: u32, tid: u32) -> Vec<usize> {
    let p = format!("/proc/{pid}/task/{tid}/status");
    parse_cpu_list(&status_field(Path::new(&p), "Cpus_allowed_list:").expect("cpus"))
}

/// Until `f` holds or `secs` pass (a bound on a hang, not a speed); whether it held.
fn eventually(secs: f64, f: impl Fn() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < secs {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    f()
}

const SCHED_OTHER: u32 = 0;
const SCHED_FIFO: u32 = 1;

/// Every thread named `name` of `pid` runs under SCHED_FIFO `prio` on `cpu` only.
fn fifo_on(pid: u32, name: &str, prio: u32, cpu: usize) -> bool {
    let t = threads(pid, name);
    !t.is_empty()
        && t.iter()
            .all(|&tid| sched(pid, tid) == (SCHED_FIFO, prio) && thread_cpus(pid, tid) == [cpu])
}

fn is_root() -> bool {
    // SAFETY: geteuid takes nothing and cannot fail.
    unsafe { libc::geteuid() == 0 }
}

#[test]
fn a_priority_out_of_range_and_a_cpu_not_ours_are_refused_before_anything_starts() {
    let dir = tmpdir("shadow-tuning-refused");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let c = cfg.to_str().expect("utf-8");
    let refused = |extra: &[&str]| {
        let out = vmp()
            .args(["shadow", "--config", c, "--real", "127.0.0.1:9"])
            .args(["--listen", "127.0.0.1:0"])
            .args(extra)
            .output()
            .expect("vmp shadow runs");
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!String::from_utf8_lossy(&out.stdout).contains("listening"));
        err
    };
    let err = refused(&["--rt-priority", "100"]);
    assert!(
        err.contains("--rt-priority") && err.contains("0..=99"),
        "{err}"
    );
    let err = refused(&["--rt-priority=-1"]);
    assert!(err.contains("--rt-priority"), "{err}");
    // A CPU this process may not run on (beyond any machine's, or outside our set).
    let mine = our_cpus();
    let not_ours = (0..4096).rev().find(|c| !mine.contains(c)).expect("a cpu");
    let err = refused(&["--cpu", &not_ours.to_string()]);
    assert!(
        err.contains(&format!("--cpu {not_ours}")) && err.contains("may run on CPUs"),
        "{err}"
    );
    let err = refused(&["--cpu", "many"]);
    assert!(err.contains("--cpu"), "{err}");
}

#[test]
fn the_relay_threads_run_under_sched_fifo_on_the_cpu_asked_and_the_model_off_it() {
    let dir = tmpdir("shadow-tuning-fifo");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    let cpu = a_cpu();
    let cpu_s = cpu.to_string();
    let rep = dir.join("udp.json");
    let tuned = ["--rt-priority", "7", "--cpu", &cpu_s, "--quiet"];

    // UDP: the shadow in front of the daemon's UDP port.
    let mut args = vec!["--listen", "127.0.0.1:0", "--report"];
    args.push(rep.to_str().expect("utf-8"));
    args.extend_from_slice(&tuned);
    let real = daemon.udp.expect("udp").to_string();
    let shadow = Proc::shadow(&cfg, &real, &args, &["udp", "tcp"]);
    let pid = shadow.pid();
    let host = udp_host(shadow.udp.expect("udp"));
    let (mut sent, mut got, mut seq) = (Vec::new(), Vec::new(), 0u32);
    let d = vmp_exchange(&host, &mut seq, Message::Describe, &mut sent, &mut got);
    assert!(matches!(d.message, Message::Description(_)), "{d:?}");
    let f = vmp_exchange(&host, &mut seq, Message::Poll, &mut sent, &mut got);
    assert!(matches!(f.message, Message::Feedback(_)), "{f:?}");
    // The UDP thread relayed those: it had set itself up before its first poll.
    let root = is_root();
    if root {
        assert!(fifo_on(pid, "shadow-udp", 7, cpu), "{}", shadow.stderr());
        assert!(
            eventually(10.0, || fifo_on(pid, "shadow-tcp", 7, cpu)),
            "{}",
            shadow.stderr()
        );
    } else {
        assert!(
            eventually(10.0, || shadow.stderr().contains("SCHED_FIFO refused")),
            "{}",
            shadow.stderr()
        );
    }
    // The model: normal scheduling, and off the relay's CPU when there is another.
    let model_ok = || {
        let t = threads(pid, "shadow-model");
        t.len() == 1 && {
            let cpus = thread_cpus(pid, t[0]);
            sched(pid, t[0]).0 == SCHED_OTHER
                && if our_cpus().len() > 1 {
                    !cpus.contains(&cpu) && !cpus.is_empty()
                } else {
                    cpus == [cpu]
                }
        }
    };
    assert!(eventually(10.0, model_ok), "{}", shadow.stderr());
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    let r = read_report(&rep);
    let s = &r["relay_settings"];
    assert_eq!(s["rt_priority"], 7, "{r:#}");
    assert_eq!(s["cpu"], cpu, "{r:#}");
    assert_eq!(s["busy_poll"], false, "{r:#}");
    if root {
        assert_eq!(s["refused"], serde_json::json!([]), "{r:#}");
    }
    assert!(r["relay"]["host_chunks"].as_u64() >= Some(2), "{r:#}");

    // TCP: the pump threads of a connection are set up as well.
    let real = daemon.tcp.expect("tcp").to_string();
    let mut args = vec!["--listen", "127.0.0.1:0"];
    args.extend_from_slice(&tuned);
    let shadow = Proc::shadow(&cfg, &real, &args, &["udp", "tcp"]);
    let pid = shadow.pid();
    let mut host = TcpStream::connect(shadow.tcp.expect("tcp")).expect("connect");
    host.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    host.write_all(&Frame::new(1, 0, Message::Describe).emit_framed())
        .expect("write");
    let mut asm = vw::Reassembler::new();
    let mut buf = [0u8; 9000];
    loop {
        let n = host.read(&mut buf).expect("a reply through the shadow");
        assert!(n > 0, "closed");
        if !asm.push(&buf[..n]).is_empty() {
            break;
        }
    }
    if root {
        // Both pumps relayed (the reply came back): each had set itself up first.
        assert!(fifo_on(pid, "shadow-tcp-up", 7, cpu), "{}", shadow.stderr());
        assert!(
            fifo_on(pid, "shadow-tcp-down", 7, cpu),
            "{}",
            shadow.stderr()
        );
    }
    drop(host);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A kernel that refuses SCHED_FIFO (here: the shadow run without CAP_SYS_NICE): a warning,
/// the refusal in the report, and the relay runs on at normal priority.
#[test]
fn a_refused_priority_is_a_warning_and_the_relay_runs_on() {
    let dir = tmpdir("shadow-tuning-no-cap");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    let rep = dir.join("r.json");
    let c = cfg.to_str().expect("utf-8");
    let real = daemon.udp.expect("udp").to_string();
    let args = [
        "shadow",
        "--config",
        c,
        "--real",
        &real,
        "--listen",
        "127.0.0.1:0",
        "--quiet",
        "--rt-priority",
        "9",
        "--report",
        rep.to_str().expect("utf-8"),
    ];
    let cmd = if is_root() {
        // Root may: drop the capability for this run (setpriv, util-linux).
        let mut cmd = std::process::Command::new("setpriv");
        cmd.args(["--bounding-set", "-sys_nice", "--"])
            .arg(env!("CARGO_BIN_EXE_vmp"));
        cmd
    } else {
        vmp()
    };
    let shadow = Proc::start_cmd(cmd, &args, &["udp", "tcp"], dir.join("shadow.log"));
    let pid = shadow.pid();
    let host = udp_host(shadow.udp.expect("udp"));
    let (mut sent, mut got, mut seq) = (Vec::new(), Vec::new(), 0u32);
    let d = vmp_exchange(&host, &mut seq, Message::Describe, &mut sent, &mut got);
    assert!(matches!(d.message, Message::Description(_)), "{d:?}");
    let t = threads(pid, "shadow-udp");
    assert_eq!(t.len(), 1);
    assert_eq!(sched(pid, t[0]).0, SCHED_OTHER);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(
        err.contains("SCHED_FIFO refused") && err.contains("at normal priority"),
        "{err}"
    );
    let r = read_report(&rep);
    let refused = r["relay_settings"]["refused"].as_array().expect("a list");
    assert!(
        refused
            .iter()
            .any(|n| n.as_str().is_some_and(|s| s.contains("SCHED_FIFO refused"))),
        "{r:#}"
    );
}

/// The serial relay's two threads (SMC3 through the pseudo-terminal) take the same settings.
#[test]
fn the_serial_relay_threads_run_under_sched_fifo_on_the_cpu_asked() {
    let dir = tmpdir("shadow-tuning-serial");
    let cfg = super::serial::smc3_config(&dir, "smc3.toml", "real-tty");
    let daemon = Proc::serve(&cfg, &["tcp", "serial"]);
    let (real_link, _) = daemon.serial.clone().expect("the daemon's pty");
    let link = dir.join("shadow-tty");
    let cpu = a_cpu();
    let cpu_s = cpu.to_string();
    let shadow = Proc::shadow(
        &cfg,
        real_link.to_str().expect("utf-8"),
        &[
            "--listen",
            link.to_str().expect("utf-8"),
            "--quiet",
            "--rt-priority",
            "7",
            "--cpu",
            &cpu_s,
        ],
        &["serial"],
    );
    let pid = shadow.pid();
    let mut port = super::serial::open_port(&link);
    // Both threads relayed (the question one way, the answer the other): each had set itself
    // up first. Thread names are cut to 15 bytes.
    assert_eq!(super::serial::ask(&mut port, b"[ver]"), b"[v\x00\x46]");
    if is_root() {
        assert!(
            fifo_on(pid, "shadow-serial-u", 7, cpu),
            "{}",
            shadow.stderr()
        );
        assert!(
            fifo_on(pid, "shadow-serial-d", 7, cpu),
            "{}",
            shadow.stderr()
        );
    } else {
        assert!(
            shadow.stderr().contains("SCHED_FIFO refused"),
            "{}",
            shadow.stderr()
        );
    }
    drop(port);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
