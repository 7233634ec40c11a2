//! Typed SMC3 frames: host commands ([`Command`]) and controller replies ([`Reply`]). See
//! `protocol/smc3.md`, "Commands" and "Replies", for the exact bytes.
//!
//! Codes are letters; a letter the firmware does not know is kept as a value
//! ([`Command::Unknown`], [`Param::Unknown`]) so the dialect can react exactly as the firmware
//! does (which is: not at all, except that the frame still counts as communication).

use super::frame::{self, Frame, FrameError, FRAME_LEN};

/// One of the three motor channels of the controller (1, 2, 3 on the wire; A, B, C in codes).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Motor {
    M1,
    M2,
    M3,
}

impl Motor {
    pub const ALL: [Motor; 3] = [Motor::M1, Motor::M2, Motor::M3];

    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Motor::M1 => 0,
            Motor::M2 => 1,
            Motor::M3 => 2,
        }
    }
    pub fn from_index(i: usize) -> Option<Motor> {
        Motor::ALL.get(i).copied()
    }
    /// The motor of the `n`th letter of a group of three starting at `base`.
    fn of(code: u8, base: u8) -> Motor {
        match code.wrapping_sub(base) {
            0 => Motor::M1,
            1 => Motor::M2,
            _ => Motor::M3,
        }
    }
    fn offset(self) -> u8 {
        match self {
            Motor::M1 => 0,
            Motor::M2 => 1,
            Motor::M3 => 2,
        }
    }
    /// `'1'`, `'2'` or `'3'`.
    pub fn digit(self) -> u8 {
        b'1' + self.offset()
    }
}

/// A value the host can read with `[rdX]` (X is [`Param::code`]).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum Param {
    /// `A`/`B`/`C`: feedback/4 and target/4.
    Position(Motor),
    /// `a`/`b`/`c`: status byte and PWM.
    Status(Motor),
    /// `D`/`E`/`F`: Kp × 100.
    Kp(Motor),
    /// `G`/`H`/`I`: Ki × 100.
    Ki(Motor),
    /// `J`/`K`/`L`: Kd × 100.
    Kd(Motor),
    /// `M`/`N`/`O`: Ks.
    Ks(Motor),
    /// `P`/`Q`/`R`: PWM minimum and maximum.
    PwmLimits(Motor),
    /// `S`/`T`/`U`: cut-off minimum and input clip minimum.
    Limits(Motor),
    /// `V`/`W`/`X`: dead zone and PWM reverse duty.
    DeadZone(Motor),
    /// `Y`: status byte, 0.
    StatusByte,
    /// `Z`: PID loop iterations since the last such read.
    LoopCount,
    /// `~`: PWM timer frequencies (kHz).
    PwmFrequency,
    /// Any other byte: the firmware sends nothing.
    Unknown(u8),
}

impl Param {
    pub fn from_code(c: u8) -> Param {
        match c {
            b'A'..=b'C' => Param::Position(Motor::of(c, b'A')),
            b'a'..=b'c' => Param::Status(Motor::of(c, b'a')),
            b'D'..=b'F' => Param::Kp(Motor::of(c, b'D')),
            b'G'..=b'I' => Param::Ki(Motor::of(c, b'G')),
            b'J'..=b'L' => Param::Kd(Motor::of(c, b'J')),
            b'M'..=b'O' => Param::Ks(Motor::of(c, b'M')),
            b'P'..=b'R' => Param::PwmLimits(Motor::of(c, b'P')),
            b'S'..=b'U' => Param::Limits(Motor::of(c, b'S')),
            b'V'..=b'X' => Param::DeadZone(Motor::of(c, b'V')),
            b'Y' => Param::StatusByte,
            b'Z' => Param::LoopCount,
            b'~' => Param::PwmFrequency,
            other => Param::Unknown(other),
        }
    }

