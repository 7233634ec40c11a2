//! Byte layouts of the vmp wire protocol, version 1. The specification is `protocol/vmp.md`;
//! this module is its executable form.
//!
//! Every number is **little-endian**; reals are IEEE-754 binary64 (`f64`).
//!
//! Every message starts with the same 16-byte header:
//!
//! ```text
//!  0      2      3      4             8                            16
//! +------+------+------+-------------+-----------------------------+---------
//! |magic |vers. |type  |  sequence   |       timestamp (ns)        | body ...
//! | "VM" | 0x01 | u8   |  u32        |       u64                   |
//! +------+------+------+-------------+-----------------------------+---------
//! ```
//!
//! Over TCP each message is preceded by a u16 length (of the message, without the prefix).
//!
//! The views ([`Packet`]) check the length once in `new_checked`; after that their accessors
//! cannot panic. [`parse`] turns bytes into a typed [`Frame`], [`Frame::emit`] the reverse.
//!
//! Files: this one holds the constants, the field layouts and the typed messages; `parse`
//! the decoder, `emit` the encoder, `tcp` the length-prefix framing and its reassembler.

mod emit;
mod parse;
mod tcp;

pub use emit::frame_bytes;
pub use parse::parse;
use parse::{rd_u32, rd_u64};
pub use tcp::{Reassembled, Reassembler};

use crate::{Pose, ReachError};

/// The two magic bytes, "VM".
pub const MAGIC: [u8; 2] = *b"VM";
/// The protocol version this module speaks.
pub const VERSION: u8 = 1;
/// Length of the header.
pub const HEADER_LEN: usize = 16;
/// Largest actuator count a message may carry.
pub const MAX_ACTUATORS: usize = 64;
/// Largest message (without the TCP length prefix) the controller accepts or sends.
pub const MAX_MESSAGE_LEN: usize = 8192;
/// Length of the TCP length prefix.
pub const FRAME_PREFIX_LEN: usize = 2;

/// Header fields (every message).
pub mod field {
    use std::ops::Range;
    pub const MAGIC: Range<usize> = 0..2;
    pub const VERSION: usize = 2;
    pub const TYPE: usize = 3;
    pub const SEQ: Range<usize> = 4..8;
    pub const TIME: Range<usize> = 8..16;
    pub const BODY: usize = 16;
}

/// `Targets` (0x01): u16 count N, then N × f64 (rad or m).
pub mod targets_field {
    use std::ops::Range;
    pub const COUNT: Range<usize> = 16..18;
    pub const VALUES: usize = 18;
    pub const fn value(i: usize) -> Range<usize> {
        VALUES + 8 * i..VALUES + 8 * i + 8
    }
    pub const fn len(n: usize) -> usize {
        VALUES + 8 * n
    }
}

/// `Pose` (0x02): 6 × f64, [x, y, z, roll, pitch, yaw] (m, rad), vmp frame, relative to home.
pub mod pose_field {
    use std::ops::Range;
    pub const VALUES: usize = 16;
    pub const fn value(i: usize) -> Range<usize> {
        VALUES + 8 * i..VALUES + 8 * i + 8
    }
    pub const LEN: usize = 64;
}

/// `Subscribe` (0x06): u16 rate in Hz.
pub mod subscribe_field {
    use std::ops::Range;
    pub const RATE: Range<usize> = 16..18;
    pub const LEN: usize = 18;
}

/// The `arg` of `out_of_reach` / `step_too_large` after a pose when no single pose axis is to
/// blame (an actuator's limit or step refused the pose as a whole).
pub const WHOLE_POSE: u16 = 0xFFFF;

/// Messages without a body (engage, park, reset, unsubscribe, describe, poll).
pub const EMPTY_LEN: usize = 16;

/// `Validate` (0x0A): u64, the token of a challenge, echoed.
pub mod validate_field {
    use std::ops::Range;
    pub const TOKEN: Range<usize> = 16..24;
    pub const LEN: usize = 24;
}

