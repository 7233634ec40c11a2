//! The output-string template and its value encoding (`protocol/output-string.md`,
//! "Template" and "Values").
//!
//! A template such as `[A<Axis1a>][B<Axis2a>]` is what the user types into SimTools, FlyPT
//! Mover or SimHub. `<Axis1a>`…`<Axis6a>` and `<Axis1b>`…`<Axis6b>` are replaced by axis values,
//! `<n>` (0–255) is the byte n, everything else is sent as it stands. [`Template::parse`] turns
//! it into [`Segment`]s, refusing what the decoder could not frame (naming the token);
//! [`Encoding`] is how one value is written (bits, output type, byte order); [`Encoding::raw`]
//! and [`Encoding::value`] go between an axis value v ∈ [−1, 1] and the number on the wire.

use std::fmt;

/// One of the twelve axis values a motion program sends: `Axis1a`…`Axis6a` are channels
/// 0…5, `Axis1b`…`Axis6b` channels 6…11.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Channel(u8);

/// Number of channels (`Axis1a`…`Axis6a`, `Axis1b`…`Axis6b`).
pub const CHANNELS: usize = 12;

impl Channel {
    /// Axis `n` (1…6) of bank `b` (`'a'` or `'b'`).
    pub fn new(n: u8, bank: char) -> Option<Channel> {
        if !(1..=6).contains(&n) {
            return None;
        }
        match bank {
            'a' => Some(Channel(n - 1)),
            'b' => Some(Channel(n - 1 + 6)),
            _ => None,
        }
    }
    /// The channel of a name as typed in a template or a setting: `Axis1a`…`Axis6b`.
    pub fn from_name(name: &str) -> Option<Channel> {
        let rest = name.strip_prefix("Axis")?;
        let mut c = rest.chars();
        let n = c.next()?.to_digit(10)?;
        let bank = c.next()?;
        if c.next().is_some() {
            return None;
        }
        Channel::new(n as u8, bank)
    }
    /// 0…11.
    pub fn index(self) -> usize {
        usize::from(self.0)
    }
    /// The channel of index 0…11.
    pub fn from_index(i: usize) -> Option<Channel> {
        (i < CHANNELS).then_some(Channel(i as u8))
    }
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (n, bank) = if self.0 < 6 {
            (self.0 + 1, 'a')
        } else {
            (self.0 - 5, 'b')
        };
        write!(f, "Axis{n}{bank}")
    }
}

/// A piece of a template.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Segment {
    /// Bytes sent as they stand (text and `<n>` tokens).
    Literal(Vec<u8>),
    /// An axis value.
    Axis(Channel),
}

/// How a value is written on the wire.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputType {
    /// ceil(bits/8) bytes, zero-padded, the integer rounded half to even.
    #[default]
    Binary,
    /// Upper-case hexadecimal of the rounded integer, no padding.
    Hex,
    /// The number as decimal text, up to 4 decimals.
    Decimal,
}

impl OutputType {
    pub fn name(self) -> &'static str {
        match self {
            OutputType::Binary => "binary",
            OutputType::Hex => "hex",
            OutputType::Decimal => "decimal",
        }
    }
}

/// Byte order of a binary value: big-endian is what SimTools and FlyPT send; little-endian is
/// the 6-DoF ESP32 bridge's fixed frame.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    #[default]
    Big,
    Little,
}

/// Lowest and highest output bit count.
pub const MIN_BITS: u8 = 7;
pub const MAX_BITS: u8 = 32;

