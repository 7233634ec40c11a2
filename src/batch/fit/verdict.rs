//! Whether the fitted model reproduces the recording, and how far the residuals can be taken
//! as independent samples.
//!
//! - The **floor** of a channel is what its noise and rounding alone put into its NRMSE: the
//!   encoder's rounding, q/√12 over the channel's range (for a scored `thetam*`), and the part
//!   of the remaining error that changes from row to row, median |Δe| / (√2 · 0.6745) for the
//!   errors e of consecutive scored rows (white noise of deviation σ has Δe of deviation √2·σ,
//!   whose median size is 0.6745 of that; a model error, lasting, adds little to most steps,
//!   and the median is not moved by the few rows where a transient the model misses jumps),
//!   at least [`ABS_FLOOR`].
//! - A channel whose NRMSE after the fit exceeds [`NOT_REPRODUCED`] times its floor is not
//!   reproduced, and the fit is reported as not reproducing the recording (exit 1, nothing
//!   written) with those channels and the times they part ways: the spans of [`SPAN_S`] where
//!   their own NRMSE is over that bound.
//! - The **effective sample size**: the errors of a channel are correlated in time (a model
//!   error lasts for many rows); with ρ the lag-1 autocorrelation of its errors, n samples
//!   carry the information of n·(1 − ρ)/(1 + ρ) independent ones (an AR(1) process). The
//!   covariance of the estimates is scaled by n/n_eff, the channels weighted by their share of
//!   the misfit: the 1-σ uncertainties are those of the information the recording has.

/// A channel whose NRMSE is more than this many times its floor is not reproduced.
pub const NOT_REPRODUCED: f64 = 10.0;
/// The least floor, a fraction of the channel's range (0.02 % NRMSE): what a live recording's
/// timing alone leaves, a few rows sampled on another tick than the replay takes them at (a
/// Moog session through `vmp shadow`, the rows put on the ticks: 0.02–0.05 % per channel, the
/// median step of the errors below 0.01 %; docs/fit.md).
pub const ABS_FLOOR: f64 = 2e-4;
/// The median of |x| for x normal of deviation 1.
const MEDIAN_OF_NORMAL: f64 = 0.674_489_75;
/// The spans of time a channel is judged over, s.
pub const SPAN_S: f64 = 1.0;
/// The most spans a report names per channel.
pub const MAX_SPANS: usize = 3;

/// One scored channel after the fit.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChannelFit {
    pub name: String,
    /// NRMSE, a fraction of the channel's range.
    pub nrmse: f64,
    /// What noise and rounding alone explain, the same unit.
    pub floor: f64,
    /// The lag-1 autocorrelation of its errors.
    pub rho: f64,
    /// Where it is not reproduced: (from, to, its NRMSE there), s and fraction, at most
    /// [`MAX_SPANS`] (the worst), in time order.
    pub spans: Vec<(f64, f64, f64)>,
}

impl ChannelFit {
    pub fn reproduced(&self) -> bool {
        self.nrmse <= NOT_REPRODUCED * self.floor
    }
}

/// Every scored channel after the fit, and the factor the covariance is scaled by.
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    pub channels: Vec<ChannelFit>,
    /// n / n_eff, weighted by each channel's share of the misfit (≥ 1).
    pub inflation: f64,
}

impl Default for Assessment {
    fn default() -> Assessment {
        Assessment {
            channels: Vec::new(),
            inflation: 1.0,
        }
    }
}

impl Assessment {
    /// √Σ NRMSE², a fraction.
    pub fn misfit(&self) -> f64 {
        self.channels
            .iter()
            .map(|c| c.nrmse * c.nrmse)
            .sum::<f64>()
            .sqrt()
    }

    /// √Σ floor², a fraction.
    pub fn floor(&self) -> f64 {
        self.channels
            .iter()
            .map(|c| c.floor * c.floor)
            .sum::<f64>()
            .sqrt()
    }

    /// The channels not reproduced.
    pub fn failing(&self) -> Vec<&ChannelFit> {
        self.channels.iter().filter(|c| !c.reproduced()).collect()
    }
}