/// `Challenge` (0x84): the header alone, no larger than the smallest host message. Its
/// sequence field echoes the sequence of the message it answers (which was not acted on); its
/// timestamp field is the token the host echoes in `Validate`.
pub mod challenge_field {
    use std::ops::Range;
    pub const ECHO_SEQ: Range<usize> = super::field::SEQ;
    pub const TOKEN: Range<usize> = super::field::TIME;
    pub const LEN: usize = 16;
}

/// `Feedback` (0x81).
pub mod feedback_field {
    use std::ops::Range;
    pub const ECHO_SEQ: Range<usize> = 16..20;
    pub const ECHO_TIME: Range<usize> = 20..28;
    pub const STATE: usize = 28;
    pub const FLAGS: usize = 29;
    pub const COUNT: Range<usize> = 30..32;
    pub const FAULTS: Range<usize> = 32..36;
    pub const SIM_TIME: Range<usize> = 36..44;
    /// 6 × f64 each.
    pub const POSE: usize = 44;
    pub const TWIST: usize = 92;
    /// 3 × f64 each.
    pub const SPECIFIC_FORCE: usize = 140;
    pub const ANGULAR_VELOCITY: usize = 164;
    pub const ACTUATORS: usize = 188;
    /// One actuator record: target, position, speed, effort (f64 each), flags (u8).
    pub const ACTUATOR_LEN: usize = 33;
    pub const A_TARGET: Range<usize> = 0..8;
    pub const A_POSITION: Range<usize> = 8..16;
    pub const A_SPEED: Range<usize> = 16..24;
    pub const A_EFFORT: Range<usize> = 24..32;
    pub const A_FLAGS: usize = 32;
    pub const fn actuator(i: usize) -> usize {
        ACTUATORS + ACTUATOR_LEN * i
    }
    pub const fn len(n: usize) -> usize {
        ACTUATORS + ACTUATOR_LEN * n
    }
}

/// `Description` (0x82). Later revisions of version 1 only append fields after the last one
/// here; a host ignores bytes after the fields it knows (`protocol/vmp.md`, 5.2).
pub mod description_field {
    use std::ops::Range;
    pub const ECHO_SEQ: Range<usize> = 16..20;
    pub const ECHO_TIME: Range<usize> = 20..28;
    pub const DOF: usize = 28;
    pub const FREE_AXES: usize = 29;
    pub const COUNT: Range<usize> = 30..32;
    pub const CONTROLLER_RATE: Range<usize> = 32..40;
    pub const COMMAND_RATE: Range<usize> = 40..48;
    pub const STREAM_MAX: Range<usize> = 48..56;
    pub const WATCHDOG_MS: Range<usize> = 56..60;
    pub const MAX_STEP: Range<usize> = 60..68;
    pub const MAX_STEP_LINEAR: Range<usize> = 68..76;
    pub const MAX_STEP_ANGULAR: Range<usize> = 76..84;
    /// 12 × f64: [min, max] for x, y, z, roll, pitch, yaw.
    pub const REACH: usize = 84;
    /// 6 × f64.
    pub const PARK_POSE: usize = 180;
    pub const NAME_LEN: usize = 228;
    pub const NAME: usize = 229;
    /// One actuator record: kind (u8), min, max, max_speed, max_effort, neutral, park (f64).
    pub const ACTUATOR_LEN: usize = 49;
    pub const A_KIND: usize = 0;
    pub const A_MIN: Range<usize> = 1..9;
    pub const A_MAX: Range<usize> = 9..17;
    pub const A_MAX_SPEED: Range<usize> = 17..25;
    pub const A_MAX_EFFORT: Range<usize> = 25..33;
    pub const A_NEUTRAL: Range<usize> = 33..41;
    pub const A_PARK: Range<usize> = 41..49;
    pub const fn actuator(name_len: usize, i: usize) -> usize {
        NAME + name_len + ACTUATOR_LEN * i
    }
    /// Length of a first-revision description, which ends after the actuator records.
    pub const fn base_len(name_len: usize, n: usize) -> usize {
        NAME + name_len + ACTUATOR_LEN * n
    }
    /// The sensing point, 3 × f64 (plate frame, m), right after the actuator records.
    pub const fn sensor(name_len: usize, n: usize) -> usize {
        base_len(name_len, n)
    }
    pub const SENSOR_LEN: usize = 24;
    /// Length of a description of the second and third revisions (ends after the sensing
    /// point).
    pub const fn len(name_len: usize, n: usize) -> usize {
        base_len(name_len, n) + SENSOR_LEN
    }
    /// `validation_lifetime_ms`, u32 (revision 4), right after the sensing point.
    pub const fn lifetime(name_len: usize, n: usize) -> usize {
        len(name_len, n)
    }
    pub const LIFETIME_LEN: usize = 4;
    /// Length of a description of this revision (4).
    pub const fn len4(name_len: usize, n: usize) -> usize {
        len(name_len, n) + LIFETIME_LEN
    }
}

