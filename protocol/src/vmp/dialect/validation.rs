//! Address validation (`protocol/vmp.md` §2.1): the challenge, the `validate` that answers
//! it, and the proof's lifetime.

use super::wire::{Frame, Message, MessageType};
use super::{Reply, VmpDialect};
use crate::outbox::bump;
use crate::{Instant, Peer};

impl VmpDialect {
    /// True if `peer` may be answered in full: a stream peer, or a UDP peer whose proof of
    /// its address (§2.1) has not lapsed.
    pub fn is_proved(&self, peer: &Peer, now: Instant) -> bool {
        match peer {
            Peer::Udp(_) => self
                .peers
                .get(peer)
                .and_then(|p| p.proved_until)
                .is_some_and(|t| now < t),
            Peer::Tcp(_) | Peer::Serial(_) => true,
        }
    }

    /// Test support: `peer` passed address validation at `now`, as if it had echoed a
    /// challenge's token (the vectors use it for hosts whose handshake is not their subject).
    #[cfg(feature = "testkit")]
    pub fn mark_proved(&mut self, now: Instant, peer: Peer) {
        self.prove(now, peer);
    }

    pub(super) fn lifetime_ns(&self) -> u64 {
        self.settings
            .validation_lifetime_ms
            .saturating_mul(1_000_000)
    }

    /// `peer` proved its address now: answered in full for a lifetime.
    pub(super) fn prove(&mut self, now: Instant, peer: Peer) {
        let until = now.add_nanos(self.lifetime_ns());
        let ps = self.peer_mut(now, peer);
        if ps.proved_until.is_none_or(|t| now >= t) {
            // A host back after its proof lapsed may number its messages afresh.
            ps.last_seq = None;
        }
        ps.proved_until = Some(until);
    }

    /// A well-formed message from a UDP source that has not proved its address: not acted
    /// on; answered with a challenge no larger than the message (§2.1).
    pub(super) fn challenge(&mut self, now: Instant, peer: Peer, echo_seq: u32) {
        let Peer::Udp(addr) = peer else {
            return;
        };
        let token = self.tokens.token(&addr, now);
        let frame = Frame::new(echo_seq, token, Message::Challenge { echo_seq, token });
        bump(&mut self.out.stats.challenges);
        self.out.send(peer, frame.emit());
    }

    /// A `validate` from a UDP source: its token proves the address, or it is challenged anew.
    pub(super) fn on_validate(&mut self, now: Instant, peer: Peer, frame: &Frame, token: u64) {
        let good = match peer {
            Peer::Udp(addr) => self.tokens.check(&addr, now, token),
            Peer::Tcp(_) | Peer::Serial(_) => true,
        };
        if !good {
            self.out
                .reject(now, peer, "validate with a wrong or expired token".into());
            return self.challenge(now, peer, frame.seq);
        }
        self.prove(now, peer);
        let ps = self.peer_mut(now, peer);
        ps.echo_seq = frame.seq;
        ps.echo_time = frame.time;
        let echo = (frame.seq, frame.time);
        self.reply(now, peer, MessageType::Validate, echo, Reply::Feedback);
    }
}
