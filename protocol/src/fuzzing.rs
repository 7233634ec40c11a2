//! Dialect-independent parts of the fuzz targets in `fuzz/` (cargo-fuzz with libFuzzer, or the
//! stable replay binary and the `*_fuzz_replay` tests over the corpus): the record format that
//! drives any [`Dialect`] through time, [`Outputs`] and the checks every dialect shares.
//! The targets themselves live with their dialect (`vmp::fuzzing`, `moog::fuzzing`,
//! `smc3::fuzzing`). Every target is a plain function of `&[u8]` that must never panic; the
//! checks inside panic when an invariant breaks.
//!
//! # Record format
//!
//! `[op u8][len u16 LE][payload; len]`, repeated ([`records`]). A truncated last record takes
//! what is left; a record cut inside its length field has `len` = the 0 or 1 bytes left and
//! no payload. `op & 3` is the
//! peer index (the [`Harness`] maps it to a [`Peer`]; it may use the high bits too), `op >> 2 &
//! 3` the kind:
//!
//! | kind | record |
//! | --- | --- |
//! | 0 [`KIND_INPUT`] | bytes from the peer (a datagram, or a stream chunk for a stream peer) |
//! | 1 [`KIND_ADVANCE`] | advance `len` ms, running every due timeout at its own deadline |
//! | 2 [`KIND_PLANT`] | a plant snapshot built by the harness from the payload |
//! | 3 [`KIND_CONTROL`] | the harness's control action (default [`Dialect::shutdown`]) |
//!
//! An advance record carries `len` payload bytes like every other record (they are ignored):
//! the format is the same for every kind, so any mutation of a length stays a valid input.
//! [`push_advance`] writes those bytes (zeros).

use crate::{Demand, Dialect, Event, Instant, Peer, PlantState, PlatformInfo, Stats, Transmit};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};

/// Record kinds (`op >> 2 & 3`).
pub const KIND_INPUT: u8 = 0;
pub const KIND_ADVANCE: u8 = 1;
pub const KIND_PLANT: u8 = 2;
pub const KIND_CONTROL: u8 = 3;

/// At most this many timeouts are run by one advance record; more means `poll_timeout` does not
/// advance (a hang), which fails the target.
pub const MAX_TIMEOUTS_PER_ADVANCE: u32 = 100_000;

/// The i-th fuzz peer (10.0.0.(i+1):5000, i in 0..4), over UDP or TCP.
pub fn fuzz_peer(i: u8, stream: bool) -> Peer {
    let a = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(10, 0, 0, 1 + (i & 3))), 5000);
    if stream {
        Peer::Tcp(a)
    } else {
        Peer::Udp(a)
    }
}

/// One record of the format (see the module doc).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Record<'a> {
    pub op: u8,
    /// The length as written (for an advance: the milliseconds), even if the payload was cut.
    pub len: u16,
    pub payload: &'a [u8],
}

impl Record<'_> {
    pub fn kind(&self) -> u8 {
        (self.op >> 2) & 3
    }
    pub fn peer_index(&self) -> u8 {
        self.op & 3
    }
}

/// Iterator over the records of a fuzz input.
#[derive(Clone, Debug)]
pub struct Records<'a> {
    rest: &'a [u8],
}

/// The records of `data`.
pub fn records(data: &[u8]) -> Records<'_> {
    Records { rest: data }
}

impl<'a> Iterator for Records<'a> {
    type Item = Record<'a>;
    fn next(&mut self) -> Option<Record<'a>> {
        let (&op, tail) = self.rest.split_first()?;
        let (len, tail) = match tail {
            [a, b, t @ ..] => (u16::from_le_bytes([*a, *b]), t),
            _ => (tail.len() as u16, &tail[tail.len()..]),
        };
        let take = (len as usize).min(tail.len());
        let (payload, next) = tail.split_at(take);
        self.rest = next;
        Some(Record { op, len, payload })
    }
}

/// Append one record (payload cut at 65535 bytes).
pub fn push_record(out: &mut Vec<u8>, op: u8, payload: &[u8]) {
    let p = &payload[..payload.len().min(u16::MAX as usize)];
    out.push(op);
    out.extend_from_slice(&(p.len() as u16).to_le_bytes());
    out.extend_from_slice(p);
}

/// Append input bytes from peer `peer` (0..4) with extra op bits `flags` (above bit 4).
pub fn push_input(out: &mut Vec<u8>, peer: u8, flags: u8, payload: &[u8]) {
    push_record(
        out,
        (peer & 3) | (flags & 0xf0) | (KIND_INPUT << 2),
        payload,
    );
}