/// The assessment of channels `names` whose errors (model − recorded, over the channel's
/// range) at the scored rows (times `t`, s) are `errors`, with the encoder's rounding
/// `rounding` (q/√12 over the range; 0 for a channel without it).
pub fn assess(names: &[String], errors: &[Vec<f64>], rounding: &[f64], t: &[f64]) -> Assessment {
    let mut channels = Vec::with_capacity(names.len());
    let (mut weight, mut weighted) = (0.0, 0.0);
    for ((name, e), &q) in names.iter().zip(errors).zip(rounding) {
        let n = e.len().max(1) as f64;
        let ss: f64 = e.iter().map(|x| x * x).sum();
        let nrmse = (ss / n).sqrt();
        let mut steps: Vec<f64> = e.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
        steps.sort_by(f64::total_cmp);
        let white = steps
            .get(steps.len() / 2)
            .map_or(0.0, |m| m / (2f64.sqrt() * MEDIAN_OF_NORMAL));
        let floor = (q * q + white * white).sqrt().max(ABS_FLOOR);
        let lagged: f64 = e.windows(2).map(|w| w[0] * w[1]).sum();
        let rho = if ss > 0.0 {
            (lagged / ss).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let n_eff = (n * (1.0 - rho) / (1.0 + rho)).clamp(1.0, n);
        weight += ss / n;
        weighted += ss / n * (n / n_eff);
        let mut c = ChannelFit {
            name: name.clone(),
            nrmse,
            floor,
            rho,
            spans: Vec::new(),
        };
        if !c.reproduced() {
            c.spans = spans(e, t, NOT_REPRODUCED * floor);
        }
        channels.push(c);
    }
    Assessment {
        channels,
        inflation: if weight > 0.0 {
            (weighted / weight).max(1.0)
        } else {
            1.0
        },
    }
}

/// The spans of [`SPAN_S`] (from the first time on) whose NRMSE exceeds `bound`, adjacent ones
/// merged: the [`MAX_SPANS`] worst, in time order.
fn spans(e: &[f64], t: &[f64], bound: f64) -> Vec<(f64, f64, f64)> {
    let Some(&t0) = t.first() else {
        return Vec::new();
    };
    // (bin, Σe², count)
    let mut bins: Vec<(i64, f64, usize)> = Vec::new();
    for (&x, &tk) in e.iter().zip(t) {
        let b = ((tk - t0) / SPAN_S).floor() as i64;
        match bins.last_mut() {
            Some(last) if last.0 == b => {
                last.1 += x * x;
                last.2 += 1;
            }
            _ => bins.push((b, x * x, 1)),
        }
    }
    let mut out: Vec<(f64, f64, f64)> = Vec::new();
    let mut last_bin = i64::MIN;
    for (b, ss, n) in bins {
        let local = (ss / n as f64).sqrt();
        if local <= bound {
            continue;
        }
        let (from, to) = (t0 + b as f64 * SPAN_S, t0 + (b + 1) as f64 * SPAN_S);
        match out.last_mut() {
            Some(span) if b == last_bin + 1 => {
                span.1 = to;
                span.2 = span.2.max(local);
            }
            _ => out.push((from, to, local)),
        }
        last_bin = b;
    }
    out.sort_by(|a, b| b.2.total_cmp(&a.2));
    out.truncate(MAX_SPANS);
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn white_noise_is_the_floor_and_a_lasting_error_is_not_reproduced_where_it_is() {
        // 10 s at 100 Hz: an alternating ±0.1 % everywhere (every step 0.2 %), and on the
        // second channel a lasting 10 % error from 3 to 6 s, whose two jumps the median of the
        // steps does not see.
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * 0.01).collect();
        let noise: Vec<f64> = (0..1000)
            .map(|k| if k % 2 == 0 { 1e-3 } else { -1e-3 })
            .collect();
        let bump: Vec<f64> = t
            .iter()
            .zip(&noise)
            .map(|(&t, n)| n + if (3.0..6.0).contains(&t) { 0.1 } else { 0.0 })
            .collect();
        let names = ["a".to_string(), "b".to_string()];
        let a = assess(&names, &[noise.clone(), bump], &[0.0, 0.0], &t);
        let (ca, cb) = (&a.channels[0], &a.channels[1]);
        assert!((ca.floor - cb.floor).abs() < 1e-12, "{a:?}");
        let white = 2e-3 / (2f64.sqrt() * MEDIAN_OF_NORMAL);
        assert!(
            (ca.nrmse - 1e-3).abs() < 1e-9 && (ca.floor - white).abs() < 1e-5,
            "{ca:?}"
        );
        assert!(ca.reproduced() && ca.rho == 0.0, "{ca:?}");
        assert!(!cb.reproduced(), "{cb:?}");
        assert_eq!(a.failing().len(), 1);
        assert_eq!(cb.spans.len(), 1, "{cb:?}");
        let (from, to, local) = cb.spans[0];
        assert!(
            (from - 3.0).abs() < 1e-9 && (to - 6.0).abs() < 1e-9,
            "{cb:?}"
        );
        assert!((local - 0.1).abs() < 2e-3, "{cb:?}");
        // The lasting error is correlated: the covariance grows by more than 10.
        assert!(cb.rho > 0.9 && a.inflation > 10.0, "{a:?}");
        // Independent errors do not inflate it; the rounding is part of the floor.
        let b = assess(&names[..1], &[noise], &[5e-3], &t);
        assert_eq!(b.inflation, 1.0);
        assert!((b.channels[0].floor - (25e-6 + white * white).sqrt()).abs() < 1e-6);
    }
}
