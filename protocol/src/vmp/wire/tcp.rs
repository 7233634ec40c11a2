//! TCP framing: a u16 length before each message, and the reassembler that undoes it.

use super::{FRAME_PREFIX_LEN, MAX_MESSAGE_LEN};
/// A TCP stream reassembler: bytes in, whole messages out.
///
/// A length prefix above [`MAX_MESSAGE_LEN`] cannot be resynchronised from: the reassembler
/// reports [`DecodeError::FrameTooLong`] once and then drops every further byte of the stream
/// (the host must reconnect). The buffer never holds more than one incomplete frame, so it is
/// bounded by `MAX_MESSAGE_LEN + 2` bytes between calls.
#[derive(Debug, Default, Clone)]
pub struct Reassembler {
    buf: Vec<u8>,
    poisoned: bool,
}

/// One item out of the reassembler.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reassembled {
    /// A whole message (without the prefix).
    Message(Vec<u8>),
    /// The prefix announced `len` bytes; the stream is dead from here on.
    TooLong { len: usize, prefix: [u8; 2] },
}

impl Reassembler {
    pub fn new() -> Reassembler {
        Reassembler::default()
    }
    /// True once a too-long prefix was seen.
    pub fn is_poisoned(&self) -> bool {
        self.poisoned
    }
    /// Bytes held waiting for the rest of a frame.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
    /// Feed bytes; returns the complete items in order.
    pub fn push(&mut self, data: &[u8]) -> Vec<Reassembled> {
        let mut out = Vec::new();
        if self.poisoned {
            return out;
        }
        self.buf.extend_from_slice(data);
        let mut at = 0;
        while self.buf.len() - at >= FRAME_PREFIX_LEN {
            let prefix = [self.buf[at], self.buf[at + 1]];
            let len = u16::from_le_bytes(prefix) as usize;
            if len > MAX_MESSAGE_LEN {
                out.push(Reassembled::TooLong { len, prefix });
                self.poisoned = true;
                self.buf = Vec::new();
                return out;
            }
            let end = at + FRAME_PREFIX_LEN + len;
            if self.buf.len() < end {
                break;
            }
            out.push(Reassembled::Message(
                self.buf[at + FRAME_PREFIX_LEN..end].to_vec(),
            ));
            at = end;
        }
        self.buf.drain(..at);
        out
    }
}