/// Append advance records for `ms` milliseconds (several if more than 65535), each with its
/// `len` zero bytes.
pub fn push_advance(out: &mut Vec<u8>, ms: u64) {
    let mut left = ms;
    loop {
        let step = left.min(u16::MAX as u64) as u16;
        out.push(KIND_ADVANCE << 2);
        out.extend_from_slice(&step.to_le_bytes());
        out.resize(out.len() + step as usize, 0);
        left -= u64::from(step);
        if left == 0 {
            break;
        }
    }
}

/// Append a plant record.
pub fn push_plant(out: &mut Vec<u8>, payload: &[u8]) {
    push_record(out, KIND_PLANT << 2, payload);
}

/// Append a control record.
pub fn push_control(out: &mut Vec<u8>, payload: &[u8]) {
    push_record(out, KIND_CONTROL << 2, payload);
}

/// Everything a dialect produced, for comparisons and invariant checks. `demands[i]` and
/// `drives[i]` are the targets and the drive of the i-th demand.
#[derive(Debug, Default, PartialEq)]
pub struct Outputs {
    pub transmits: Vec<Transmit>,
    pub demands: Vec<Vec<f64>>,
    pub drives: Vec<Option<Vec<f64>>>,
    pub events: Vec<Event>,
    pub stats: Stats,
}

impl Outputs {
    /// Append `step` (what came out since the last drain); the stats become `step`'s.
    pub fn append(&mut self, step: Outputs) {
        self.transmits.extend(step.transmits);
        self.demands.extend(step.demands);
        self.drives.extend(step.drives);
        self.events.extend(step.events);
        self.stats = step.stats;
    }

    /// The demands as [`Demand`]s.
    pub fn demand_list(&self) -> impl Iterator<Item = Demand> + '_ {
        self.demands.iter().zip(&self.drives).map(|(t, d)| Demand {
            targets: t.clone(),
            drive: d.clone(),
        })
    }
}

/// Drain a dialect into `out` (stats: the dialect's current ones).
pub fn drain<D: Dialect + ?Sized>(d: &mut D, out: &mut Outputs) {
    while let Some(t) = d.poll_transmit() {
        out.transmits.push(t);
    }
    while let Some(x) = d.poll_demand() {
        out.demands.push(x.targets);
        out.drives.push(x.drive);
    }
    while let Some(e) = d.poll_event() {
        out.events.push(e);
    }
    out.stats = d.stats();
}

/// What a target supplies to [`drive_records`]: the dialect's peers, plant snapshots, control
/// action and the checks it runs after every record.
pub trait Harness {
    type D: Dialect + ?Sized;
    /// The peer of an input record's `op`.
    fn peer(&self, op: u8) -> Peer;
    /// The plant snapshot of a plant record.
    fn plant(&self, now: Instant, payload: &[u8]) -> PlantState;
    /// A control record.
    fn control(&mut self, d: &mut Self::D, now: Instant, _payload: &[u8]) {
        d.shutdown(now);
    }
    /// Called after every record with what it produced (`step`, its `stats` those after the
    /// record) and the stats before it. Panics on a broken invariant.
    fn check(
        &mut self,
        _d: &Self::D,
        _now: Instant,
        _rec: &Record<'_>,
        _step: &Outputs,
        _before: &Stats,
    ) {
    }
}

/// Drive a dialect with the records of `data` (see the module doc), time starting at 0,
/// collecting everything into `out`.
pub fn drive_records<H: Harness>(h: &mut H, d: &mut H::D, data: &[u8], out: &mut Outputs) {
    let mut now = Instant::ZERO;
    for rec in records(data) {
        let before = d.stats();
        let mut step = Outputs::default();
        match rec.kind() {
            KIND_INPUT => {
                let peer = h.peer(rec.op);
                if peer.is_stream() {
                    d.handle_stream(now, peer, rec.payload);
                } else {
                    d.handle_datagram(now, peer, rec.payload);
                }
            }
            KIND_ADVANCE => {
                let target = now.add_nanos(u64::from(rec.len) * 1_000_000);
                let mut guard = 0;
                while let Some(t) = d.poll_timeout() {
                    if t > target || guard > MAX_TIMEOUTS_PER_ADVANCE {
                        break;
                    }
                    guard += 1;
                    now = t.max(now);
                    d.handle_timeout(now);
                    drain(d, &mut step);
                }
                assert!(
                    guard <= MAX_TIMEOUTS_PER_ADVANCE,
                    "poll_timeout does not advance"
                );
                now = target;
            }
            KIND_PLANT => {
                let p = h.plant(now, rec.payload);
                d.handle_plant(now, &p);
            }
            _ => h.control(d, now, rec.payload),
        }
        drain(d, &mut step);
        h.check(d, now, &rec, &step, &before);
        out.append(step);
    }
}

