//! The encoder: a typed [`Frame`] to bytes (a datagram or a length-prefixed TCP frame).

use super::*;
pub(super) fn wr_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
pub(super) fn wr_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
pub(super) fn wr_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
pub(super) fn wr_f64(b: &mut [u8], at: usize, v: f64) {
    wr_u64(b, at, v.to_bits());
}
pub(super) fn wr_f64s(b: &mut [u8], at: usize, v: &[f64]) {
    for (i, x) in v.iter().enumerate() {
        wr_f64(b, at + 8 * i, *x);
    }
}

/// The longest prefix of `s` that is at most `max` bytes and ends on a character boundary.
pub(super) fn cut_utf8(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while end > 0 && !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

impl Frame {
    pub fn new(seq: u32, time: u64, message: Message) -> Frame {
        Frame { seq, time, message }
    }

    /// Encoded length. Counts above [`MAX_ACTUATORS`] are cut to it on emit.
    pub fn buffer_len(&self) -> usize {
        match &self.message {
            Message::Targets(v) => targets_field::len(v.len().min(MAX_ACTUATORS)),
            Message::Pose(_) => pose_field::LEN,
            Message::Subscribe { .. } => subscribe_field::LEN,
            Message::Engage
            | Message::Park
            | Message::Reset
            | Message::Unsubscribe
            | Message::Describe
            | Message::Poll => EMPTY_LEN,
            Message::Validate { .. } => validate_field::LEN,
            Message::Challenge { .. } => challenge_field::LEN,
            Message::Feedback(f) => feedback_field::len(f.actuators.len().min(MAX_ACTUATORS)),
            Message::Description(d) => {
                let (name_len, n) = (
                    cut_utf8(&d.name, 255).len(),
                    d.actuators.len().min(MAX_ACTUATORS),
                );
                match (d.sensor_position, d.validation_lifetime_ms) {
                    (Some(_), Some(_)) => description_field::len4(name_len, n),
                    (Some(_), None) => description_field::len(name_len, n),
                    (None, _) => description_field::base_len(name_len, n),
                }
            }
            Message::Error(_) => error_field::LEN,
        }
    }

    /// Encode into a new buffer.
    pub fn emit(&self) -> Vec<u8> {
        let mut b = vec![0u8; self.buffer_len()];
        b[field::MAGIC].copy_from_slice(&MAGIC);
        b[field::VERSION] = VERSION;
        b[field::TYPE] = u8::from(self.message.msg_type());
        wr_u32(&mut b, field::SEQ.start, self.seq);
        wr_u64(&mut b, field::TIME.start, self.time);
        match &self.message {
            Message::Targets(v) => {
                let n = v.len().min(MAX_ACTUATORS);
                wr_u16(&mut b, targets_field::COUNT.start, n as u16);
                wr_f64s(&mut b, targets_field::VALUES, &v[..n]);
            }
            Message::Pose(p) => wr_f64s(&mut b, pose_field::VALUES, p),
            Message::Subscribe { rate_hz } => wr_u16(&mut b, subscribe_field::RATE.start, *rate_hz),
            Message::Engage
            | Message::Park
            | Message::Reset
            | Message::Unsubscribe
            | Message::Describe
            | Message::Poll => {}
            Message::Validate { token } => wr_u64(&mut b, validate_field::TOKEN.start, *token),
            Message::Challenge { echo_seq, token } => {
                wr_u32(&mut b, challenge_field::ECHO_SEQ.start, *echo_seq);
                wr_u64(&mut b, challenge_field::TOKEN.start, *token);
            }
            Message::Feedback(fb) => emit_feedback(&mut b, fb),
            Message::Description(d) => emit_description(&mut b, d),
            Message::Error(e) => {
                use error_field as f;
                wr_u32(&mut b, f::ECHO_SEQ.start, e.echo_seq);
                wr_u64(&mut b, f::ECHO_TIME.start, e.echo_time);
                b[f::CODE] = u8::from(e.code);
                b[f::REFERS_TO] = e.refers_to;
                wr_u16(&mut b, f::ARG.start, e.arg);
            }
        }
        b
    }

    /// Encode with the TCP length prefix.
    pub fn emit_framed(&self) -> Vec<u8> {
        frame_bytes(&self.emit())
    }
}

pub(super) fn emit_feedback(b: &mut [u8], fb: &Feedback) {
    use feedback_field as f;
    let n = fb.actuators.len().min(MAX_ACTUATORS);
    wr_u32(b, f::ECHO_SEQ.start, fb.echo_seq);
    wr_u64(b, f::ECHO_TIME.start, fb.echo_time);
    b[f::STATE] = u8::from(fb.state);
    b[f::FLAGS] = fb.flags;
    wr_u16(b, f::COUNT.start, n as u16);
    wr_u32(b, f::FAULTS.start, fb.faults);
    wr_f64(b, f::SIM_TIME.start, fb.sim_time);
    wr_f64s(b, f::POSE, &fb.pose);
    wr_f64s(b, f::TWIST, &fb.twist);
    wr_f64s(b, f::SPECIFIC_FORCE, &fb.specific_force);
    wr_f64s(b, f::ANGULAR_VELOCITY, &fb.angular_velocity);
    for (i, a) in fb.actuators.iter().take(n).enumerate() {
        let at = f::actuator(i);
        wr_f64(b, at + f::A_TARGET.start, a.target);
        wr_f64(b, at + f::A_POSITION.start, a.position);
        wr_f64(b, at + f::A_SPEED.start, a.speed);
        wr_f64(b, at + f::A_EFFORT.start, a.effort);
        b[at + f::A_FLAGS] = a.flags;
    }
}

pub(super) fn emit_description(b: &mut [u8], d: &Description) {
    use description_field as f;
    let n = d.actuators.len().min(MAX_ACTUATORS);
    let name = cut_utf8(&d.name, 255);
    wr_u32(b, f::ECHO_SEQ.start, d.echo_seq);
    wr_u64(b, f::ECHO_TIME.start, d.echo_time);
    b[f::DOF] = d.dof;
    b[f::FREE_AXES] = d.free_axes;
    wr_u16(b, f::COUNT.start, n as u16);
    wr_f64(b, f::CONTROLLER_RATE.start, d.controller_rate_hz);
    wr_f64(b, f::COMMAND_RATE.start, d.command_rate_hz);
    wr_f64(b, f::STREAM_MAX.start, d.stream_max_hz);
    wr_u32(b, f::WATCHDOG_MS.start, d.watchdog_ms);
    wr_f64(b, f::MAX_STEP.start, d.max_step);
    wr_f64(b, f::MAX_STEP_LINEAR.start, d.max_step_linear);
    wr_f64(b, f::MAX_STEP_ANGULAR.start, d.max_step_angular);
    let flat: Vec<f64> = d.reach.iter().flat_map(|r| r.iter().copied()).collect();
    wr_f64s(b, f::REACH, &flat);
    wr_f64s(b, f::PARK_POSE, &d.park_pose);
    b[f::NAME_LEN] = name.len() as u8;
    b[f::NAME..f::NAME + name.len()].copy_from_slice(name.as_bytes());
    for (i, a) in d.actuators.iter().take(n).enumerate() {
        let at = f::actuator(name.len(), i);
        b[at + f::A_KIND] = u8::from(a.kind);
        wr_f64(b, at + f::A_MIN.start, a.min);
        wr_f64(b, at + f::A_MAX.start, a.max);
        wr_f64(b, at + f::A_MAX_SPEED.start, a.max_speed);
        wr_f64(b, at + f::A_MAX_EFFORT.start, a.max_effort);
        wr_f64(b, at + f::A_NEUTRAL.start, a.neutral);
        wr_f64(b, at + f::A_PARK.start, a.park);
    }
    if let Some(p) = &d.sensor_position {
        wr_f64s(b, f::sensor(name.len(), n), p);
        if let Some(ms) = d.validation_lifetime_ms {
            wr_u32(b, f::lifetime(name.len(), n), ms);
        }
    }
}

/// Prefix `msg` with its u16 length (TCP framing). Messages are at most [`MAX_MESSAGE_LEN`].
pub fn frame_bytes(msg: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(msg.len() + FRAME_PREFIX_LEN);
    out.extend_from_slice(&(msg.len().min(u16::MAX as usize) as u16).to_le_bytes());
    out.extend_from_slice(msg);
    out
}
