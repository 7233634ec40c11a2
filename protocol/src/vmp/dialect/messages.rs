//! One message from a host: decoding and its error answers, the sequence and commander
//! checks, and dispatch by type.

use super::wire::{self, DecodeError, ErrorCode, Frame, Message, MessageType};
use super::{
    kind_name, Msg, Refusal, Reply, Rule, State, VmpDialect, ERROR_REPLY_BURST, ERROR_REPLY_RATE_HZ,
};
use crate::outbox::bump;
use crate::{Instant, Peer};

impl VmpDialect {
    /// One whole message from `peer` (a datagram or a reassembled TCP frame).
    pub(super) fn handle_message(&mut self, now: Instant, peer: Peer, bytes: &[u8]) {
        self.out.stats.packets_in += 1;
        // A controller-to-host type is refused as such, whatever its layout.
        if let Ok(p) = wire::Packet::new_checked(bytes) {
            let ty = p.msg_type();
            if p.magic() == wire::MAGIC
                && p.version() == wire::VERSION
                && bytes.len() <= wire::MAX_MESSAGE_LEN
                && matches!(
                    ty,
                    MessageType::Feedback
                        | MessageType::Description
                        | MessageType::Error
                        | MessageType::Challenge
                )
            {
                let e = DecodeError::WrongDirection { code: u8::from(ty) };
                return self.decode_error(now, peer, bytes, e, Some((p.seq(), p.time())));
            }
        }
        match wire::parse(bytes) {
            Ok(frame) => {
                if frame.message.msg_type().is_host_to_controller() {
                    let n = self.n();
                    if let Message::Targets(v) = &frame.message {
                        if v.len() != n {
                            let e = DecodeError::ActuatorCount {
                                expected: n,
                                got: v.len(),
                            };
                            let echo = (frame.seq, frame.time);
                            return self.decode_error(now, peer, bytes, e, Some(echo));
                        }
                    }
                    if let Message::Validate { token } = frame.message {
                        return self.on_validate(now, peer, &frame, token);
                    }
                    if !self.is_proved(&peer, now) {
                        let (echo, ty) = ((frame.seq, frame.time), frame.message.msg_type());
                        return self.challenge(now, peer, echo, u8::from(ty), bytes.len());
                    }
                    self.handle_frame(now, peer, bytes, frame);
                } else {
                    let e = DecodeError::WrongDirection {
                        code: u8::from(frame.message.msg_type()),
                    };
                    self.decode_error(now, peer, bytes, e, Some((frame.seq, frame.time)));
                }
            }
            Err(e) => {
                let echo = wire::Packet::new_checked(bytes)
                    .ok()
                    .map(|p| (p.seq(), p.time()));
                self.decode_error(now, peer, bytes, e, echo);
            }
        }
    }

    pub(super) fn decode_error(
        &mut self,
        now: Instant,
        peer: Peer,
        bytes: &[u8],
        e: DecodeError,
        echo: Option<(u32, u64)>,
    ) {
        self.out.stats.decode_errors += 1;
        self.out.reject(now, peer, e.to_string());
        if !self.is_proved(&peer, now) {
            // A source that has not proved its address is no host: reported in the log, not
            // in the hosts' conformance report, and never answered (no reflection).
            if !matches!(
                e,
                DecodeError::TooShort { .. } | DecodeError::BadMagic { .. }
            ) {
                bump(&mut self.out.stats.replies_withheld);
            }
            return;
        }
        self.out
            .violation(now, peer, Rule::WellFormed, e.to_string(), bytes);
        let refers = bytes
            .get(wire::field::TYPE)
            .map(|b| MessageType::from(*b))
            .unwrap_or(MessageType::Unknown(0));
        let max_n = wire::MAX_ACTUATORS as u16;
        let (code, arg, echo) = match e {
            // Not addressed to us, or unreadable: no answer (no reflection of garbage).
            DecodeError::TooShort { .. } | DecodeError::BadMagic { .. } => return,
            // The header of another version may differ: echo nothing.
            DecodeError::BadVersion { .. } => (ErrorCode::BadVersion, wire::VERSION as u16, (0, 0)),
            DecodeError::UnknownType { .. } => (ErrorCode::UnknownType, 0, echo.unwrap_or((0, 0))),
            DecodeError::BadLength { expected, .. } => (
                ErrorCode::BadLength,
                expected.min(u16::MAX as usize) as u16,
                echo.unwrap_or((0, 0)),
            ),
            DecodeError::TooManyActuators { .. } => (
                ErrorCode::BadCount,
                (self.n() as u16).min(max_n),
                echo.unwrap_or((0, 0)),
            ),
            DecodeError::ActuatorCount { expected, .. } => {
                (ErrorCode::BadCount, expected as u16, echo.unwrap_or((0, 0)))
            }
            DecodeError::WrongDirection { .. } => {
                (ErrorCode::WrongDirection, 0, echo.unwrap_or((0, 0)))
            }
            DecodeError::BadField { .. } => (ErrorCode::BadField, 0, echo.unwrap_or((0, 0))),
            DecodeError::FrameTooLong { max, .. } => {
                (ErrorCode::FrameTooLong, max as u16, echo.unwrap_or((0, 0)))
            }
        };
        let budget = &mut self.peer_mut(now, peer).error_budget;
        if !budget.take(now, ERROR_REPLY_RATE_HZ, ERROR_REPLY_BURST) {
            bump(&mut self.out.stats.replies_withheld);
            return;
        }
        self.reply(now, peer, refers, echo, Reply::Error(code, arg));
    }