    /// The code letter (also the code of the reply frame).
    pub fn code(self) -> u8 {
        match self {
            Param::Position(m) => b'A' + m.offset(),
            Param::Status(m) => b'a' + m.offset(),
            Param::Kp(m) => b'D' + m.offset(),
            Param::Ki(m) => b'G' + m.offset(),
            Param::Kd(m) => b'J' + m.offset(),
            Param::Ks(m) => b'M' + m.offset(),
            Param::PwmLimits(m) => b'P' + m.offset(),
            Param::Limits(m) => b'S' + m.offset(),
            Param::DeadZone(m) => b'V' + m.offset(),
            Param::StatusByte => b'Y',
            Param::LoopCount => b'Z',
            Param::PwmFrequency => b'~',
            Param::Unknown(c) => c,
        }
    }

    /// True when the reply carries one big-endian u16 (rather than two bytes).
    pub fn is_word(self) -> bool {
        matches!(
            self,
            Param::Kp(_) | Param::Ki(_) | Param::Kd(_) | Param::Ks(_) | Param::LoopCount
        )
    }
}

/// A frame from the host.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum Command {
    /// `[A hi lo]` … `[C hi lo]`: target, raw (before the firmware's clipping).
    Target { motor: Motor, value: u16 },
    /// `[D/E/F hi lo]`.
    Kp { motor: Motor, value: u16 },
    /// `[G/H/I hi lo]`.
    Ki { motor: Motor, value: u16 },
    /// `[J/K/L hi lo]`.
    Kd { motor: Motor, value: u16 },
    /// `[M/N/O hi lo]`.
    Ks { motor: Motor, value: u16 },
    /// `[P/Q/R min max]`.
    PwmLimits { motor: Motor, min: u8, max: u8 },
    /// `[S/T/U cut clip]`: the maxima are 1023 − value.
    Limits {
        motor: Motor,
        cutoff_min: u8,
        clip_min: u8,
    },
    /// `[V/W/X dz rev]`.
    DeadZone {
        motor: Motor,
        dead_zone: u8,
        pwm_rev: u8,
    },
    /// `[Z d x]`: PID divider (the firmware constrains it to 1–10), second byte unused.
    PidDivider { divider: u8, unused: u8 },
    /// `[~ a b]`: PWM timer frequencies (kHz).
    PwmFrequency { timer1_khz: u8, timer2_khz: u8 },
    /// `[rdX]`.
    Read(Param),
    /// `[moX]`: X is `'0'` … `'3'`; any other byte is kept (the firmware ignores it).
    Monitor(u8),
    /// `[enX]`: X is `'a'` or `'1'` … `'3'`; any other byte is kept (ignored).
    Enable(u8),
    /// `[sav]`.
    Save,
    /// `[ver]`.
    Version,
    /// Any other valid frame: the firmware does nothing (but it counts as communication).
    Unknown { code: u8, a: u8, b: u8 },
}

impl Command {
    /// The command in a frame's body (code, a, b). Never fails: unknown codes are values.
    pub fn from_body([code, a, b]: [u8; 3]) -> Command {
        let word = u16::from_be_bytes([a, b]);
        match code {
            b'A'..=b'C' => Command::Target {
                motor: Motor::of(code, b'A'),
                value: word,
            },
            b'D'..=b'F' => Command::Kp {
                motor: Motor::of(code, b'D'),
                value: word,
            },
            b'G'..=b'I' => Command::Ki {
                motor: Motor::of(code, b'G'),
                value: word,
            },
            b'J'..=b'L' => Command::Kd {
                motor: Motor::of(code, b'J'),
                value: word,
            },
            b'M'..=b'O' => Command::Ks {
                motor: Motor::of(code, b'M'),
                value: word,
            },
            b'P'..=b'R' => Command::PwmLimits {
                motor: Motor::of(code, b'P'),
                min: a,
                max: b,
            },
            b'S'..=b'U' => Command::Limits {
                motor: Motor::of(code, b'S'),
                cutoff_min: a,
                clip_min: b,
            },
            b'V'..=b'X' => Command::DeadZone {
                motor: Motor::of(code, b'V'),
                dead_zone: a,
                pwm_rev: b,
            },
            b'Z' => Command::PidDivider {
                divider: a,
                unused: b,
            },
            b'~' => Command::PwmFrequency {
                timer1_khz: a,
                timer2_khz: b,
            },
            b'r' if a == b'd' => Command::Read(Param::from_code(b)),
            b'm' if a == b'o' => Command::Monitor(b),
            b'e' if a == b'n' => Command::Enable(b),
            b's' if a == b'a' && b == b'v' => Command::Save,
            b'v' if a == b'e' && b == b'r' => Command::Version,
            _ => Command::Unknown { code, a, b },
        }
    }