/// `Error` (0x83).
pub mod error_field {
    use std::ops::Range;
    pub const ECHO_SEQ: Range<usize> = 16..20;
    pub const ECHO_TIME: Range<usize> = 20..28;
    pub const CODE: usize = 28;
    pub const REFERS_TO: usize = 29;
    pub const ARG: Range<usize> = 30..32;
    pub const LEN: usize = 32;
}

macro_rules! enum_with_unknown {
    ($(#[$m:meta])* pub enum $name:ident { $($(#[$vm:meta])* $var:ident = $val:expr,)+ }) => {
        $(#[$m])*
        #[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum $name {
            $($(#[$vm])* $var,)+
            /// A code this version does not know, kept as a value.
            Unknown(u8),
        }
        impl From<u8> for $name {
            fn from(v: u8) -> Self {
                match v {
                    $($val => $name::$var,)+
                    other => $name::Unknown(other),
                }
            }
        }
        impl From<$name> for u8 {
            fn from(v: $name) -> u8 {
                match v {
                    $($name::$var => $val,)+
                    $name::Unknown(other) => other,
                }
            }
        }
    };
}

enum_with_unknown! {
    /// Message type (header byte 3).
    pub enum MessageType {
        Targets = 0x01,
        Pose = 0x02,
        Engage = 0x03,
        Park = 0x04,
        Reset = 0x05,
        Subscribe = 0x06,
        Unsubscribe = 0x07,
        Describe = 0x08,
        Poll = 0x09,
        Validate = 0x0A,
        Feedback = 0x81,
        Description = 0x82,
        Error = 0x83,
        Challenge = 0x84,
    }
}

impl MessageType {
    /// True for the messages a host sends to the controller.
    pub fn is_host_to_controller(self) -> bool {
        matches!(u8::from(self), 0x01..=0x0A)
    }
}

enum_with_unknown! {
    /// Controller state as carried in feedback.
    pub enum WireState {
        Parked = 0,
        Engaging = 1,
        Engaged = 2,
        Parking = 3,
        Fault = 4,
    }
}

enum_with_unknown! {
    /// Error codes of the `Error` reply; see `protocol/vmp.md` for each one's `arg`.
    pub enum ErrorCode {
        BadVersion = 1,
        UnknownType = 2,
        BadLength = 3,
        BadCount = 4,
        NotFinite = 5,
        OutOfReach = 6,
        StepTooLarge = 7,
        WrongState = 8,
        NotCommander = 9,
        Faulted = 10,
        BadRate = 11,
        WrongDirection = 12,
        FrameTooLong = 13,
        Stale = 14,
        BadField = 15,
        Closed = 16,
    }
}

enum_with_unknown! {
    /// Actuator kind in the description.
    pub enum KindCode {
        Rotary = 0,
        Linear = 1,
    }
}

/// Feedback `flags` bits.
pub mod feedback_flags {
    /// The receiver of this feedback is the commanding host.
    pub const COMMANDER: u8 = 0x01;
    /// Sent on the subscription schedule, not as a reply.
    pub const STREAMED: u8 = 0x02;
    /// The controller is shutting down (engage is refused).
    pub const SHUTTING_DOWN: u8 = 0x04;
}

/// Latched fault bits (feedback `faults`).
pub mod faults {
    pub const WATCHDOG: u32 = 0x0001;
    pub const OUT_OF_REACH: u32 = 0x0002;
    pub const STEP_TOO_LARGE: u32 = 0x0004;
    pub const NOT_FINITE: u32 = 0x0008;
    pub const HOST_LOST: u32 = 0x0010;
}

/// Why bytes are not a valid vmp message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{len} bytes, shorter than the 16-byte header")]
    TooShort { len: usize },
    #[error("bad magic {found:02x?}")]
    BadMagic { found: [u8; 2] },
    #[error("version {found}, this controller speaks version 1")]
    BadVersion { found: u8 },
    #[error("unknown message type 0x{code:02x}")]
    UnknownType { code: u8 },
    #[error("message type 0x{code:02x}: {got} bytes, expected {expected}")]
    BadLength {
        code: u8,
        expected: usize,
        got: usize,
    },
    #[error("{count} actuators, at most 64")]
    TooManyActuators { count: usize },
    #[error("{got} actuator values, this platform has {expected}")]
    ActuatorCount { expected: usize, got: usize },
    #[error("message type 0x{code:02x} is sent by the controller, not to it")]
    WrongDirection { code: u8 },
    #[error("field {field} is invalid")]
    BadField { field: &'static str },
    #[error("frame length {len} above the limit {max}")]
    FrameTooLong { len: usize, max: usize },
}

/// The header of any message, typed.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Header {
    pub msg_type: MessageType,
    pub seq: u32,
    /// Host messages: the host's timestamp (ns, host clock, opaque to the controller).
    /// Controller messages: the controller's time (ns since the daemon started).
    pub time: u64,
}

/// A checked view of a message's header over a byte buffer.
#[derive(Debug, Clone)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap without checking; accessors may panic on short input. Use [`Packet::new_checked`].
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }
    /// Wrap, rejecting input shorter than the header.
    pub fn new_checked(buffer: T) -> Result<Packet<T>, DecodeError> {
        let len = buffer.as_ref().len();
        if len < HEADER_LEN {
            return Err(DecodeError::TooShort { len });
        }
        Ok(Packet { buffer })
    }
    pub fn magic(&self) -> [u8; 2] {
        let b = self.buffer.as_ref();
        [b[field::MAGIC.start], b[field::MAGIC.start + 1]]
    }
    pub fn version(&self) -> u8 {
        self.buffer.as_ref()[field::VERSION]
    }
    pub fn msg_type(&self) -> MessageType {
        MessageType::from(self.buffer.as_ref()[field::TYPE])
    }
    pub fn seq(&self) -> u32 {
        rd_u32(self.buffer.as_ref(), field::SEQ.start)
    }
    pub fn time(&self) -> u64 {
        rd_u64(self.buffer.as_ref(), field::TIME.start)
    }
    pub fn len(&self) -> usize {
        self.buffer.as_ref().len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn header(&self) -> Header {
        Header {
            msg_type: self.msg_type(),
            seq: self.seq(),
            time: self.time(),
        }
    }
    pub fn as_bytes(&self) -> &[u8] {
        self.buffer.as_ref()
    }
}

/// One actuator in a feedback message.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorFeedback {
    /// The setpoint in force (rad or m; NaN before the first demand).
    pub target: f64,
    /// Measured position, speed and torque/force (NaN when the plant has not reported).
    pub position: f64,
    pub speed: f64,
    pub effort: f64,
    /// [`crate::actuator_flags`].
    pub flags: u8,
}

