//! The scores of a cue run, per axis and overall, for one machine (simulated or ideal): how far
//! what the rider perceives on the platform is from what they would perceive in the vehicle.
//!
//! Per axis (surge, sway, heave: otolith output less rest, m/s²; roll, pitch, yaw: canal output,
//! rad/s), over every tick:
//!
//! - `rms`: the RMS of perceived delivered − perceived vehicle;
//! - `corr`: their correlation coefficient (NaN where either is constant);
//! - `delay`: the lag of the delivered behind the vehicle's that maximises their
//!   cross-correlation, searched over 0..=1 s on the signals taken every 10 ms, refined by a
//!   parabola through the peak, s; **none** ("no delay found") where the largest value is at
//!   the window's far edge (the cross-correlation still rising at 1 s: the peak, if there is
//!   one, lies beyond the window, and the edge is not a delay), where the correlation
//!   coefficient at the peak is below [`DELAY_MIN_CORR`] (no delayed copy of the vehicle's
//!   motion in the delivered), or where either signal is constant;
//! - `false`: the % of ticks both are above the axis's threshold with opposite signs (a cue
//!   the wrong way: the SimHub complaint of a motion "from 0° to −3°");
//! - `missing`: the % of ticks the vehicle's is above the threshold and the delivered not.
//!
//! Overall: the % of ticks with a false (or missing) cue on any axis, and the machine's
//! workspace used (the peak actuator excursion from home ÷ the travel on that side, %), the
//! ticks its commanded pose was out of reach (held at the last reachable one) and, simulated
//! only, the ticks an actuator was limited (torque, speed, end stop).

/// Axis names in the order of the perceived channels.
pub const AXES: [&str; 6] = ["surge", "sway", "heave", "roll", "pitch", "yaw"];

/// The delay's search: signals every this many seconds …
pub const DELAY_STEP_S: f64 = 0.01;
/// … lags 0..=this.
pub const DELAY_MAX_S: f64 = 1.0;
/// The smallest correlation coefficient at the cross-correlation's peak (the peak over both
/// signals' standard deviations) that is a delay: below it the vehicle's motion, delayed,
/// explains under 4 % (ρ²) of the delivered motion's variance, and the peak is not told from
/// the wiggles of two unrelated signals.
pub const DELAY_MIN_CORR: f64 = 0.2;

/// What a summary's cell reads where a score has no value (a delay not found).
pub const NONE: &str = "none";

#[derive(Debug, Clone, Default)]
struct Axis {
    n: u64,
    sum_sq_err: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    syy: f64,
    sxy: f64,
    false_ticks: u64,
    missing_ticks: u64,
}

/// Accumulates one machine's scores tick by tick.
#[derive(Debug, Clone)]
pub struct Scorer {
    thresholds: [f64; 6],
    axes: [Axis; 6],
    /// Ticks between two samples of the delay's series, and that in seconds.
    every: u64,
    step_s: f64,
    vehicle: Vec<[f64; 6]>,
    delivered: Vec<[f64; 6]>,
    ticks: u64,
    false_any: u64,
    missing_any: u64,
    workspace: f64,
    unreachable: u64,
    machine_limited: u64,
}

/// One axis's scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisScore {
    pub rms: f64,
    pub corr: f64,
    /// None: no delay found (see the module's doc).
    pub delay_s: Option<f64>,
    pub false_pct: f64,
    pub missing_pct: f64,
}

/// One machine's scores.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    pub axes: [AxisScore; 6],
    pub false_pct: f64,
    pub missing_pct: f64,
    pub workspace_pct: f64,
    pub unreachable_ticks: u64,
    pub machine_limited_ticks: u64,
}

fn pct(n: u64, of: u64) -> f64 {
    if of == 0 {
        0.0
    } else {
        100.0 * n as f64 / of as f64
    }
}

impl Scorer {
    pub fn new(thresholds: [f64; 6], rate_hz: f64) -> Scorer {
        let every = ((DELAY_STEP_S * rate_hz).round() as u64).max(1);
        Scorer {
            thresholds,
            axes: Default::default(),
            every,
            step_s: every as f64 / rate_hz,
            vehicle: Vec::new(),
            delivered: Vec::new(),
            ticks: 0,
            false_any: 0,
            missing_any: 0,
            workspace: 0.0,
            unreachable: 0,
            machine_limited: 0,
        }
    }

