//! The client libraries of `clients/` (issue 25) against a real `vmp serve`: the Python package
//! (installed into the tests' venv by tests/py/setup-venv.sh), the C library (compiled here with
//! `cc`) and the C# one (compiled with Mono's `mcs`, run with `mono`). A missing compiler skips
//! its tests, saying so, except in CI (`CI` set), where it fails them. Each runs its example session — describe, engage, a second of poses, the
//! feedback, park — and the failures a host meets: no daemon, a fault latched by a bad pose, the
//! watchdog, a lapsed address proof.

use crate::serve_common;

use serve_common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Fast timings so that the watchdog and the proof's lapse are seen in about a second.
fn clients_server() -> String {
    "[server]\ndialect = \"vmp\"\nudp = [\"127.0.0.1:0\"]\ntcp = [\"127.0.0.1:0\"]\n\
     metrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\n\n\
     [server.vmp]\nengage_time_s = 0.3\npark_time_s = 0.3\nwatchdog_ms = 300\n\
     validation_lifetime_ms = 600\n"
        .to_string()
}

/// A loopback port nothing listens on (bound, then let go).
fn closed_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind a free port");
    l.local_addr().expect("addr").port()
}

/// Run a client command; its output after checking it passed and printed every `PASS check:`.
fn run_checks(mut cmd: Command, checks: &[&str]) -> String {
    let out = cmd.output().expect("the client runs");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{text}");
    assert!(out.status.success(), "client failed:\n{text}\n{err}");
    for check in checks {
        assert!(
            text.contains(&format!("PASS {check}:")),
            "{check} not passed:\n{text}\n{err}"
        );
    }
    text
}

fn python() -> String {
    let setup = Command::new(root().join("tests/py/setup-venv.sh"))
        .output()
        .expect("tests/py/setup-venv.sh runs");
    assert!(
        setup.status.success(),
        "venv: {}",
        String::from_utf8_lossy(&setup.stderr)
    );
    String::from_utf8_lossy(&setup.stdout).trim().to_string()
}

fn python_cases(args: &[&str], cases: &[&str], checks: &[&str]) {
    let mut cmd = Command::new(python());
    cmd.arg(root().join("clients/python/examples/session.py"))
        .args(args);
    for c in cases {
        cmd.args(["--case", c]);
    }
    run_checks(cmd, checks);
}

const SESSION: &[&str] = &["describe", "engage", "poses", "park"];
const BAD_POSE: &[&str] = &["bad pose", "fault latched", "engage refused", "reset"];

#[test]
fn python_client_over_udp() {
    let dir = tmpdir("client-py-udp");
    let d = Daemon::start_with(&write_config(&dir, &clients_server()), &[], true);
    let udp = d.udp.to_string();
    let mut checks = SESSION.to_vec();
    checks.extend(["stream"]);
    checks.extend(BAD_POSE);
    checks.extend(["keep-alive", "watchdog", "pose after watchdog", "recovered"]);
    checks.extend(["lapsed proof", "stream stops", "renewal"]);
    python_cases(
        &["--udp", &udp],
        &["session", "bad_pose", "watchdog", "lapsed"],
        &checks,
    );
    d.terminate();
}

#[test]
fn python_client_over_tcp() {
    let dir = tmpdir("client-py-tcp");
    let d = Daemon::start_with(&write_config(&dir, &clients_server()), &[], true);
    let tcp = d.tcp.expect("tcp").to_string();
    let mut checks = SESSION.to_vec();
    checks.extend(["stream"]);
    checks.extend(BAD_POSE);
    checks.extend(["keep-alive", "watchdog"]);
    python_cases(
        &["--tcp", &tcp],
        &["session", "bad_pose", "watchdog"],
        &checks,
    );
    d.terminate();
}

#[test]
fn python_client_without_a_daemon() {
    let closed = format!("127.0.0.1:{}", closed_port());
    python_cases(
        &["--closed", &closed],
        &["unreachable"],
        &["unreachable udp", "unreachable tcp"],
    );
}

/// Run a compiler; `None`, saying so, when it is not installed (outside CI).
fn compile(mut cmd: Command, what: &str) -> Option<()> {
    let out = match cmd.output() {
        Ok(o) => o,
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "{what}: no compiler in CI ({cmd:?}: {e})"
            );
            eprintln!("SKIPPED the {what} tests: no compiler ({cmd:?}: {e})");
            return None;
        }
    };
    assert!(
        out.status.success(),
        "{what} does not compile:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Some(())
}

