//! The output-string template parser (clear errors naming the token) and round trips of every
//! bit count, output type and sign against an encoder written here from the public facts
//! (issue 22; `protocol/output-string.md`, "Values"), not the crate's.

use vmp_protocol::output_string::fuzzing::fixture_dialect;
use vmp_protocol::output_string::{
    OutputStringSettings, OutputStringSettingsError, OutputType, Template, TemplateError,
};
use vmp_protocol::{Dialect, Instant, Peer};

#[test]
fn template_errors_name_the_token() {
    let cases: &[(&str, &str)] = &[
        (
            "[A<Axis1a>][B<Axis7a>]",
            "unknown token `<Axis7a>` at column 14",
        ),
        ("[A<Speed>]", "unknown token `<Speed>` at column 3"),
        (
            "<256>A<Axis1a>",
            "token `<256>` at column 1: a byte is 0…255",
        ),
        ("<1000000000000>A<Axis1a>", "token `<1000000000000>`"),
        (
            "[A<Axis1a>][B<Axis1a>]",
            "`<Axis1a>` at column 14 is used twice",
        ),
        ("[A<Axis1a", "`<` at column 3 is not closed"),
        ("[A]", "the template holds no axis"),
        ("", "the template is empty"),
    ];
    for (t, want) in cases {
        let e = Template::parse(t).expect_err(t).to_string();
        assert!(e.contains(want), "{t}: {e}");
    }
    assert_eq!(
        Template::parse_literal("<255><255><Axis1a>", "the start string")
            .expect_err("axis in start")
            .to_string(),
        "the start string holds `<Axis1a>`: only text and <n> bytes may be sent there"
    );
    assert_eq!(
        Template::parse_literal("<255><255>S", "s").expect("start"),
        b"\xff\xffS"
    );
}

fn settings(template: &str, bits: u8, output: OutputType) -> OutputStringSettings {
    OutputStringSettings {
        template: Some(template.into()),
        bits: Some(bits),
        output: Some(output),
        ..OutputStringSettings::default()
    }
}

#[test]
fn bits_outside_7_to_32_are_refused_naming_the_key() {
    for bits in [0u8, 6, 33, 255] {
        let e = fixture_dialect(settings("[A<Axis1a>]", bits, OutputType::Binary), 3)
            .err()
            .expect("refused");
        assert_eq!(
            e,
            OutputStringSettingsError::Template {
                key: "bits",
                source: TemplateError::Bits(bits)
            }
        );
        assert!(
            e.to_string()
                .starts_with("`bits`: bits must be within 7…32"),
            "{e}"
        );
    }
    for bits in [7u8, 32] {
        assert!(fixture_dialect(settings("[A<Axis1a>]", bits, OutputType::Binary), 3).is_ok());
    }
}

#[test]
fn settings_errors_name_what_is_wrong() {
    let mut s = settings("[A<Axis1a>][B<Axis4a>]", 10, OutputType::Binary);
    let e = fixture_dialect(s.clone(), 3)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("`Axis4a` names actuator 4, the platform has 3"),
        "{e}"
    );
    s.template = Some("[A<Axis1a>][B<Axis1b>]".into());
    let e = fixture_dialect(s.clone(), 3)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("`<Axis1b>`, which no entry of `axes` maps"),
        "{e}"
    );
    let e = fixture_dialect(settings("<Axis1a><Axis2a>;", 10, OutputType::Decimal), 3)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("cannot be told apart"), "{e}");
    let two: OutputStringSettings = toml::from_str(
        "template = \"[A<Axis1a>][B<Axis2a>]\"\n\
         axes = [{channel = \"Axis1a\", actuator = 1}, {channel = \"Axis2a\", actuator = 1}]\n",
    )
    .expect("toml");
    let e = fixture_dialect(two, 3).err().expect("refused").to_string();
    assert!(
        e.contains("actuator 1 is the target of both `Axis1a` and `Axis2a`"),
        "{e}"
    );
    let preset: OutputStringSettings =
        toml::from_str("preset = \"smc3\"\nbits = 12\n").expect("toml");
    let e = fixture_dialect(preset, 3)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("`preset = \"smc3\"` sets `bits` too"), "{e}");
    let unknown = toml::from_str::<OutputStringSettings>("templat = \"x\"\n")
        .expect_err("unknown key refused")
        .to_string();
    assert!(unknown.contains("templat"), "{unknown}");
}

