//! Test support for the vmp dialect, shared by the tests, the conformance vectors and the fuzz
//! targets: a fixed fake machine ([`fixture_info`], [`FakeReach`], [`fixture_plant`]) and the
//! runner of the vector files in `protocol/vectors/vmp/` (format: `protocol/vectors/vmp/README.md`).

use std::net::SocketAddr;

use super::wire::{self, Frame, Message};
use super::{State, VmpDialect, VmpSettings};
use crate::{
    ActuatorInfo, ActuatorKind, Demand, Dialect, Event, Instant, Peer, PlantState, PlatformInfo,
    Pose, Reach, ReachError, Transmit,
};

/// Actuator limit of the fixture, rad.
pub const LIMIT: f64 = 1.3;

/// The fixture's sensing point, plate frame, m (exact in binary; no two coordinates alike).
pub const SENSOR: [f64; 3] = [0.25, -0.125, 0.75];

/// A 6-DoF machine with six rotary actuators limited to ±[`LIMIT`] rad, neutral 0, park
/// −0.25 rad, the reach box of T3R3, the sensing point [`SENSOR`].
pub fn fixture_info() -> PlatformInfo {
    PlatformInfo {
        name: "fixture-6".into(),
        dof: 6,
        free_axes: [true; 6],
        actuators: (0..6)
            .map(|_| ActuatorInfo {
                kind: ActuatorKind::Rotary,
                min: -LIMIT,
                max: LIMIT,
                max_speed: 8.0,
                max_effort: 200.0,
            })
            .collect(),
        neutral: vec![0.0; 6],
        park: vec![-0.25; 6],
        park_pose: [0.0, 0.0, -0.0625, 0.0, 0.0, 0.0],
        controller_rate_hz: 1000.0,
        reach: [
            [-0.19, 0.24],
            [-0.20, 0.20],
            [-0.16, 0.128],
            [-0.377, 0.377],
            [-0.508, 0.372],
            [-0.565, 0.565],
        ],
        sensor_position: SENSOR,
    }
}

/// The fixture's machine at rest in its park posture (values exact in binary).
pub fn fixture_plant() -> PlantState {
    PlantState {
        time: 2.0,
        measured: vec![-0.25; 6],
        speed: vec![0.0; 6],
        effort: vec![12.5; 6],
        flags: vec![0, 0, 0, 0, 0, 4],
        pose: [0.0, 0.0, -0.0625, 0.0, 0.0, 0.0],
        twist: [0.0; 6],
        specific_force: [0.0, 0.0, 9.8125],
        angular_velocity: [0.0; 3],
    }
}

/// A fixed, linear fake kinematics for tests: the pose must lie in the reach box (a violation
/// of axis k is reported as `Actuator { actuator: k }`), then
/// t0 = 4z + 2x + roll, t1 = 4z + 2x − roll, t2 = 4z + 2y + pitch, t3 = 4z − 2y + pitch,
/// t4 = 4z + yaw − pitch, t5 = 4z − yaw − pitch, each within ±[`LIMIT`].
#[derive(Clone, Debug)]
pub struct FakeReach {
    pub reach: [[f64; 2]; 6],
}

impl Default for FakeReach {
    fn default() -> Self {
        FakeReach {
            reach: fixture_info().reach,
        }
    }
}

impl Reach for FakeReach {
    fn inverse(&self, p: &Pose) -> Result<Vec<f64>, ReachError> {
        if let Some(index) = p.iter().position(|v| !v.is_finite()) {
            return Err(ReachError::NotFinite { index });
        }
        for (k, v) in p.iter().enumerate() {
            let [lo, hi] = self.reach[k];
            if *v < lo || *v > hi {
                return Err(ReachError::Actuator {
                    actuator: k,
                    why: format!("pose axis {k} = {v} outside the reach box [{lo}, {hi}]"),
                });
            }
        }
        let [x, y, z, r, pi, ya] = *p;
        let t = vec![
            4.0 * z + 2.0 * x + r,
            4.0 * z + 2.0 * x - r,
            4.0 * z + 2.0 * y + pi,
            4.0 * z - 2.0 * y + pi,
            4.0 * z + ya - pi,
            4.0 * z - ya - pi,
        ];
        self.check_targets(&t)?;
        Ok(t)
    }

