//! The output-string conformance vectors: one test per file in `protocol/vectors/output-string/`
//! (format in the README there), and a check that no file is left out.

use std::net::SocketAddr;

use vmp_protocol::output_string::fuzzing::{fixture_dialect, parse_hex};
use vmp_protocol::output_string::{OutputStringDialect, OutputStringSettings};
use vmp_protocol::{Demand, Dialect, Event, Instant, Peer, PlantState};

fn peer(s: &str) -> Peer {
    let addr = |a: &str| -> SocketAddr { a.parse().unwrap_or_else(|e| panic!("peer {s}: {e}")) };
    if let Some(a) = s.strip_prefix("udp:") {
        Peer::Udp(addr(a))
    } else if let Some(a) = s.strip_prefix("tcp:") {
        Peer::Tcp(addr(a))
    } else if let Some(i) = s.strip_prefix("serial:") {
        Peer::Serial(i.parse().expect("serial index"))
    } else {
        panic!("bad peer {s}")
    }
}

fn floats(s: &str) -> Vec<f64> {
    s.split(',')
        .map(|x| x.trim().parse().unwrap_or_else(|e| panic!("{x}: {e}")))
        .collect()
}

struct Runner {
    file: &'static str,
    line: usize,
    n: usize,
    d: Option<OutputStringDialect>,
    now: Instant,
    demand: Option<Demand>,
    events: Vec<Event>,
}

impl Runner {
    fn d(&mut self) -> &mut OutputStringDialect {
        let (f, l) = (self.file, self.line);
        self.d
            .as_mut()
            .unwrap_or_else(|| panic!("{f}:{l}: no `config` yet"))
    }

    fn drain(&mut self) {
        let Some(d) = self.d.as_mut() else { return };
        if let Some(t) = d.poll_transmit() {
            panic!("{}:{}: the controller sent {t:?}", self.file, self.line);
        }
        while let Some(x) = d.poll_demand() {
            self.demand = Some(x);
        }
        while let Some(e) = d.poll_event() {
            self.events.push(e);
        }
    }

    fn at(&mut self, t: Instant) {
        while let Some(due) = self.d().poll_timeout() {
            if due > t {
                break;
            }
            let now = due.max(self.now);
            self.now = now;
            self.d().handle_timeout(now);
            self.drain();
        }
        self.now = t;
    }

    fn stat(&self, name: &str) -> u64 {
        let d = self.d.as_ref().expect("config");
        let s = d.stats();
        let c = d.counters();
        match name {
            "packets_in" => s.packets_in,
            "decode_errors" => s.decode_errors,
            "refused_commands" => s.refused_commands,
            "ignored_peers" => s.ignored_peers,
            "violations" => s.violations,
            "events_dropped" => s.events_dropped,
            "frames" => c.frames,
            "applied" => c.applied,
            "skipped_bytes" => c.skipped_bytes,
            "malformed_frames" => c.malformed_frames,
            "out_of_range_frames" => c.out_of_range_frames,
            "clamped_values" => c.clamped_values,
            "bit_count_frames" => c.bit_count_frames,
            "frames_before_start" => c.frames_before_start,
            "starts" => c.starts,
            "stops" => c.stops,
            "gaps" => c.gaps,
            "watchdog_expiries" => c.watchdog_expiries,
            "foreign_frames" => c.foreign_frames,
            "unreachable" => c.unreachable,
            other => panic!("{}:{}: unknown stat {other}", self.file, self.line),
        }
    }

    fn matches(e: &Event, kind: &str, name: Option<&str>) -> bool {
        match (e, kind) {
            (Event::HostCommand { kind: k, .. }, "host-command") => name.is_none_or(|n| n == *k),
            (Event::State { to, .. }, "state") => name.is_none_or(|n| n == *to),
            (Event::Rejected { .. }, "rejected") => true,
            (Event::Violation { rule, .. }, "violation") => name.is_none_or(|n| n == *rule),
            (Event::Fault { name: f, .. }, "fault") => name.is_none_or(|n| n == *f),
            _ => false,
        }
    }

