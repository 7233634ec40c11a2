//! What a rider perceives: the semicircular canals for rotation and the otoliths for specific
//! force, one model per axis, and the thresholds below which a motion is not felt.
//!
//! - Canals (Telban & Cardullo 2005): ω̂ / ω = τ_a τ_L s² / ((τ_a s + 1)(τ_L s + 1)(τ_S s + 1)),
//!   τ_L = 5.73 s, τ_S = 0.005 s, τ_a = 80 s: unity gain between about 0.2 and 30 rad/s, a
//!   sustained rotation fades with τ_L and, adapted (τ_a), is then felt reversed.
//! - Otoliths (Young & Meiry 1968): f̂ / f = K (τ_a s + 1) / ((τ_L s + 1)(τ_S s + 1)),
//!   K = 0.4, τ_a = 13.2 s, τ_L = 5.33 s, τ_S = 0.66 s, applied to the specific force less its
//!   value at rest (the model is linear: the rest value only adds a constant).

use super::filter::{self, Filter, FilterError};
use crate::config::cueing::Perception;

/// The six perceived channels: surge, sway, heave specific force (less rest), roll, pitch, yaw
/// rate.
pub type Perceived = [f64; 6];

/// The perception models of the six axes.
#[derive(Debug, Clone)]
pub struct Perceiver {
    axes: [Filter; 6],
}

impl Perceiver {
    pub fn new(p: &Perception, dt: f64) -> Result<Perceiver, FilterError> {
        let oto = filter::otoliths(
            p.otolith_gain,
            p.otolith_lead_s,
            p.otolith_long_s,
            p.otolith_short_s,
        );
        let scc = filter::canals(p.canal_long_s, p.canal_short_s, p.canal_adaptation_s);
        let o = Filter::new(&oto, dt)?;
        let c = Filter::new(&scc, dt)?;
        Ok(Perceiver {
            axes: [o.clone(), o.clone(), o, c.clone(), c.clone(), c],
        })
    }

    /// The perceived values now of the specific force less rest `f` and the angular velocity
    /// `w`, held from now; then one tick on.
    pub fn step(&mut self, f: [f64; 3], w: [f64; 3]) -> Perceived {
        let input = [f[0], f[1], f[2], w[0], w[1], w[2]];
        let mut out = [0.0; 6];
        for i in 0..6 {
            out[i] = self.axes[i].step(input[i]);
        }
        out
    }
}

/// The thresholds of the six axes, in the order of [`Perceived`].
pub fn thresholds(p: &Perception) -> [f64; 6] {
    let [fx, fy, fz] = p.force_threshold;
    let [r, q, y] = p.rotation_threshold;
    [fx, fy, fz, r, q, y]
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn step(axis: usize, seconds: f64) -> Vec<f64> {
        let mut p = Perceiver::new(&Perception::default(), DT).unwrap();
        let (mut f, mut w) = ([0.0; 3], [0.0; 3]);
        if axis < 3 {
            f[axis] = 1.0;
        } else {
            w[axis - 3] = 1.0;
        }
        (0..(seconds / DT) as usize)
            .map(|_| p.step(f, w)[axis])
            .collect()
    }

    #[test]
    fn the_otoliths_follow_young_and_meirys_step_response() {
        // K (τa s + 1) / ((τL s + 1)(τS s + 1)) / s by partial fractions.
        let (k, ta, tl, ts) = (0.4, 13.2, 5.33, 0.66);
        let analytic = |t: f64| {
            k * (1.0
                - (tl - ta) / (tl - ts) * (-t / tl).exp()
                - (ta - ts) / (tl - ts) * (-t / ts).exp())
        };
        let y = step(0, 60.0);
        for (i, &v) in y.iter().enumerate() {
            let t = i as f64 * DT;
            assert!((v - analytic(t)).abs() < 1e-9, "t = {t}: {v}");
        }
        // The published shape: a sustained specific force is felt at about 80 % after about
        // 2 s (the short lag), then fades toward K = 0.4.
        let (peak_at, peak) =
            y.iter()
                .copied()
                .enumerate()
                .fold((0, 0.0), |b, (i, v)| if v > b.1 { (i, v) } else { b });
        assert!(peak > 0.75 && peak < 0.9, "peak {peak}");
        let peak_t = peak_at as f64 * DT;
        assert!((1.0..5.0).contains(&peak_t), "peak at {peak_t} s");
        assert!((y[y.len() - 1] - 0.4).abs() < 0.01, "{}", y[y.len() - 1]);
    }

    #[test]
    fn the_canals_follow_telban_and_cardullos_step_response() {
        // τa τL s / ((τa s + 1)(τL s + 1)(τS s + 1)): residues at the three poles.
        let (tl, ts, ta) = (5.73, 0.005, 80.0);
        let poles = [-1.0 / ta, -1.0 / tl, -1.0 / ts];
        let analytic = |t: f64| {
            (0..3)
                .map(|i| {
                    let others: f64 = (0..3)
                        .filter(|&j| j != i)
                        .map(|j| poles[i] - poles[j])
                        .product();
                    poles[i] / (ts * others) * (poles[i] * t).exp()
                })
                .sum::<f64>()
        };
        let y = step(4, 120.0);
        for (i, &v) in y.iter().enumerate() {
            let t = i as f64 * DT;
            assert!(
                (v - analytic(t)).abs() < 1e-9,
                "t = {t}: {v} vs {}",
                analytic(t)
            );
        }
        // The published shape: a step in rate is felt at once (within τS), fades with τL
        // (to about a third after 5.73 s) and, adapted, is felt the other way from about 20 s.
        let at = |t: f64| y[(t / DT) as usize];
        assert!(at(0.05) > 0.97, "{}", at(0.05));
        assert!((at(5.73) - 0.33).abs() < 0.03, "{}", at(5.73));
        assert!(at(40.0) < 0.0 && at(40.0) > -0.1, "{}", at(40.0));
    }

    #[test]
    fn the_thresholds_are_in_the_order_of_the_axes() {
        let t = thresholds(&Perception::default());
        assert_eq!(&t[..3], &[0.17, 0.17, 0.28]);
        assert!((t[4] - 3.6_f64.to_radians()).abs() < 1e-15);
    }
}
