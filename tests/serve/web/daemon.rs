//! The live view of the real daemon: `vmp serve` (the binary) with `http = "127.0.0.1:0"`, a
//! Moog host on loopback moving the platform, the HTTP side read as a page and an operator
//! read it, and the page in headless Chromium.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;

use super::browser::{open_live, shot, text, wait_moved_up};
use super::cdp::{browser_or_skip, Browser};
use super::fake::{get, raw};
use crate::serve_common::{
    pace, tmpdir, write_config, Daemon, Host, NEUTRAL, NEUTRAL_HEAVE, NEW_POSITION,
};

/// The Moog test table with the live view on a free port; `park_s` as given.
fn live_config(name: &str, park_s: f64) -> std::path::PathBuf {
    let dir = tmpdir(name);
    let server = format!(
        "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\ntcp = []\n\
         http = \"127.0.0.1:0\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 10.0\n\
         [server.moog]\npower_up_s = 0.3\nengage_s = 0.4\npark_s = {park_s}\nwatchdog_s = 0.25\n"
    );
    write_config(&dir, &server)
}

/// A Moog host on its own thread: engages, then sends NEW POSITION at 60 Hz, its heave
/// moving smoothly (at most 5 cm/s) toward the target heave the test sets (m above neutral).
struct MovingHost {
    target: Arc<Mutex<f32>>,
    engaged: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl MovingHost {
    fn start(udp: SocketAddr) -> MovingHost {
        let target = Arc::new(Mutex::new(0.0f32));
        let engaged = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (t, e, s) = (target.clone(), engaged.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let host = Host::new(udp);
            host.engage();
            e.store(true, Ordering::Release);
            let t0 = Instant::now();
            let mut heave = 0.0f32;
            let mut k = 0;
            while !s.load(Ordering::Acquire) {
                let want = *t.lock().expect("target");
                let step = 0.05 / 60.0;
                heave += (want - heave).clamp(-step, step);
                let mut v = NEUTRAL;
                // Wire heave: up is more negative (protocol/moog-6dof2000e.md §10).
                v[2] = NEUTRAL_HEAVE - heave;
                let _ = host.raw(&crate::serve_common::command(NEW_POSITION, v));
                pace(t0, k, 60.0);
                k += 1;
            }
        });
        MovingHost {
            target,
            engaged,
            stop,
            thread: Some(thread),
        }
    }

