//! The driver's end of the live view ([`LiveFeed`]): the dialect's events folded into the
//! controller's state, latched faults, commanding host, refusals by reason and violations by
//! rule, handed to the [`LiveHub`] at most every [`PUBLISH_NS`].

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use vmp_protocol::{Decoded, Dialect, Event, Instant, Peer, Stats};

use super::hub::{LiveHub, HISTORY_NS, HOST_FRESH_NS, MAX_EVENTS, MAX_REASONS, PUBLISH_NS};
use crate::config::DialectKind;
use crate::server::Counters;
use crate::telemetry::LiveEvent;

/// The driver's end of the live view (owned by the driver; see the module documentation).
pub struct LiveFeed {
    hub: Arc<LiveHub>,
    dialect: &'static str,
    state: &'static str,
    faults: Vec<String>,
    host: Option<(Peer, Instant)>,
    refusals: BTreeMap<String, u64>,
    violations: BTreeMap<String, u64>,
    /// The last violation's instant, detail and rule: a refusal with the same instant and
    /// detail is counted under that rule.
    last_violation: Option<(Instant, String, &'static str)>,
    transports: Vec<&'static str>,
    pending: VecDeque<LiveEvent>,
    seq: u64,
    events_dropped: u64,
    next_publish: u64,
    next_sample: u64,
    /// The tick of the last frame sampled into the history.
    sampled: Option<u64>,
}

impl LiveFeed {
    /// `state`: the controller's state before its first transition; `transports`: those
    /// served ("udp", "tcp", "serial").
    pub fn new(
        hub: Arc<LiveHub>,
        dialect: &'static str,
        state: &'static str,
        transports: Vec<&'static str>,
    ) -> LiveFeed {
        LiveFeed {
            hub,
            dialect,
            state,
            faults: Vec::new(),
            host: None,
            refusals: BTreeMap::new(),
            violations: BTreeMap::new(),
            last_violation: None,
            transports,
            pending: VecDeque::new(),
            seq: 0,
            events_dropped: 0,
            next_publish: 0,
            next_sample: 0,
            sampled: None,
        }
    }

    fn push(&mut self, at: Instant, kind: &'static str, name: String, detail: String) {
        if self.pending.len() >= MAX_EVENTS {
            self.pending.pop_front();
            self.events_dropped += 1;
        }
        self.seq += 1;
        self.pending.push_back(LiveEvent {
            seq: self.seq,
            t: at.as_secs_f64(),
            kind,
            name,
            detail,
        });
    }

    /// One event of the dialect, as the driver drains it.
    pub fn on_event(&mut self, e: &Event) {
        match e {
            Event::HostCommand { at, peer, .. } => self.host = Some((*peer, *at)),
            Event::State { at, from, to } => {
                if is_fault(from) && !is_fault(to) {
                    self.faults.clear();
                }
                self.state = to;
                self.push(*at, "state", (*to).into(), format!("{from} → {to}"));
            }
            Event::Fault { at, name, detail } => {
                if !self.faults.iter().any(|f| f == name) {
                    self.faults.push((*name).into());
                }
                self.push(*at, "fault", (*name).into(), detail.clone());
            }
            Event::Rejected { at, peer, reason } => {
                let label = match &self.last_violation {
                    Some((t, d, rule)) if t == at && d == reason => (*rule).to_string(),
                    _ => reason_label(reason),
                };
                let label =
                    if self.refusals.contains_key(&label) || self.refusals.len() < MAX_REASONS {
                        label
                    } else {
                        "other".into()
                    };
                *self.refusals.entry(label.clone()).or_default() += 1;
                self.push(*at, "refused", label, format!("{peer}: {reason}"));
            }
            Event::Violation {
                at,
                peer,
                rule,
                detail,
                ..
            } => {
                *self.violations.entry((*rule).into()).or_default() += 1;
                self.last_violation = Some((*at, detail.clone(), rule));
                self.push(
                    *at,
                    "violation",
                    (*rule).into(),
                    format!("{peer}: {detail}"),
                );
            }
        }
    }

