//! Numbers of the CSV outputs, written fast: [`push_f64`] appends exactly the bytes of
//! `format!("{x}")` (Rust's `Display` for `f64`: the shortest digits that read back as `x`,
//! in plain decimal notation, never an exponent), at a fraction of `core::fmt`'s cost.
//!
//! The digits come from `ryu`, which finds the same shortest round-trip digits as the standard
//! library but for one case: both pick, among the shortest digit strings that read back as
//! `x`, the one nearest to it, but where `x` lies exactly halfway between two of them `ryu`
//! takes the even one and `Display` the one away from zero (`1.34876251220703125`, an encoder
//! reading: `ryu` 1.3487625122070312, `Display` 1.3487625122070313). Such a tie needs `x`'s
//! exact decimal expansion to be one digit longer than the shortest form, which
//! `away_from_zero` checks exactly in integers. And the notation differs: `ryu` writes
//! `1e-7`, `1.0` and `-0.0` where `Display` writes `0.0000001`, `1` and `-0`, so its text is
//! taken apart into sign, digits and decimal exponent and written out again in `Display`'s
//! notation. The tests check the result against `format!` over every binary exponent, on
//! random bit patterns and on values of few significant bits (where the ties are).

/// Append `x` as `format!("{x}")` writes it.
pub fn push_f64(out: &mut Vec<u8>, x: f64) {
    if !x.is_finite() {
        out.extend_from_slice(if x.is_nan() {
            b"NaN"
        } else if x > 0.0 {
            b"inf"
        } else {
            b"-inf"
        });
        return;
    }
    let mut buf = ryu::Buffer::new();
    let text = buf.format_finite(x).as_bytes();
    let (negative, text) = match text.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, text),
    };
    let (mantissa, exponent) = match text.iter().position(|&b| b == b'e') {
        Some(e) => (&text[..e], parse_exponent(&text[e + 1..])),
        None => (text, 0),
    };
    // The digits without the point, and where the point was.
    let mut digits = [0u8; 24];
    let mut n = 0usize;
    let mut point = None;
    for &b in mantissa {
        if b == b'.' {
            point = Some(n);
        } else if n < digits.len() {
            digits[n] = b;
            n += 1;
        }
    }
    // x = 0.d₁d₂…dₙ × 10^e.
    let mut e = point.unwrap_or(n) as i32 + exponent;
    let mut d = &digits[..n];
    while let Some((b'0', rest)) = d.split_first() {
        d = rest;
        e -= 1;
    }
    while let Some((b'0', rest)) = d.split_last() {
        d = rest;
    }
    let mut tie = [0u8; 24];
    if let Some(up) = away_from_zero(x, d.len()) {
        // The same number of digits (a carry would make 10…0, which `ryu`'s even choice
        // already is), so the decimal exponent stays.
        let mut k = d.len();
        let mut v = up;
        while k > 0 {
            k -= 1;
            tie[k] = b'0' + (v % 10) as u8;
            v /= 10;
        }
        d = &tie[..d.len()];
        while let Some((b'0', rest)) = d.split_last() {
            d = rest;
        }
    }
    if negative {
        out.push(b'-');
    }
    if d.is_empty() {
        out.push(b'0');
    } else if e <= 0 {
        out.extend_from_slice(b"0.");
        out.extend(std::iter::repeat_n(b'0', e.unsigned_abs() as usize));
        out.extend_from_slice(d);
    } else if e as usize >= d.len() {
        out.extend_from_slice(d);
        out.extend(std::iter::repeat_n(b'0', e as usize - d.len()));
    } else {
        let (int, frac) = d.split_at(e as usize);
        out.extend_from_slice(int);
        out.push(b'.');
        out.extend_from_slice(frac);
    }
}

/// Append `,x` for every x (a CSV row's cells after its first).
pub fn push_cells<'a>(out: &mut Vec<u8>, xs: impl IntoIterator<Item = &'a f64>) {
    for &x in xs {
        out.push(b',');
        push_f64(out, x);
    }
}