/// Feedback (0x81).
#[derive(Clone, Debug, PartialEq)]
pub struct Feedback {
    pub echo_seq: u32,
    pub echo_time: u64,
    pub state: WireState,
    /// [`feedback_flags`].
    pub flags: u8,
    /// [`faults`].
    pub faults: u32,
    pub sim_time: f64,
    pub pose: Pose,
    pub twist: [f64; 6],
    pub specific_force: [f64; 3],
    pub angular_velocity: [f64; 3],
    pub actuators: Vec<ActuatorFeedback>,
}

/// One actuator in a description message.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorDescription {
    pub kind: KindCode,
    pub min: f64,
    pub max: f64,
    pub max_speed: f64,
    pub max_effort: f64,
    pub neutral: f64,
    pub park: f64,
}

/// Description (0x82).
#[derive(Clone, Debug, PartialEq)]
pub struct Description {
    pub echo_seq: u32,
    pub echo_time: u64,
    pub dof: u8,
    /// Bit i set: pose axis i (x, y, z, roll, pitch, yaw) is free.
    pub free_axes: u8,
    pub controller_rate_hz: f64,
    pub command_rate_hz: f64,
    pub stream_max_hz: f64,
    pub watchdog_ms: u32,
    pub max_step: f64,
    pub max_step_linear: f64,
    pub max_step_angular: f64,
    pub reach: [[f64; 2]; 6],
    pub park_pose: Pose,
    /// UTF-8, at most 255 bytes (longer names are cut at a character boundary on emit).
    pub name: String,
    pub actuators: Vec<ActuatorDescription>,
    /// The sensing point of the feedback's specific force and angular velocity, in the plate
    /// frame (m). `None` in a description of the first revision, which ends after the
    /// actuator records.
    pub sensor_position: Option<[f64; 3]>,
    /// How long a UDP host's address proof lasts, ms (§2.1). `None` in a description of a
    /// revision before 4 (and never without a sensing point: fields are appended in order).
    pub validation_lifetime_ms: Option<u32>,
}

