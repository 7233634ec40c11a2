//! Body of the SMC3 fuzz target `smc3_stream` in `fuzz/`, its fixture (the numbers of
//! `protocol/tests/dialects/smc3_fixture.rs`) and the seeds derived from the conformance vectors
//! `protocol/vectors/smc3/*.vec`.
//!
//! Input: byte 0 picks a chunk size (`% 13 + 1`), byte 1 the set-up ([`Setup::from_flags`]),
//! the rest is one serial byte stream. It is fed to one controller whole and to another in
//! chunks. Checks (`protocol/smc3.md`):
//! - no panic;
//! - replies are whole 5-byte frames, each transmit a run of them ("All replies go … as whole
//!   5-byte frames (never split …)"), each framed `[` … `]` and re-emitted identically by
//!   [`Reply`];
//! - whole and chunked give the same bytes to each peer, the same latest demand, the same
//!   stats and counters, and the same events apart from `Rejected` (one per read that skipped
//!   bytes, by design) — "any split of any stream gives the same output as the whole";
//! - every demand (the chunked run is polled after every chunk) has one finite target per
//!   motor within the actuator limits and a drive in 0..=1.

use super::{Reply, Smc3Dialect, Smc3Settings};
use crate::fuzzing::{
    bytes_per_peer, check_demands_in_limits, check_whole_equals_chunked, drain, Outputs,
};
use crate::{
    ActuatorInfo, ActuatorKind, Demand, Dialect, Instant, Peer, PlantState, PlatformInfo, Pose,
    Reach, ReachError,
};

/// Actuator limits of the fixture (rad), peak torque (N·m) and park angle (rad).
pub const MIN: f64 = -1.0;
pub const MAX: f64 = 1.0;
pub const MAX_EFFORT: f64 = 100.0;
pub const PARK: f64 = -0.9;

/// `n` rotary actuators, ±1.0 rad, 5 rad/s, 100 N·m; parked at −0.9 rad.
pub fn fixture_info(n: usize) -> PlatformInfo {
    PlatformInfo {
        name: format!("fixture-{n}"),
        dof: 3,
        free_axes: [false, false, true, true, true, false],
        actuators: (0..n)
            .map(|_| ActuatorInfo {
                kind: ActuatorKind::Rotary,
                min: MIN,
                max: MAX,
                max_speed: 5.0,
                max_effort: MAX_EFFORT,
            })
            .collect(),
        neutral: vec![0.0; n],
        park: vec![PARK; n],
        park_pose: [0.0, 0.0, -0.1, 0.0, 0.0, 0.0],
        controller_rate_hz: 1000.0,
        reach: [
            [0.0, 0.0],
            [0.0, 0.0],
            [-0.1, 0.1],
            [-0.2, 0.2],
            [-0.2, 0.2],
            [0.0, 0.0],
        ],
        sensor_position: [0.0, 0.0, 0.75],
    }
}

/// Checks count and limits of actuator targets; the SMC3 dialect never asks for a pose.
#[derive(Clone, Copy, Debug)]
pub struct FakeReach {
    pub n: usize,
}

impl Reach for FakeReach {
    fn inverse(&self, pose: &Pose) -> Result<Vec<f64>, ReachError> {
        Err(ReachError::AxisNotFree {
            axis: 0,
            value: pose[0],
        })
    }
    fn check_targets(&self, targets: &[f64]) -> Result<(), ReachError> {
        if targets.len() != self.n {
            return Err(ReachError::Count {
                expected: self.n,
                got: targets.len(),
            });
        }
        for (i, t) in targets.iter().enumerate() {
            if !t.is_finite() {
                return Err(ReachError::NotFinite { index: i });
            }
            if *t < MIN || *t > MAX {
                return Err(ReachError::Actuator {
                    actuator: i,
                    why: format!("{t} outside {MIN}..={MAX}"),
                });
            }
        }
        Ok(())
    }
}

/// The fixture controller with default settings and `n` motors.
pub fn fixture_dialect(n: usize) -> Smc3Dialect {
    match Smc3Dialect::new(
        Smc3Settings::default(),
        fixture_info(n),
        Box::new(FakeReach { n }),
    ) {
        Ok(d) => d,
        Err(e) => panic!("the fixture's settings are refused: {e}"),
    }
}

/// The set-up of an `smc3_stream` input (its byte 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setup {
    /// 2 or 3 motors (bit 0 set: 2).
    pub motors: usize,
    /// A plant state before the stream (bit 1), every motor at this angle (bits 2–3: 0 rad,
    /// the minimum, the maximum, NaN), effort 50 N·m, plant time 1 s.
    pub plant: Option<f64>,
    /// `shutdown` before the stream (bit 4).
    pub shutdown: bool,
}

impl Setup {
    pub fn from_flags(f: u8) -> Setup {
        let angle = match (f >> 2) & 3 {
            0 => 0.0,
            1 => MIN,
            2 => MAX,
            _ => f64::NAN,
        };
        Setup {
            motors: if f & 1 != 0 { 2 } else { 3 },
            plant: (f & 2 != 0).then_some(angle),
            shutdown: f & 0x10 != 0,
        }
    }
}

/// The serial peer of the stream.
pub const PEER: Peer = Peer::Serial(0);

fn prepared(s: &Setup, now: Instant) -> Smc3Dialect {
    let mut d = fixture_dialect(s.motors);
    if let Some(a) = s.plant {
        let p = PlantState {
            time: 1.0,
            measured: vec![a; s.motors],
            speed: vec![0.0; s.motors],
            effort: vec![50.0; s.motors],
            flags: vec![0; s.motors],
            ..PlantState::default()
        };
        d.handle_plant(now, &p);
    }
    if s.shutdown {
        d.shutdown(now);
    }
    d
}