    fn check_targets(&self, t: &[f64]) -> Result<(), ReachError> {
        if t.len() != 6 {
            return Err(ReachError::Count {
                expected: 6,
                got: t.len(),
            });
        }
        if let Some(index) = t.iter().position(|v| !v.is_finite()) {
            return Err(ReachError::NotFinite { index });
        }
        match t.iter().position(|v| v.abs() > LIMIT) {
            Some(actuator) => Err(ReachError::Actuator {
                actuator,
                why: format!("{} outside ±{LIMIT}", t[actuator]),
            }),
            None => Ok(()),
        }
    }
}

/// The fixture controller with `settings`.
pub fn fixture_dialect(settings: VmpSettings) -> VmpDialect {
    VmpDialect::new(settings, fixture_info(), Box::new(FakeReach::default()))
}

/// Parse "udp:1.2.3.4:5", "tcp:[::1]:5" or "serial:0".
pub fn parse_peer(s: &str) -> Result<Peer, String> {
    let (kind, rest) = s
        .split_once(':')
        .ok_or_else(|| format!("peer {s:?}: expected udp:ADDR, tcp:ADDR or serial:N"))?;
    let addr = || {
        rest.parse::<SocketAddr>()
            .map_err(|e| format!("peer {s:?}: {e}"))
    };
    match kind {
        "udp" => Ok(Peer::Udp(addr()?)),
        "tcp" => Ok(Peer::Tcp(addr()?)),
        "serial" => rest
            .parse()
            .map(Peer::Serial)
            .map_err(|e| format!("peer {s:?}: {e}")),
        _ => Err(format!("peer {s:?}: unknown transport")),
    }
}

/// Hex digits (whitespace and `_` allowed between them) to bytes.
pub fn parse_hex(s: &str) -> Result<Vec<u8>, String> {
    let digits: Vec<u8> = s
        .bytes()
        .filter(|b| !b.is_ascii_whitespace() && *b != b'_')
        .collect();
    if digits.len() % 2 != 0 {
        return Err(format!("odd number of hex digits in {s:?}"));
    }
    digits
        .chunks(2)
        .map(|c| {
            let t = std::str::from_utf8(c).map_err(|e| e.to_string())?;
            u8::from_str_radix(t, 16).map_err(|e| format!("hex {t:?}: {e}"))
        })
        .collect()
}

pub fn to_hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// One input of a vector (what the fuzz corpus is seeded from).
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Datagram(Peer, Vec<u8>),
    Stream(Peer, Vec<u8>),
    /// Advance to this time (ms), running timeouts.
    At(u64),
}

/// The inputs of a vector file, in order (settings and checks left out).
pub fn vector_inputs(text: &str) -> Result<Vec<Input>, String> {
    let mut out = Vec::new();
    for (no, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        let err = |e: String| format!("line {}: {e}", no + 1);
        match it.next() {
            Some("in") => {
                let peer = parse_peer(it.next().unwrap_or("")).map_err(err)?;
                let rest: Vec<&str> = it.collect();
                let bytes = parse_hex(&rest.join("")).map_err(err)?;
                out.push(if peer.is_stream() {
                    Input::Stream(peer, bytes)
                } else {
                    Input::Datagram(peer, bytes)
                });
            }
            Some("at") => {
                let ms = it
                    .next()
                    .unwrap_or("")
                    .parse()
                    .map_err(|e| err(format!("at: {e}")))?;
                out.push(Input::At(ms));
            }
            _ => {}
        }
    }
    Ok(out)
}

