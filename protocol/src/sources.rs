//! Per-source bounds of a connection table: which connection a full table gives up for a
//! newcomer, so that one host cannot hold the slots every other host needs.
//!
//! The daemon's controller TCP port and its HTTP port both keep a bounded table of open
//! connections. Each counts against its **source**: the peer's IPv4 address, or the /64 of an
//! IPv6 one (what one host is usually given; an IPv4-mapped address is its IPv4 address, as in
//! the allow lists). A newcomer is admitted by [`admit`]:
//!
//! 1. its source already holds `per_source` connections: the oldest of them that may be given
//!    up makes room (one host's flood pushes out only that host's connections); none may:
//!    the newcomer is refused;
//! 2. else the table holds `max`: the oldest connection that may be given up, of the source
//!    that holds the most, makes room; none may: the newcomer is refused;
//! 3. else it is simply admitted.
//!
//! Which connections may be given up, and what "oldest" means, is the table's: the TCP port
//! gives up any connection but the commanding host's, least recently active first; the HTTP
//! port only those that have not sent a complete request head, first accepted first.
//!
//! Sans-IO like the rest of the crate: the caller passes its entries in and applies the answer.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv6Addr};

/// What one connection counts against: an IPv4 address, or the /64 of an IPv6 one.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Source(IpAddr);

impl Source {
    pub fn of(ip: IpAddr) -> Source {
        match ip {
            IpAddr::V4(v4) => Source(IpAddr::V4(v4)),
            IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
                Some(v4) => Source(IpAddr::V4(v4)),
                None => {
                    let bits = u128::from(v6) & !((1u128 << 64) - 1);
                    Source(IpAddr::V6(Ipv6Addr::from(bits)))
                }
            },
        }
    }

    /// The address (IPv4) or prefix (IPv6, host bits zero) this source stands for.
    pub fn addr(self) -> IpAddr {
        self.0
    }
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            IpAddr::V4(a) => write!(f, "{a}"),
            IpAddr::V6(a) => write!(f, "{a}/64"),
        }
    }
}

/// One open connection as [`admit`] sees it.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Entry<K, T> {
    /// The table's own key for it.
    pub key: K,
    pub source: Source,
    /// Its age or activity: the smallest is given up first.
    pub since: T,
    /// Whether the table may give it up for a newcomer.
    pub evictable: bool,
}

/// What becomes of a newcomer.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Admission<K> {
    /// There is room.
    Room,
    /// There is room once this connection is closed.
    Evict {
        key: K,
        /// Whether the room is made within the newcomer's own source (rule 1) rather than in
        /// a full table (rule 2).
        own_source: bool,
    },
    /// No room: the source, or the whole table, holds only connections that may not be given
    /// up.
    Refuse {
        /// Whether it is the source's bound (rather than the table's) that refuses.
        own_source: bool,
    },
}

