//! Framing of output strings (`protocol/output-string.md`, "Framing"): the frame template, the
//! start string and the stop string are matched at every byte position of a stream; what
//! matches none of them is skipped until a byte where one of them could begin.
//!
//! At a position each pattern either matched whole, needs more bytes, or failed. More bytes
//! are awaited while any pattern could still match (so the answer never depends on how the
//! stream was cut into reads); otherwise the first whole match wins (frame, start, stop); when
//! all failed, one byte is skipped. A frame whose first literal matched and that then failed is
//! a broken frame (torn, garbled, a number that is not one). A datagram is a stream of its
//! own that ends with it: what waits at its end is decided without more bytes.

use super::template::{ByteOrder, Encoding, OutputType, Segment, Template, CHANNELS};

/// What is tried at a position.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Pattern {
    Frame,
    Start,
    Stop,
    /// The frame with binary values this many bytes wide (another bit count).
    Width(usize),
}

/// One pattern's answer at a position.
#[derive(Clone, Debug, PartialEq)]
enum Attempt {
    Need,
    /// `at`: the byte where it failed.
    Fail {
        started: bool,
        at: usize,
    },
    Frame {
        len: usize,
        raw: [f64; CHANNELS],
    },
    Literal {
        len: usize,
    },
}

/// What the scanner found, in stream order.
#[derive(Clone, Debug, PartialEq)]
pub enum Item<'a> {
    /// A frame: the numbers per channel (NaN where the template has none) and its bytes.
    Frame {
        raw: [f64; CHANNELS],
        bytes: &'a [u8],
    },
    Start,
    Stop,
    /// A whole frame with binary values `width` bytes wide instead of the configured width:
    /// the host sends another bit count. Not applied.
    OtherWidth {
        width: usize,
        bytes: &'a [u8],
    },
    /// A frame that began (its first literal matched whole) and broke: its bytes up to and
    /// including the one where it broke (a datagram's: to its end).
    Broken {
        bytes: &'a [u8],
    },
    /// Bytes skipped (outside any frame; a broken frame's bytes are skipped too).
    Skipped(usize),
}

/// The patterns of one configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Framer {
    template: Template,
    encoding: Encoding,
    start: Vec<u8>,
    stop: Vec<u8>,
    /// Bytes where a pattern may begin (all bytes if the template starts with a value).
    firsts: [bool; 256],
    /// The longest any pattern can be (bytes), which bounds what waits between reads.
    max_len: usize,
}

impl Framer {
    pub fn new(template: Template, encoding: Encoding, start: Vec<u8>, stop: Vec<u8>) -> Framer {
        let mut firsts = [false; 256];
        match template.segments().first() {
            Some(Segment::Literal(b)) => {
                if let Some(&f) = b.first() {
                    firsts[usize::from(f)] = true;
                }
            }
            _ => firsts = [true; 256],
        }
        for s in [&start, &stop] {
            if let Some(&f) = s.first() {
                firsts[usize::from(f)] = true;
            }
        }
        let frame_len: usize = template
            .segments()
            .iter()
            .map(|s| match s {
                Segment::Literal(b) => b.len(),
                Segment::Axis(_) => encoding.max_text_len(),
            })
            .sum();
        let widest: usize = template
            .segments()
            .iter()
            .map(|s| match s {
                Segment::Literal(b) => b.len(),
                Segment::Axis(_) => 4,
            })
            .sum();
        let max_len = frame_len.max(widest).max(start.len()).max(stop.len());
        Framer {
            template,
            encoding,
            start,
            stop,
            firsts,
            max_len,
        }
    }

    pub fn encoding(&self) -> &Encoding {
        &self.encoding
    }