/// Each transmit is a run of whole reply frames.
fn check_frames(out: &Outputs) {
    for t in &out.transmits {
        assert!(
            !t.payload.is_empty() && t.payload.len() % 5 == 0,
            "a transmit of {} bytes is not whole frames",
            t.payload.len()
        );
        for f in t.payload.chunks(5) {
            match Reply::parse(f) {
                Ok(r) => assert_eq!(&r.emit()[..], f, "reply round trip"),
                Err(e) => panic!("reply frame {f:02x?} is broken: {e}"),
            }
        }
    }
}

/// Fuzz target `smc3_stream` (see the module doc).
pub fn smc3_stream(data: &[u8]) {
    let [sel, flags, bytes @ ..] = data else {
        return;
    };
    let setup = Setup::from_flags(*flags);
    let info = fixture_info(setup.motors);
    let now = Instant::from_millis(1);

    let mut a = prepared(&setup, now);
    a.handle_stream(now, PEER, bytes);
    let mut oa = Outputs::default();
    drain(&mut a, &mut oa);

    let mut b = prepared(&setup, now);
    let mut demands: Vec<Demand> = Vec::new();
    for chunk in bytes.chunks(*sel as usize % 13 + 1) {
        b.handle_stream(now, PEER, chunk);
        if let Some(x) = b.poll_demand() {
            demands.push(x);
        }
    }
    let mut ob = Outputs::default();
    drain(&mut b, &mut ob);
    for x in ob.demand_list() {
        demands.push(x);
    }

    check_frames(&oa);
    check_frames(&ob);
    check_demands_in_limits(&info, &oa);
    let chunked = Outputs {
        demands: demands.iter().map(|x| x.targets.clone()).collect(),
        drives: demands.iter().map(|x| x.drive.clone()).collect(),
        ..Outputs::default()
    };
    check_demands_in_limits(&info, &chunked);

    assert_eq!(
        bytes_per_peer(&oa.transmits),
        bytes_per_peer(&ob.transmits),
        "chunking changed the replies"
    );
    check_whole_equals_chunked(&oa, &ob, &demands);
    assert_eq!(a.counters(), b.counters(), "chunking changed the counters");
}

/// `send-repeat` counts are cut to this in seeds: the flood vector's 100 000 bytes would make
/// every fuzz run slow; the queue limits it tests stay covered by the vector itself.
pub const MAX_SEED_REPEAT: usize = 256;

/// Bytes written as a mix of quoted strings (with `\xNN`, `\\`, `\"` escapes) and bare hex
/// bytes, as in the vector files (`protocol/vectors/smc3/README.md`).
pub fn parse_bytes(s: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut chars = s.trim().chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            ' ' | '\t' => {}
            '"' => loop {
                match chars.next() {
                    None => return Err(format!("unterminated string in {s}")),
                    Some('"') => break,
                    Some('\\') => match chars.next() {
                        Some('x') => {
                            let h: String = chars.by_ref().take(2).collect();
                            out.push(
                                u8::from_str_radix(&h, 16).map_err(|e| format!("\\x{h}: {e}"))?,
                            );
                        }
                        Some('\\') => out.push(b'\\'),
                        Some('"') => out.push(b'"'),
                        other => return Err(format!("bad escape \\{other:?} in {s}")),
                    },
                    Some(ch) if ch.is_ascii() => out.push(ch as u8),
                    Some(ch) => return Err(format!("non-ASCII {ch:?} in {s}")),
                }
            },
            h => {
                let mut hex = String::from(h);
                while let Some(&n) = chars.peek() {
                    if n == ' ' || n == '"' {
                        break;
                    }
                    hex.push(n);
                    chars.next();
                }
                out.push(u8::from_str_radix(&hex, 16).map_err(|e| format!("hex {hex}: {e}"))?);
            }
        }
    }
    Ok(out)
}

/// The `smc3_stream` seed of a vector file: chunk byte 0, the set-up byte (2 motors if the
/// file says `actuators 2`; a plant state at 0 rad if it has a `plant` line), then every byte
/// the file sends (`send`, `send-repeat` at most [`MAX_SEED_REPEAT`] times), from any peer, in
/// order. `None` if it sends nothing.
pub fn stream_seed(text: &str) -> Result<Option<Vec<u8>>, String> {
    let mut flags = 0u8;
    let mut stream = Vec::new();
    for (no, raw) in text.lines().enumerate() {
        let line = raw.trim();
        let (cmd, rest) = line.split_once(' ').unwrap_or((line, ""));
        let err = |e: String| format!("line {}: {e}", no + 1);
        match cmd {
            "actuators" if rest.trim() == "2" => flags |= 1,
            "plant" => flags |= 2,
            "send" => {
                let (_, b) = rest
                    .split_once(' ')
                    .ok_or_else(|| err("send: peer".into()))?;
                stream.extend(parse_bytes(b).map_err(err)?);
            }
            "send-repeat" => {
                let (n, r) = rest
                    .split_once(' ')
                    .ok_or_else(|| err("send-repeat: n".into()))?;
                let (_, b) = r
                    .split_once(' ')
                    .ok_or_else(|| err("send-repeat: peer".into()))?;
                let n: usize = n.parse().map_err(|e| err(format!("count: {e}")))?;
                stream.extend(parse_bytes(b).map_err(err)?.repeat(n.min(MAX_SEED_REPEAT)));
            }
            _ => {}
        }
    }
    if stream.is_empty() {
        return Ok(None);
    }
    let mut out = vec![0u8, flags];
    out.extend(stream);
    Ok(Some(out))
}
