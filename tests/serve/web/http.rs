//! The HTTP side on loopback, fed by the fake: routes, bad requests, the stream, the limits.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use vmp::web::http::HttpConfig;
use vmp::web::HttpStats;

use super::fake::{get, platform, raw, Fake};

fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("{what}: not within {timeout:?}");
}

/// Open a stream; the reader past the response head.
fn open_stream(addr: std::net::SocketAddr, hz: u32) -> (u16, BufReader<TcpStream>) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    write!(s, "GET /api/stream?hz={hz} HTTP/1.1\r\nHost: x\r\n\r\n").expect("send");
    let mut r = BufReader::new(s);
    let mut line = String::new();
    r.read_line(&mut line).expect("status line");
    let status = line
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    loop {
        line.clear();
        r.read_line(&mut line).expect("header");
        if line == "\r\n" || line.is_empty() {
            break;
        }
    }
    (status, r)
}

/// The next `data:` message of a stream.
fn next_message(r: &mut BufReader<TcpStream>) -> serde_json::Value {
    let mut line = String::new();
    loop {
        line.clear();
        assert!(
            r.read_line(&mut line).expect("stream line") > 0,
            "stream ended"
        );
        if let Some(json) = line.strip_prefix("data: ") {
            return serde_json::from_str(json).expect("message json");
        }
    }
}

#[test]
fn the_page_and_the_api_are_served() {
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig::default());
    let addr = server.local_addr();

    let page = get(addr, "/");
    assert_eq!(page.status, 200);
    assert!(page.head.contains("Content-Type: text/html"));
    assert!(page.body.contains("<canvas id=\"scene\""));
    // Nothing but this origin: the policy says so, and the page names no other host.
    assert!(page
        .head
        .contains("Content-Security-Policy: default-src 'self'"));
    const SCRIPTS: [&str; 4] = ["/view.js", "/scene.js", "/charts.js", "/common.js"];
    for asset in ["/", "/view.css"].into_iter().chain(SCRIPTS) {
        let r = get(addr, asset);
        assert_eq!(r.status, 200, "{asset}");
        assert!(
            !r.body.contains("http://") && !r.body.contains("https://"),
            "{asset} links elsewhere"
        );
    }
    for script in SCRIPTS {
        assert!(
            get(addr, script).head.contains("text/javascript"),
            "{script}"
        );
    }

    let d: serde_json::Value =
        serde_json::from_str(&get(addr, "/api/describe").body).expect("json");
    assert_eq!(d["mode"], "live");
    assert_eq!(d["name"], "T3R3");
    assert_eq!(d["legs"].as_array().map(Vec::len), Some(6));

    fake.set(|s| s.pose[2] = 0.05);
    fake.event("violation", "declared_rate", "late");
    let snap: serde_json::Value =
        serde_json::from_str(&get(addr, "/api/snapshot").body).expect("json");
    assert_eq!(snap["frame"]["pose"][2], 0.05);
    assert_eq!(snap["frame"]["theta"].as_array().map(Vec::len), Some(6));
    assert_eq!(snap["status"]["state"], "parked");
    assert_eq!(snap["events"][0]["name"], "declared_rate");

    let m = get(addr, "/metrics");
    assert_eq!(m.status, 200);
    assert!(m.head.contains("text/plain; version=0.0.4"));
    for needle in [
        "# TYPE vmp_fake_ticks_total counter",
        "vmp_http_requests_total ",
        "vmp_http_streams_active 0",
        "process_resident_memory_bytes ",
    ] {
        assert!(m.body.contains(needle), "{needle} missing:\n{}", m.body);
    }

    assert_eq!(get(addr, "/health").status, 200);
    fake.set(|s| s.health = Some("the physics stopped".into()));
    let h = get(addr, "/health");
    assert_eq!(h.status, 503);
    assert!(h.body.contains("the physics stopped"));
    server.stop();
}