    /// Parse five bytes.
    pub fn parse(bytes: &[u8]) -> Result<Command, FrameError> {
        let f = Frame::new_checked(bytes)?;
        Ok(Command::from_body(f.body()))
    }

    /// The body (code, a, b) of this command.
    pub fn body(&self) -> [u8; 3] {
        let w = |code: u8, m: Motor, v: u16| {
            let [hi, lo] = v.to_be_bytes();
            [code + m.offset(), hi, lo]
        };
        match *self {
            Command::Target { motor, value } => w(b'A', motor, value),
            Command::Kp { motor, value } => w(b'D', motor, value),
            Command::Ki { motor, value } => w(b'G', motor, value),
            Command::Kd { motor, value } => w(b'J', motor, value),
            Command::Ks { motor, value } => w(b'M', motor, value),
            Command::PwmLimits { motor, min, max } => [b'P' + motor.offset(), min, max],
            Command::Limits {
                motor,
                cutoff_min,
                clip_min,
            } => [b'S' + motor.offset(), cutoff_min, clip_min],
            Command::DeadZone {
                motor,
                dead_zone,
                pwm_rev,
            } => [b'V' + motor.offset(), dead_zone, pwm_rev],
            Command::PidDivider { divider, unused } => [b'Z', divider, unused],
            Command::PwmFrequency {
                timer1_khz,
                timer2_khz,
            } => [b'~', timer1_khz, timer2_khz],
            Command::Read(p) => [b'r', b'd', p.code()],
            Command::Monitor(x) => [b'm', b'o', x],
            Command::Enable(x) => [b'e', b'n', x],
            Command::Save => *b"sav",
            Command::Version => *b"ver",
            Command::Unknown { code, a, b } => [code, a, b],
        }
    }

    /// The five bytes of this command.
    pub fn emit(&self) -> [u8; FRAME_LEN] {
        let [c, a, b] = self.body();
        frame::emit(c, a, b)
    }

    /// Short name for events and the recorder.
    pub fn kind(&self) -> &'static str {
        match self {
            Command::Target { .. } => "target",
            Command::Kp { .. } => "kp",
            Command::Ki { .. } => "ki",
            Command::Kd { .. } => "kd",
            Command::Ks { .. } => "ks",
            Command::PwmLimits { .. } => "pwm-limits",
            Command::Limits { .. } => "limits",
            Command::DeadZone { .. } => "dead-zone",
            Command::PidDivider { .. } => "pid-divider",
            Command::PwmFrequency { .. } => "pwm-frequency",
            Command::Read(_) => "read",
            Command::Monitor(_) => "monitor",
            Command::Enable(_) => "enable",
            Command::Save => "save",
            Command::Version => "version",
            Command::Unknown { .. } => "unknown",
        }
    }

    /// True for commands that only ask for information (answered for any peer).
    pub fn is_query(&self) -> bool {
        matches!(
            self,
            Command::Read(_) | Command::Version | Command::Monitor(_)
        )
    }
}