    /// One tick's perceived values of the vehicle (`v`) and of the delivered motion (`d`).
    pub fn add(&mut self, v: &[f64; 6], d: &[f64; 6]) {
        let (mut any_false, mut any_missing) = (false, false);
        for i in 0..6 {
            let a = &mut self.axes[i];
            let (x, y) = (v[i], d[i]);
            a.n += 1;
            a.sum_sq_err += (y - x) * (y - x);
            a.sx += x;
            a.sy += y;
            a.sxx += x * x;
            a.syy += y * y;
            a.sxy += x * y;
            let th = self.thresholds[i];
            let felt_v = x.abs() > th;
            let felt_d = y.abs() > th;
            if felt_v && felt_d && x.signum() != y.signum() {
                a.false_ticks += 1;
                any_false = true;
            }
            if felt_v && !felt_d {
                a.missing_ticks += 1;
                any_missing = true;
            }
        }
        self.false_any += u64::from(any_false);
        self.missing_any += u64::from(any_missing);
        if self.ticks % self.every == 0 {
            self.vehicle.push(*v);
            self.delivered.push(*d);
        }
        self.ticks += 1;
    }

    /// The machine's state of one tick: its workspace used (fraction), whether the commanded
    /// pose was out of reach and whether an actuator was limited.
    pub fn machine(&mut self, workspace: f64, unreachable: bool, limited: bool) {
        self.workspace = self.workspace.max(workspace);
        self.unreachable += u64::from(unreachable);
        self.machine_limited += u64::from(limited);
    }

    pub fn finish(&self) -> Scores {
        let axes = std::array::from_fn(|i| {
            let a = &self.axes[i];
            let n = a.n.max(1) as f64;
            let cov = a.sxy / n - (a.sx / n) * (a.sy / n);
            let vx = a.sxx / n - (a.sx / n).powi(2);
            let vy = a.syy / n - (a.sy / n).powi(2);
            // The product of the two standard deviations; NaN where either is constant.
            let scale = if vx > 1e-300 && vy > 1e-300 {
                (vx * vy).sqrt()
            } else {
                f64::NAN
            };
            AxisScore {
                rms: (a.sum_sq_err / n).sqrt(),
                corr: (cov / scale).clamp(-1.0, 1.0),
                delay_s: delay(&self.vehicle, &self.delivered, i, self.step_s, scale),
                false_pct: pct(a.false_ticks, a.n),
                missing_pct: pct(a.missing_ticks, a.n),
            }
        });
        Scores {
            axes,
            false_pct: pct(self.false_any, self.ticks),
            missing_pct: pct(self.missing_any, self.ticks),
            workspace_pct: 100.0 * self.workspace,
            unreachable_ticks: self.unreachable,
            machine_limited_ticks: self.machine_limited,
        }
    }
}

/// The lag of `d` behind `v` on axis `i` (series sampled every `step_s`) that maximises their
/// cross-correlation (means removed) over 0..=[`DELAY_MAX_S`], refined by a parabola; `None`
/// where either is constant, where the largest value is at the window's far edge or where
/// the correlation coefficient there (against `scale`, the product of the two signals'
/// standard deviations over every tick, as for `corr`) is below [`DELAY_MIN_CORR`].
fn delay(v: &[[f64; 6]], d: &[[f64; 6]], i: usize, step_s: f64, scale: f64) -> Option<f64> {
    let n = v.len().min(d.len());
    if n < 3 {
        return None;
    }
    let mean = |s: &[[f64; 6]]| s[..n].iter().map(|r| r[i]).sum::<f64>() / n as f64;
    let (mv, md) = (mean(v), mean(d));
    let max_lag = ((DELAY_MAX_S / step_s).round() as usize).min(n - 2);
    let xc: Vec<f64> = (0..=max_lag)
        .map(|lag| {
            let m = n - lag;
            (0..m)
                .map(|t| (v[t][i] - mv) * (d[t + lag][i] - md))
                .sum::<f64>()
                / m as f64
        })
        .collect();
    let (best, peak) = xc
        .iter()
        .copied()
        .enumerate()
        .fold(
            (0, f64::NEG_INFINITY),
            |b, (k, x)| if x > b.1 { (k, x) } else { b },
        );
    let strong = peak / scale >= DELAY_MIN_CORR;
    if !(peak.is_finite() && strong) || best == max_lag {
        return None;
    }
    let mut lag = best as f64;
    if best > 0 {
        let (a, b, c) = (xc[best - 1], xc[best], xc[best + 1]);
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            lag += 0.5 * (a - c) / den;
        }
    }
    Some(lag * step_s)
}

