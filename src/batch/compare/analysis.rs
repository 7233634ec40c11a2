//! The figures: alignment on A's time base, NRMSE, max difference, offset and delay.
//!
//! Definitions (A is the reference, B the recording under test):
//!
//! - **Overlap**: `[max(A.t₀, B.t₀), min(A.t_end, B.t_end)]`. Only A's samples inside it count;
//!   B is interpolated linearly onto their times.
//! - **NRMSE** = RMS(B − A) ÷ peak-to-peak(A), in %, over those samples. A channel whose
//!   peak-to-peak in A is below [`CompareOptions::flat_below`] is *flat*: not scored.
//! - **Max abs diff**: the largest |B − A| and the first A time where it occurs.
//! - **Offset**: mean of B − A.
//! - **Delay**: both signals resampled linearly onto a uniform grid (A's median sample spacing,
//!   but at most 1000 steps per `max_delay`); for every lag k within ±`max_delay` (and at most
//!   half the overlap) the Pearson correlation of A\[i\] with B\[i + k\] over the samples both
//!   cover (i.e. the cross-correlation of the mean-removed, normalised signals); the best lag
//!   is refined by a parabola through it and its two neighbours. **Positive delay = B lags A**:
//!   B(t) ≈ A(t − delay). A peak on the edge of the window is reported with `at_limit`.
//! - **Smoothing** (optional, per channel): a centred moving average of width W over the
//!   linearly interpolated signal, i.e. the mean of the continuous signal over
//!   `[t − W/2, t + W/2]`, so a given width does the same to a signal whatever its sample rate.
//!   Near either end the window shrinks symmetrically (it stays centred and adds no delay).
//!   It is applied to A and B alike, before everything above.

use serde::Serialize;

use crate::recording::{Recording, RecordingError};

/// What to compare and how. `Default` gives the CLI's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct CompareOptions {
    /// Channels to compare, as [patterns](matches_pattern); `None` = every channel both have.
    pub channels: Option<Vec<String>>,
    /// Largest delay searched, s (either sign); `0` = no delay estimate.
    pub max_delay_s: f64,
    /// Width of the moving average, s; `0` = no smoothing.
    pub smooth_width_s: f64,
    /// The channels the moving average applies to, as [patterns](matches_pattern).
    pub smooth_channels: Vec<String>,
    /// Peak-to-peak range of A below which a channel is flat and not scored (channel units).
    pub flat_below: f64,
}

/// Default of [`CompareOptions::max_delay_s`]: 0.5 s, well above any latency a platform
/// controller may show while still a small part of a typical recording.
pub fn default_max_delay_s() -> f64 {
    0.5
}

/// Default of [`CompareOptions::smooth_width_s`]: 10 ms, what the validation data's README
/// prescribes for the torque channels (their tick-to-tick chatter is ±10 N·m).
pub fn default_smooth_width_s() -> f64 {
    0.010
}

/// Default of [`CompareOptions::smooth_channels`]: the torques `tau*` only.
pub fn default_smooth_channels() -> Vec<String> {
    vec!["tau*".to_string()]
}

/// Default of [`CompareOptions::flat_below`]: 1e-6 (1 µm, 1 µrad, 1 µN·m): far below any real
/// motion (the reference platforms' smallest moving channel spans about 0.06 m) and far above
/// the numerical noise a channel that should be still shows (~1e-12).
pub fn default_flat_below() -> f64 {
    1e-6
}

impl Default for CompareOptions {
    fn default() -> Self {
        Self {
            channels: None,
            max_delay_s: default_max_delay_s(),
            smooth_width_s: default_smooth_width_s(),
            smooth_channels: default_smooth_channels(),
            flat_below: default_flat_below(),
        }
    }
}

/// Whether channel `name` matches `pattern`: `*` matches all, `prefix*` every name that starts
/// with `prefix`, anything else only that exact name.
pub fn matches_pattern(pattern: &str, name: &str) -> bool {
    match pattern.strip_suffix('*') {
        Some(prefix) => name.starts_with(prefix),
        None => pattern == name,
    }
}