/// Why a template (or a start or stop string) cannot be used. Columns count characters from 1.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TemplateError {
    #[error("unknown token `{token}` at column {column} (axes are <Axis1a>…<Axis6a>, <Axis1b>…<Axis6b>; a byte is <0>…<255>)")]
    UnknownToken { token: String, column: usize },
    #[error("token `{token}` at column {column}: a byte is 0…255")]
    ByteOutOfRange { token: String, column: usize },
    #[error("`<` at column {column} is not closed by `>` (a literal `<` is <60>)")]
    Unclosed { column: usize },
    #[error("`{token}` at column {column} is used twice: each axis may appear once in a frame")]
    AxisTwice { token: String, column: usize },
    #[error("the template holds no axis")]
    NoAxis,
    #[error("the template is empty")]
    Empty,
    #[error("{what} holds `{token}`: only text and <n> bytes may be sent there")]
    AxisInString { what: &'static str, token: String },
    #[error("{output} output: `{first}` is followed by `{second}` with nothing between them, so the two numbers cannot be told apart")]
    Adjacent {
        output: &'static str,
        first: String,
        second: String,
    },
    #[error("{output} output: `{token}` ends the template; a text value needs a delimiter after it (e.g. <10>)")]
    NoDelimiter { output: &'static str, token: String },
    #[error("{output} output: `{token}` is followed by byte {byte:#04x}, which can be part of the number; use another delimiter")]
    AmbiguousDelimiter {
        output: &'static str,
        token: String,
        byte: u8,
    },
    #[error("bits must be within {MIN_BITS}…{MAX_BITS}, got {0} (the plugin's 0-bit −5…5 mode is not supported)")]
    Bits(u8),
}

/// A parsed template.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Template {
    segments: Vec<Segment>,
}

/// Parse `text` into segments; axis tokens only when `axes` is true (start and stop strings
/// take none).
fn segments(text: &str, what: &'static str, axes: bool) -> Result<Vec<Segment>, TemplateError> {
    let mut out: Vec<Segment> = Vec::new();
    let mut lit: Vec<u8> = Vec::new();
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    let mut seen = [false; CHANNELS];
    while i < chars.len() {
        let c = chars[i];
        if c != '<' {
            let mut b = [0u8; 4];
            lit.extend_from_slice(c.encode_utf8(&mut b).as_bytes());
            i += 1;
            continue;
        }
        let column = i + 1;
        let Some(len) = chars[i + 1..].iter().position(|&c| c == '>') else {
            return Err(TemplateError::Unclosed { column });
        };
        let inner: String = chars[i + 1..i + 1 + len].iter().collect();
        let token = format!("<{inner}>");
        i += len + 2;
        if !inner.is_empty() && inner.chars().all(|c| c.is_ascii_digit()) {
            match inner.parse::<u32>() {
                Ok(n) if n <= 255 => lit.push(n as u8),
                _ => return Err(TemplateError::ByteOutOfRange { token, column }),
            }
            continue;
        }
        let Some(ch) = Channel::from_name(&inner) else {
            return Err(TemplateError::UnknownToken { token, column });
        };
        if !axes {
            return Err(TemplateError::AxisInString { what, token });
        }
        if seen[ch.index()] {
            return Err(TemplateError::AxisTwice { token, column });
        }
        seen[ch.index()] = true;
        if !lit.is_empty() {
            out.push(Segment::Literal(std::mem::take(&mut lit)));
        }
        out.push(Segment::Axis(ch));
    }
    if !lit.is_empty() {
        out.push(Segment::Literal(lit));
    }
    Ok(out)
}

impl Template {
    /// Parse a frame template. Every axis at most once; a template without an axis is refused.
    /// Whether text values can be delimited is checked by [`Template::check_encoding`].
    pub fn parse(text: &str) -> Result<Template, TemplateError> {
        let segments = segments(text, "the template", true)?;
        if segments.is_empty() {
            return Err(TemplateError::Empty);
        }
        if !segments.iter().any(|s| matches!(s, Segment::Axis(_))) {
            return Err(TemplateError::NoAxis);
        }
        Ok(Template { segments })
    }