/// Where `x` lies exactly halfway between its two nearest decimals of `n` significant digits,
/// the one away from zero (what `Display` writes), as an integer of those digits.
///
/// With x = m·2^e, m odd: for e ≥ 0 x is an integer with no such tie (its shortest form is
/// never shorter than its exact digits by one 5). For e = −k < 0, x = m·5^k / 10^k exactly,
/// so its exact significant digits are those of the integer m·5^k, which ends in 5; a tie at
/// `n` digits is m·5^k having n + 1 digits, and the digit away from zero is (m·5^k + 5) / 10.
/// 17 digits suffice for any f64, so only m·5^k < 10^18 (k ≤ 25) can tie.
fn away_from_zero(x: f64, n: usize) -> Option<u64> {
    let bits = x.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1u64 << 52) - 1);
    let (m, e) = if biased == 0 {
        (fraction, -1074)
    } else {
        (fraction | (1u64 << 52), biased - 1075)
    };
    if m == 0 {
        return None;
    }
    let shift = m.trailing_zeros();
    let (m, e) = (m >> shift, e + shift as i32);
    if !(-25..0).contains(&e) {
        return None;
    }
    let exact = u128::from(m) * 5u128.pow(e.unsigned_abs());
    let limit = 10u128.pow(18);
    if exact >= limit
        || n >= 18
        || exact < 10u128.pow(n as u32)
        || exact >= 10u128.pow(n as u32 + 1)
    {
        return None;
    }
    u64::try_from((exact + 5) / 10).ok()
}

/// The exponent `ryu` wrote after its `e` (at most three digits and a sign).
fn parse_exponent(t: &[u8]) -> i32 {
    let (sign, digits) = match t.split_first() {
        Some((b'-', rest)) => (-1, rest),
        _ => (1, t),
    };
    sign * digits
        .iter()
        .fold(0i32, |acc, &b| acc * 10 + i32::from(b.wrapping_sub(b'0')))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(x: f64) {
        let mut out = Vec::new();
        push_f64(&mut out, x);
        assert_eq!(
            String::from_utf8_lossy(&out),
            format!("{x}"),
            "bits {:#018x}",
            x.to_bits()
        );
    }

    #[test]
    fn special_values_and_notation_edges_read_as_display_writes_them() {
        for x in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            1e-7,
            1.5e-7,
            123456.0,
            1e15,
            1e16,
            1.2345e16,
            1e21,
            1e22,
            1e300,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            5e-324,
            -5e-324,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            9007199254740993.0,
            0.30000000000000004,
            2.0f64.powi(60),
        ] {
            check(x);
        }
        for k in -325..=308 {
            check(10f64.powi(k));
            check(3.0 * 10f64.powi(k));
        }
        for k in -1074..=1023 {
            check(2f64.powi(k));
        }
    }

    #[test]
    fn random_bit_patterns_of_every_exponent_read_as_display_writes_them() {
        let mut s: u64 = 0x2545_f491_4f6c_dd1d;
        for _ in 0..200_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            check(f64::from_bits(s));
        }
        // Values of few significant bits, where the exact value can lie halfway between two
        // shortest forms (an encoder's counts over a power of two).
        for _ in 0..200_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let bits = 1 + (s % 30) as u32;
            let m = ((s >> 8) & ((1u64 << bits) - 1)) | 1;
            let e = ((s >> 40) % 121) as i32 - 60;
            let x = m as f64 * 2f64.powi(e);
            check(x);
            check(-x);
        }
        check(f64::from_bits(0x3ff5_9488_0000_0000)); // 1.34876251220703125 exactly
                                                      // Values like a run's: ticks over a rate, small angles, their sums.
        for k in 0..20_000u32 {
            let t = f64::from(k) / 1000.0;
            check(t);
            check((t * 7.3).sin() * 0.01);
            check(t / 60.0 - 1e-9);
        }
    }
}