/// A summary's cell of a score: its shortest round-trip number, or [`NONE`].
pub fn cell(x: Option<f64>) -> String {
    x.map_or_else(|| NONE.to_string(), |x| x.to_string())
}

impl Scores {
    /// The scores as named columns (what `vmp sweep` writes and `vmp cue` prints): overall
    /// first, then per axis; `prefix` says the machine (`cue_` simulated, `ideal_` ideal).
    /// `None`: no value (a delay not found; its cell is [`NONE`], see [`cell`]).
    pub fn columns(&self, prefix: &str) -> Vec<(String, Option<f64>)> {
        let mut out = vec![
            (format!("{prefix}false_pct"), Some(self.false_pct)),
            (format!("{prefix}missing_pct"), Some(self.missing_pct)),
            (format!("{prefix}workspace_pct"), Some(self.workspace_pct)),
            (
                format!("{prefix}unreachable_ticks"),
                Some(self.unreachable_ticks as f64),
            ),
        ];
        for (name, a) in AXES.iter().zip(&self.axes) {
            out.push((format!("{prefix}{name}_rms"), Some(a.rms)));
            out.push((format!("{prefix}{name}_corr"), Some(a.corr)));
            out.push((format!("{prefix}{name}_delay_s"), a.delay_s));
            out.push((format!("{prefix}{name}_false_pct"), Some(a.false_pct)));
            out.push((format!("{prefix}{name}_missing_pct"), Some(a.missing_pct)));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic random signal at 100 Hz through a first-order low-pass of time
    /// constant `tau` s (its autocorrelation falls off as e^(−|lag|/tau)).
    fn noise(seed: u64, n: usize, tau: f64) -> Vec<f64> {
        let mut x = seed;
        let a = (-0.01 / tau).exp();
        let mut y = 0.0;
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let u = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                y = a * y + (1.0 - a) * u;
                y
            })
            .collect()
    }

    /// The surge delay the scorer finds for `d` against `v` (both at 100 Hz).
    fn surge_delay(v: &[f64], d: &[f64]) -> Option<f64> {
        let mut s = Scorer::new([0.1; 6], 100.0);
        for (x, y) in v.iter().zip(d) {
            s.add(
                &[*x, 0.0, 0.0, 0.0, 0.0, 0.0],
                &[*y, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
        }
        s.finish().axes[0].delay_s
    }

    #[test]
    fn a_delayed_copy_gives_its_delay() {
        let v = noise(1, 12_000, 0.5);
        for lag in [0usize, 7, 25, 60] {
            let d: Vec<f64> = (0..v.len()).map(|t| v[t.saturating_sub(lag)]).collect();
            let got = surge_delay(&v, &d).expect("a delay");
            assert!(
                (got - lag as f64 * 0.01).abs() < 0.002,
                "delayed {lag} samples: {got} s"
            );
        }
    }

    #[test]
    fn an_uncorrelated_signal_or_a_peak_beyond_the_window_gives_none() {
        let v = noise(1, 12_000, 0.5);
        let other = noise(99, 12_000, 0.5);
        assert_eq!(surge_delay(&v, &other), None, "an unrelated signal");
        // Delayed by 1.5 s: the cross-correlation rises all through 0..1 s, its largest value
        // the window's edge, which is not a delay.
        let late: Vec<f64> = (0..v.len()).map(|t| v[t.saturating_sub(150)]).collect();
        assert_eq!(surge_delay(&v, &late), None, "a peak beyond the window");
        // The same copy 0.9 s late is inside: found.
        let inside: Vec<f64> = (0..v.len()).map(|t| v[t.saturating_sub(90)]).collect();
        let got = surge_delay(&v, &inside).expect("a delay inside the window");
        assert!((got - 0.9).abs() < 0.002, "{got}");
        // A constant delivered signal: none, and its cell is the marker.
        assert_eq!(surge_delay(&v, &vec![0.3; v.len()]), None);
        assert_eq!(cell(None), NONE);
        assert_eq!(cell(Some(0.25)), "0.25");
    }
}
