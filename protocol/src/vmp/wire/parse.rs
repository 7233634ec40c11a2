//! The decoder: bytes to a typed [`Frame`], every length checked before it is read.

use super::*;
pub(super) fn rd_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
pub(super) fn rd_u32(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}
pub(super) fn rd_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}
pub(super) fn rd_f64(b: &[u8], at: usize) -> f64 {
    f64::from_bits(rd_u64(b, at))
}
pub(super) fn rd_f64s<const N: usize>(b: &[u8], at: usize) -> [f64; N] {
    let mut out = [0.0; N];
    for (i, v) in out.iter_mut().enumerate() {
        *v = rd_f64(b, at + 8 * i);
    }
    out
}

pub(super) fn exact(code: u8, expected: usize, got: usize) -> Result<(), DecodeError> {
    if expected == got {
        Ok(())
    } else {
        Err(DecodeError::BadLength {
            code,
            expected,
            got,
        })
    }
}

/// Parse one whole message (a datagram, or a TCP frame without its length prefix).
///
/// Checks, in this order: header length, magic, at most [`MAX_MESSAGE_LEN`], version, known
/// type, exact length for the type (including its counts). Both directions are parsed (hosts
/// use this too); the controller rejects controller-to-host types itself.
pub fn parse(bytes: &[u8]) -> Result<Frame, DecodeError> {
    let p = Packet::new_checked(bytes)?;
    if p.magic() != MAGIC {
        return Err(DecodeError::BadMagic { found: p.magic() });
    }
    if bytes.len() > MAX_MESSAGE_LEN {
        return Err(DecodeError::FrameTooLong {
            len: bytes.len(),
            max: MAX_MESSAGE_LEN,
        });
    }
    if p.version() != VERSION {
        return Err(DecodeError::BadVersion { found: p.version() });
    }
    let b = p.as_bytes();
    let len = b.len();
    let ty = p.msg_type();
    let code = u8::from(ty);
    let message = match ty {
        MessageType::Unknown(code) => return Err(DecodeError::UnknownType { code }),
        MessageType::Targets => Message::Targets(parse_targets(b, code)?),
        MessageType::Pose => {
            exact(code, pose_field::LEN, len)?;
            Message::Pose(rd_f64s::<6>(b, pose_field::VALUES))
        }
        MessageType::Subscribe => {
            exact(code, subscribe_field::LEN, len)?;
            Message::Subscribe {
                rate_hz: rd_u16(b, subscribe_field::RATE.start),
            }
        }
        MessageType::Engage
        | MessageType::Park
        | MessageType::Reset
        | MessageType::Unsubscribe
        | MessageType::Describe
        | MessageType::Poll => {
            exact(code, EMPTY_LEN, len)?;
            match ty {
                MessageType::Engage => Message::Engage,
                MessageType::Park => Message::Park,
                MessageType::Reset => Message::Reset,
                MessageType::Unsubscribe => Message::Unsubscribe,
                MessageType::Describe => Message::Describe,
                _ => Message::Poll,
            }
        }
        MessageType::Validate => {
            exact(code, validate_field::LEN, len)?;
            Message::Validate {
                token: rd_u64(b, validate_field::TOKEN.start),
            }
        }
        MessageType::Challenge => {
            exact(code, challenge_field::LEN, len)?;
            Message::Challenge {
                echo_seq: p.seq(),
                token: p.time(),
            }
        }
        MessageType::Feedback => Message::Feedback(parse_feedback(b, code)?),
        MessageType::Description => Message::Description(parse_description(b, code)?),
        MessageType::Error => {
            exact(code, error_field::LEN, len)?;
            Message::Error(ErrorReply {
                echo_seq: rd_u32(b, error_field::ECHO_SEQ.start),
                echo_time: rd_u64(b, error_field::ECHO_TIME.start),
                code: ErrorCode::from(b[error_field::CODE]),
                refers_to: b[error_field::REFERS_TO],
                arg: rd_u16(b, error_field::ARG.start),
            })
        }
    };
    Ok(Frame {
        seq: p.seq(),
        time: p.time(),
        message,
    })
}

/// The actuator count at `count` of a message of type `code` that must be at least `fixed`
/// bytes long to hold it (without it the length is unknown), at most [`MAX_ACTUATORS`].
pub(super) fn actuator_count(
    b: &[u8],
    code: u8,
    fixed: usize,
    count: usize,
) -> Result<usize, DecodeError> {
    if b.len() < fixed {
        return Err(DecodeError::BadLength {
            code,
            expected: fixed,
            got: b.len(),
        });
    }
    let n = rd_u16(b, count) as usize;
    if n > MAX_ACTUATORS {
        return Err(DecodeError::TooManyActuators { count: n });
    }
    Ok(n)
}

