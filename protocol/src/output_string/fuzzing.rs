//! Body of the fuzz target `output_string_stream` in `fuzz/`, its fixture (also the vectors'
//! fixture, `protocol/vectors/output-string/README.md`) and the seeds derived from the
//! conformance vectors `protocol/vectors/output-string/*.vec`.
//!
//! Input: byte 0 picks a chunk size (`% 13 + 1`), byte 1 the set-up ([`Setup::from_flags`]),
//! the rest is the host's bytes. Checks (`protocol/output-string.md`):
//! - no panic, and nothing is ever sent (the host is open loop);
//! - on a stream, whole and chunked give the same counters, the same stats, the same latest
//!   demand and the same events apart from `Rejected` (one per read that skipped bytes) —
//!   "what is found depends on the bytes only, never on how they were cut into reads";
//! - every demand has one finite target per actuator within the actuator limits.

use super::{
    BeforeStart, BeyondRange, OutputStringDialect, OutputStringSettings, OutputType, Preset,
    WatchdogAction,
};
use crate::fuzzing::{check_demands_in_limits, check_whole_equals_chunked, drain, Outputs};
use crate::{
    ActuatorInfo, ActuatorKind, Demand, Dialect, Instant, Peer, PlatformInfo, Pose, Reach,
    ReachError,
};

/// Actuator limits of the fixture (rad) and park angle (rad).
pub const MIN: f64 = -1.0;
pub const MAX: f64 = 1.0;
pub const PARK: f64 = -0.9;
/// The fixture's fake inverse kinematics: actuator i is `GAIN × pose[i % 6]`.
pub const GAIN: f64 = 5.0;

/// `n` rotary actuators, ±1.0 rad, neutral 0, parked at −0.9 rad; every pose axis free, reach
/// ±0.1 m and ±0.2 rad.
pub fn fixture_info(n: usize) -> PlatformInfo {
    PlatformInfo {
        name: format!("fixture-{n}"),
        dof: 6,
        free_axes: [true; 6],
        actuators: (0..n)
            .map(|_| ActuatorInfo {
                kind: ActuatorKind::Rotary,
                min: MIN,
                max: MAX,
                max_speed: 5.0,
                max_effort: 100.0,
            })
            .collect(),
        neutral: vec![0.0; n],
        park: vec![PARK; n],
        park_pose: [0.0, 0.0, -0.1, 0.0, 0.0, 0.0],
        controller_rate_hz: 1000.0,
        reach: [
            [-0.1, 0.1],
            [-0.1, 0.1],
            [-0.1, 0.1],
            [-0.2, 0.2],
            [-0.2, 0.2],
            [-0.2, 0.2],
        ],
        sensor_position: [0.0, 0.0, 0.75],
    }
}

/// A linear fake inverse ([`GAIN`]) and a check of count and limits.
#[derive(Clone, Copy, Debug)]
pub struct FakeReach {
    pub n: usize,
}

impl Reach for FakeReach {
    fn inverse(&self, pose: &Pose) -> Result<Vec<f64>, ReachError> {
        Ok((0..self.n).map(|i| GAIN * pose[i % 6]).collect())
    }
    /// The SMC3 fixture's check: the same limits.
    fn check_targets(&self, targets: &[f64]) -> Result<(), ReachError> {
        crate::smc3::fuzzing::FakeReach { n: self.n }.check_targets(targets)
    }
}

/// The fixture controller with `settings` and `n` actuators.
pub fn fixture_dialect(
    settings: OutputStringSettings,
    n: usize,
) -> Result<OutputStringDialect, super::OutputStringSettingsError> {
    OutputStringDialect::new(settings, fixture_info(n), Box::new(FakeReach { n }))
}

/// The set-up of an `output_string_stream` input (its byte 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setup {
    /// Bits 0–1: the SMC3 string (3 actuators), the FlyPT 6-DoF string, nullCAT (6), or a hex
    /// template `X<Axis1a>,<Axis2a>;` at 12 bits (2 actuators).
    pub config: u8,
    /// Bit 2: each chunk is a datagram.
    pub datagrams: bool,
    /// Bit 3: `beyond_range = "clamp"`.
    pub clamp: bool,
    /// Bit 4: `before_start = "refuse"`.
    pub refuse_before_start: bool,
    /// Bit 5: `watchdog = "park"`.
    pub park: bool,
    /// Bit 6: shut down before the input.
    pub shutdown: bool,
}

impl Setup {
    pub fn from_flags(f: u8) -> Setup {
        Setup {
            config: f & 3,
            datagrams: f & 4 != 0,
            clamp: f & 8 != 0,
            refuse_before_start: f & 16 != 0,
            park: f & 32 != 0,
            shutdown: f & 64 != 0,
        }
    }

    /// Settings and actuator count.
    pub fn settings(&self) -> (OutputStringSettings, usize) {
        let mut s = OutputStringSettings::default();
        let n = match self.config {
            0 => {
                s.preset = Some(Preset::Smc3);
                3
            }
            1 => {
                s.preset = Some(Preset::FlyPt6Dof);
                6
            }
            2 => {
                s.preset = Some(Preset::NullCat);
                6
            }
            _ => {
                s.template = Some("X<Axis1a>,<Axis2a>;".into());
                s.bits = Some(12);
                s.output = Some(OutputType::Hex);
                2
            }
        };
        if self.clamp {
            s.beyond_range = BeyondRange::Clamp;
        }
        if self.refuse_before_start {
            s.before_start = BeforeStart::Refuse;
        }
        if self.park {
            s.watchdog = WatchdogAction::Park;
        }
        (s, n)
    }
}

