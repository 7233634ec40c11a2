//! Address validation (`protocol/vmp.md` §2.1): the challenge, the `validate` that answers
//! it, the proof's lifetime, and the notice to a host that does not validate (§2.2).

use std::net::SocketAddr;

use super::wire::{
    self, challenge_field, error_field, validate_field, ErrorCode, ErrorReply, Frame, Message,
    MessageType,
};
use super::{Reply, VmpDialect, MAX_PEERS};
use crate::outbox::bump;
use crate::{Instant, Peer};

/// A UDP address challenged this long without validating is a host that does not know
/// address validation (revision 1 or 2): it is told so (§2.2) …
pub const NOTICE_AFTER_MS: u64 = 1000;
/// … at most once per this period.
pub const NOTICE_PERIOD_MS: u64 = 1000;

/// What the controller remembers of a UDP address that has not proved itself, so as to tell
/// a host that does not validate why it is not served, without ever sending the address more
/// bytes than it sent. At most [`MAX_PEERS`] are kept (the least recently heard forgotten):
/// a flood of forged sources costs a real host its notice, never its service.
#[derive(Clone, Debug)]
pub(super) struct Unproved {
    /// First challenge since the address was last proved (or first heard).
    since: Instant,
    last_seen: Instant,
    /// Bytes received from the address minus bytes sent to it.
    credit: usize,
    last_notice: Option<Instant>,
}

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
        if let Peer::Udp(addr) = peer {
            self.unproved.remove(&addr);
        }
    }

    /// A well-formed message (`len` bytes, header `echo`, type `refers`) from a UDP source
    /// that has not proved its address: not acted on; answered with a challenge, never
    /// sending the source more bytes in all than it sent (§2.1). A source challenged for
    /// [`NOTICE_AFTER_MS`] is told once a [`NOTICE_PERIOD_MS`] with `error bad_version` that
    /// it is not served (§2.2), and keeps the bytes for that notice in reserve.
    pub(super) fn challenge(
        &mut self,
        now: Instant,
        peer: Peer,
        echo: (u32, u64),
        refers: u8,
        len: usize,
    ) {
        let Peer::Udp(addr) = peer else {
            return;
        };
        let u = self.unproved_mut(now, addr);
        u.credit = u.credit.saturating_add(len);
        let late = now.since(u.since) >= NOTICE_AFTER_MS * 1_000_000;
        let due = u
            .last_notice
            .is_none_or(|t| now.since(t) >= NOTICE_PERIOD_MS * 1_000_000);
        if late && due && u.credit >= error_field::LEN {
            u.credit -= error_field::LEN;
            u.last_notice = Some(now);
            let notice = Message::Error(ErrorReply {
                echo_seq: echo.0,
                echo_time: echo.1,
                code: ErrorCode::BadVersion,
                refers_to: refers,
                arg: u16::from(wire::VERSION),
            });
            bump(&mut self.out.stats.revision_notices);
            return self
                .out
                .send(peer, Frame::new(0, now.nanos(), notice).emit());
        }
        let reserve = if late { error_field::LEN } else { 0 };
        if u.credit < challenge_field::LEN + reserve {
            bump(&mut self.out.stats.replies_withheld);
            return;
        }
        u.credit -= challenge_field::LEN;
        let token = self.tokens.token(&addr, now);
        let frame = Frame::new(
            echo.0,
            token,
            Message::Challenge {
                echo_seq: echo.0,
                token,
            },
        );
        bump(&mut self.out.stats.challenges);
        self.out.send(peer, frame.emit());
    }

    /// The record of the unproved address `addr`, made if new (the table bounded by
    /// [`MAX_PEERS`]).
    fn unproved_mut(&mut self, now: Instant, addr: SocketAddr) -> &mut Unproved {
        if !self.unproved.contains_key(&addr) && self.unproved.len() >= MAX_PEERS {
            let victim = self
                .unproved
                .iter()
                .min_by_key(|(a, u)| (u.last_seen, **a))
                .map(|(a, _)| *a);
            if let Some(v) = victim {
                self.unproved.remove(&v);
            }
        }
        let u = self.unproved.entry(addr).or_insert(Unproved {
            since: now,
            last_seen: now,
            credit: 0,
            last_notice: None,
        });
        u.last_seen = now;
        u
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
            let echo = (frame.seq, frame.time);
            let ty = u8::from(MessageType::Validate);
            return self.challenge(now, peer, echo, ty, validate_field::LEN);
        }
        self.prove(now, peer);
        let ps = self.peer_mut(now, peer);
        ps.echo_seq = frame.seq;
        ps.echo_time = frame.time;
        let echo = (frame.seq, frame.time);
        self.reply(now, peer, MessageType::Validate, echo, Reply::Feedback);
    }
}
