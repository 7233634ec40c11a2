//! Per-source budgets of datagrams (issue 15.3): a peer that is not the commanding host may
//! send at most `udp_peer_rate_hz` datagrams per second (a token bucket of a tenth of a second's
//! worth, at least 16); what it sends beyond is dropped before the dialect sees it, and counted
//! (`rate limited`). The commanding host has no budget: its traffic is always served.
//!
//! The table of sources is bounded ([`MAX_SOURCES`]): when it is full, sources whose bucket has
//! refilled (idle ones) are forgotten; if none has, a new source shares one overflow bucket with
//! every other source that found no room (a flood from many forged addresses then costs one
//! budget, not many).

use std::collections::HashMap;
use std::net::SocketAddr;

use vmp_protocol::{Instant, ReplyBudget};

/// Most sources with a bucket of their own.
pub const MAX_SOURCES: usize = 4096;

/// The budgets of the sources that do not command.
#[derive(Debug)]
pub struct Budgets {
    /// Datagrams per second per source; 0: no limit.
    rate: f64,
    burst: f64,
    /// Per source, its bucket and when it last sent.
    sources: HashMap<SocketAddr, (ReplyBudget, Instant)>,
    overflow: ReplyBudget,
}

impl Budgets {
    pub fn new(rate_hz: f64) -> Budgets {
        let burst = (rate_hz * 0.1).max(16.0);
        Budgets {
            rate: rate_hz,
            burst,
            sources: HashMap::new(),
            overflow: ReplyBudget::full(Instant::ZERO, burst),
        }
    }

    /// Whether one more datagram from `from` is within its budget (and spend it).
    pub fn admit(&mut self, now: Instant, from: SocketAddr) -> bool {
        if self.rate <= 0.0 {
            return true;
        }
        let (rate, burst) = (self.rate, self.burst);
        if let Some((b, seen)) = self.sources.get_mut(&from) {
            *seen = now;
            return b.take(now, rate, burst);
        }
        if self.sources.len() >= MAX_SOURCES {
            // Forget the sources whose bucket has had the time to refill: idle ones.
            let refill_ns = (burst / rate * 1e9) as u64;
            self.sources
                .retain(|_, (_, seen)| now.since(*seen) < refill_ns);
        }
        if self.sources.len() >= MAX_SOURCES {
            return self.overflow.take(now, rate, burst);
        }
        let mut b = ReplyBudget::full(now, burst);
        let ok = b.take(now, rate, burst);
        self.sources.insert(from, (b, now));
        ok
    }

    /// Sources with a bucket of their own.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.sources.len()
    }

    #[cfg(test)]
    pub fn is_empty(&self) -> bool {
        self.sources.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn a_source_gets_its_burst_then_its_rate() {
        let mut b = Budgets::new(1000.0);
        let t0 = Instant::from_millis(1);
        let first: usize = (0..1000).filter(|_| b.admit(t0, addr(1))).count();
        assert_eq!(first, 100, "a tenth of a second's worth at once");
        // One second later: 100 more (the bucket holds no more than its burst).
        let t1 = Instant::from_millis(1001);
        assert_eq!((0..1000).filter(|_| b.admit(t1, addr(1))).count(), 100);
        // 10 ms later: 10.
        let t2 = Instant::from_millis(1011);
        assert_eq!((0..1000).filter(|_| b.admit(t2, addr(1))).count(), 10);
        // Another source has a budget of its own.
        assert!(b.admit(t2, addr(2)));
    }

    #[test]
    fn rate_zero_is_no_limit() {
        let mut b = Budgets::new(0.0);
        assert!((0..100_000).all(|_| b.admit(Instant::ZERO, addr(1))));
        assert!(b.is_empty());
    }

    #[test]
    fn the_table_is_bounded_and_strangers_share_the_overflow() {
        let mut b = Budgets::new(100.0);
        let now = Instant::from_millis(5);
        // Every source spends its whole burst: none is idle, none can be forgotten.
        for p in 0..MAX_SOURCES as u16 {
            while b.admit(now, addr(p + 1)) {}
        }
        assert_eq!(b.len(), MAX_SOURCES);
        let strangers = (0..1000u16)
            .filter(|p| b.admit(now, addr(50_000 + p)))
            .count();
        assert_eq!(strangers, 16, "one shared burst for all that found no room");
        assert_eq!(b.len(), MAX_SOURCES);
        // A second later every bucket has refilled: idle sources are forgotten, room again.
        let later = Instant::from_millis(1005);
        assert!(b.admit(later, addr(60_000)));
        assert_eq!(b.len(), 1);
    }
}
