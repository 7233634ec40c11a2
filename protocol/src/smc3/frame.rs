//! The SMC3 frame and the firmware's byte-stream reassembly (see `protocol/smc3.md`, "Framing").
//!
//! Every frame, in both directions, is exactly five bytes:
//!
//! ```text
//!   0       1       2       3       4
//! +-------+-------+-------+-------+-------+
//! |  '['  | code  |   a   |   b   |  ']'  |
//! +-------+-------+-------+-------+-------+
//!                 \_______________/
//!                  word = a·256 + b (big-endian u16) for one-value frames
//! ```
//!
//! [`FrameParser`] is the receiver of the firmware, byte for byte: it skips bytes until a `[`,
//! then takes the next four bytes whatever they are; if the last of them is not `]` the frame is
//! dropped and counted, and scanning starts again *after* it. A half frame therefore swallows
//! the start of the next one.

use std::ops::Range;

/// Byte offsets of the fields of a frame.
pub mod field {
    use std::ops::Range;
    pub const START: usize = 0;
    pub const CODE: usize = 1;
    pub const A: usize = 2;
    pub const B: usize = 3;
    /// The two argument bytes; a big-endian u16 for one-value frames.
    pub const ARG: Range<usize> = 2..4;
    pub const END: usize = 4;
}

/// Length of every frame.
pub const FRAME_LEN: usize = 5;
pub const START_BYTE: u8 = b'[';
pub const END_BYTE: u8 = b']';

/// Why a buffer is not a frame.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("frame is {len} bytes long, expected 5")]
    Length { len: usize },
    #[error("frame starts with {0:#04x}, expected '[' (0x5b)")]
    Start(u8),
    #[error("frame ends with {0:#04x}, expected ']' (0x5d)")]
    End(u8),
}

/// A checked view over the five bytes of a frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wrap a buffer without checking it. Accessors panic on a short buffer: use
    /// [`Frame::new_checked`] on anything that comes from outside.
    pub fn new_unchecked(buffer: T) -> Frame<T> {
        Frame { buffer }
    }

    /// Wrap a buffer, checking its length and framing bytes once; the accessors cannot panic
    /// afterwards.
    pub fn new_checked(buffer: T) -> Result<Frame<T>, FrameError> {
        let frame = Frame { buffer };
        frame.check()?;
        Ok(frame)
    }

    /// Check length and framing bytes.
    pub fn check(&self) -> Result<(), FrameError> {
        let b = self.buffer.as_ref();
        if b.len() != FRAME_LEN {
            return Err(FrameError::Length { len: b.len() });
        }
        if b[field::START] != START_BYTE {
            return Err(FrameError::Start(b[field::START]));
        }
        if b[field::END] != END_BYTE {
            return Err(FrameError::End(b[field::END]));
        }
        Ok(())
    }

    pub fn code(&self) -> u8 {
        self.buffer.as_ref()[field::CODE]
    }
    pub fn a(&self) -> u8 {
        self.buffer.as_ref()[field::A]
    }
    pub fn b(&self) -> u8 {
        self.buffer.as_ref()[field::B]
    }
    /// The argument bytes as a big-endian u16.
    pub fn word(&self) -> u16 {
        let r: Range<usize> = field::ARG;
        let b = &self.buffer.as_ref()[r];
        u16::from_be_bytes([b[0], b[1]])
    }
    /// Code and argument bytes.
    pub fn body(&self) -> [u8; 3] {
        [self.code(), self.a(), self.b()]
    }
    pub fn into_inner(self) -> T {
        self.buffer
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    /// Write the framing bytes.
    pub fn fill_framing(&mut self) {
        let b = self.buffer.as_mut();
        b[field::START] = START_BYTE;
        b[field::END] = END_BYTE;
    }
    pub fn set_code(&mut self, code: u8) {
        self.buffer.as_mut()[field::CODE] = code;
    }
    pub fn set_a(&mut self, v: u8) {
        self.buffer.as_mut()[field::A] = v;
    }
    pub fn set_b(&mut self, v: u8) {
        self.buffer.as_mut()[field::B] = v;
    }
    pub fn set_word(&mut self, v: u16) {
        self.buffer.as_mut()[field::ARG].copy_from_slice(&v.to_be_bytes());
    }
}

