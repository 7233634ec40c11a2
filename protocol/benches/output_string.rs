//! Output-string decoding speed: the controller (`OutputStringDialect::handle_stream`, the
//! framer and everything a frame does) fed 1 MB of each kind of input, in reads of 1 byte
//! and of 4 kB, for the four set-ups of the fuzz target (`fuzzing::Setup`), and the fuzz
//! target's body on 4 kB inputs (what `fuzz/ci.sh` runs, without the sanitizer).
//! `cargo bench -p vmp-protocol --bench output_string` (`-- --quick`: 64 kB per case).
//!
//! The inputs: whole frames (values sweeping their range); garbage (a fixed pseudo-random
//! sequence); the template's first byte repeated (`[[[[`, every position a possible frame);
//! the frame's first literal repeated (`[A[A[A`, every frame begun and broken). The time per
//! byte must not grow with the input: each line also gives the figure at a quarter of the
//! length, so a scan that is not linear shows as a ratio well above 1.

use std::time::Instant;

use vmp_protocol::fuzzing::{drain, Outputs};
use vmp_protocol::output_string::fuzzing::{fixture_dialect, output_string_stream, Setup, PEER};
use vmp_protocol::output_string::{OutputStringDialect, Segment, CHANNELS};
use vmp_protocol::Dialect;

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

/// A fixed pseudo-random byte sequence (xorshift64).
fn garbage(n: usize) -> Vec<u8> {
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

fn dialect(setup: &Setup) -> OutputStringDialect {
    let (settings, n) = setup.settings();
    match fixture_dialect(settings, n) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("the fixture's settings are refused: {e}");
            std::process::exit(1);
        }
    }
}

/// Whole frames of `d`'s template, about `n` bytes of them, the values sweeping their range.
fn frames(d: &OutputStringDialect, n: usize) -> Vec<u8> {
    let r = d.resolved();
    let mut out = Vec::with_capacity(n + 256);
    let mut k = 0u32;
    while out.len() < n {
        let v = f64::from(k % 2001) / 1000.0 - 1.0;
        out.extend(r.template.encode(&r.encoding, &[v; CHANNELS]));
        k += 1;
    }
    out
}

/// Seconds to feed `bytes` to a fresh controller in reads of `chunk` bytes.
fn feed(setup: &Setup, bytes: &[u8], chunk: usize) -> f64 {
    let mut d = dialect(setup);
    let started = Instant::now();
    for c in bytes.chunks(chunk) {
        d.handle_stream(vmp_protocol::Instant::from_millis(1), PEER, c);
        let mut out = Outputs::default();
        drain(&mut d, &mut out);
        std::hint::black_box(&out);
    }
    started.elapsed().as_secs_f64()
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let len = if quick { 64 << 10 } else { 1 << 20 };
    println!("load average before: {}", loadavg());
    let names = ["smc3", "flypt-6dof", "nullcat", "hex"];
    for (config, name) in names.iter().enumerate() {
        let setup = Setup::from_flags(config as u8);
        let d = dialect(&setup);
        let good = frames(&d, len);
        // The frame's first literal (every set-up's template begins with one).
        let prefix = match d.resolved().template.segments().first() {
            Some(Segment::Literal(l)) if !l.is_empty() => l.clone(),
            _ => b"?".to_vec(),
        };
        let cases: [(&str, Vec<u8>); 4] = [
            ("frames", good),
            ("garbage", garbage(len)),
            ("first byte", vec![prefix[0]; len]),
            ("first literal", prefix.repeat(len / prefix.len())),
        ];
        for (case, bytes) in &cases {
            for chunk in [1usize, 4096] {
                let t = feed(&setup, bytes, chunk);
                let q = feed(&setup, &bytes[..bytes.len() / 4], chunk);
                println!(
                    "output-string {name:<10} {case:<13} reads of {chunk:>4} B: {:8.1} MB/s, {:7.1} ns/byte (a quarter of it: {:5.2}× that per byte)",
                    bytes.len() as f64 / t / 1e6,
                    t / bytes.len() as f64 * 1e9,
                    (q * 4.0) / t,
                );
            }
        }
    }
    // The fuzz target's body (whole and in chunks, both), on 4 kB inputs of each kind.
    for config in 0..4u8 {
        let setup = Setup::from_flags(config);
        let d = dialect(&setup);
        let mut input = vec![0u8, config];
        input.extend(frames(&d, 4096));
        input.truncate(4098);
        let runs = if quick { 50 } else { 500 };
        let started = Instant::now();
        for _ in 0..runs {
            output_string_stream(std::hint::black_box(&input));
        }
        let t = started.elapsed().as_secs_f64();
        println!(
            "fuzz body output_string_stream {:<10} 4 kB of frames, chunk 1: {:8.0} inputs/s",
            names[usize::from(config)],
            f64::from(runs) / t
        );
    }
    println!("load average after: {}", loadavg());
}