/// The C library and its example host, compiled with `cc` (C99, warnings as errors).
fn c_example(dir: &Path) -> Option<PathBuf> {
    let src = root().join("clients/c");
    let exe = dir.join("example_sine");
    let mut cmd = Command::new("cc");
    cmd.args([
        "-std=c99",
        "-Wall",
        "-Wextra",
        "-pedantic",
        "-Werror",
        "-O2",
    ])
    .arg(src.join("example_sine.c"))
    .arg(src.join("vmp_client.c"))
    .arg("-o")
    .arg(&exe)
    .arg("-lm");
    compile(cmd, "C client").map(|()| exe)
}

/// The C# library and its example, compiled with `mcs` (warnings as errors), run by `mono`.
fn csharp_example(dir: &Path) -> Option<PathBuf> {
    let src = root().join("clients/csharp");
    let exe = dir.join("example.exe");
    let mut cmd = Command::new("mcs");
    cmd.arg("-warnaserror")
        .arg(format!("-out:{}", exe.display()))
        .arg(src.join("Example.cs"))
        .arg(src.join("VmpClient.cs"));
    compile(cmd, "C# client").map(|()| exe)
}

fn csharp_case(
    exe: &Path,
    transport: &str,
    addr: std::net::SocketAddr,
    case: &str,
    checks: &[&str],
) {
    let mut cmd = Command::new("mono");
    cmd.arg(exe).args([
        transport,
        &addr.ip().to_string(),
        &addr.port().to_string(),
        case,
    ]);
    run_checks(cmd, checks);
}

#[test]
fn csharp_client_over_udp() {
    let dir = tmpdir("client-cs-udp");
    let Some(exe) = csharp_example(&dir) else {
        return;
    };
    let d = Daemon::start_with(&write_config(&dir, &clients_server()), &[], true);
    csharp_case(&exe, "udp", d.udp, "session", SESSION);
    csharp_case(&exe, "udp", d.udp, "bad_pose", BAD_POSE);
    let watchdog = &["watchdog", "pose after watchdog", "recovered"];
    csharp_case(&exe, "udp", d.udp, "watchdog", watchdog);
    csharp_case(&exe, "udp", d.udp, "lapsed", &["lapsed proof", "renewal"]);
    d.terminate();
}

#[test]
fn csharp_client_over_tcp_and_without_a_daemon() {
    let dir = tmpdir("client-cs-tcp");
    let Some(exe) = csharp_example(&dir) else {
        return;
    };
    let d = Daemon::start_with(&write_config(&dir, &clients_server()), &[], true);
    let tcp = d.tcp.expect("tcp");
    csharp_case(&exe, "tcp", tcp, "session", SESSION);
    d.terminate();
    let closed: std::net::SocketAddr = format!("127.0.0.1:{}", closed_port())
        .parse()
        .expect("addr");
    csharp_case(&exe, "udp", closed, "unreachable", &["unreachable udp"]);
    csharp_case(&exe, "tcp", closed, "unreachable", &["unreachable tcp"]);
}

fn c_case(exe: &Path, transport: &str, addr: std::net::SocketAddr, case: &str, checks: &[&str]) {
    let mut cmd = Command::new(exe);
    cmd.args([
        transport,
        &addr.ip().to_string(),
        &addr.port().to_string(),
        "1",
        case,
    ]);
    run_checks(cmd, checks);
}

#[test]
fn c_client_over_udp() {
    let dir = tmpdir("client-c-udp");
    let Some(exe) = c_example(&dir) else { return };
    let d = Daemon::start_with(&write_config(&dir, &clients_server()), &[], true);
    c_case(&exe, "udp", d.udp, "session", SESSION);
    c_case(&exe, "udp", d.udp, "bad_pose", BAD_POSE);
    let watchdog = &["watchdog", "pose after watchdog", "recovered"];
    c_case(&exe, "udp", d.udp, "watchdog", watchdog);
    c_case(&exe, "udp", d.udp, "lapsed", &["lapsed proof", "renewal"]);
    d.terminate();
}

#[test]
fn c_client_over_tcp() {
    let dir = tmpdir("client-c-tcp");
    let Some(exe) = c_example(&dir) else { return };
    let d = Daemon::start_with(&write_config(&dir, &clients_server()), &[], true);
    let tcp = d.tcp.expect("tcp");
    c_case(&exe, "tcp", tcp, "session", SESSION);
    c_case(&exe, "tcp", tcp, "bad_pose", BAD_POSE);
    d.terminate();
}

#[test]
fn c_client_without_a_daemon() {
    let dir = tmpdir("client-c-none");
    let Some(exe) = c_example(&dir) else { return };
    let closed: std::net::SocketAddr = format!("127.0.0.1:{}", closed_port())
        .parse()
        .expect("addr");
    c_case(&exe, "udp", closed, "unreachable", &["unreachable udp"]);
    c_case(&exe, "tcp", closed, "unreachable", &["unreachable tcp"]);
}