/// The five bytes of a frame with `code` and argument bytes `a`, `b`.
pub fn emit(code: u8, a: u8, b: u8) -> [u8; FRAME_LEN] {
    let mut buf = [0u8; FRAME_LEN];
    let mut f = Frame::new_unchecked(&mut buf[..]);
    f.fill_framing();
    f.set_code(code);
    f.set_a(a);
    f.set_b(b);
    buf
}

/// The five bytes of a one-value frame: `code` and a big-endian u16.
pub fn emit_word(code: u8, value: u16) -> [u8; FRAME_LEN] {
    let [hi, lo] = value.to_be_bytes();
    emit(code, hi, lo)
}

/// What one byte fed to the [`FrameParser`] completed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Parsed {
    /// A valid frame: code and the two argument bytes.
    Frame([u8; 3]),
    /// Four bytes after a `[` whose last is not `]`: dropped (the five bytes as received).
    Dropped([u8; FRAME_LEN]),
}

/// The firmware's receiver for one byte stream. Holds at most four bytes, so no input can make
/// it grow.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FrameParser {
    /// Bytes after the `[` so far (`None`: scanning for a `[`).
    body: Option<([u8; 4], u8)>,
    /// Bytes skipped while scanning for a `[`.
    pub skipped: u64,
    /// Frames dropped because their fifth byte was not `]`.
    pub dropped: u64,
    /// Valid frames.
    pub frames: u64,
}

impl FrameParser {
    pub fn new() -> FrameParser {
        FrameParser::default()
    }

    /// True when the parser is inside a frame (has seen a `[`).
    pub fn in_frame(&self) -> bool {
        self.body.is_some()
    }

    /// Feed one byte.
    pub fn push(&mut self, byte: u8) -> Option<Parsed> {
        match &mut self.body {
            None => {
                if byte == START_BYTE {
                    self.body = Some(([0; 4], 0));
                } else {
                    self.skipped = self.skipped.saturating_add(1);
                }
                None
            }
            Some((buf, len)) => {
                let i = usize::from(*len).min(3);
                buf[i] = byte;
                *len = len.saturating_add(1);
                if *len < 4 {
                    return None;
                }
                let b = *buf;
                self.body = None;
                if b[3] == END_BYTE {
                    self.frames = self.frames.saturating_add(1);
                    Some(Parsed::Frame([b[0], b[1], b[2]]))
                } else {
                    self.dropped = self.dropped.saturating_add(1);
                    Some(Parsed::Dropped([START_BYTE, b[0], b[1], b[2], b[3]]))
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(p: &mut FrameParser, bytes: &[u8]) -> Vec<Parsed> {
        bytes.iter().filter_map(|&b| p.push(b)).collect()
    }

    #[test]
    fn view_rejects_short_and_bad_framing() {
        assert_eq!(
            Frame::new_checked(&b"[rdA"[..]).unwrap_err(),
            FrameError::Length { len: 4 }
        );
        assert_eq!(
            Frame::new_checked(&b"(rdA]"[..]).unwrap_err(),
            FrameError::Start(b'(')
        );
        assert_eq!(
            Frame::new_checked(&b"[rdA)"[..]).unwrap_err(),
            FrameError::End(b')')
        );
        let f = Frame::new_checked(&b"[A\x02\x01]"[..]).unwrap();
        assert_eq!((f.code(), f.a(), f.b(), f.word()), (b'A', 2, 1, 0x0201));
    }

    #[test]
    fn emit_round_trips() {
        let b = emit_word(b'D', 420);
        assert_eq!(&b, b"[D\x01\xa4]");
        assert_eq!(Frame::new_checked(&b[..]).unwrap().word(), 420);
    }

    #[test]
    fn half_frame_swallows_start_of_next() {
        let mut p = FrameParser::new();
        let out = feed(&mut p, b"[rd[rdA][ver]");
        assert_eq!(
            out,
            vec![Parsed::Dropped(*b"[rd[r"), Parsed::Frame(*b"ver"),]
        );
        // "dA]" was skipped while scanning.
        assert_eq!((p.skipped, p.dropped, p.frames), (3, 1, 1));
    }

    #[test]
    fn closing_bracket_inside_body_is_data() {
        let mut p = FrameParser::new();
        assert_eq!(feed(&mut p, b"[]]]]"), vec![Parsed::Frame(*b"]]]")]);
        assert_eq!(feed(&mut p, b"[[[[]"), vec![Parsed::Frame(*b"[[[")]);
    }
}
