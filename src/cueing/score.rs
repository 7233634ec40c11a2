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
//!   parabola through the peak, s;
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
    pub delay_s: f64,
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
            let corr = if vx > 1e-300 && vy > 1e-300 {
                (cov / (vx * vy).sqrt()).clamp(-1.0, 1.0)
            } else {
                f64::NAN
            };
            AxisScore {
                rms: (a.sum_sq_err / n).sqrt(),
                corr,
                delay_s: delay(&self.vehicle, &self.delivered, i, self.step_s),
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
/// cross-correlation (means removed) over 0..=[`DELAY_MAX_S`], refined by a parabola; NaN
/// where either is constant.
fn delay(v: &[[f64; 6]], d: &[[f64; 6]], i: usize, step_s: f64) -> f64 {
    let n = v.len().min(d.len());
    if n < 3 {
        return f64::NAN;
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
    if !(peak.is_finite() && peak > 0.0) {
        return f64::NAN;
    }
    let mut lag = best as f64;
    if best > 0 && best < max_lag {
        let (a, b, c) = (xc[best - 1], xc[best], xc[best + 1]);
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            lag += 0.5 * (a - c) / den;
        }
    }
    lag * step_s
}

impl Scores {
    /// The scores as named columns (what `vmp sweep` writes and `vmp cue` prints): overall
    /// first, then per axis; `prefix` says the machine (`cue_` simulated, `ideal_` ideal).
    pub fn columns(&self, prefix: &str) -> Vec<(String, f64)> {
        let mut out = vec![
            (format!("{prefix}false_pct"), self.false_pct),
            (format!("{prefix}missing_pct"), self.missing_pct),
            (format!("{prefix}workspace_pct"), self.workspace_pct),
            (
                format!("{prefix}unreachable_ticks"),
                self.unreachable_ticks as f64,
            ),
        ];
        for (name, a) in AXES.iter().zip(&self.axes) {
            out.push((format!("{prefix}{name}_rms"), a.rms));
            out.push((format!("{prefix}{name}_corr"), a.corr));
            out.push((format!("{prefix}{name}_delay_s"), a.delay_s));
            out.push((format!("{prefix}{name}_false_pct"), a.false_pct));
            out.push((format!("{prefix}{name}_missing_pct"), a.missing_pct));
        }
        out
    }
}