    /// Hand the view to the hub when [`PUBLISH_NS`] has passed (`force`: now), unless the
    /// HTTP side holds it (then the next call tries again); sample the history every
    /// [`HISTORY_NS`].
    pub fn publish(
        &mut self,
        now: Instant,
        counters: &Counters,
        dialect: &dyn Dialect,
        force: bool,
    ) {
        self.publish_with(
            now,
            counters,
            || (dialect.stats(), dialect.decoded()),
            force,
        );
    }

    /// [`LiveFeed::publish`] with the dialect's stats and decoded frame from `input`, called
    /// only when the view is handed over.
    fn publish_with(
        &mut self,
        now: Instant,
        counters: &Counters,
        input: impl FnOnce() -> (Stats, Option<Decoded>),
        force: bool,
    ) {
        if now.nanos() >= self.next_sample {
            self.next_sample = now.nanos().saturating_add(HISTORY_NS);
            self.sampled = self.hub.sample_history(self.sampled);
        }
        if !force && now.nanos() < self.next_publish {
            return;
        }
        let Ok(mut p) = self.hub.published.try_lock() else {
            return;
        };
        self.next_publish = now.nanos().saturating_add(PUBLISH_NS);
        let (stats, decoded) = input();
        let stats = &stats;
        let host = self
            .host
            .filter(|(_, at)| now.since(*at) <= HOST_FRESH_NS)
            .map(|(peer, _)| peer.to_string());
        p.commanding = host.is_some();
        let s = &mut p.status;
        s.dialect.clear();
        s.dialect.push_str(self.dialect);
        s.state.clear();
        s.state.push_str(self.state);
        s.faults.clone_from(&self.faults);
        s.host = host;
        s.transports.clear();
        for t in &self.transports {
            let c = match *t {
                "udp" => counters.udp,
                "tcp" => counters.tcp,
                _ => counters.serial,
            };
            s.transports.insert((*t).into(), c);
        }
        s.counters = driver_counters(counters, stats, self.events_dropped);
        s.refusals.clone_from(&self.refusals);
        s.violations.clone_from(&self.violations);
        s.decoded = decoded;
        for e in self.pending.drain(..) {
            if p.events.len() >= MAX_EVENTS {
                p.events.pop_front();
            }
            p.events.push_back(e);
        }
    }
}

fn driver_counters(c: &Counters, s: &Stats, live_dropped: u64) -> BTreeMap<String, u64> {
    [
        ("decode_errors", s.decode_errors),
        ("refused_commands", s.refused_commands),
        ("ignored_peers", s.ignored_peers),
        ("denied", c.denied),
        ("send_errors", c.send_errors),
        ("recv_errors", c.recv_errors),
        ("host_commands", c.host_commands),
        ("state_changes", c.state_changes),
        ("faults", c.faults),
        ("replies_dropped", s.replies_dropped),
        ("events_dropped", s.events_dropped),
        ("live_events_dropped", live_dropped),
        ("tcp_connections", c.tcp_connections),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// A fault state by its name ("fault", "fault_2", …).
fn is_fault(state: &str) -> bool {
    state.contains("fault")
}

pub use super::reason::reason_label;

/// The state a dialect starts in (until its first `Event::State`).
pub fn initial_state(dialect: DialectKind) -> &'static str {
    match dialect {
        DialectKind::Vmp => vmp_protocol::vmp::State::Parked.name(),
        DialectKind::Moog6dof2000e => vmp_protocol::moog::MachineState::PowerUp.name(),
        DialectKind::Smc3 => "no-host",
        DialectKind::OutputString => vmp_protocol::output_string::State::Idle.name(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::server::live::hub::tests::hub;
    use crate::telemetry::LiveSource;
    use std::net::SocketAddr;

    fn none() -> (Stats, Option<Decoded>) {
        (Stats::default(), None)
    }

    fn peer() -> Peer {
        Peer::Udp(SocketAddr::from(([127, 0, 0, 1], 5000)))
    }

    #[test]
    fn refusals_are_counted_by_rule_or_by_their_text_without_numbers() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "vmp", "parked", vec!["udp"]);
        let at = Instant(5);
        f.on_event(&Event::Violation {
            at,
            peer: peer(),
            rule: "step_too_large",
            detail: "step of 0.3 rad".into(),
            bytes: vec![],
        });
        f.on_event(&Event::Rejected {
            at,
            peer: peer(),
            reason: "step of 0.3 rad".into(),
        });
        for n in [12, 345] {
            f.on_event(&Event::Rejected {
                at: Instant(9),
                peer: peer(),
                reason: format!("datagram of {n} bytes, expected 24"),
            });
        }
        f.publish_with(Instant(10), &Counters::default(), none, true);
        let s = h.status();
        assert_eq!(s.violations["step_too_large"], 1);
        assert_eq!(s.refusals["step_too_large"], 1);
        // Both lengths make one label: the reason's words without its numbers.
        let label = super::super::reason::reason_label("datagram of 12 bytes, expected 24");
        assert!(!label.chars().any(|c| c.is_ascii_digit()), "{label}");
        assert_eq!(s.refusals[&label], 2, "{:?}", s.refusals);
        let ev = h.events_after(0, 10);
        assert_eq!(ev.len(), 4);
        assert_eq!((ev[0].kind, ev[0].seq), ("violation", 1));
        assert_eq!(h.events_after(3, 10).len(), 1);
    }

    #[test]
    fn reasons_past_the_bound_count_as_other() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "vmp", "parked", vec![]);
        for i in 0..MAX_REASONS + 5 {
            let word: String = (0..3)
                .map(|k| (b'a' + ((i >> k) % 26) as u8) as char)
                .collect();
            f.on_event(&Event::Rejected {
                at: Instant(1),
                peer: peer(),
                reason: format!("reason {word}"),
            });
        }
        f.publish_with(Instant(2), &Counters::default(), none, true);
        let r = h.status().refusals;
        assert_eq!(r.len(), MAX_REASONS + 1, "{r:?}");
        assert_eq!(r["other"], 5);
    }