/// Why two recordings could not be compared.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("recording {which}")]
    BadRecording {
        which: &'static str,
        #[source]
        source: RecordingError,
    },
    #[error("invalid option: {0}")]
    InvalidOption(String),
    #[error(
        "the recordings do not overlap in time by two samples of A \
         (A spans {a_start}..{a_end} s, B spans {b_start}..{b_end} s)"
    )]
    NoOverlap {
        a_start: f64,
        a_end: f64,
        b_start: f64,
        b_end: f64,
    },
    #[error("no channel is in both recordings (A has: {a}; B has: {b})")]
    NoCommonChannels { a: String, b: String },
    #[error("--channels: `{pattern}` matches no channel of {missing_in}")]
    UnknownChannel {
        pattern: String,
        missing_in: &'static str,
    },
}

/// The delay that best aligns B with A.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Delay {
    /// s; positive = B lags A, B(t) ≈ A(t − seconds).
    pub seconds: f64,
    /// Pearson correlation at the best whole lag (1 = same shape).
    pub correlation: f64,
    /// The best lag is on the edge of the searched window: the true delay may be larger.
    pub at_limit: bool,
}

/// The figures of one channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelReport {
    pub name: String,
    /// RMS(B − A) ÷ peak-to-peak(A) in %; `None` when the channel is flat in A.
    pub nrmse_pct: Option<f64>,
    /// Peak-to-peak range of A over the overlap.
    pub peak_to_peak_a: f64,
    /// RMS of B − A.
    pub rms_diff: f64,
    /// Largest |B − A|.
    pub max_abs_diff: f64,
    /// Time (s, on A's time base) of the first occurrence of `max_abs_diff`.
    pub max_abs_diff_t: f64,
    /// Mean of B − A.
    pub offset: f64,
    /// `None` when not estimated (flat channel, flat B, `max_delay` 0, overlap too short).
    pub delay: Option<Delay>,
    /// Width (s) of the moving average applied to this channel, if any.
    pub smoothing_s: Option<f64>,
}

impl ChannelReport {
    /// Whether the channel is flat in A (not scored).
    pub fn is_flat(&self) -> bool {
        self.nrmse_pct.is_none()
    }
}

/// The time span both recordings cover.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Overlap {
    pub t_start: f64,
    pub t_end: f64,
    /// A's samples inside it: the samples every figure is computed over.
    pub samples: usize,
}

/// The outcome of [`compare`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// One per compared channel, in A's column order.
    pub channels: Vec<ChannelReport>,
    /// Index into `channels` of the scored channel with the largest NRMSE (the first on a tie);
    /// `None` when every channel is flat.
    pub worst: Option<usize>,
    /// Channels of A that B does not have.
    pub only_in_a: Vec<String>,
    /// Channels of B that A does not have.
    pub only_in_b: Vec<String>,
    pub overlap: Overlap,
    /// Step (s) of the uniform grid the delay was searched on; `None` when not searched.
    pub delay_step_s: Option<f64>,
}

impl Report {
    /// The worst channel, if any was scored.
    pub fn worst_channel(&self) -> Option<&ChannelReport> {
        self.worst.and_then(|i| self.channels.get(i))
    }

    /// The figures of channel `name`.
    pub fn channel(&self, name: &str) -> Option<&ChannelReport> {
        self.channels.iter().find(|c| c.name == name)
    }
}

/// One channel of both recordings over the overlap, smoothed where asked.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedChannel {
    pub name: String,
    /// A on [`Alignment::t`].
    pub a: Vec<f64>,
    /// B interpolated onto [`Alignment::t`].
    pub b: Vec<f64>,
    /// B at its own times [`Alignment::b_t`].
    pub b_own: Vec<f64>,
    pub smoothing_s: Option<f64>,
}

/// Both recordings restricted to the overlap, on A's time base.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// A's times inside the overlap.
    pub t: Vec<f64>,
    /// B's times covering the overlap (including the sample just outside either end, if any,
    /// so that B can be interpolated anywhere in it).
    pub b_t: Vec<f64>,
    pub channels: Vec<AlignedChannel>,
    pub only_in_a: Vec<String>,
    pub only_in_b: Vec<String>,
    pub overlap: Overlap,
}