    fn wait_engaged(&self) {
        let t0 = Instant::now();
        while !self.engaged.load(Ordering::Acquire) {
            assert!(t0.elapsed() < Duration::from_secs(30), "not engaged");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn heave_to(&self, m: f32) {
        *self.target.lock().expect("target") = m;
    }

    fn stop(mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.join().expect("host thread");
        }
    }
}

pub(super) fn json(addr: SocketAddr, path: &str) -> Value {
    let r = get(addr, path);
    assert_eq!(r.status, 200, "{path}: {}", r.head);
    serde_json::from_str(&r.body).unwrap_or_else(|e| panic!("{path}: {e}: {}", r.body))
}

/// The value of the sample `line` (a metric with its labels) on a /metrics page.
fn sample(page: &str, line: &str) -> Option<f64> {
    page.lines()
        .find_map(|l| l.strip_prefix(line)?.strip_prefix(' ')?.parse().ok())
}

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "{what}: not within {timeout:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `/health`, `/metrics`, `/api/describe` and `/api/snapshot` of a daemon a host commands;
/// then SIGTERM: unhealthy at once, while the platform parks.
#[test]
fn the_daemon_serves_its_health_metrics_and_state_while_a_host_commands() {
    // Parking takes 6 s: the window in which /health must say 503 before the daemon exits.
    let cfg = live_config("live-metrics", 6.0);
    let d = Daemon::start_live(&cfg, &[]);
    let http = d.http.expect("listening http");
    // Logged on stderr after the `listening` lines on stdout: wait for it.
    let url = format!("live view at http://{http}/");
    wait_for("the URL printed", Duration::from_secs(10), || {
        d.stderr().contains(&url)
    });
    wait_for("healthy", Duration::from_secs(10), || {
        get(http, "/health").status == 200
    });
    assert_eq!(get(http, "/health").body, "ok\n");

    let describe = json(http, "/api/describe");
    assert_eq!(describe["mode"], "live");
    assert_eq!(describe["source"], "moog-6dof2000e");
    assert_eq!(describe["legs"].as_array().map(Vec::len), Some(6));

    let t0 = json(http, "/api/snapshot")["frame"]["tick"].as_u64();
    wait_for(
        "the frame follows the worker",
        Duration::from_secs(10),
        || json(http, "/api/snapshot")["frame"]["tick"].as_u64() > t0,
    );
    let s = json(http, "/api/snapshot");
    // Before any host: powering up (0.3 s), then idle.
    assert!(
        matches!(s["status"]["state"].as_str(), Some("power_up" | "idle")),
        "{}",
        s["status"]
    );
    assert_eq!(s["status"]["host"], Value::Null);

    let host = MovingHost::start(d.udp);
    host.wait_engaged();
    // A malformed datagram from another source: counted, reported, refused by reason.
    let stranger = Host::new(d.udp);
    let _ = stranger.raw(&[0u8; 7]);
    wait_for("engaged in the status", Duration::from_secs(10), || {
        json(http, "/api/snapshot")["status"]["state"] == "engaged"
    });
    host.heave_to(0.03);
    // Until the heave is there and the host has sent 60 commands (the commands come at
    // 60 Hz; a loaded machine only takes longer).
    let followed = |s: &Value| {
        let z = s["frame"]["pose"][2].as_f64().unwrap_or(f64::NAN);
        let udp = &s["status"]["transports"]["udp"];
        (z - 0.03).abs() < 0.01
            && udp["messages_in"].as_u64() > Some(60)
            && udp["bytes_out"].as_u64() > Some(60 * 40)
            && s["status"]["counters"]["ticks"].as_u64() > Some(1000)
    };
    wait_for(
        "the snapshot follows the host",
        Duration::from_secs(20),
        || followed(&json(http, "/api/snapshot")),
    );
    let s = json(http, "/api/snapshot");
    let st = &s["status"];
    assert!(
        st["host"]
            .as_str()
            .is_some_and(|h| h.starts_with("udp:127.0.0.1:")),
        "{st}"
    );
    assert!(
        st["transports"]["udp"]["messages_in"].as_u64() > Some(60),
        "{st}"
    );
    assert!(
        st["transports"]["udp"]["bytes_out"].as_u64() > Some(60 * 40),
        "{st}"
    );
    assert_eq!(
        st["transports"].as_object().map(|o| o.len()),
        Some(1),
        "{st}"
    );
    assert!(st["counters"]["ticks"].as_u64() > Some(1000), "{st}");
    assert!(st["timing_us"]["lateness_p50"].as_f64() > Some(0.0), "{st}");

    let m = get(http, "/metrics");
    assert_eq!(m.status, 200);
    assert!(m.head.contains("text/plain; version=0.0.4"), "{}", m.head);
    let page = &m.body;
    let want = |line: &str| {
        sample(page, line).unwrap_or_else(|| panic!("no `{line}` in /metrics:\n{page}"))
    };
    assert_eq!(want("vmp_state{state=\"engaged\"}"), 1.0);
    assert_eq!(want("vmp_host_commanding"), 1.0);
    assert!(want("vmp_ticks_total") > 1000.0);
    assert!(want("vmp_messages_received_total{transport=\"udp\"}") > 60.0);
    assert!(want("vmp_bytes_sent_total{transport=\"udp\"}") > 2400.0);
    want("vmp_overruns_total");
    let ticks = want("vmp_tick_lateness_seconds_count");
    assert!(ticks > 1000.0, "{ticks}");
    assert_eq!(want("vmp_tick_lateness_seconds_bucket{le=\"+Inf\"}"), ticks);
    assert!(want("vmp_step_seconds_count") > 1000.0);
    assert!(want("process_resident_memory_bytes") > 1e6);
    let stranger_refused = page
        .lines()
        .filter(|l| l.starts_with("vmp_refusals_total{") || l.starts_with("vmp_violations_total{"))
        .count();
    assert!(
        want("vmp_decode_errors_total") + want("vmp_ignored_peers_total") >= 1.0
            || stranger_refused > 0,
        "the malformed datagram is counted:\n{page}"
    );
    assert!(page.contains("# TYPE vmp_tick_lateness_seconds histogram"));

    // Read-only and bounded: other methods, unknown paths.
    let post = raw(
        http,
        b"POST /api/snapshot HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\n\r\n",
    );
    assert_eq!(post.status, 405);
    assert_eq!(get(http, "/api/engage").status, 404);
    assert_eq!(get(http, "/../etc/passwd").status, 404);

    // SIGTERM: the daemon parks (6 s) — not healthy from the first moment.
    d.signal(libc::SIGTERM);
    wait_for(
        "unhealthy once asked to stop",
        Duration::from_secs(5),
        || {
            let r = get(http, "/health");
            r.status == 503 && r.body.contains("shutting down")
        },
    );
    host.stop();
    let (status, err) = d.wait(Duration::from_secs(30));
    assert!(status.success(), "{err}");
}

/// A live-view port that cannot be bound (here: taken) is a loud warning naming the address
/// and the key to change, and the controller is served without the page: the wire protocol is
/// the product, and two shipped configs run side by side share the default 7480. `/health` is
/// then not served by this daemon, so `vmp health` fails.
#[test]
fn a_taken_http_port_leaves_the_controller_served() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = taken.local_addr().expect("addr");
    let dir = tmpdir("live-taken");
    let server = format!(
        "[server]\ndialect = \"moog-6dof2000e\"\nudp = [\"127.0.0.1:0\"]\ntcp = []\n\
         http = \"{addr}\"\nmetrics_interval_s = 0.0\nshutdown_timeout_s = 5.0\n{}",
        crate::serve_common::FAST_MOOG
    );
    let cfg = write_config(&dir, &server);
    let d = Daemon::start(&cfg, &[]);
    let host = Host::new(d.udp);
    assert!(host
        .raw(&crate::serve_common::command(NEW_POSITION, NEUTRAL))
        .is_some());
    let warning = format!("warning: LIVE VIEW OFF: cannot bind http {addr}");
    wait_for("the warning", Duration::from_secs(10), || {
        d.stderr().contains(&warning)
    });
    let err = d.stderr();
    assert!(
        err.contains("set [server] http to a free") && err.contains("`vmp health` fails"),
        "{err}"
    );
    assert!(
        !err.contains("live view at"),
        "no URL for a page not served: {err}"
    );
    // The port freed: this daemon did not bind it later, and `vmp health` says so.
    drop(taken);
    let probe = crate::serve_common::vmp()
        .args(["health", &addr.to_string()])
        .output()
        .expect("vmp health");
    assert_eq!(probe.status.code(), Some(1));
    let said = String::from_utf8_lossy(&probe.stderr);
    assert!(said.contains(&format!("cannot reach {addr}")), "{said}");
    // The controller still answers.
    assert!(host
        .raw(&crate::serve_common::command(NEW_POSITION, NEUTRAL))
        .is_some());
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait(Duration::from_secs(30));
    assert!(status.success(), "{err}");
}