    #[test]
    fn faults_latch_until_the_controller_leaves_the_fault_and_the_host_goes_stale() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "moog-6dof2000e", "engaged", vec!["udp"]);
        let s = Instant::from_secs_f64;
        f.on_event(&Event::HostCommand {
            at: s(1.0),
            peer: peer(),
            kind: "new_position",
            code: 130,
            values: vec![],
        });
        f.on_event(&Event::Fault {
            at: s(1.0),
            name: "envelope",
            detail: "x".into(),
        });
        f.on_event(&Event::State {
            at: s(1.0),
            from: "engaged",
            to: "fault_2",
        });
        f.publish_with(s(1.5), &Counters::default(), none, true);
        let st = h.status();
        assert_eq!(
            (st.state.as_str(), st.faults.clone(), st.host.clone()),
            (
                "fault_2",
                vec!["envelope".to_string()],
                Some(peer().to_string())
            )
        );
        f.on_event(&Event::State {
            at: s(2.0),
            from: "fault_2",
            to: "idle",
        });
        // Within PUBLISH_NS of the last: not published yet.
        f.publish_with(s(1.52), &Counters::default(), none, false);
        assert_eq!(h.status().state, "fault_2");
        f.publish_with(s(3.0), &Counters::default(), none, false);
        let st = h.status();
        assert_eq!(st.state, "idle");
        assert!(st.faults.is_empty());
        assert_eq!(st.host, None, "no command for 2 s");
    }

    #[test]
    fn a_busy_hub_keeps_the_events_for_the_next_publish_and_bounds_them() {
        let h = hub();
        let mut f = LiveFeed::new(h.clone(), "vmp", "parked", vec![]);
        let guard = h.published.lock().unwrap();
        for i in 0..MAX_EVENTS + 10 {
            f.on_event(&Event::Fault {
                at: Instant(i as u64),
                name: "watchdog",
                detail: String::new(),
            });
        }
        f.publish_with(Instant(1), &Counters::default(), none, true);
        drop(guard);
        assert!(h.events_after(0, 1000).is_empty(), "the hub was busy");
        f.publish_with(Instant(2), &Counters::default(), none, true);
        let ev = h.events_after(0, 1000);
        assert_eq!(ev.len(), MAX_EVENTS);
        assert_eq!(ev[0].seq, 11, "the oldest were dropped");
        assert_eq!(h.status().counters["live_events_dropped"], 10);
    }
}
