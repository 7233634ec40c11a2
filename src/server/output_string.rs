//! What `vmp check` prints of an output-string `[server]` (`protocol/output-string.md`): the
//! string as the motion program is to be given it, and the exact bytes of "every axis at
//! centre".

use std::fmt::Write;

use vmp_protocol::output_string::{ByteOrder, OutputType, Segment};

use crate::config::DialectKind;
use crate::config::Platform;
/// What `vmp check` adds for the output-string dialect: the string, its encoding and line, and
/// the exact bytes a host sends for "every axis at centre" (hex, and as text where printable).
/// Empty for the other dialects, or settings that do not fit the platform (the loader has
/// refused those already).
pub fn check_lines(p: &Platform) -> String {
    let mut s = String::new();
    if p.server.dialect != DialectKind::OutputString {
        return s;
    }
    let info = crate::config::platform_info(p);
    let Ok(r) = p.server.output_string.resolve(&info) else {
        return s;
    };
    let e = r.encoding;
    let template: String = r
        .template
        .segments()
        .iter()
        .map(|seg| match seg {
            Segment::Literal(b) => printable(b),
            Segment::Axis(c) => format!("<{c}>"),
        })
        .collect();
    let order = match (e.output, e.byte_order) {
        (OutputType::Binary, ByteOrder::Little) => " little-endian",
        _ => "",
    };
    let _ = writeln!(
        s,
        "  output string: {template}  ({}-bit {}{order}, {} baud)",
        e.bits,
        e.output.name(),
        r.baud
    );
    let frame = r.centre_frame();
    let hex: Vec<String> = frame.iter().map(|b| format!("{b:02x}")).collect();
    let _ = writeln!(
        s,
        "  every axis at centre ({} bytes): {}",
        frame.len(),
        hex.join(" ")
    );
    let _ = writeln!(s, "    as text: {}", printable(&frame));
    for (what, bytes) in [("start", &r.start), ("stop", &r.stop)] {
        if !bytes.is_empty() {
            let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02x}")).collect();
            let _ = writeln!(
                s,
                "  {what} string: {} ({})",
                hex.join(" "),
                printable(bytes)
            );
        }
    }
    s
}

/// Bytes as text: printable ASCII as it stands, anything else as `<n>` (the template's
/// notation, so the line can be typed back into a motion program).
fn printable(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|&b| {
            if (0x20..0x7f).contains(&b) && b != b'<' {
                (b as char).to_string()
            } else {
                format!("<{b}>")
            }
        })
        .collect()
}