    /// Refuse the command `m`: latch the refusal's fault, count it, report its rule and
    /// `Rejected`, answer with its error.
    pub(super) fn refuse(&mut self, m: &Msg, r: Refusal) {
        if let Some(bit) = r.fault {
            self.latch(m.now, bit, r.detail.clone());
        }
        self.out.refuse(m.now, m.peer, m.bytes, &r);
        let (code, arg) = r.answer;
        self.reply(m.now, m.peer, m.ty, m.echo, Reply::Error(code, arg));
    }

    /// An accepted command `m` (as the host sent it: `values`): recorded, answered with feedback.
    pub(super) fn accepted(&mut self, m: &Msg, values: Vec<f64>) {
        self.command_event(m.now, m.peer, m.ty, values);
        self.reply(m.now, m.peer, m.ty, m.echo, Reply::Feedback);
    }

    /// An accepted host command, labelled with its message type.
    pub(super) fn command_event(
        &mut self,
        now: Instant,
        peer: Peer,
        ty: MessageType,
        values: Vec<f64>,
    ) {
        self.out
            .host_command(now, peer, kind_name(ty), u32::from(u8::from(ty)), values);
    }

    pub(super) fn handle_frame(&mut self, now: Instant, peer: Peer, bytes: &[u8], frame: Frame) {
        let ty = frame.message.msg_type();
        let m = Msg {
            now,
            peer,
            ty,
            echo: (frame.seq, frame.time),
            bytes,
        };
        let stale = self.check_sequence(&m, frame.seq, frame.time);
        if !matches!(ty, MessageType::Targets | MessageType::Pose) {
            self.peer_mut(now, peer).held = true;
        }
        let is_command = matches!(
            ty,
            MessageType::Targets
                | MessageType::Pose
                | MessageType::Engage
                | MessageType::Park
                | MessageType::Reset
        );
        if is_command {
            if let Err(r) = self.check_commander(stale, frame.seq, peer) {
                return self.refuse(&m, r);
            }
        }
        self.dispatch(&m, frame.message);
    }

    /// Sequence numbers: serial-number order per peer; a peer quiet for a watchdog period may
    /// start afresh. Records the message as heard; true (and a violation) when it is stale.
    pub(super) fn check_sequence(&mut self, m: &Msg, seq: u32, time: u64) -> bool {
        let watchdog = self.settings.watchdog_ms.saturating_mul(1_000_000);
        let now = m.now;
        let ps = self.peer_mut(now, m.peer);
        let fresh = ps.last_heard.is_none_or(|t| now.since(t) >= watchdog);
        let prev = if fresh { None } else { ps.last_seq };
        let stale = prev.is_some_and(|last| (seq.wrapping_sub(last) as i32) <= 0);
        if !stale {
            ps.last_seq = Some(seq);
        }
        ps.echo_seq = seq;
        ps.echo_time = time;
        ps.last_heard = Some(now);
        if stale {
            let detail = format!("sequence {seq} not after {}", prev.unwrap_or_default());
            self.out
                .violation(now, m.peer, Rule::SequenceIncreases, detail, m.bytes);
        }
        stale
    }

    /// A command must be fresh and come from the commander, if there is one.
    pub(super) fn check_commander(&self, stale: bool, seq: u32, peer: Peer) -> Result<(), Refusal> {
        if stale {
            let d = format!("stale sequence number {seq}");
            return Err(Refusal::plain((ErrorCode::Stale, 0), d));
        }
        match self.commander {
            Some(c) if c != peer => {
                let d = format!("{c} commands the platform");
                let answer = (ErrorCode::NotCommander, 0);
                Err(Refusal::broken(Rule::SingleCommander, answer, d))
            }
            _ => Ok(()),
        }
    }

    pub(super) fn dispatch(&mut self, m: &Msg, message: Message) {
        let Msg {
            now,
            peer,
            ty,
            echo,
            ..
        } = *m;
        match message {
            Message::Engage => self.on_engage(m),
            Message::Park => {
                if matches!(self.state, State::Engaging | State::Engaged) {
                    self.start_parking(now, State::Parking);
                }
                self.accepted(m, Vec::new());
            }
            Message::Reset => {
                self.faults = 0;
                if self.state == State::Fault {
                    if self.ramp.is_some() {
                        self.set_state(now, State::Parking);
                    } else {
                        self.set_state(now, State::Parked);
                    }
                }
                self.accepted(m, Vec::new());
            }
            Message::Targets(v) => self.on_motion(m, None, v),
            Message::Pose(p) => self.on_motion(m, Some(p), Vec::new()),
            Message::Subscribe { rate_hz } => self.on_subscribe(m, rate_hz),
            Message::Unsubscribe => {
                self.peer_mut(now, peer).subscription = None;
                self.accepted(m, Vec::new());
            }
            Message::Describe => self.reply(now, peer, ty, echo, Reply::Description),
            Message::Poll => self.reply(now, peer, ty, echo, Reply::Feedback),
            // Validate was handled before; controller-to-host types were rejected before.
            Message::Validate { .. }
            | Message::Feedback(_)
            | Message::Description(_)
            | Message::Error(_)
            | Message::Challenge { .. } => {}
        }
    }
}