/// The plugin's encoding, written from the facts: the number for v at N bits, rounded to 4
/// decimals (14 bits: 8142 / 8141).
fn plugin_number(v: f64, bits: u8) -> f64 {
    let (pos, c) = if bits == 14 {
        (8142.0, 8141.0)
    } else {
        let h = (1u64 << (bits - 1)) as f64;
        (h, h - 1.0)
    };
    let r = if v > 0.0 {
        v * pos + c
    } else {
        c - v.abs() * c
    };
    (r * 1e4).round() / 1e4
}

/// The wire form and the number sent.
fn plugin_wire(v: f64, bits: u8, output: OutputType) -> (Vec<u8>, f64) {
    let r = plugin_number(v, bits);
    match output {
        OutputType::Decimal => {
            let mut t = format!("{r:.4}");
            while t.ends_with('0') {
                t.pop();
            }
            if t.ends_with('.') {
                t.pop();
            }
            let n: f64 = t.parse().expect("number");
            (t.into_bytes(), n)
        }
        OutputType::Hex => {
            let n = r.round_ties_even() as u64;
            (format!("{n:X}").into_bytes(), n as f64)
        }
        OutputType::Binary => {
            let n = r.round_ties_even() as u64;
            let w = usize::from(bits).div_ceil(8);
            (n.to_be_bytes()[8 - w..].to_vec(), n as f64)
        }
    }
}

/// What the number stands for, from the same facts.
fn plugin_value(n: f64, bits: u8) -> f64 {
    let (pos, c) = if bits == 14 {
        (8142.0, 8141.0)
    } else {
        let h = (1u64 << (bits - 1)) as f64;
        (h, h - 1.0)
    };
    if n > c {
        (n - c) / pos
    } else {
        -(c - n) / c
    }
}

#[test]
fn every_bit_count_type_and_sign_round_trips() {
    let values = [-1.0, -0.999, -0.5, -1e-3, 0.0, 1e-3, 0.3, 0.5, 0.75, 1.0];
    for output in [OutputType::Binary, OutputType::Hex, OutputType::Decimal] {
        for bits in 7..=32u8 {
            let s = settings("S<Axis1a>;<Axis2a>;", bits, output);
            let mut d = fixture_dialect(s, 2).expect("settings");
            let now = Instant::from_millis(1);
            for (i, &v) in values.iter().enumerate() {
                let w = -values[values.len() - 1 - i];
                let (a, na) = plugin_wire(v, bits, output);
                let (b, nb) = plugin_wire(w, bits, output);
                let mut frame = b"S".to_vec();
                frame.extend(&a);
                frame.push(b';');
                frame.extend(&b);
                frame.push(b';');
                d.handle_stream(now, Peer::Serial(0), &frame);
                let got = d.poll_demand().map(|x| x.targets);
                let want = [plugin_value(na, bits), plugin_value(nb, bits)];
                let ctx = format!("{} {bits} bits, v = {v}, {w}: {frame:02x?}", output.name());
                let got = got.unwrap_or_else(|| panic!("{ctx}: no demand"));
                for k in 0..2 {
                    assert!(
                        (got[k] - want[k]).abs() <= 1e-12,
                        "{ctx}: {got:?} vs {want:?}"
                    );
                }
                // The value within the rounding of the wire.
                let step = 1.0 / plugin_number(1.0, bits).max(1.0);
                let tol = if output == OutputType::Decimal {
                    1e-4 * step
                } else {
                    step
                };
                assert!((got[0] - v).abs() <= tol * 1.01, "{ctx}: {} vs {v}", got[0]);
                // The crate's encoder writes the same bytes.
                let mut mine = Vec::new();
                d.resolved().encoding.write(v, &mut mine);
                assert_eq!(mine, a, "{ctx}: the crate's encoder");
            }
            assert_eq!(d.counters().applied, values.len() as u64);
            assert_eq!(d.counters().skipped_bytes, 0);
        }
    }
}

#[test]
fn the_fourteen_bit_quirk_is_the_plugins() {
    assert_eq!(plugin_number(1.0, 14), 16283.0);
    assert_eq!(plugin_number(0.0, 14), 8141.0);
    let mut d = fixture_dialect(settings("[A<Axis1a>]", 14, OutputType::Binary), 3).expect("ok");
    d.handle_stream(Instant::from_millis(1), Peer::Serial(0), b"[A\x3f\x9b]");
    let got = d.poll_demand().expect("demand").targets;
    assert_eq!(got[0], 1.0, "16283 is +1 at 14 bits");
}