/// The stream peer, and the datagram peer.
pub const PEER: Peer = Peer::Serial(0);
pub fn udp_peer() -> Peer {
    Peer::Udp(std::net::SocketAddr::from(([10, 0, 0, 1], 5000)))
}

fn prepared(s: &Setup, now: Instant) -> (OutputStringDialect, usize) {
    let (settings, n) = s.settings();
    let mut d = match fixture_dialect(settings, n) {
        Ok(d) => d,
        Err(e) => panic!("the fuzz set-up's settings are refused: {e}"),
    };
    if s.shutdown {
        d.shutdown(now);
    }
    (d, n)
}

/// Fuzz target `output_string_stream` (see the module doc).
pub fn output_string_stream(data: &[u8]) {
    let [sel, flags, bytes @ ..] = data else {
        return;
    };
    let setup = Setup::from_flags(*flags);
    let now = Instant::from_millis(1);
    let chunk = *sel as usize % 13 + 1;

    if setup.datagrams {
        let (mut d, n) = prepared(&setup, now);
        let mut out = Outputs::default();
        for c in bytes.chunks(chunk.max(1) * 4) {
            d.handle_datagram(now, udp_peer(), c);
            drain(&mut d, &mut out);
        }
        assert!(out.transmits.is_empty(), "the controller answered");
        check_demands_in_limits(&fixture_info(n), &out);
        return;
    }

    let (mut a, n) = prepared(&setup, now);
    a.handle_stream(now, PEER, bytes);
    let mut oa = Outputs::default();
    drain(&mut a, &mut oa);

    let (mut b, _) = prepared(&setup, now);
    let mut demands: Vec<Demand> = Vec::new();
    let mut ob = Outputs::default();
    // What the set-up itself queued (the shutdown's park demand) is drained before any chunk,
    // as the whole run drains it with its one read: an empty stream has no chunk at all.
    drain(&mut b, &mut ob);
    demands.extend(ob.demand_list());
    for c in bytes.chunks(chunk) {
        b.handle_stream(now, PEER, c);
        let mut step = Outputs::default();
        drain(&mut b, &mut step);
        demands.extend(step.demand_list());
        ob.append(step);
    }

    let info = fixture_info(n);
    assert!(
        oa.transmits.is_empty() && ob.transmits.is_empty(),
        "the controller answered"
    );
    check_demands_in_limits(&info, &oa);
    check_demands_in_limits(&info, &ob);
    check_whole_equals_chunked(&oa, &ob, &demands);
    assert_eq!(a.counters(), b.counters(), "chunking changed the counters");
}

/// `repeat` counts are cut to this in seeds.
pub const MAX_SEED_REPEAT: usize = 256;

/// Hex bytes, spaces allowed.
pub fn parse_hex(s: &str) -> Result<Vec<u8>, String> {
    let h: String = s.chars().filter(|c| !c.is_whitespace()).collect();
    if h.len() % 2 != 0 {
        return Err(format!("odd number of hex digits in {s:?}"));
    }
    (0..h.len())
        .step_by(2)
        .map(|i| {
            u8::from_str_radix(&h[i..i + 2], 16).map_err(|e| format!("{:?}: {e}", &h[i..i + 2]))
        })
        .collect()
}

/// The `output_string_stream` seed of a vector file: chunk byte 0, the set-up byte (the
/// config its `settings` line names: `flypt` 1, `nullcat` 2, `hex` 3, else 0; bit 2 if it
/// sends datagrams), then every byte the file sends (`stream`, `datagram`, `repeat` at most
/// [`MAX_SEED_REPEAT`] times), in order. `None` if it sends nothing.
pub fn stream_seed(text: &str) -> Result<Option<Vec<u8>>, String> {
    let mut flags = 0u8;
    let mut out = Vec::new();
    for (no, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        let (cmd, rest) = line.split_once(' ').unwrap_or((line, ""));
        let err = |e: String| format!("line {}: {e}", no + 1);
        match cmd {
            "settings" => {
                if rest.contains("flypt") {
                    flags |= 1;
                } else if rest.contains("nullcat") {
                    flags |= 2;
                } else if rest.contains("hex") {
                    flags |= 3;
                }
            }
            "stream" | "datagram" => {
                if cmd == "datagram" {
                    flags |= 4;
                }
                let (_, b) = rest.split_once(' ').ok_or_else(|| err("peer".into()))?;
                out.extend(parse_hex(b).map_err(err)?);
            }
            "repeat" => {
                let mut it = rest.splitn(3, ' ');
                let n: usize = it
                    .next()
                    .unwrap_or("")
                    .parse()
                    .map_err(|e| err(format!("count: {e}")))?;
                let _peer = it.next();
                let b = parse_hex(it.next().unwrap_or("")).map_err(err)?;
                out.extend(b.repeat(n.min(MAX_SEED_REPEAT)));
            }
            _ => {}
        }
    }
    if out.is_empty() {
        return Ok(None);
    }
    let mut seed = vec![0u8, flags];
    seed.extend(out);
    Ok(Some(seed))
}