    /// The longest pattern (bytes).
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// The frame template at the start of `buf`, with binary values `width` bytes wide.
    fn frame(&self, buf: &[u8], width: usize) -> Attempt {
        let enc = &self.encoding;
        let mut raw = [f64::NAN; CHANNELS];
        let mut i = 0;
        let mut started = false;
        let segs = self.template.segments();
        for (k, seg) in segs.iter().enumerate() {
            match seg {
                Segment::Literal(lit) => {
                    for &b in lit {
                        if i >= buf.len() {
                            return Attempt::Need;
                        }
                        if buf[i] != b {
                            return Attempt::Fail { started, at: i };
                        }
                        i += 1;
                    }
                    if k == 0 {
                        started = true;
                    }
                }
                Segment::Axis(ch) => {
                    if enc.output == OutputType::Binary {
                        if i + width > buf.len() {
                            return Attempt::Need;
                        }
                        let b = &buf[i..i + width];
                        let mut n: u64 = 0;
                        for j in 0..width {
                            let byte = match enc.byte_order {
                                ByteOrder::Big => b[j],
                                ByteOrder::Little => b[width - 1 - j],
                            };
                            n = (n << 8) | u64::from(byte);
                        }
                        raw[ch.index()] = n as f64;
                        i += width;
                        continue;
                    }
                    // Text: up to the next literal's first byte (the template guarantees one).
                    let term = match segs.get(k + 1) {
                        Some(Segment::Literal(l)) => l.first().copied(),
                        _ => None,
                    };
                    let Some(term) = term else {
                        return Attempt::Fail { started, at: i };
                    };
                    let mut j = i;
                    loop {
                        if j >= buf.len() {
                            return Attempt::Need;
                        }
                        if buf[j] == term {
                            break;
                        }
                        if !enc.is_value_byte(buf[j]) || j - i >= enc.max_text_len() {
                            return Attempt::Fail { started, at: j };
                        }
                        j += 1;
                    }
                    match parse_text(enc.output, &buf[i..j]) {
                        Some(v) => raw[ch.index()] = v,
                        None => return Attempt::Fail { started, at: j },
                    }
                    i = j;
                }
            }
        }
        Attempt::Frame { len: i, raw }
    }

    fn literal(pat: &[u8], buf: &[u8]) -> Attempt {
        if pat.is_empty() {
            return Attempt::Fail {
                started: false,
                at: 0,
            };
        }
        for (i, &b) in pat.iter().enumerate() {
            if i >= buf.len() {
                return Attempt::Need;
            }
            if buf[i] != b {
                return Attempt::Fail {
                    started: false,
                    at: i,
                };
            }
        }
        Attempt::Literal { len: pat.len() }
    }

    /// The length of the frame template with binary values `width` bytes wide (binary only).
    pub fn binary_len(&self, width: usize) -> usize {
        self.template
            .segments()
            .iter()
            .map(|s| match s {
                Segment::Literal(b) => b.len(),
                Segment::Axis(_) => width,
            })
            .sum()
    }

    /// The patterns tried at every position, in priority order: the frame, the start string,
    /// the stop string, then (binary output) the frame with values of every other width.
    fn attempts<'s>(&'s self, rest: &'s [u8]) -> impl Iterator<Item = (Pattern, Attempt)> + 's {
        let width = self.encoding.width();
        let probe = self.encoding.output == OutputType::Binary && self.template.has_literal();
        let probes = (1..=4usize).filter(move |_| probe);
        [Pattern::Frame, Pattern::Start, Pattern::Stop]
            .into_iter()
            .map(move |p| {
                let a = match p {
                    Pattern::Frame => self.frame(rest, width),
                    Pattern::Start => Framer::literal(&self.start, rest),
                    _ => Framer::literal(&self.stop, rest),
                };
                (p, a)
            })
            .chain(
                probes
                    .filter(move |&w| w != width)
                    .map(move |w| (Pattern::Width(w), self.frame(rest, w))),
            )
    }

