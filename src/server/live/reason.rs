//! The refusals' labels on the live page and `/metrics`: words from a bounded set, so that a
//! label names a reason and not each value (the numbers stay in the event and the log line).

/// A refusal's reason as a label in words, from a bounded set: the shapes the dialects give
/// are named ("message too short for its type", "bad magic"); any other reason keeps its words
/// without its numbers, byte lists and peer addresses, cut at 60 characters. The numbers stay
/// in the event's detail and the log line.
pub fn reason_label(reason: &str) -> String {
    known_reason(reason).map_or_else(|| words_of(reason), str::to_string)
}

/// The refusal reasons the dialects give, by a phrase of their text: the label of each.
const REASONS: &[(&str, &str)] = &[
    (
        "from a source that does not command",
        "not a command, from a source that does not command",
    ),
    ("bad magic", "bad magic"),
    (
        "shorter than the 16-byte header",
        "message shorter than the header",
    ),
    ("this controller speaks version", "unknown protocol version"),
    ("unknown message type", "unknown message type"),
    (
        "is sent by the controller, not to it",
        "a controller's message sent to the controller",
    ),
    (
        "actuator values, this platform has",
        "wrong number of actuator values",
    ),
    ("actuators, at most", "too many actuators"),
    ("above the limit", "frame too long"),
    ("is the commanding host", "another host commands"),
    ("bytes dropped: more than", "too many peers"),
    ("bytes outside a frame skipped", "bytes outside a frame"),
    ("does not end with", "frame without its end"),
    (
        "another bit count than the configured",
        "another bit count than configured",
    ),
    ("packet must be", "wrong packet length"),
    ("cannot reach", "out of reach"),
    ("is not finite", "value not finite"),
];

fn known_reason(reason: &str) -> Option<&'static str> {
    // `message type 0x0a: 12 bytes, expected 40` (vmp): too short or too long for its type.
    if let Some((got, expected)) = reason
        .strip_prefix("message type ")
        .and_then(|r| r.split_once(": "))
        .and_then(|(_, r)| r.split_once(" bytes, expected "))
    {
        if let (Ok(got), Ok(expected)) = (got.parse::<usize>(), expected.parse::<usize>()) {
            return Some(if got < expected {
                "message too short for its type"
            } else {
                "message too long for its type"
            });
        }
    }
    REASONS
        .iter()
        .find(|(phrase, _)| reason.contains(phrase))
        .map(|(_, label)| *label)
}

/// The words of a reason: without byte lists (`[..]`), tokens holding a digit (numbers,
/// addresses, hex), at most 60 characters.
fn words_of(reason: &str) -> String {
    let mut plain = String::new();
    let mut depth = 0usize;
    for c in reason.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            _ if depth == 0 => plain.push(c),
            _ => {}
        }
    }
    let mut out = String::new();
    for w in plain.split_whitespace() {
        if w.chars().any(|c| c.is_ascii_digit()) {
            // Keep the punctuation that ends it (`… 31: rest` → `…: rest`).
            if let Some(p) = w.chars().last().filter(|c| matches!(c, ':' | ',' | ';')) {
                out.push(p);
            }
            continue;
        }
        if out.chars().count() + w.chars().count() >= 60 {
            break;
        }
        if !out.is_empty() {
            out.push(' ');
        }
        out.push_str(w);
    }
    let out = out.trim_matches(|c: char| matches!(c, ':' | ',' | ';' | ' '));
    if out.is_empty() {
        "other".into()
    } else {
        out.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Refusal labels are words from a bounded set: the numbers of the reason (lengths,
    /// magic bytes, addresses) never make a new label.
    #[test]
    fn reason_labels_are_bounded_words() {
        assert_eq!(
            reason_label("message type 0x0a: 12 bytes, expected 40"),
            "message too short for its type"
        );
        assert_eq!(
            reason_label("message type 0x0a: 52 bytes, expected 40"),
            "message too long for its type"
        );
        assert_eq!(reason_label("bad magic [00, 00]"), "bad magic");
        assert_eq!(
            reason_label("udp:10.0.0.2:5000 is the commanding host"),
            "another host commands"
        );
        assert_eq!(reason_label("bad length 31"), "bad length");
        assert_eq!(
            reason_label("frame [5b, 41, 00] refused, 3 values: try again"),
            "frame refused, values: try again"
        );
        assert_eq!(reason_label("1234"), "other");
        let mut labels = std::collections::BTreeSet::new();
        for n in 0..300usize {
            let reasons = [
                format!("message type 0x{:02x}: {n} bytes, expected 40", n % 256),
                format!("bad magic [{:02x}, {:02x}]", n % 256, (n * 7) % 256),
                format!("{n} bytes, shorter than the 16-byte header"),
                format!(
                    "udp:10.0.{}.{}:{} is the commanding host",
                    n / 256,
                    n % 256,
                    1000 + n
                ),
                format!("{n} bytes outside a frame skipped"),
                format!("actuator {n} cannot reach: {n}.5 m beyond its travel"),
                format!("an unforeseen reason {n} with 0x{n:x} in it"),
            ];
            for r in &reasons {
                let l = reason_label(r);
                assert!(!l.chars().any(|c| c.is_ascii_digit()), "{r} → {l}");
                labels.insert(l);
            }
        }
        assert_eq!(labels.len(), 8, "{labels:?}");
    }
}
