//! The host conformance report: every `Event::Violation` the dialect raised, with time, peer,
//! rule, detail and the offending bytes, written as JSON by `--conformance-report FILE.json`,
//! summarised on stderr on exit. Every violation is counted; the first `report_limit` of each
//! rule are listed with their bytes, so a host that breaks one rule at every frame neither
//! grows the daemon's memory without bound nor hides a rarer rule behind it.
//!
//! ```json
//! {
//!   "dialect": "moog-6dof2000e", "platform": "T3R3", "duration_s": 12.5,
//!   "violations_total": 3, "violations_listed": 3,
//!   "rules": [ { "rule": "malformed_datagram", "count": 2, "listed": 2,
//!                "first_at_s": 1.02, "last_at_s": 3.4 }, … ],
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
    /// How many of them are in `violations`.
    pub listed: usize,
    pub first_at_s: f64,
    pub last_at_s: f64,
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
    rules: BTreeMap<&'static str, RuleSummary>,
}

pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        let _ = write!(s, "{b:02x}");
    }
    s
}

impl Conformance {
    /// A report that lists at most `limit_per_rule` violations of each rule.
    pub fn new(limit_per_rule: usize) -> Conformance {
        Conformance {
            limit: limit_per_rule,
            ..Conformance::default()
        }
    }

    pub fn add(&mut self, at: Instant, peer: Peer, rule: &'static str, detail: &str, bytes: &[u8]) {
        self.total += 1;
        let t = at.as_secs_f64();
        let e = self.rules.entry(rule).or_insert_with(|| RuleSummary {
            rule: rule.to_string(),
            count: 0,
            listed: 0,
            first_at_s: t,
            last_at_s: t,
        });
        e.count += 1;
        e.last_at_s = t;
        if e.listed < self.limit {
            e.listed += 1;
            self.entries.push(ViolationEntry {
                at_s: t,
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
        self.rules.values().cloned().collect()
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
            .map(|(r, c)| format!("{r} ×{}", c.count))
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
    fn counts_all_lists_up_to_the_limit_of_each_rule() {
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
        // A rarer rule after the frequent one has used up its share is still listed.
        c.add(Instant::from_millis(9), p, "not_finite", "nan", &[]);
        assert_eq!(c.total(), 4);
        let j: serde_json::Value = serde_json::from_str(&c.to_json("moog", "T3R3", 1.0)).unwrap();
        assert_eq!(j["violations_total"], 4);
        assert_eq!(j["violations_listed"], 3);
        let v = j["violations"].as_array().unwrap();
        assert_eq!(v.len(), 3);
        assert_eq!(v[0]["bytes"], "ab01");
        assert_eq!(v[2]["rule"], "not_finite");
        assert_eq!(j["rules"][0]["rule"], "malformed_datagram");
        assert_eq!(j["rules"][0]["count"], 3);
        assert_eq!(j["rules"][0]["listed"], 2);
        assert_eq!(j["rules"][0]["first_at_s"], 0.0);
        assert_eq!(j["rules"][0]["last_at_s"], 0.002);
        assert!(c.summary().contains("not_finite ×1"));
    }

    /// What is kept is bounded by the number of rules, however many violations come.
    #[test]
    fn a_flood_of_one_rule_keeps_only_its_share() {
        let mut c = Conformance::new(100);
        let p = Peer::Udp("127.0.0.1:5000".parse().unwrap());
        for i in 0..100_000 {
            c.add(
                Instant::from_millis(i),
                p,
                "declared_rate",
                "late",
                &[0; 64],
            );
        }
        assert_eq!(c.total(), 100_000);
        assert_eq!(c.entries.len(), 100);
        assert!((c.rules()[0].last_at_s - 99.999).abs() < 1e-9);
    }
}