/// The page in Chromium against the real daemon: drawn, the plate follows the host's heave,
/// the charts and the state panel update; the screenshot is the README's.
#[test]
fn the_live_page_follows_a_real_daemon_a_host_moves() {
    let Some(exe) = browser_or_skip("the_live_page_follows_a_real_daemon_a_host_moves") else {
        return;
    };
    let cfg = live_config("live-browser", 0.4);
    let d = Daemon::start_live(&cfg, &[]);
    let http = d.http.expect("listening http");
    let host = MovingHost::start(d.udp);
    host.wait_engaged();

    let mut b = Browser::launch(&exe, 1400, 860);
    let (before, charts_before) = open_live(&mut b, &format!("http://{http}/"), "engaged");
    let counters_before = text(&mut b, "counters");

    // 6 cm at 5 cm/s: the page follows as the platform rises.
    host.heave_to(0.06);
    wait_moved_up(&mut b, &before, &charts_before);
    assert!(
        text(&mut b, "host").contains("udp:127.0.0.1:"),
        "{}",
        text(&mut b, "host")
    );
    let counters = text(&mut b, "counters");
    assert!(counters.contains("udp in / out"), "{counters}");
    assert_ne!(counters, counters_before, "the counters did not update");
    assert!(
        text(&mut b, "events").contains("engaged"),
        "{}",
        text(&mut b, "events")
    );
    b.screenshot(&shot("web-live-daemon.png"));
    host.stop();
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait(Duration::from_secs(30));
    assert!(status.success(), "{err}");
}