#[test]
fn bad_requests_get_their_status() {
    let fake = Fake::new(&platform("t1r2.toml"));
    // Long enough that a loaded machine never cuts a whole request short.
    let config = HttpConfig {
        request_timeout: Duration::from_secs(2),
        ..HttpConfig::default()
    };
    let server = fake.serve(config);
    let addr = server.local_addr();
    let r = get(addr, "/nope");
    assert_eq!(r.status, 404);
    assert!(r.body.contains("/nope"));
    assert_eq!(
        get(addr, "/api/recording").status,
        404,
        "no recording in a live view"
    );
    let post = raw(
        addr,
        b"POST /api/snapshot HTTP/1.1\r\nContent-Length: 0\r\n\r\n",
    );
    assert_eq!(post.status, 405);
    assert!(post.head.contains("Allow: GET, HEAD"));
    assert_eq!(raw(addr, b"GARBAGE\r\n\r\n").status, 400);
    assert_eq!(raw(addr, b"GET / HTTP/3\r\n\r\n").status, 505);
    let huge = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(10_000));
    assert_eq!(raw(addr, huge.as_bytes()).status, 431);
    // A client that never finishes its request is answered 408 and closed.
    let t = Instant::now();
    let slow = raw(addr, b"GET / HTTP/1.1\r\n");
    assert_eq!(slow.status, 408);
    assert!(t.elapsed() < Duration::from_secs(10));
    assert_eq!(get(addr, "/api/stream?hz=1000").status, 400);
    let head = raw(addr, b"HEAD / HTTP/1.1\r\n\r\n");
    assert_eq!(head.status, 200);
    assert!(head.body.is_empty());
    assert!(HttpStats::get(&server.stats().not_found) >= 2);
    server.stop();
}

/// The rate asked for is a ceiling the server keeps (load can only slow it) and it follows
/// the rate: four times the rate, at least twice the messages, in the same window. An event is
/// sent once, whenever it comes (the first message may go before it).
#[test]
fn the_stream_comes_at_the_rate_asked_and_sends_each_event_once() {
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig::default());
    // Each stream's time counts from before it is opened (its first message goes at once).
    let opened = Instant::now();
    let (status, mut fast) = open_stream(server.local_addr(), 20);
    assert_eq!(status, 200);
    let slow_opened = Instant::now();
    let (status, mut slow) = open_stream(server.local_addr(), 5);
    assert_eq!(status, 200);
    fake.event("fault", "overtravel", "actuator 2");
    // Read both for 2 s: ticks and events per stream.
    let read = |r: &mut BufReader<TcpStream>, opened: Instant| {
        let t = Instant::now();
        let (mut ticks, mut events) = (Vec::new(), Vec::new());
        while t.elapsed() < Duration::from_secs(2) {
            let m = next_message(r);
            ticks.push(m["frame"]["tick"].as_u64().expect("tick"));
            for e in m["events"].as_array().into_iter().flatten() {
                events.push(e["name"].as_str().unwrap_or_default().to_string());
            }
        }
        (ticks, events, opened.elapsed().as_secs_f64())
    };
    let ((ticks, events, secs), (slow_ticks, slow_events, slow_secs)) = std::thread::scope(|s| {
        let f = s.spawn(|| read(&mut fast, opened));
        let w = s.spawn(|| read(&mut slow, slow_opened));
        (f.join().expect("fast"), w.join().expect("slow"))
    });
    assert!(
        ticks.len() as f64 <= 20.0 * secs + 1.0 && slow_ticks.len() as f64 <= 5.0 * slow_secs + 1.0,
        "faster than asked: {} at 20 Hz in {secs:.2} s, {} at 5 Hz in {slow_secs:.2} s",
        ticks.len(),
        slow_ticks.len()
    );
    assert!(
        slow_ticks.len() >= 3 && ticks.len() >= 2 * slow_ticks.len(),
        "the rate asked is not followed: {} at 20 Hz, {} at 5 Hz",
        ticks.len(),
        slow_ticks.len()
    );
    assert!(
        ticks.windows(2).all(|w| w[0] < w[1]),
        "frames newer each time"
    );
    assert_eq!(events, ["overtravel"], "each stream gets the event once");
    assert_eq!(slow_events, ["overtravel"]);
    server.stop();
}