/// Admit a newcomer from `from` into a table holding `entries`, at most `max` connections and
/// `per_source` of one source (the module documentation has the rules).
pub fn admit<K: Copy, T: Copy + Ord>(
    entries: impl IntoIterator<Item = Entry<K, T>>,
    from: Source,
    per_source: usize,
    max: usize,
) -> Admission<K> {
    // Per source: how many it holds, and its oldest connection that may be given up.
    let mut by_source: HashMap<Source, (usize, Option<(T, K)>)> = HashMap::new();
    let mut total = 0usize;
    for e in entries {
        total += 1;
        let s = by_source.entry(e.source).or_insert((0, None));
        s.0 += 1;
        if e.evictable && s.1.is_none_or(|(t, _)| e.since < t) {
            s.1 = Some((e.since, e.key));
        }
    }
    let own = by_source.get(&from).copied().unwrap_or((0, None));
    if own.0 >= per_source {
        return match own.1 {
            Some((_, key)) => Admission::Evict {
                key,
                own_source: true,
            },
            None => Admission::Refuse { own_source: true },
        };
    }
    if total < max {
        return Admission::Room;
    }
    // The source holding the most (ties: the one with the oldest connection to give up).
    // (The lowest source last, so that the answer never depends on the map's order.)
    let victim = by_source
        .iter()
        .filter_map(|(s, (n, oldest))| oldest.map(|(t, k)| (*n, t, *s, k)))
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.cmp(&a.1)).then(b.2.cmp(&a.2)));
    match victim {
        Some((_, _, _, key)) => Admission::Evict {
            key,
            own_source: false,
        },
        None => Admission::Refuse { own_source: false },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn src(s: &str) -> Source {
        Source::of(s.parse().expect("ip"))
    }

    fn e(key: u32, source: &str, since: u32, evictable: bool) -> Entry<u32, u32> {
        Entry {
            key,
            source: src(source),
            since,
            evictable,
        }
    }

    #[test]
    fn a_source_is_an_ipv4_address_or_an_ipv6_64() {
        assert_eq!(src("10.0.0.1"), src("::ffff:10.0.0.1"));
        assert_ne!(src("10.0.0.1"), src("10.0.0.2"));
        assert_eq!(src("2001:db8:1:2::1"), src("2001:db8:1:2:ffff::9"));
        assert_ne!(src("2001:db8:1:2::1"), src("2001:db8:1:3::1"));
        assert_eq!(src("2001:db8:1:2::1").to_string(), "2001:db8:1:2::/64");
        assert_eq!(src("::ffff:10.0.0.1").to_string(), "10.0.0.1");
    }

    #[test]
    fn below_both_bounds_there_is_room() {
        let t = [e(1, "10.0.0.1", 5, true), e(2, "10.0.0.2", 1, true)];
        assert_eq!(admit(t, src("10.0.0.1"), 2, 3), Admission::Room);
        let none: [Entry<u32, u32>; 0] = [];
        assert_eq!(admit(none, src("10.0.0.1"), 1, 1), Admission::Room);
    }

    #[test]
    fn a_source_at_its_bound_gives_up_its_own_oldest_never_another_sources() {
        let t = [
            e(1, "10.0.0.9", 0, true), // older, but another source's
            e(2, "10.0.0.1", 7, true),
            e(3, "10.0.0.1", 3, true),
            e(4, "10.0.0.1", 1, false), // the oldest of the source, not to be given up
        ];
        assert_eq!(
            admit(t, src("10.0.0.1"), 3, 64),
            Admission::Evict {
                key: 3,
                own_source: true
            }
        );
        let held = [e(1, "10.0.0.9", 0, true), e(4, "10.0.0.1", 1, false)];
        assert_eq!(
            admit(held, src("10.0.0.1"), 1, 64),
            Admission::Refuse { own_source: true }
        );
    }

    #[test]
    fn a_full_table_gives_up_the_oldest_of_the_source_holding_most() {
        let t = [
            e(1, "10.0.0.1", 0, true), // the oldest of all, but its source holds one
            e(2, "10.0.0.2", 9, true),
            e(3, "10.0.0.2", 4, true),
            e(4, "10.0.0.2", 2, false),
            e(5, "10.0.0.3", 1, true),
            e(6, "10.0.0.3", 8, true),
        ];
        assert_eq!(
            admit(t, src("10.0.0.7"), 4, 6),
            Admission::Evict {
                key: 3,
                own_source: false
            }
        );
        // Two sources holding as many: the one with the older connection to give up.
        let tie = [
            e(1, "10.0.0.1", 5, true),
            e(2, "10.0.0.1", 6, true),
            e(3, "10.0.0.2", 2, true),
            e(4, "10.0.0.2", 9, true),
        ];
        assert_eq!(
            admit(tie, src("10.0.0.3"), 4, 4),
            Admission::Evict {
                key: 3,
                own_source: false
            }
        );
        // Nothing that may be given up: refused, whoever asks.
        let held = [e(1, "10.0.0.1", 0, false), e(2, "10.0.0.2", 0, false)];
        assert_eq!(
            admit(held, src("10.0.0.3"), 4, 2),
            Admission::Refuse { own_source: false }
        );
    }
}