fn apply_setting(s: &mut VmpSettings, key: &str, v: &str) -> Result<(), String> {
    let f = || v.parse::<f64>().map_err(|e| format!("{key}: {e}"));
    let u = || v.parse::<u64>().map_err(|e| format!("{key}: {e}"));
    match key {
        "watchdog_ms" => s.watchdog_ms = u()?,
        "engage_time_s" => s.engage_time_s = f()?,
        "park_time_s" => s.park_time_s = f()?,
        "ramp_period_ms" => s.ramp_period_ms = u()?,
        "max_step" => s.max_step = f()?,
        "max_step_linear" => s.max_step_linear = f()?,
        "max_step_angular" => s.max_step_angular = f()?,
        "stream_max_hz" => {
            s.stream_max_hz = v.parse().map_err(|e| format!("{key}: {e}"))?;
        }
        "subscription_timeout_ms" => s.subscription_timeout_ms = u()?,
        "command_rate_hz" => s.command_rate_hz = f()?,
        "command_rate_tolerance" => s.command_rate_tolerance = f()?,
        "allow" => s.allow = crate::AllowList::parse(v.split(',')).map_err(|e| e.to_string())?,
        "validation_lifetime_ms" => s.validation_lifetime_ms = u()?,
        _ => return Err(format!("unknown setting {key:?}")),
    }
    Ok(())
}

fn parse_f64s<'a>(it: impl Iterator<Item = &'a str>) -> Result<Vec<f64>, String> {
    it.map(|t| t.parse::<f64>().map_err(|e| format!("number {t:?}: {e}")))
        .collect()
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= 1e-9 || (x.is_nan() && y.is_nan()))
}

fn event_matches(e: &Event, want: &[&str]) -> Result<bool, String> {
    Ok(match (e, want) {
        (Event::State { from, to, .. }, ["state", f, t]) => from == f && to == t,
        (Event::Fault { name, .. }, ["fault", n]) => name == n,
        (Event::Rejected { .. }, ["rejected"]) => true,
        (Event::Violation { rule, .. }, ["violation", r]) => rule == r,
        (Event::HostCommand { kind, values, .. }, ["command", k, rest @ ..]) => {
            kind == k && close(values, &parse_f64s(rest.iter().copied())?)
        }
        _ => false,
    })
}

/// Drives a [`VmpDialect`] through a vector file and checks every expectation.
pub struct VectorRun {
    settings: VmpSettings,
    dialect: Option<VmpDialect>,
    now: Instant,
    transmits: std::collections::VecDeque<Transmit>,
    demands: std::collections::VecDeque<Demand>,
    events: std::collections::VecDeque<Event>,
    /// The token of the last challenge checked with `out-challenge`.
    token: Option<u64>,
}

impl Default for VectorRun {
    fn default() -> Self {
        VectorRun::new()
    }
}

impl VectorRun {
    pub fn new() -> VectorRun {
        VectorRun {
            settings: VmpSettings::default(),
            dialect: None,
            now: Instant::ZERO,
            transmits: Default::default(),
            demands: Default::default(),
            events: Default::default(),
            token: None,
        }
    }

    fn d(&mut self) -> &mut VmpDialect {
        let s = self.settings.clone();
        self.dialect.get_or_insert_with(|| fixture_dialect(s))
    }

    fn drain(&mut self) {
        let Some(d) = self.dialect.as_mut() else {
            return;
        };
        while let Some(t) = d.poll_transmit() {
            self.transmits.push_back(t);
        }
        while let Some(x) = d.poll_demand() {
            self.demands.push_back(x);
        }
        while let Some(e) = d.poll_event() {
            self.events.push_back(e);
        }
    }

    /// Run one line; `Err` describes the first mismatch.
    pub fn line(&mut self, line: &str) -> Result<(), String> {
        let line = line.split('#').next().unwrap_or("").trim();
        let toks: Vec<&str> = line.split_whitespace().collect();
        let Some((&cmd, args)) = toks.split_first() else {
            return Ok(());
        };
        match cmd {
            "settings" | "plant" => self.setup(cmd, args)?,
            "at" | "in" | "disconnect" | "shutdown" | "validated" | "in-validate" => {
                self.input(cmd, args)?
            }
            "state" | "faults" | "parked" | "commander" | "stats" | "timeout" => {
                self.check_state(cmd, args)?
            }
            "out" | "out-prefix" | "out-challenge" | "no-out" | "drop-out" => {
                self.check_transmits(cmd, args)?
            }
            "demand" | "last-demand" | "demands" | "no-demand" => self.check_demands(cmd, args)?,
            _ => self.check_events(cmd, args)?,
        }
        // Drain after every call, as the daemon's driver does (a dialect keeps only the latest
        // demand until it is polled).
        self.drain();
        Ok(())
    }