/// Error reply (0x83).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ErrorReply {
    pub echo_seq: u32,
    pub echo_time: u64,
    pub code: ErrorCode,
    /// Type code of the message the error is about (0 if unknown).
    pub refers_to: u8,
    /// Meaning depends on `code` (see `protocol/vmp.md`).
    pub arg: u16,
}

/// A typed message body.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    Targets(Vec<f64>),
    Pose(Pose),
    Engage,
    Park,
    Reset,
    Subscribe {
        rate_hz: u16,
    },
    Unsubscribe,
    Describe,
    Poll,
    /// A challenge's token, echoed: the host proves it receives at its address.
    Validate {
        token: u64,
    },
    Feedback(Feedback),
    Description(Description),
    Error(ErrorReply),
    /// Address validation (`protocol/vmp.md` §2.1): the message with sequence `echo_seq` was
    /// not acted on; echo `token` in a `Validate`. Emitted in the header's sequence and
    /// timestamp fields (the frame's own are ignored).
    Challenge {
        echo_seq: u32,
        token: u64,
    },
}

impl Message {
    pub fn msg_type(&self) -> MessageType {
        match self {
            Message::Targets(_) => MessageType::Targets,
            Message::Pose(_) => MessageType::Pose,
            Message::Engage => MessageType::Engage,
            Message::Park => MessageType::Park,
            Message::Reset => MessageType::Reset,
            Message::Subscribe { .. } => MessageType::Subscribe,
            Message::Unsubscribe => MessageType::Unsubscribe,
            Message::Describe => MessageType::Describe,
            Message::Poll => MessageType::Poll,
            Message::Validate { .. } => MessageType::Validate,
            Message::Feedback(_) => MessageType::Feedback,
            Message::Description(_) => MessageType::Description,
            Message::Error(_) => MessageType::Error,
            Message::Challenge { .. } => MessageType::Challenge,
        }
    }
}

/// A whole message: header fields and body.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub seq: u32,
    pub time: u64,
    pub message: Message,
}

impl From<&ReachError> for ErrorCode {
    fn from(e: &ReachError) -> ErrorCode {
        match e {
            ReachError::NotFinite { .. } => ErrorCode::NotFinite,
            ReachError::Count { .. } => ErrorCode::BadCount,
            ReachError::AxisNotFree { .. } | ReachError::Actuator { .. } => ErrorCode::OutOfReach,
        }
    }
}