/// A frame from the controller.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum Reply {
    /// `[A f t]`: feedback/4, target/4.
    Position {
        motor: Motor,
        feedback: u8,
        target: u8,
    },
    /// `[a s p]`: status byte, PWM.
    Status { motor: Motor, status: u8, pwm: u8 },
    /// One big-endian u16 under `param`'s code (`[rdD]` … `[rdO]`, `[rdZ]`).
    Word { param: Param, value: u16 },
    /// Two bytes under `param`'s code (`[rdP]` … `[rdX]`, `[rdY]`, `[rd~]`).
    Pair { param: Param, a: u8, b: u8 },
    /// `[v hi lo]`: firmware version × 100.
    Version(u16),
}

impl Reply {
    pub fn emit(&self) -> [u8; FRAME_LEN] {
        match *self {
            Reply::Position {
                motor,
                feedback,
                target,
            } => frame::emit(Param::Position(motor).code(), feedback, target),
            Reply::Status { motor, status, pwm } => {
                frame::emit(Param::Status(motor).code(), status, pwm)
            }
            Reply::Word { param, value } => frame::emit_word(param.code(), value),
            Reply::Pair { param, a, b } => frame::emit(param.code(), a, b),
            Reply::Version(v) => frame::emit_word(b'v', v),
        }
    }

    /// Parse five bytes from a controller (for hosts written against this crate).
    pub fn parse(bytes: &[u8]) -> Result<Reply, FrameError> {
        let f = Frame::new_checked(bytes)?;
        let (a, b) = (f.a(), f.b());
        Ok(match Param::from_code(f.code()) {
            Param::Position(motor) => Reply::Position {
                motor,
                feedback: a,
                target: b,
            },
            Param::Status(motor) => Reply::Status {
                motor,
                status: a,
                pwm: b,
            },
            Param::Unknown(b'v') => Reply::Version(f.word()),
            p if p.is_word() => Reply::Word {
                param: p,
                value: f.word(),
            },
            p => Reply::Pair { param: p, a, b },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_body_round_trips() {
        for code in 0..=255u8 {
            for (a, b) in [
                (0u8, 0u8),
                (b'd', b'A'),
                (b'o', b'1'),
                (b'n', b'a'),
                (b'a', b'v'),
                (b'e', b'r'),
                (0xff, 0x7f),
            ] {
                let body = [code, a, b];
                assert_eq!(Command::from_body(body).body(), body, "{body:?}");
            }
        }
    }

    #[test]
    fn letters_map_to_motors() {
        assert_eq!(
            Command::parse(b"[C\x03\xff]").unwrap(),
            Command::Target {
                motor: Motor::M3,
                value: 1023
            }
        );
        assert_eq!(
            Command::parse(b"[rdq]").unwrap(),
            Command::Read(Param::Unknown(b'q'))
        );
        assert_eq!(
            Command::parse(b"[rxA]").unwrap(),
            Command::Unknown {
                code: b'r',
                a: b'x',
                b: b'A'
            }
        );
        assert_eq!(Command::parse(b"[sav]").unwrap(), Command::Save);
        assert_eq!(
            Command::parse(b"[sa!]").unwrap(),
            Command::Unknown {
                code: b's',
                a: b'a',
                b: b'!'
            }
        );
    }

    #[test]
    fn replies_round_trip() {
        for r in [
            Reply::Position {
                motor: Motor::M2,
                feedback: 1,
                target: 2,
            },
            Reply::Status {
                motor: Motor::M3,
                status: 0x15,
                pwm: 99,
            },
            Reply::Word {
                param: Param::Kd(Motor::M1),
                value: 40,
            },
            Reply::Word {
                param: Param::LoopCount,
                value: 400,
            },
            Reply::Pair {
                param: Param::PwmFrequency,
                a: 25,
                b: 31,
            },
            Reply::Version(70),
        ] {
            assert_eq!(Reply::parse(&r.emit()).unwrap(), r);
        }
        assert_eq!(&Reply::Version(70).emit(), b"[v\x00\x46]");
    }
}