pub(super) fn parse_targets(b: &[u8], code: u8) -> Result<Vec<f64>, DecodeError> {
    // The count sits right after the header.
    let n = actuator_count(b, code, targets_field::VALUES, targets_field::COUNT.start)?;
    exact(code, targets_field::len(n), b.len())?;
    Ok((0..n)
        .map(|i| rd_f64(b, targets_field::value(i).start))
        .collect())
}

pub(super) fn parse_feedback(b: &[u8], code: u8) -> Result<Feedback, DecodeError> {
    use feedback_field as f;
    let n = actuator_count(b, code, f::ACTUATORS, f::COUNT.start)?;
    exact(code, f::len(n), b.len())?;
    let actuators = (0..n)
        .map(|i| {
            let at = f::actuator(i);
            ActuatorFeedback {
                target: rd_f64(b, at + f::A_TARGET.start),
                position: rd_f64(b, at + f::A_POSITION.start),
                speed: rd_f64(b, at + f::A_SPEED.start),
                effort: rd_f64(b, at + f::A_EFFORT.start),
                flags: b[at + f::A_FLAGS],
            }
        })
        .collect();
    Ok(Feedback {
        echo_seq: rd_u32(b, f::ECHO_SEQ.start),
        echo_time: rd_u64(b, f::ECHO_TIME.start),
        state: WireState::from(b[f::STATE]),
        flags: b[f::FLAGS],
        faults: rd_u32(b, f::FAULTS.start),
        sim_time: rd_f64(b, f::SIM_TIME.start),
        pose: rd_f64s::<6>(b, f::POSE),
        twist: rd_f64s::<6>(b, f::TWIST),
        specific_force: rd_f64s::<3>(b, f::SPECIFIC_FORCE),
        angular_velocity: rd_f64s::<3>(b, f::ANGULAR_VELOCITY),
        actuators,
    })
}

pub(super) fn parse_description(b: &[u8], code: u8) -> Result<Description, DecodeError> {
    use description_field as f;
    let n = actuator_count(b, code, f::NAME, f::COUNT.start)?;
    let name_len = b[f::NAME_LEN] as usize;
    let len = b.len();
    // A first-revision description ends after the actuator records; the second appends the
    // sensing point, the fourth the proof's lifetime; bytes after that belong to later
    // revisions and are ignored. A description that ends inside a field is malformed.
    let base = f::base_len(name_len, n);
    let bad = |expected: usize| DecodeError::BadLength {
        code,
        expected,
        got: len,
    };
    let (sensor_position, validation_lifetime_ms) = if len == base {
        (None, None)
    } else if len < f::len(name_len, n) {
        return Err(bad(f::len(name_len, n)));
    } else if len == f::len(name_len, n) {
        (Some(rd_f64s::<3>(b, f::sensor(name_len, n))), None)
    } else if len < f::len4(name_len, n) {
        return Err(bad(f::len4(name_len, n)));
    } else {
        (
            Some(rd_f64s::<3>(b, f::sensor(name_len, n))),
            Some(rd_u32(b, f::lifetime(name_len, n))),
        )
    };
    let name = std::str::from_utf8(&b[f::NAME..f::NAME + name_len])
        .map_err(|_| DecodeError::BadField { field: "name" })?
        .to_string();
    let mut reach = [[0.0; 2]; 6];
    let flat = rd_f64s::<12>(b, f::REACH);
    for (i, r) in reach.iter_mut().enumerate() {
        *r = [flat[2 * i], flat[2 * i + 1]];
    }
    let actuators = (0..n)
        .map(|i| {
            let at = f::actuator(name_len, i);
            ActuatorDescription {
                kind: KindCode::from(b[at + f::A_KIND]),
                min: rd_f64(b, at + f::A_MIN.start),
                max: rd_f64(b, at + f::A_MAX.start),
                max_speed: rd_f64(b, at + f::A_MAX_SPEED.start),
                max_effort: rd_f64(b, at + f::A_MAX_EFFORT.start),
                neutral: rd_f64(b, at + f::A_NEUTRAL.start),
                park: rd_f64(b, at + f::A_PARK.start),
            }
        })
        .collect();
    Ok(Description {
        echo_seq: rd_u32(b, f::ECHO_SEQ.start),
        echo_time: rd_u64(b, f::ECHO_TIME.start),
        dof: b[f::DOF],
        free_axes: b[f::FREE_AXES],
        controller_rate_hz: rd_f64(b, f::CONTROLLER_RATE.start),
        command_rate_hz: rd_f64(b, f::COMMAND_RATE.start),
        stream_max_hz: rd_f64(b, f::STREAM_MAX.start),
        watchdog_ms: rd_u32(b, f::WATCHDOG_MS.start),
        max_step: rd_f64(b, f::MAX_STEP.start),
        max_step_linear: rd_f64(b, f::MAX_STEP_LINEAR.start),
        max_step_angular: rd_f64(b, f::MAX_STEP_ANGULAR.start),
        reach,
        park_pose: rd_f64s::<6>(b, f::PARK_POSE),
        name,
        actuators,
        sensor_position,
        validation_lifetime_ms,
    })
}