    /// Parse a start or stop string (`what` names it in errors): text and `<n>` bytes only.
    pub fn parse_literal(text: &str, what: &'static str) -> Result<Vec<u8>, TemplateError> {
        let segments = segments(text, what, false)?;
        let mut out = Vec::new();
        for s in segments {
            if let Segment::Literal(b) = s {
                out.extend(b);
            }
        }
        Ok(out)
    }

    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// The channels of the template, in order.
    pub fn channels(&self) -> impl Iterator<Item = Channel> + '_ {
        self.segments.iter().filter_map(|s| match s {
            Segment::Axis(c) => Some(*c),
            Segment::Literal(_) => None,
        })
    }

    /// True when the template has bytes other than values (a byte stream can be resynchronised
    /// on them; without any, only datagrams frame it).
    pub fn has_literal(&self) -> bool {
        self.segments
            .iter()
            .any(|s| matches!(s, Segment::Literal(_)))
    }

    /// Check that every text value can be told from what follows it.
    pub fn check_encoding(&self, enc: &Encoding) -> Result<(), TemplateError> {
        enc.check()?;
        if enc.output == OutputType::Binary {
            return Ok(());
        }
        let output = enc.output.name();
        for (i, s) in self.segments.iter().enumerate() {
            let Segment::Axis(ch) = s else { continue };
            match self.segments.get(i + 1) {
                None => {
                    return Err(TemplateError::NoDelimiter {
                        output,
                        token: format!("<{ch}>"),
                    })
                }
                Some(Segment::Axis(next)) => {
                    return Err(TemplateError::Adjacent {
                        output,
                        first: format!("<{ch}>"),
                        second: format!("<{next}>"),
                    })
                }
                Some(Segment::Literal(b)) => {
                    if let Some(&byte) = b.first() {
                        if enc.is_value_byte(byte) {
                            return Err(TemplateError::AmbiguousDelimiter {
                                output,
                                token: format!("<{ch}>"),
                                byte,
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The frame for `values` (v per channel, index 0…11; channels not in the template are not
    /// read).
    pub fn encode(&self, enc: &Encoding, values: &[f64; CHANNELS]) -> Vec<u8> {
        let mut out = Vec::new();
        for s in &self.segments {
            match s {
                Segment::Literal(b) => out.extend_from_slice(b),
                Segment::Axis(ch) => enc.write(values[ch.index()], &mut out),
            }
        }
        out
    }
}

/// How one value is written: bit count, output type, byte order.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Encoding {
    pub bits: u8,
    pub output: OutputType,
    pub byte_order: ByteOrder,
}

impl Encoding {
    pub fn check(&self) -> Result<(), TemplateError> {
        if (MIN_BITS..=MAX_BITS).contains(&self.bits) {
            Ok(())
        } else {
            Err(TemplateError::Bits(self.bits))
        }
    }

    /// (scale above the centre, centre): 2^(N−1) and 2^(N−1) − 1; at 14 bits the plugin's
    /// 8142 and 8141.
    pub fn scale(&self) -> (f64, f64) {
        scale(self.bits)
    }

    /// The largest number N bits hold, 2^N − 1.
    pub fn max_raw(&self) -> f64 {
        max_raw(self.bits)
    }

    /// Bytes of a binary value: ceil(N/8).
    pub fn width(&self) -> usize {
        usize::from(self.bits).div_ceil(8)
    }

    /// The number for v (v clamped to ±1), rounded to 4 decimals as the plugin does.
    pub fn raw(&self, v: f64) -> f64 {
        let (pos, c) = self.scale();
        let v = if v.is_finite() {
            v.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let r = if v > 0.0 {
            v * pos + c
        } else {
            c - v.abs() * c
        };
        (r * 10_000.0).round() / 10_000.0
    }

    /// The axis value of a number on the wire (not clamped: at 14 bits a number above 16283
    /// is beyond +1).
    pub fn value(&self, raw: f64) -> f64 {
        let (pos, c) = self.scale();
        if raw > c {
            (raw - c) / pos
        } else {
            -(c - raw) / c
        }
    }

    /// Bytes that can be part of a text number of this output type.
    pub fn is_value_byte(&self, b: u8) -> bool {
        match self.output {
            OutputType::Binary => true,
            OutputType::Hex => b.is_ascii_hexdigit(),
            OutputType::Decimal => b.is_ascii_digit() || b == b'.',
        }
    }

    /// Longest text of one value: 8 hex digits; 10 digits, a point and 4 decimals.
    pub fn max_text_len(&self) -> usize {
        match self.output {
            OutputType::Binary => self.width(),
            OutputType::Hex => 8,
            OutputType::Decimal => 15,
        }
    }

    /// Append the wire form of v.
    pub fn write(&self, v: f64, out: &mut Vec<u8>) {
        let raw = self.raw(v);
        match self.output {
            OutputType::Binary | OutputType::Hex => {
                let n = raw.round_ties_even().clamp(0.0, u32::MAX as f64) as u32;
                if self.output == OutputType::Hex {
                    out.extend_from_slice(format!("{n:X}").as_bytes());
                } else {
                    let w = self.width();
                    match self.byte_order {
                        ByteOrder::Big => out.extend_from_slice(&n.to_be_bytes()[4 - w..]),
                        ByteOrder::Little => out.extend_from_slice(&n.to_le_bytes()[..w]),
                    }
                }
            }
            OutputType::Decimal => {
                let s = format!("{raw:.4}");
                let s = s.trim_end_matches('0').trim_end_matches('.');
                out.extend_from_slice(s.as_bytes());
            }
        }
    }
}

/// See [`Encoding::scale`].
pub fn scale(bits: u8) -> (f64, f64) {
    if bits == 14 {
        (8142.0, 8141.0)
    } else {
        let half = 2f64.powi(i32::from(bits) - 1);
        (half, half - 1.0)
    }
}

/// 2^bits − 1.
pub fn max_raw(bits: u8) -> f64 {
    2f64.powi(i32::from(bits)) - 1.0
}

/// The smallest bit count (7…32) whose numbers reach `raw`, for the hint that a host sends
/// more bits than configured.
pub fn bits_for(raw: f64) -> Option<u8> {
    (MIN_BITS..=MAX_BITS).find(|&b| raw <= max_raw(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(bits: u8, output: OutputType) -> Encoding {
        Encoding {
            bits,
            output,
            byte_order: ByteOrder::Big,
        }
    }

    #[test]
    fn the_smc3_string_parses_into_literals_and_axes() {
        let t = Template::parse("[A<Axis1a>][B<Axis2a>][C<Axis3a>]").unwrap();
        assert_eq!(t.segments().len(), 7);
        assert_eq!(t.segments()[0], Segment::Literal(b"[A".to_vec()));
        assert_eq!(t.segments()[1], Segment::Axis(Channel(0)));
        assert_eq!(t.segments()[2], Segment::Literal(b"][B".to_vec()));
        assert_eq!(t.segments()[6], Segment::Literal(b"]".to_vec()));
        let v = [0.0; CHANNELS];
        assert_eq!(
            t.encode(&enc(10, OutputType::Binary), &v),
            b"[A\x01\xff][B\x01\xff][C\x01\xff]"
        );
    }

    #[test]
    fn channels_name_round_trip() {
        for i in 0..CHANNELS {
            let c = Channel::from_index(i).unwrap();
            assert_eq!(Channel::from_name(&c.to_string()), Some(c));
        }
        assert_eq!(Channel::from_name("Axis7a"), None);
        assert_eq!(Channel::from_name("Axis1c"), None);
        assert_eq!(Channel::from_name("Axis1ab"), None);
    }

    #[test]
    fn centres_and_ends() {
        assert_eq!(enc(10, OutputType::Binary).raw(0.0), 511.0);
        assert_eq!(enc(10, OutputType::Binary).raw(1.0), 1023.0);
        assert_eq!(enc(10, OutputType::Binary).raw(-1.0), 0.0);
        assert_eq!(enc(16, OutputType::Binary).raw(0.0), 32767.0);
        assert_eq!(enc(14, OutputType::Binary).raw(1.0), 16283.0);
        assert_eq!(enc(32, OutputType::Binary).raw(1.0), 4_294_967_295.0);
        let mut out = Vec::new();
        enc(10, OutputType::Decimal).write(0.5, &mut out);
        assert_eq!(out, b"767");
        out.clear();
        enc(10, OutputType::Decimal).write(0.0005, &mut out);
        assert_eq!(out, b"511.256");
        out.clear();
        enc(12, OutputType::Hex).write(1.0, &mut out);
        assert_eq!(out, b"FFF");
    }

    #[test]
    fn text_values_need_delimiters() {
        let t = Template::parse("<Axis1a><Axis2a>X").unwrap();
        assert!(matches!(
            t.check_encoding(&enc(10, OutputType::Decimal)),
            Err(TemplateError::Adjacent { .. })
        ));
        assert!(t.check_encoding(&enc(10, OutputType::Binary)).is_ok());
        let t = Template::parse("A<Axis1a>").unwrap();
        assert!(matches!(
            t.check_encoding(&enc(10, OutputType::Hex)),
            Err(TemplateError::NoDelimiter { .. })
        ));
        let t = Template::parse("<Axis1a>B").unwrap();
        assert!(matches!(
            t.check_encoding(&enc(10, OutputType::Hex)),
            Err(TemplateError::AmbiguousDelimiter { byte: b'B', .. })
        ));
        assert!(t.check_encoding(&enc(10, OutputType::Decimal)).is_ok());
    }
}