#[test]
fn live_clients_are_bounded_and_their_slots_come_back() {
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig {
        max_streams: 2,
        ..HttpConfig::default()
    });
    let addr = server.local_addr();
    let (a, ra) = open_stream(addr, 10);
    let (b, _rb) = open_stream(addr, 10);
    assert_eq!((a, b), (200, 200));
    let third = get(addr, "/api/stream?hz=10");
    assert_eq!(third.status, 503);
    assert!(third.head.contains("Retry-After"));
    assert!(
        third.body.contains("too many live clients"),
        "{}",
        third.body
    );
    // The rest of the server still answers.
    assert_eq!(get(addr, "/api/snapshot").status, 200);
    // A page that goes away frees its slot.
    drop(ra);
    let stats = server.stats().clone();
    wait_until("the closed stream's slot", Duration::from_secs(5), || {
        stats.streams_active.load(Ordering::Relaxed) == 1
    });
    let (c, _rc) = open_stream(addr, 10);
    assert_eq!(c, 200);
    assert_eq!(HttpStats::get(&stats.streams_refused), 1);
    server.stop();
}

#[test]
fn a_client_that_stops_reading_is_dropped_and_holds_nothing() {
    let fake = Fake::new(&platform("t3r3.toml"));
    fake.set(|s| s.padding = 2000); // ~40 kB a message
    let server = fake.serve(HttpConfig {
        write_timeout: Duration::from_millis(300),
        ..HttpConfig::default()
    });
    let addr = server.local_addr();
    let mut s = TcpStream::connect(addr).expect("connect");
    s.write_all(b"GET /api/stream?hz=100 HTTP/1.1\r\n\r\n")
        .expect("send");
    let mut first = [0u8; 12];
    s.read_exact(&mut first).expect("response starts");
    assert_eq!(&first, b"HTTP/1.1 200");
    let stats = server.stats().clone();
    // It never reads again: once the buffers are full, the write times out and it is dropped.
    wait_until(
        "the stalled client dropped",
        Duration::from_secs(30),
        || {
            HttpStats::get(&stats.streams_dropped) == 1
                && stats.streams_active.load(Ordering::Relaxed) == 0
        },
    );
    // Meanwhile, and after, everything else answered.
    assert_eq!(get(addr, "/health").status, 200);
    let (ok, _r) = open_stream(addr, 10);
    assert_eq!(ok, 200);
    drop(s);
    server.stop();
}

/// Issue 28: connections that sent no request head make room for a newcomer (the first
/// accepted first, told with a 503 and `Retry-After`); a table of connections being answered
/// refuses the newcomer at once.
#[test]
fn head_less_connections_make_room_and_a_busy_table_refuses_at_once() {
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig {
        max_connections: 3,
        request_timeout: Duration::from_secs(10),
        ..HttpConfig::default()
    });
    let addr = server.local_addr();
    let mut idle: Vec<TcpStream> = (0..3)
        .map(|_| TcpStream::connect(addr).expect("c"))
        .collect();
    let stats = server.stats().clone();
    wait_until(
        "the three idle connections held",
        Duration::from_secs(10),
        || stats.connections.load(Ordering::Acquire) == 3,
    );
    // At once, not after the 10 s the idle ones may take: the oldest idle one made room.
    let t = Instant::now();
    assert_eq!(get(addr, "/health").status, 200);
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    assert_eq!(HttpStats::get(&stats.connections_evicted), 1);
    idle[0]
        .set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    let mut told = Vec::new();
    let _ = idle[0].read_to_end(&mut told);
    let told = super::fake::parse_reply(&told);
    assert_eq!(told.status, 503, "{}", told.head);
    assert!(told.head.contains("Retry-After"), "{}", told.head);
    drop(idle);
    wait_until("the idle connections gone", Duration::from_secs(5), || {
        stats.connections.load(Ordering::Acquire) == 0
    });
    // Three streams: nothing to give up, so a newcomer is refused at once.
    let _streams: Vec<_> = (0..3).map(|_| open_stream(addr, 50)).collect();
    let t = Instant::now();
    let r = get(addr, "/");
    assert_eq!(r.status, 503);
    assert!(r.head.contains("Retry-After"), "{}", r.head);
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    assert_eq!(HttpStats::get(&stats.connections_refused), 1);
    // Stopping does not wait for open streams.
    let t = Instant::now();
    server.stop();
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "stop took {:?}",
        t.elapsed()
    );
}

