//! The host conformance report: every `Event::Violation` the dialect raised, with time, peer,
//! rule, detail and the offending bytes, written as JSON by `--conformance-report FILE.json`,
//! summarised on stderr on exit.
//!
//! ```json
//! {
//!   "dialect": "moog-6dof2000e", "platform": "T3R3", "duration_s": 12.5,
//!   "violations_total": 3, "violations_listed": 3,
//!   "rules": [ { "rule": "malformed_datagram", "count": 2, "first_at_s": 1.02 }, … ],
//!   "violations": [ { "at_s": 1.02, "peer": "udp:127.0.0.1:40000",
//!                     "rule": "malformed_datagram", "detail": "…", "bytes": "0000…" }, … ]
//! }
//! ```

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;
use vmp_protocol::{Instant, Peer};

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ViolationEntry {
    pub at_s: f64,
    pub peer: String,
    pub rule: String,
    pub detail: String,
    /// The offending bytes, lowercase hex.
    pub bytes: String,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RuleSummary {
    pub rule: String,
    pub count: u64,
    pub first_at_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct ConformanceJson<'a> {
    pub dialect: &'a str,
    pub platform: &'a str,
    pub duration_s: f64,
    pub violations_total: u64,
    pub violations_listed: usize,
    pub rules: Vec<RuleSummary>,
    pub violations: &'a [ViolationEntry],
}

/// Collected violations.
#[derive(Clone, Debug, Default)]
pub struct Conformance {
    limit: usize,
    total: u64,
    entries: Vec<ViolationEntry>,
    rules: BTreeMap<&'static str, (u64, f64)>,
}

pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        let _ = write!(s, "{b:02x}");
    }
    s
}

impl Conformance {
    pub fn new(limit: usize) -> Conformance {
        Conformance {
            limit,
            ..Conformance::default()
        }
    }

    pub fn add(&mut self, at: Instant, peer: Peer, rule: &'static str, detail: &str, bytes: &[u8]) {
        self.total += 1;
        let e = self.rules.entry(rule).or_insert((0, at.as_secs_f64()));
        e.0 += 1;
        if self.entries.len() < self.limit {
            self.entries.push(ViolationEntry {
                at_s: at.as_secs_f64(),
                peer: peer.to_string(),
                rule: rule.to_string(),
                detail: detail.to_string(),
                bytes: hex(bytes),
            });
        }
    }

    pub fn total(&self) -> u64 {
        self.total
    }

    pub fn rules(&self) -> Vec<RuleSummary> {
        self.rules
            .iter()
            .map(|(r, (c, t))| RuleSummary {
                rule: r.to_string(),
                count: *c,
                first_at_s: *t,
            })
            .collect()
    }

    pub fn to_json(&self, dialect: &str, platform: &str, duration_s: f64) -> String {
        let j = ConformanceJson {
            dialect,
            platform,
            duration_s,
            violations_total: self.total,
            violations_listed: self.entries.len(),
            rules: self.rules(),
            violations: &self.entries,
        };
        serde_json::to_string_pretty(&j).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// One line for stderr.
    pub fn summary(&self) -> String {
        if self.total == 0 {
            return "conformance: the host broke no rule".into();
        }
        let rules: Vec<String> = self
            .rules
            .iter()
            .map(|(r, (c, _))| format!("{r} ×{c}"))
            .collect();
        format!(
            "conformance: {} violation(s) of {} rule(s): {}",
            self.total,
            self.rules.len(),
            rules.join(", ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_all_lists_up_to_the_limit() {
        let mut c = Conformance::new(2);
        let p = Peer::Udp("127.0.0.1:5000".parse().unwrap());
        for i in 0..3 {
            c.add(
                Instant::from_millis(i),
                p,
                "malformed_datagram",
                "short",
                &[0xab, 0x01],
            );
        }
        c.add(Instant::from_millis(9), p, "not_finite", "nan", &[]);
        assert_eq!(c.total(), 4);
        let j: serde_json::Value = serde_json::from_str(&c.to_json("moog", "T3R3", 1.0)).unwrap();
        assert_eq!(j["violations_total"], 4);
        assert_eq!(j["violations"].as_array().unwrap().len(), 2);
        assert_eq!(j["violations"][0]["bytes"], "ab01");
        assert_eq!(j["rules"][0]["rule"], "malformed_datagram");
        assert_eq!(j["rules"][0]["count"], 3);
        assert!(c.summary().contains("not_finite ×1"));
    }
}