    /// Scan `carry` followed by `data`, calling `on` for what is found; what may still begin a
    /// pattern is left in `carry` (at most [`Framer::max_len`] bytes). With `end`, the input
    /// ends here (a datagram): nothing is left.
    ///
    /// At each position the patterns are taken in priority order: the first that needs more
    /// bytes stops the scan until they come (with `end`: it fails), the first that matched
    /// whole wins, a failed one passes to the next. So what is found depends on the bytes
    /// only, never on how they were cut into reads.
    pub fn scan(&self, carry: &mut Vec<u8>, data: &[u8], end: bool, mut on: impl FnMut(Item<'_>)) {
        let owned;
        let buf: &[u8] = if carry.is_empty() {
            data
        } else {
            let mut v = std::mem::take(carry);
            v.extend_from_slice(data);
            owned = v;
            &owned
        };
        let mut pos = 0;
        let mut skipped = 0usize;
        'scan: while pos < buf.len() {
            let rest = &buf[pos..];
            // Where the frame broke, if it had begun.
            let mut broke: Option<usize> = None;
            for (p, a) in self.attempts(rest) {
                match a {
                    Attempt::Need if !end => break 'scan,
                    Attempt::Need => {
                        if p == Pattern::Frame && self.starts_frame(rest) {
                            broke = Some(rest.len() - 1);
                        }
                    }
                    Attempt::Fail { started, at } => {
                        if p == Pattern::Frame && started {
                            broke = Some(at);
                        }
                    }
                    Attempt::Frame { len, raw } => {
                        flush(&mut skipped, &mut on);
                        let bytes = &rest[..len];
                        on(match p {
                            Pattern::Width(width) => Item::OtherWidth { width, bytes },
                            _ => Item::Frame { raw, bytes },
                        });
                        pos += len;
                        continue 'scan;
                    }
                    Attempt::Literal { len } => {
                        flush(&mut skipped, &mut on);
                        on(if p == Pattern::Start {
                            Item::Start
                        } else {
                            Item::Stop
                        });
                        pos += len;
                        continue 'scan;
                    }
                }
            }
            if let Some(at) = broke {
                flush(&mut skipped, &mut on);
                on(Item::Broken {
                    bytes: &rest[..=at.min(rest.len() - 1)],
                });
            }
            skipped += 1;
            pos += 1;
            while pos < buf.len() && !self.firsts[usize::from(buf[pos])] {
                skipped += 1;
                pos += 1;
            }
        }
        flush(&mut skipped, &mut on);
        if !end && pos < buf.len() {
            *carry = buf[pos..].to_vec();
        }
    }

    /// True when the frame's first literal matches the start of `buf` whole.
    fn starts_frame(&self, buf: &[u8]) -> bool {
        match self.template.segments().first() {
            Some(Segment::Literal(l)) => buf.len() >= l.len() && buf[..l.len()] == l[..],
            _ => false,
        }
    }
}