fn check_options(opts: &CompareOptions) -> Result<(), CompareError> {
    let bad = |what: &str, v: f64| {
        Err(CompareError::InvalidOption(format!(
            "{what} must be finite and not negative, got {v}"
        )))
    };
    if !(opts.max_delay_s.is_finite() && opts.max_delay_s >= 0.0) {
        return bad("max delay", opts.max_delay_s);
    }
    if !(opts.smooth_width_s.is_finite() && opts.smooth_width_s >= 0.0) {
        return bad("smoothing width", opts.smooth_width_s);
    }
    if !(opts.flat_below.is_finite() && opts.flat_below >= 0.0) {
        return bad("flat threshold", opts.flat_below);
    }
    if let Some(p) = opts
        .channels
        .iter()
        .flatten()
        .chain(&opts.smooth_channels)
        .find(|p| p.is_empty())
    {
        return Err(CompareError::InvalidOption(format!(
            "empty channel pattern `{p}`"
        )));
    }
    Ok(())
}

/// Restricts both recordings to their overlap and the chosen channels, smooths where asked and
/// interpolates B onto A's times.
pub fn align(
    a: &Recording,
    b: &Recording,
    opts: &CompareOptions,
) -> Result<Alignment, CompareError> {
    check_options(opts)?;
    a.validate("A")
        .map_err(|source| CompareError::BadRecording { which: "A", source })?;
    b.validate("B")
        .map_err(|source| CompareError::BadRecording { which: "B", source })?;
    let only_in = |x: &Recording, y: &Recording| -> Vec<String> {
        x.names
            .iter()
            .filter(|n| !y.names.contains(n))
            .cloned()
            .collect()
    };
    let selected = select_channels(a, b, opts)?;
    let w = window(a, b)?;
    let t = a.t[w.a.clone()].to_vec();
    let b_t = b.t[w.b.clone()].to_vec();
    let channels = selected
        .into_iter()
        .map(|name| {
            let smoothing_s = (opts.smooth_width_s > 0.0
                && opts
                    .smooth_channels
                    .iter()
                    .any(|p| p != "none" && matches_pattern(p, name)))
            .then_some(opts.smooth_width_s);
            let prep = |r: &Recording| -> Vec<f64> {
                let col = r.channel(name).unwrap_or_default();
                match smoothing_s {
                    Some(w) => moving_average(&r.t, col, w),
                    None => col.to_vec(),
                }
            };
            let a_full = prep(a);
            let b_full = prep(b);
            let b_own = b_full[w.b.clone()].to_vec();
            AlignedChannel {
                name: name.clone(),
                a: a_full[w.a.clone()].to_vec(),
                b: interpolate(&b_t, &b_own, &t),
                b_own,
                smoothing_s,
            }
        })
        .collect();

    Ok(Alignment {
        overlap: Overlap {
            t_start: w.lo,
            t_end: w.hi,
            samples: t.len(),
        },
        t,
        b_t,
        channels,
        only_in_a: only_in(a, b),
        only_in_b: only_in(b, a),
    })
}

/// The channels both recordings have that `opts.channels` picks (all of them by default); a
/// pattern that matches no common channel is an error.
fn select_channels<'r>(
    a: &'r Recording,
    b: &Recording,
    opts: &CompareOptions,
) -> Result<Vec<&'r String>, CompareError> {
    let common: Vec<&String> = a.names.iter().filter(|n| b.names.contains(n)).collect();
    let selected: Vec<&String> = match &opts.channels {
        None => common,
        Some(patterns) => {
            for p in patterns {
                let in_a = a.names.iter().any(|n| matches_pattern(p, n));
                let in_b = b.names.iter().any(|n| matches_pattern(p, n));
                let in_both = common.iter().any(|n| matches_pattern(p, n));
                if !in_both {
                    return Err(CompareError::UnknownChannel {
                        pattern: p.clone(),
                        missing_in: match (in_a, in_b) {
                            (true, false) => "B",
                            (false, true) => "A",
                            _ => "either recording",
                        },
                    });
                }
            }
            common
                .into_iter()
                .filter(|n| patterns.iter().any(|p| matches_pattern(p, n)))
                .collect()
        }
    };
    if selected.is_empty() {
        return Err(CompareError::NoCommonChannels {
            a: a.names.join(", "),
            b: b.names.join(", "),
        });
    }
    Ok(selected)
}

/// The overlap of two recordings: its time span, A's samples inside it, and B's samples
/// bracketing those.
struct Window {
    lo: f64,
    hi: f64,
    a: std::ops::Range<usize>,
    b: std::ops::Range<usize>,
}