/// Every demand has one finite target per actuator within its limits, and a drive (if any) of
/// one finite fraction in 0..=1 per actuator.
pub fn check_demands_in_limits(info: &PlatformInfo, out: &Outputs) {
    for (targets, drive) in out.demands.iter().zip(&out.drives) {
        assert_eq!(
            targets.len(),
            info.actuators.len(),
            "demand {targets:?}: one target per actuator"
        );
        for (v, a) in targets.iter().zip(&info.actuators) {
            assert!(
                v.is_finite() && *v >= a.min && *v <= a.max,
                "demand {targets:?} out of limits"
            );
        }
        if let Some(dr) = drive {
            assert_eq!(dr.len(), info.actuators.len(), "drive {dr:?}");
            assert!(
                dr.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)),
                "drive {dr:?} outside 0..=1"
            );
        }
    }
}

/// Largest per-actuator change between two demands, or `None` if their lengths differ.
pub fn max_change(a: &[f64], b: &[f64]) -> Option<f64> {
    (a.len() == b.len()).then(|| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    })
}

/// Events without the ones that may legitimately differ with how input is chunked
/// ([`Event::Rejected`], which some dialects emit once per read).
pub fn events_without_rejected(events: &[Event]) -> Vec<&Event> {
    events
        .iter()
        .filter(|e| !matches!(e, Event::Rejected { .. }))
        .collect()
}

/// A stream fed whole (`whole`) and in chunks (`chunked`, with every demand polled after each
/// chunk in `chunked_demands`) gave the same result: the same latest demand, the same stats and
/// the same events apart from `Rejected` (emitted once per read, by design; with them, how many
/// a full queue drops may differ).
pub fn check_whole_equals_chunked(whole: &Outputs, chunked: &Outputs, chunked_demands: &[Demand]) {
    assert_eq!(
        whole.demand_list().last(),
        chunked_demands.last().cloned(),
        "chunking changed the latest demand"
    );
    let mut sb = chunked.stats.clone();
    sb.events_dropped = whole.stats.events_dropped;
    assert_eq!(whole.stats, sb, "chunking changed the stats");
    if whole.stats.events_dropped == 0 && chunked.stats.events_dropped == 0 {
        assert_eq!(
            events_without_rejected(&whole.events),
            events_without_rejected(&chunked.events),
            "chunking changed the events"
        );
    }
}

/// The bytes sent to each peer, concatenated in order (stream output compares this way:
/// how replies are cut into transmits is not part of a byte stream).
pub fn bytes_per_peer(transmits: &[Transmit]) -> std::collections::BTreeMap<Peer, Vec<u8>> {
    let mut m = std::collections::BTreeMap::<Peer, Vec<u8>>::new();
    for t in transmits {
        m.entry(t.peer).or_default().extend_from_slice(&t.payload);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_advance_carries_its_bytes() {
        let mut v = Vec::new();
        push_input(&mut v, 2, 0x10, b"abc");
        push_advance(&mut v, 3);
        push_plant(&mut v, &[9]);
        push_control(&mut v, &[]);
        let r: Vec<Record<'_>> = records(&v).collect();
        assert_eq!(r.len(), 4);
        assert_eq!(
            (r[0].kind(), r[0].peer_index(), r[0].op & 0x10),
            (0, 2, 0x10)
        );
        assert_eq!(r[0].payload, b"abc");
        assert_eq!(
            (r[1].kind(), r[1].len, r[1].payload),
            (1, 3, &[0u8, 0, 0][..])
        );
        assert_eq!((r[2].kind(), r[2].payload), (2, &[9u8][..]));
        assert_eq!(r[3].kind(), 3);
    }

    #[test]
    fn long_advances_are_split_and_truncated_records_take_the_rest() {
        let mut v = Vec::new();
        push_advance(&mut v, 70_000);
        let ms: u64 = records(&v).map(|r| u64::from(r.len)).sum();
        assert_eq!(ms, 70_000);
        let r: Vec<Record<'_>> = records(&[0x00, 0x05]).collect();
        assert_eq!((r[0].len, r[0].payload), (1, &[][..]));
        let r: Vec<Record<'_>> = records(&[0x00, 0x05, 0x00, 1, 2]).collect();
        assert_eq!((r[0].len, r[0].payload), (5, &[1u8, 2][..]));
    }
}