fn flush(skipped: &mut usize, on: &mut impl FnMut(Item<'_>)) {
    if *skipped > 0 {
        on(Item::Skipped(*skipped));
        *skipped = 0;
    }
}

/// A text number: hex digits (1…8), or decimal digits (1…10) with up to 4 decimals.
fn parse_text(output: OutputType, t: &[u8]) -> Option<f64> {
    match output {
        OutputType::Hex => {
            if t.is_empty() || t.len() > 8 || !t.iter().all(u8::is_ascii_hexdigit) {
                return None;
            }
            let s = std::str::from_utf8(t).ok()?;
            u64::from_str_radix(s, 16).ok().map(|n| n as f64)
        }
        OutputType::Decimal => {
            let (int, frac) = match t.iter().position(|&b| b == b'.') {
                Some(p) => (&t[..p], Some(&t[p + 1..])),
                None => (t, None),
            };
            if int.is_empty() || int.len() > 10 || !int.iter().all(u8::is_ascii_digit) {
                return None;
            }
            if let Some(f) = frac {
                if f.is_empty() || f.len() > 4 || !f.iter().all(u8::is_ascii_digit) {
                    return None;
                }
            }
            std::str::from_utf8(t).ok()?.parse::<f64>().ok()
        }
        OutputType::Binary => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn framer(t: &str, bits: u8, output: OutputType, start: &[u8], stop: &[u8]) -> Framer {
        Framer::new(
            Template::parse(t).unwrap(),
            Encoding {
                bits,
                output,
                byte_order: ByteOrder::Big,
            },
            start.to_vec(),
            stop.to_vec(),
        )
    }

    fn items(f: &Framer, chunks: &[&[u8]], end: bool) -> Vec<String> {
        let mut carry = Vec::new();
        let mut out: Vec<String> = Vec::new();
        for (i, c) in chunks.iter().enumerate() {
            f.scan(&mut carry, c, end && i + 1 == chunks.len(), |it| {
                out.push(match it {
                    Item::Frame { raw, .. } => format!(
                        "frame {:?}",
                        raw.iter().filter(|v| !v.is_nan()).collect::<Vec<_>>()
                    ),
                    Item::Start => "start".into(),
                    Item::Stop => "stop".into(),
                    Item::Broken { .. } => "broken".into(),
                    Item::OtherWidth { width, .. } => format!("width {width}"),
                    Item::Skipped(n) => format!("skip {n}"),
                })
            });
        }
        // Skips either side of a cut are one run.
        let mut merged: Vec<String> = Vec::new();
        for s in out {
            match (merged.last_mut(), s.strip_prefix("skip ")) {
                (Some(last), Some(n)) if last.starts_with("skip ") => {
                    let a: usize = last[5..].parse().unwrap();
                    *last = format!("skip {}", a + n.parse::<usize>().unwrap());
                }
                _ => merged.push(s),
            }
        }
        merged
    }

    #[test]
    fn garbage_and_a_torn_frame_are_skipped() {
        let f = framer("[A<Axis1a>][B<Axis2a>]", 10, OutputType::Binary, b"", b"");
        let s: &[u8] = b"xy[A\x01\xff][B\x02[A\x01\xff][B\x03\xff]";
        let want = vec!["skip 2", "broken", "skip 8", "frame [511.0, 1023.0]"];
        assert_eq!(items(&f, &[s], false), want);
        // Any cut gives the same.
        for cut in 0..s.len() {
            let (a, b) = s.split_at(cut);
            assert_eq!(items(&f, &[a, b], false), want, "cut at {cut}");
        }
    }

    #[test]
    fn start_and_stop_share_the_frame_prefix() {
        let f = framer(
            "<255><255>F1<Axis1a>!",
            16,
            OutputType::Binary,
            b"\xff\xffS",
            b"\xff\xffE",
        );
        let s: &[u8] = b"\xff\xffS\xff\xffF1\x7f\xff!\xff\xffE";
        assert_eq!(
            items(&f, &[s], false),
            vec!["start", "frame [32767.0]", "stop"]
        );
    }

    #[test]
    fn decimal_values_end_at_the_delimiter() {
        let f = framer("N,<Axis1a>,<Axis2a><10>", 16, OutputType::Decimal, b"", b"");
        assert_eq!(
            items(&f, &[b"N,32767,49151.5\n", b"N,12,x\nN,1\n"], false),
            vec![
                "frame [32767.0, 49151.5]",
                "broken",
                "skip 7",
                "broken",
                "skip 4"
            ]
        );
        // A datagram's end decides what waits.
        assert_eq!(items(&f, &[b"N,327"], true), vec!["broken", "skip 5"]);
    }

    #[test]
    fn another_width_is_recognised() {
        let f = framer("[A<Axis1a>]", 10, OutputType::Binary, b"", b"");
        assert_eq!(
            items(&f, &[b"[A\x01][A\x00\x01\xff][A\x01\xff][Axx"], true),
            vec!["width 1", "width 3", "frame [511.0]", "broken", "skip 4"]
        );
    }
}