/// The overlap of two validated (non-empty) recordings, of at least two samples of A.
fn window(a: &Recording, b: &Recording) -> Result<Window, CompareError> {
    let (a0, a1) = (a.t[0], a.t[a.t.len() - 1]);
    let (b0, b1) = (b.t[0], b.t[b.t.len() - 1]);
    let (lo, hi) = (a0.max(b0), a1.min(b1));
    let i0 = a.t.partition_point(|&t| t < lo);
    let i1 = a.t.partition_point(|&t| t <= hi);
    if i1 < i0 + 2 {
        return Err(CompareError::NoOverlap {
            a_start: a0,
            a_end: a1,
            b_start: b0,
            b_end: b1,
        });
    }
    let (first, last) = (a.t[i0], a.t[i1 - 1]);
    let j0 = b.t.partition_point(|&x| x <= first).saturating_sub(1);
    let j1 = (b.t.partition_point(|&x| x < last) + 1).min(b.t.len());
    Ok(Window {
        lo,
        hi,
        a: i0..i1,
        b: j0..j1,
    })
}

/// Compares B against A channel by channel; see the [module](self) for the definitions.
pub fn compare(
    a: &Recording,
    b: &Recording,
    opts: &CompareOptions,
) -> Result<Report, CompareError> {
    let al = align(a, b, opts)?;
    Ok(score(&al, opts))
}

/// The figures of an [`Alignment`] made by [`align`] with the same `opts` (what [`compare`]
/// does after aligning; for a caller that also wants the aligned signals, e.g. to plot them).
pub fn score(al: &Alignment, opts: &CompareOptions) -> Report {
    let grid = DelayGrid::new(&al.t, opts.max_delay_s);
    let channels: Vec<ChannelReport> = al
        .channels
        .iter()
        .map(|ch| score_channel(al, ch, opts, grid.as_ref()))
        .collect();
    let mut worst: Option<usize> = None;
    for (i, c) in channels.iter().enumerate() {
        if let Some(p) = c.nrmse_pct {
            if worst
                .and_then(|w| channels[w].nrmse_pct)
                .is_none_or(|best| p > best)
            {
                worst = Some(i);
            }
        }
    }
    Report {
        channels,
        worst,
        only_in_a: al.only_in_a.clone(),
        only_in_b: al.only_in_b.clone(),
        overlap: al.overlap,
        delay_step_s: grid.map(|g| g.dt),
    }
}

fn score_channel(
    al: &Alignment,
    ch: &AlignedChannel,
    opts: &CompareOptions,
    grid: Option<&DelayGrid>,
) -> ChannelReport {
    let n = ch.a.len() as f64;
    let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut sum_d, mut sum_d2) = (0.0, 0.0);
    let (mut max_abs, mut max_abs_t) = (-1.0, al.t[0]);
    for ((&a, &b), &t) in ch.a.iter().zip(&ch.b).zip(&al.t) {
        min = min.min(a);
        max = max.max(a);
        let d = b - a;
        sum_d += d;
        sum_d2 += d * d;
        if d.abs() > max_abs {
            max_abs = d.abs();
            max_abs_t = t;
        }
    }
    let ptp = max - min;
    let rms = (sum_d2 / n).sqrt();
    let flat = ptp < opts.flat_below || ptp == 0.0;
    let delay = match grid {
        Some(g) if !flat => g.delay(&al.t, &ch.a, &al.b_t, &ch.b_own),
        _ => None,
    };
    ChannelReport {
        name: ch.name.clone(),
        nrmse_pct: (!flat).then(|| 100.0 * rms / ptp),
        peak_to_peak_a: ptp,
        rms_diff: rms,
        max_abs_diff: max_abs,
        max_abs_diff_t: max_abs_t,
        offset: sum_d / n,
        delay,
        smoothing_s: ch.smoothing_s,
    }
}

/// The uniform grid delays are searched on.
#[derive(Debug, Clone, PartialEq)]
struct DelayGrid {
    t: Vec<f64>,
    dt: f64,
    max_lag: usize,
}

impl DelayGrid {
    /// Most lags searched on either side of zero.
    const MAX_LAGS: f64 = 1000.0;