    /// Set-up lines: settings before the first input, a plant snapshot.
    fn setup(&mut self, cmd: &str, args: &[&str]) -> Result<(), String> {
        match cmd {
            "settings" => {
                if self.dialect.is_some() {
                    return Err("settings after the first input".into());
                }
                for kv in args {
                    let (k, v) = kv
                        .split_once('=')
                        .ok_or_else(|| format!("setting {kv:?}: expected key=value"))?;
                    apply_setting(&mut self.settings, k, v)?;
                }
            }
            "plant" => {
                let mut p = fixture_plant();
                p.time = self.now.as_secs_f64();
                for kv in args {
                    let (k, v) = kv
                        .split_once('=')
                        .ok_or_else(|| format!("plant {kv:?}: expected key=v,v,…"))?;
                    let vals = parse_f64s(v.split(','))?;
                    match k {
                        "measured" => p.measured = vals,
                        "time" => p.time = vals.first().copied().unwrap_or(0.0),
                        _ => return Err(format!("plant field {k:?} not supported")),
                    }
                }
                let now = self.now;
                self.d().handle_plant(now, &p);
            }
            other => return Err(format!("unknown directive {other:?}")),
        }
        Ok(())
    }

    /// Input lines: time, bytes, disconnects, shutdown.
    fn input(&mut self, cmd: &str, args: &[&str]) -> Result<(), String> {
        let peer_arg = |i: usize| parse_peer(args.get(i).copied().unwrap_or(""));
        match cmd {
            "at" => {
                let ms: u64 = args
                    .first()
                    .unwrap_or(&"")
                    .parse()
                    .map_err(|e| format!("at: {e}"))?;
                let target = Instant::from_millis(ms);
                if target < self.now {
                    return Err("time goes backwards".into());
                }
                self.d();
                let mut guard = 0u32;
                while let Some(t) = self.dialect.as_ref().and_then(|d| d.poll_timeout()) {
                    if t > target {
                        break;
                    }
                    guard += 1;
                    if guard > 1_000_000 {
                        return Err(format!("timeout at {t} does not advance"));
                    }
                    let t = t.max(self.now);
                    self.now = t;
                    self.d().handle_timeout(t);
                    self.drain();
                }
                self.now = target;
            }
            "in" => {
                let peer = peer_arg(0)?;
                let bytes = parse_hex(&args[1..].join(""))?;
                let now = self.now;
                if peer.is_stream() {
                    self.d().handle_stream(now, peer, &bytes);
                } else {
                    self.d().handle_datagram(now, peer, &bytes);
                }
            }
            "disconnect" => {
                let peer = peer_arg(0)?;
                let now = self.now;
                self.d().handle_disconnect(now, peer);
            }
            "validated" => {
                let peer = peer_arg(0)?;
                let now = self.now;
                self.d().mark_proved(now, peer);
            }
            "in-validate" => {
                let peer = peer_arg(0)?;
                let num = |i: usize| -> Result<u64, String> {
                    let t = args.get(i).copied().unwrap_or("");
                    t.parse().map_err(|e| format!("in-validate {t:?}: {e}"))
                };
                let (seq, time) = (num(1)? as u32, num(2)?);
                let token = match args.get(3) {
                    Some(&"wrong") => self.token.unwrap_or(0) ^ 1,
                    _ => self.token.ok_or("in-validate before any out-challenge")?,
                };
                let bytes = Frame::new(seq, time, Message::Validate { token }).emit();
                let now = self.now;
                self.d().handle_datagram(now, peer, &bytes);
            }
            "shutdown" => {
                let now = self.now;
                self.d().shutdown(now);
            }
            other => return Err(format!("unknown directive {other:?}")),
        }
        Ok(())
    }

