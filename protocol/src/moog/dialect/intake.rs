//! Who is answered and how: the owner, strays, malformed datagrams, the command rate.

use super::*;

impl MoogDialect {
    pub(super) fn reply(&mut self, peer: Peer) {
        let payload = self.feedback().to_bytes().to_vec();
        self.out.send(peer, payload);
    }

    /// The answer to the commanding host's malformed datagram, within its budget.
    pub(super) fn reply_malformed(&mut self, now: Instant, peer: Peer) {
        let b = &mut self.malformed_budget;
        if b.take(now, MALFORMED_REPLY_RATE_HZ, MALFORMED_REPLY_BURST) {
            self.reply(peer);
        } else {
            bump(&mut self.out.stats.replies_withheld);
        }
    }

    /// `peer` sent a valid command: it is (or stays) the commanding host.
    pub(super) fn claim(&mut self, now: Instant, peer: Peer) {
        self.owner = Some(peer);
        self.owner_last = now;
    }

    /// A datagram that is not a valid command from a source that is not the commanding host.
    pub(super) fn stray(&mut self, now: Instant, peer: Peer, parsed: &Result<Command, WireError>) {
        let what = match parsed {
            Err(e) => {
                bump(&mut self.out.stats.decode_errors);
                e.to_string()
            }
            Ok(c) => format!("unknown command word {}", u32::from(c.mcw)),
        };
        bump(&mut self.out.stats.ignored_peers);
        bump(&mut self.out.stats.replies_withheld);
        let detail = format!("{what}, from a source that does not command: not latched, no answer");
        self.out.reject(now, peer, detail);
    }

    pub(super) fn check_rate(&mut self, now: Instant, peer: Peer, data: &[u8]) {
        let fresh = match (self.last_cmd, self.rate_start) {
            (Some(last), Some(_)) => now.since(last) > RATE_GAP_NS,
            _ => true,
        };
        if fresh {
            self.rate_start = Some(now);
            self.rate_count = 0;
            return;
        }
        self.rate_count += 1;
        if self.rate_count < self.s.rate_window {
            return;
        }
        let start = self.rate_start.unwrap_or(now);
        let secs = now.since(start) as f64 * 1e-9;
        let rate = if secs > 0.0 {
            f64::from(self.rate_count) / secs
        } else {
            f64::INFINITY
        };
        let want = self.s.frame_rate_hz;
        if (rate - want).abs() > self.s.frame_rate_tolerance * want {
            let detail = format!(
                "{} commands in {secs:.3} s: {rate:.1} Hz, expected {want} Hz ± {:.0} %",
                self.rate_count,
                self.s.frame_rate_tolerance * 100.0
            );
            self.out
                .violation(now, peer, Rule::CommandRate, detail, data);
        }
        self.rate_start = Some(now);
        self.rate_count = 0;
    }
}