    fn new(t: &[f64], max_delay: f64) -> Option<Self> {
        if max_delay <= 0.0 || t.len() < 3 {
            return None;
        }
        let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        steps.sort_by(f64::total_cmp);
        let median = steps[steps.len() / 2];
        let (t0, t1) = (t[0], t[t.len() - 1]);
        // At most 1000 lags either side, and at most 4 grid points per sample of A (a file
        // with a few tightly spaced rows and a long gap must not ask for a huge grid).
        let dt = median
            .max(max_delay / Self::MAX_LAGS)
            .max((t1 - t0) / (4 * t.len()) as f64);
        let n = ((t1 - t0) / dt).floor() as usize + 1;
        let grid: Vec<f64> = (0..n).map(|k| t0 + k as f64 * dt).collect();
        let max_lag = ((max_delay / dt).round() as usize).min((n - 1) / 2);
        (max_lag >= 1).then_some(Self {
            t: grid,
            dt,
            max_lag,
        })
    }

    fn delay(&self, a_t: &[f64], a: &[f64], b_t: &[f64], b: &[f64]) -> Option<Delay> {
        let ga = interpolate(a_t, a, &self.t);
        let gb = interpolate(b_t, b, &self.t);
        let (k, frac, r) = best_lag(&ga, &gb, self.max_lag)?;
        // `+ 0.0` turns a -0 into 0.
        let seconds = (k as f64 + frac) * self.dt + 0.0;
        Some(Delay {
            seconds,
            // Rounding can put a perfect match a hair above 1.
            correlation: r.clamp(-1.0, 1.0),
            at_limit: k.unsigned_abs() == self.max_lag,
        })
    }
}

/// The lag k in `-max_lag..=max_lag` maximising the Pearson correlation of `a[i]` with
/// `b[i + k]`, the parabolic sub-sample refinement of it (in `[-0.5, 0.5]`, 0 on the window's
/// edge) and the correlation at k. `None` when no lag has a defined correlation (a flat signal).
fn best_lag(a: &[f64], b: &[f64], max_lag: usize) -> Option<(isize, f64, f64)> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    // Remove the global means first so the running sums below do not cancel.
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (ma, mb) = (mean(&a[..n]), mean(&b[..n]));
    let a: Vec<f64> = a[..n].iter().map(|v| v - ma).collect();
    let b: Vec<f64> = b[..n].iter().map(|v| v - mb).collect();
    let prefix = |x: &[f64], sq: bool| {
        let mut p = Vec::with_capacity(x.len() + 1);
        let mut s = 0.0;
        p.push(0.0);
        for v in x {
            s += if sq { v * v } else { *v };
            p.push(s);
        }
        p
    };
    let (pa, pa2, pb, pb2) = (
        prefix(&a, false),
        prefix(&a, true),
        prefix(&b, false),
        prefix(&b, true),
    );
    let max_lag = max_lag.min(n - 1) as isize;
    let corr = |k: isize| -> Option<f64> {
        // a[i] with b[i + k] for i in i0..i1.
        let i0 = (-k).max(0) as usize;
        let i1 = (n as isize - k.max(0)) as usize;
        let m = (i1 - i0) as f64;
        let (j0, j1) = ((i0 as isize + k) as usize, (i1 as isize + k) as usize);
        let sab = dot(&a[i0..i1], &b[j0..j1]);
        let (sa, sa2) = (pa[i1] - pa[i0], pa2[i1] - pa2[i0]);
        let (sb, sb2) = (pb[j1] - pb[j0], pb2[j1] - pb2[j0]);
        let den = (sa2 - sa * sa / m) * (sb2 - sb * sb / m);
        (den > 0.0 && den.is_finite()).then(|| (sab - sa * sb / m) / den.sqrt())
    };
    let r: Vec<Option<f64>> = (-max_lag..=max_lag).map(corr).collect();
    let at = |r: &[Option<f64>], k: isize| r[(k + max_lag) as usize];
    // Search 0, -1, 1, -2, 2, … so that ties go to the smallest lag.
    let mut best: Option<(isize, f64)> = None;
    for step in 0..=max_lag {
        for k in [-step, step] {
            if let Some(v) = at(&r, k) {
                if best.is_none_or(|(_, bv)| v > bv) {
                    best = Some((k, v));
                }
            }
            if step == 0 {
                break;
            }
        }
    }
    let (k, peak) = best?;
    let frac = if k.abs() < max_lag {
        match (at(&r, k - 1), at(&r, k + 1)) {
            (Some(l), Some(h)) => parabola_vertex(l, peak, h),
            _ => 0.0,
        }
    } else {
        0.0
    };
    Some((k, frac, peak))
}