    /// Lines that check (and consume) transmits.
    fn check_transmits(&mut self, cmd: &str, args: &[&str]) -> Result<(), String> {
        self.drain();
        let peer_arg = |i: usize| parse_peer(args.get(i).copied().unwrap_or(""));
        match cmd {
            "out" | "out-prefix" => {
                let peer = peer_arg(0)?;
                let want = parse_hex(&args[1..].join(""))?;
                let got = self
                    .transmits
                    .pop_front()
                    .ok_or_else(|| format!("expected a transmit to {peer}, none pending"))?;
                let ok = got.peer == peer
                    && if cmd == "out" {
                        got.payload == want
                    } else {
                        got.payload.starts_with(&want)
                    };
                if !ok {
                    return Err(format!(
                        "transmit mismatch:\n  want {peer} {}\n  got  {} {}",
                        to_hex(&want),
                        got.peer,
                        to_hex(&got.payload)
                    ));
                }
            }
            "out-challenge" => {
                let peer = peer_arg(0)?;
                let seq: u32 = args
                    .get(1)
                    .unwrap_or(&"")
                    .parse()
                    .map_err(|e| format!("out-challenge: {e}"))?;
                let got = self
                    .transmits
                    .pop_front()
                    .ok_or_else(|| format!("expected a challenge to {peer}, none pending"))?;
                match wire::parse(&got.payload) {
                    Ok(Frame {
                        message: Message::Challenge { echo_seq, token },
                        ..
                    }) if got.peer == peer && echo_seq == seq && got.payload.len() == 16 => {
                        self.token = Some(token);
                    }
                    _ => {
                        return Err(format!(
                            "expected a challenge to {peer} echoing {seq}, got {} {}",
                            got.peer,
                            to_hex(&got.payload)
                        ))
                    }
                }
            }
            "no-out" => {
                if let Some(t) = self.transmits.pop_front() {
                    return Err(format!(
                        "unexpected transmit {} {}",
                        t.peer,
                        to_hex(&t.payload)
                    ));
                }
            }
            "drop-out" => {
                self.transmits.clear();
            }
            other => return Err(format!("unknown directive {other:?}")),
        }
        Ok(())
    }

    /// Lines that check (and consume) demands.
    fn check_demands(&mut self, cmd: &str, args: &[&str]) -> Result<(), String> {
        self.drain();
        match cmd {
            "demand" | "last-demand" => {
                let want = parse_f64s(args.iter().copied())?;
                let got = if cmd == "demand" {
                    self.demands.pop_front()
                } else {
                    let last = self.demands.pop_back();
                    self.demands.clear();
                    last
                }
                .ok_or("expected a demand, none pending")?;
                if !close(&got.targets, &want) || got.drive.is_some() {
                    return Err(format!("demand mismatch: want {want:?}, got {got:?}"));
                }
            }
            "demands" => {
                let n: usize = args
                    .first()
                    .unwrap_or(&"")
                    .parse()
                    .map_err(|e| format!("demands: {e}"))?;
                if self.demands.len() != n {
                    return Err(format!(
                        "{} demands pending, expected {n}",
                        self.demands.len()
                    ));
                }
                self.demands.clear();
            }
            "no-demand" => {
                if let Some(x) = self.demands.pop_front() {
                    return Err(format!("unexpected demand {x:?}"));
                }
            }
            other => return Err(format!("unknown directive {other:?}")),
        }
        Ok(())
    }

    /// Lines that check (and consume) events.
    fn check_events(&mut self, cmd: &str, args: &[&str]) -> Result<(), String> {
        self.drain();
        match cmd {
            "event" => {
                let got = self
                    .events
                    .pop_front()
                    .ok_or_else(|| format!("expected event {args:?}, none pending"))?;
                if !event_matches(&got, args)? {
                    return Err(format!("event mismatch: want {args:?}, got {got:?}"));
                }
            }
            "no-event" => {
                if let Some(e) = self.events.pop_front() {
                    return Err(format!("unexpected event {e:?}"));
                }
            }
            "drop-events" => {
                self.events.clear();
            }
            other => return Err(format!("unknown directive {other:?}")),
        }
        Ok(())
    }