/// Issue 28: one source holds at most `max_streams_per_source` live streams (the rest 503 with
/// `Retry-After`, saying so) and `max_connections_per_source` connections (a newcomer from it
/// gives up its own oldest idle one, never another source's).
#[test]
fn one_source_is_bounded_in_streams_and_connections() {
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig {
        max_streams_per_source: 2,
        max_connections_per_source: 4,
        request_timeout: Duration::from_secs(10),
        ..HttpConfig::default()
    });
    let addr = server.local_addr();
    let (a, _ra) = open_stream(addr, 10);
    let (b, _rb) = open_stream(addr, 10);
    assert_eq!((a, b), (200, 200));
    let third = get(addr, "/api/stream?hz=10");
    assert_eq!(third.status, 503);
    assert!(third.head.contains("Retry-After"));
    assert!(third.body.contains("from this address"), "{}", third.body);
    // Two streams and two idle connections: the source is at its bound; a third idle one
    // gives up the first.
    let stats = server.stats().clone();
    let mut first = TcpStream::connect(addr).expect("c");
    let _second = TcpStream::connect(addr).expect("c");
    wait_until("four connections", Duration::from_secs(5), || {
        stats.connections.load(Ordering::Acquire) == 4
    });
    let _third = TcpStream::connect(addr).expect("c");
    first
        .set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    let mut told = Vec::new();
    let _ = first.read_to_end(&mut told);
    assert_eq!(super::fake::parse_reply(&told).status, 503);
    assert_eq!(HttpStats::get(&stats.connections_evicted), 1);
    assert_eq!(
        stats.streams_active.load(Ordering::Relaxed),
        2,
        "the streams stay"
    );
    server.stop();
}

#[test]
fn vmp_health_exits_by_the_answer() {
    let health = |addr: std::net::SocketAddr| {
        std::process::Command::new(env!("CARGO_BIN_EXE_vmp"))
            .args(["health", &addr.to_string()])
            .output()
            .expect("vmp health")
    };
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig::default());
    let ok = health(server.local_addr());
    assert_eq!(ok.status.code(), Some(0));
    assert_eq!(String::from_utf8_lossy(&ok.stdout).trim(), "ok");
    fake.set(|s| s.health = Some("the physics worker stopped ticking".into()));
    let bad = health(server.local_addr());
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("HTTP 503") && err.contains("stopped ticking"),
        "{err}"
    );
    let addr = server.local_addr();
    server.stop();
    let gone = health(addr);
    assert_eq!(gone.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&gone.stderr).contains("cannot reach"));
}

#[test]
fn bench_live_clients_read_like_pages() {
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig {
        max_streams: 3,
        ..HttpConfig::default()
    });
    let addr = server.local_addr();
    let opened = Instant::now();
    let clients = vmp::web::client::LiveClients::open(addr, 3, 20).expect("three pages");
    let stats = server.stats().clone();
    assert_eq!(stats.streams_active.load(Ordering::Relaxed), 3);
    let e = vmp::web::client::LiveClients::open(addr, 1, 20)
        .err()
        .expect("a fourth");
    assert!(e.to_string().contains("refused"), "{e}");
    // Three streams at 20 Hz: they read, and never more than the rate (plus each stream's
    // `retry:` line and its first message at once).
    wait_until(
        "the pages read 30 messages",
        Duration::from_secs(10),
        || clients.report().messages >= 30,
    );
    let r = clients.stop();
    let most = 3.0 * (20.0 * opened.elapsed().as_secs_f64() + 2.0);
    assert!(r.messages as f64 <= most, "{r:?}, at most {most}");
    assert!(r.bytes > 30 * 100, "{r:?}");
    wait_until("the pages closed", Duration::from_secs(5), || {
        stats.streams_active.load(Ordering::Relaxed) == 0
    });
    server.stop();
}