/// Σ xᵢ·yᵢ with four running sums (a fixed order, so the result is the same on every run, and
/// the compiler can keep them in one vector register).
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut acc = [0.0_f64; 4];
    let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (p, q) in xc.zip(yc) {
        for k in 0..4 {
            acc[k] += p[k] * q[k];
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(p, q)| p * q).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Offset (in samples, clamped to ±0.5) of the vertex of the parabola through (−1, l), (0, c),
/// (1, h), for c a local maximum; 0 when the three points are collinear.
fn parabola_vertex(l: f64, c: f64, h: f64) -> f64 {
    let curvature = l - 2.0 * c + h;
    if curvature < 0.0 {
        (0.5 * (l - h) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// `v` (sampled at increasing `t`) linearly interpolated at the increasing times `at`, each
/// inside `[t₀, t_end]`; outside, the nearest end value. Exact at the sample times.
pub fn interpolate(t: &[f64], v: &[f64], at: &[f64]) -> Vec<f64> {
    let n = t.len().min(v.len());
    if n == 0 {
        return vec![0.0; at.len()];
    }
    let mut j = 0;
    at.iter()
        .map(|&x| {
            // Largest j with t[j] <= x (at is increasing, so j only moves forward).
            while j + 1 < n && t[j + 1] <= x {
                j += 1;
            }
            if x <= t[j] || j + 1 == n {
                v[j]
            } else {
                let f = (x - t[j]) / (t[j + 1] - t[j]);
                v[j] + (v[j + 1] - v[j]) * f
            }
        })
        .collect()
}

/// Centred moving average of width `w` (s) of the linear interpolant of `v` sampled at `t`:
/// the mean of the continuous signal over `[tᵢ − h, tᵢ + h]`, h = min(w/2, tᵢ − t₀, t_end − tᵢ).
pub fn moving_average(t: &[f64], v: &[f64], w: f64) -> Vec<f64> {
    let n = t.len().min(v.len());
    if n < 2 || w <= 0.0 {
        return v[..n].to_vec();
    }
    // integral[j] = ∫ from t₀ to t[j] of the interpolant (trapezoids are exact for it).
    let mut integral = Vec::with_capacity(n);
    integral.push(0.0);
    for j in 1..n {
        integral.push(integral[j - 1] + 0.5 * (v[j] + v[j - 1]) * (t[j] - t[j - 1]));
    }
    // ∫ from t₀ to x, with `seg` the segment x lies in (t[seg] <= x <= t[seg + 1]).
    let at = |x: f64, seg: usize| -> f64 {
        let s = seg.min(n - 2);
        let dx = x - t[s];
        let f = dx / (t[s + 1] - t[s]);
        let vx = v[s] + (v[s + 1] - v[s]) * f;
        integral[s] + 0.5 * (v[s] + vx) * dx
    };
    let (t0, t1) = (t[0], t[n - 1]);
    let (mut lo_seg, mut hi_seg) = (0, 0);
    (0..n)
        .map(|i| {
            let h = (0.5 * w).min(t[i] - t0).min(t1 - t[i]);
            if h <= 0.0 {
                return v[i];
            }
            let (lo, hi) = (t[i] - h, t[i] + h);
            while lo_seg + 2 < n && t[lo_seg + 1] <= lo {
                lo_seg += 1;
            }
            while hi_seg + 2 < n && t[hi_seg + 1] <= hi {
                hi_seg += 1;
            }
            (at(hi, hi_seg) - at(lo, lo_seg)) / (hi - lo)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_exact_at_samples_and_linear_between() {
        let t = [0.0, 1.0, 3.0];
        let v = [1.0, 3.0, -1.0];
        let at = [0.0, 0.5, 1.0, 2.0, 3.0];
        assert_eq!(interpolate(&t, &v, &at), [1.0, 2.0, 3.0, 1.0, -1.0]);
    }

    #[test]
    fn moving_average_keeps_lines_and_removes_chatter() {
        let t: Vec<f64> = (0..1000).map(|i| i as f64 * 1e-3).collect();
        // A straight line is its own centred average (inside and, shrinking, at the ends).
        let line: Vec<f64> = t.iter().map(|x| 3.0 * x - 1.0).collect();
        for (s, l) in moving_average(&t, &line, 0.01).iter().zip(&line) {
            assert!((s - l).abs() < 1e-12, "{s} vs {l}");
        }
        // ±10 alternating tick to tick averages out over 10 ms.
        let chatter: Vec<f64> = (0..1000)
            .map(|i| if i % 2 == 0 { 10.0 } else { -10.0 })
            .collect();
        let s = moving_average(&t, &chatter, 0.01);
        for &x in &s[5..995] {
            assert!(x.abs() < 1e-9, "{x}");
        }
        // Zero width changes nothing.
        assert_eq!(moving_average(&t, &chatter, 0.0), chatter);
    }

    #[test]
    fn moving_average_does_not_depend_on_the_sample_rate() {
        let f = |x: f64| (2.0 * std::f64::consts::PI * 3.0 * x).sin();
        let fine: Vec<f64> = (0..=1000).map(|i| i as f64 * 1e-3).collect();
        let coarse: Vec<f64> = (0..=100).map(|i| i as f64 * 1e-2).collect();
        let sf = moving_average(&fine, &fine.iter().map(|&x| f(x)).collect::<Vec<_>>(), 0.05);
        let sc = moving_average(
            &coarse,
            &coarse.iter().map(|&x| f(x)).collect::<Vec<_>>(),
            0.05,
        );
        // Exact mean of sin over ±25 ms is sin(ωt)·sin(ωh)/(ωh) = 0.9634·sin(ωt); the two
        // rates differ from it only by their interpolation error (ω²Δ²/8 ≈ 4e-3 at 100 Hz).
        let w = 2.0 * std::f64::consts::PI * 3.0;
        let gain = (w * 0.025).sin() / (w * 0.025);
        for (i, &x) in coarse.iter().enumerate().skip(3).take(94) {
            assert!((sc[i] - gain * f(x)).abs() < 5e-3, "{}", sc[i]);
            assert!((sf[i * 10] - gain * f(x)).abs() < 1e-4, "{}", sf[i * 10]);
        }
    }

    #[test]
    fn parabola_vertex_finds_the_peak() {
        // y = -(x - 0.3)^2 at -1, 0, 1.
        let y = |x: f64| -(x - 0.3) * (x - 0.3);
        assert!((parabola_vertex(y(-1.0), y(0.0), y(1.0)) - 0.3).abs() < 1e-12);
        assert_eq!(parabola_vertex(1.0, 1.0, 1.0), 0.0);
    }

    #[test]
    fn best_lag_of_a_shifted_signal() {
        let s = |i: usize| ((i as f64) * 0.05).sin() + 0.3 * ((i as f64) * 0.13).cos();
        let a: Vec<f64> = (0..2000).map(|i| s(i + 100)).collect();
        // b[i] = a[i - 7]: b lags a by 7 samples.
        let b: Vec<f64> = (0..2000).map(|i| s(i + 93)).collect();
        let (k, frac, r) = best_lag(&a, &b, 50).unwrap();
        assert_eq!(k, 7);
        // The neighbours' correlations cover slightly different stretches of the signal, which
        // moves the parabola's vertex by a few 1e-5 samples.
        assert!(frac.abs() < 1e-3 && (r - 1.0).abs() < 1e-12, "{frac} {r}");
        let (k, ..) = best_lag(&b, &a, 50).unwrap();
        assert_eq!(k, -7);
        assert!(best_lag(&a, &vec![2.0; 2000], 50).is_none());
    }

    #[test]
    fn a_long_gap_does_not_blow_up_the_delay_grid() {
        let t = [0.0, 1e-9, 2e-9, 3e-9, 1e9];
        let g = DelayGrid::new(&t, 0.5);
        assert!(g.is_none_or(|g| g.t.len() <= 4 * t.len() + 1));
    }

    #[test]
    fn dot_product() {
        let x: Vec<f64> = (0..11).map(f64::from).collect();
        assert_eq!(dot(&x, &x), 385.0);
        assert_eq!(dot(&x[..3], &x[..3]), 5.0);
        assert_eq!(dot(&[], &[]), 0.0);
    }

    #[test]
    fn patterns() {
        assert!(matches_pattern("*", "x"));
        assert!(matches_pattern("tau*", "tau3"));
        assert!(!matches_pattern("tau*", "theta1"));
        assert!(matches_pattern("z", "z"));
        assert!(!matches_pattern("z", "zz"));
    }
}