    /// Lines that check the controller's state, counters and timeout.
    fn check_state(&mut self, cmd: &str, args: &[&str]) -> Result<(), String> {
        let peer_arg = |i: usize| parse_peer(args.get(i).copied().unwrap_or(""));
        match cmd {
            "state" => {
                let want = args.first().copied().unwrap_or("");
                let got = self.d().state();
                if got.name() != want {
                    return Err(format!("state {}, expected {want}", got.name()));
                }
            }
            "faults" => {
                let t = args.first().copied().unwrap_or("");
                let want = u32::from_str_radix(t.trim_start_matches("0x"), 16)
                    .map_err(|e| format!("faults {t:?}: {e}"))?;
                let got = self.d().faults();
                if got != want {
                    return Err(format!("faults 0x{got:04x}, expected 0x{want:04x}"));
                }
            }
            "parked" => {
                let want = args.first().copied() == Some("yes");
                let got = self.d().is_parked();
                if got != want {
                    return Err(format!("is_parked() = {got}, expected {want}"));
                }
            }
            "commander" => {
                let want = match args.first().copied() {
                    Some("none") => None,
                    _ => Some(peer_arg(0)?),
                };
                let got = self.d().commander();
                if got != want {
                    return Err(format!("commander {got:?}, expected {want:?}"));
                }
            }
            "stats" => {
                let s = self.d().stats();
                for kv in args {
                    let (k, v) = kv
                        .split_once('=')
                        .ok_or_else(|| format!("stats {kv:?}: expected key=n"))?;
                    let want: u64 = v.parse().map_err(|e| format!("stats {k}: {e}"))?;
                    let got = match k {
                        "packets_in" => s.packets_in,
                        "packets_out" => s.packets_out,
                        "decode_errors" => s.decode_errors,
                        "refused_commands" => s.refused_commands,
                        "ignored_peers" => s.ignored_peers,
                        "violations" => s.violations,
                        "replies_withheld" => s.replies_withheld,
                        "challenges" => s.challenges,
                        "revision_notices" => s.revision_notices,
                        _ => return Err(format!("unknown stat {k:?}")),
                    };
                    if got != want {
                        return Err(format!("stats {k} = {got}, expected {want}"));
                    }
                }
            }
            "timeout" => {
                let got = self.d().poll_timeout();
                let want = match args.first().copied() {
                    Some("none") => None,
                    Some(t) => Some(Instant(
                        t.parse::<u64>().map_err(|e| format!("timeout: {e}"))? * 1_000_000,
                    )),
                    None => return Err("timeout: expected ms or none".into()),
                };
                if got != want {
                    return Err(format!("poll_timeout {got:?}, expected {want:?}"));
                }
            }
            other => return Err(format!("unknown directive {other:?}")),
        }
        Ok(())
    }

    /// Run a whole vector file. At the end, every output must have been checked.
    pub fn run(text: &str) -> Result<(), String> {
        let mut r = VectorRun::new();
        for (no, line) in text.lines().enumerate() {
            r.line(line)
                .map_err(|e| format!("line {}: {line}\n  {e}", no + 1))?;
        }
        r.drain();
        if let Some(t) = r.transmits.front() {
            return Err(format!(
                "end: unchecked transmit {} {}",
                t.peer,
                to_hex(&t.payload)
            ));
        }
        if let Some(x) = r.demands.front() {
            return Err(format!("end: unchecked demand {x:?}"));
        }
        if let Some(e) = r.events.front() {
            return Err(format!("end: unchecked event {e:?}"));
        }
        Ok(())
    }
}

impl State {
    /// Parse a state name.
    pub fn from_name(s: &str) -> Option<State> {
        Some(match s {
            "parked" => State::Parked,
            "engaging" => State::Engaging,
            "engaged" => State::Engaged,
            "parking" => State::Parking,
            "fault" => State::Fault,
            _ => return None,
        })
    }
}