    fn run(file: &'static str, text: &str) {
        let mut r = Runner {
            file,
            line: 0,
            n: 3,
            d: None,
            now: Instant::ZERO,
            demand: None,
            events: Vec::new(),
        };
        for (no, raw) in text.lines().enumerate() {
            r.line = no + 1;
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let (cmd, rest) = line.split_once(' ').unwrap_or((line, ""));
            let rest = rest.trim();
            let at = format!("{file}:{}", r.line);
            match cmd {
                "actuators" => r.n = rest.parse().expect("actuators"),
                "config" => {
                    r.drain();
                    #[derive(serde::Deserialize)]
                    struct Line {
                        config: OutputStringSettings,
                    }
                    let s = toml::from_str::<Line>(&format!("config = {rest}"))
                        .unwrap_or_else(|e| panic!("{at}: settings: {e}"))
                        .config;
                    r.d = Some(
                        fixture_dialect(s, r.n).unwrap_or_else(|e| panic!("{at}: refused: {e}")),
                    );
                    r.demand = None;
                    r.events.clear();
                }
                "at" => r.at(Instant::from_millis(rest.parse().expect("ms"))),
                "advance" => {
                    let t = r
                        .now
                        .add_nanos(rest.parse::<u64>().expect("ms") * 1_000_000);
                    r.at(t)
                }
                "stream" | "datagram" | "repeat" => {
                    let (count, rest) = if cmd == "repeat" {
                        let (n, rest) = rest.split_once(' ').expect("repeat N");
                        (n.parse::<usize>().expect("count"), rest)
                    } else {
                        (1, rest)
                    };
                    let (p, hex) = rest.split_once(' ').expect("peer and bytes");
                    let bytes = parse_hex(hex)
                        .unwrap_or_else(|e| panic!("{at}: {e}"))
                        .repeat(count);
                    let (p, now) = (peer(p), r.now);
                    if cmd == "datagram" {
                        r.d().handle_datagram(now, p, &bytes);
                    } else {
                        r.d().handle_stream(now, p, &bytes);
                    }
                }
                "plant" => {
                    let m = floats(rest.strip_prefix("measured=").expect("measured="));
                    let p = PlantState {
                        measured: m,
                        ..PlantState::default()
                    };
                    let now = r.now;
                    r.d().handle_plant(now, &p);
                }
                "shutdown" => {
                    let now = r.now;
                    r.d().shutdown(now)
                }
                "demand" => {
                    r.drain();
                    let want = floats(rest);
                    let got = r
                        .demand
                        .take()
                        .unwrap_or_else(|| panic!("{at}: no demand, expected {want:?}"));
                    assert_eq!(got.targets.len(), want.len(), "{at}: {got:?}");
                    for (g, w) in got.targets.iter().zip(&want) {
                        assert!(
                            (g - w).abs() <= 1e-9,
                            "{at}: demand {got:?}, expected {want:?}"
                        );
                    }
                }
                "no-demand" => {
                    r.drain();
                    assert!(r.demand.is_none(), "{at}: demand {:?}", r.demand.take());
                }
                "event" | "no-event" => {
                    r.drain();
                    let (kind, name) = match rest.split_once(' ') {
                        Some((k, n)) => (k, Some(n.trim())),
                        None => (rest, None),
                    };
                    let pos = r.events.iter().position(|e| Runner::matches(e, kind, name));
                    if cmd == "event" {
                        match pos {
                            Some(i) => {
                                r.events.remove(i);
                            }
                            None => panic!("{at}: no event {rest}; events: {:#?}", r.events),
                        }
                    } else if let Some(i) = pos {
                        panic!("{at}: unexpected event {:?}", r.events[i]);
                    }
                }
                "stat" => {
                    r.drain();
                    let (name, v) = rest.split_once(' ').expect("stat NAME VALUE");
                    let want: u64 = v.trim().parse().expect("value");
                    assert_eq!(r.stat(name), want, "{at}: stat {name}");
                }
                "parked" => {
                    let want = rest == "yes";
                    assert_eq!(r.d().is_parked(), want, "{at}: parked");
                }
                "next-timeout" => {
                    let got = r.d().poll_timeout();
                    let want =
                        (rest != "none").then(|| Instant::from_millis(rest.parse().expect("ms")));
                    assert_eq!(got, want, "{at}: next timeout");
                }
                other => panic!("{at}: unknown directive {other}"),
            }
        }
        r.drain();
    }
}

macro_rules! vectors {
    ($($name:ident),* $(,)?) => {
        const LISTED: &[&str] = &[$(stringify!($name)),*];
        $(
            #[test]
            fn $name() {
                Runner::run(
                    concat!(stringify!($name), ".vec"),
                    include_str!(concat!("../../vectors/output-string/", stringify!($name), ".vec")),
                );
            }
        )*
    };
}

vectors!(
    roundtrip_binary,
    roundtrip_hex,
    roundtrip_decimal,
    fourteen_bit,
    flypt_start_stop,
    before_start_refused,
    resync,
    bit_count,
    watchdog_hold,
    watchdog_park,
    axes,
    pose_axes,
    nullcat_udp,
    esp32_udp,
    garbage,
    shutdown,
);

#[test]
fn every_vector_file_has_a_test() {
    let missing = crate::fuzz_corpus::unlisted_vectors("output-string", LISTED);
    assert!(
        missing.is_empty(),
        "vector files without a test: {missing:?}"
    );
}
