//! Linear filters from their transfer functions, discretised exactly for a held input.
//!
//! A transfer function N(s) / D(s) (D of degree n ≤ [`MAX_ORDER`], N of degree ≤ n) is put in
//! controllable canonical form, ẋ = A x + B u, y = C x + D u, with x_{i+1} = s^i X and
//! X = U / D. Over one tick of length T with the input held, the state moves exactly by
//!
//! ```text
//! x[k+1] = e^{AT} x[k] + (∫₀ᵀ e^{Aτ} dτ) B u[k],
//! ```
//!
//! both read off one matrix exponential, exp([[A, B], [0, 0]]·T) = [[A_d, B_d], [0, 1]] (the
//! zero-order-hold equivalent; nalgebra's Padé exponential). A held input thus gives the
//! continuous filter's exact values at the ticks, whatever the tick length. Several outputs
//! over one denominator (a position, its velocity and its acceleration) share one state.

use nalgebra::{Complex, DMatrix};

/// The largest denominator degree.
pub const MAX_ORDER: usize = 4;

/// A polynomial in s, coefficients in ascending powers: `[a0, a1, a2]` is a0 + a1 s + a2 s².
pub type Poly = Vec<f64>;

/// The product of polynomials.
pub fn mul(a: &[f64], b: &[f64]) -> Poly {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// A polynomial's value at a complex s.
pub fn eval(p: &[f64], s: Complex<f64>) -> Complex<f64> {
    p.iter()
        .rev()
        .fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
}

/// A continuous transfer function N(s) / D(s).
#[derive(Debug, Clone, PartialEq)]
pub struct Tf {
    pub num: Poly,
    pub den: Poly,
}

impl Tf {
    pub fn new(num: Poly, den: Poly) -> Tf {
        Tf { num, den }
    }
    /// H(jω).
    pub fn at(&self, omega: f64) -> Complex<f64> {
        let s = Complex::new(0.0, omega);
        eval(&self.num, s) / eval(&self.den, s)
    }
    /// The product of two transfer functions.
    pub fn then(&self, other: &Tf) -> Tf {
        Tf::new(mul(&self.num, &other.num), mul(&self.den, &other.den))
    }
}

/// Why a filter cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("denominator of degree {0}: expected 1..={MAX_ORDER}")]
    Order(usize),
    #[error("numerator of degree {num} over a denominator of degree {den}: not proper")]
    Improper { num: usize, den: usize },
    #[error("a coefficient is not finite, or the leading one is 0")]
    Coefficients,
}

/// One output y = C x + D u of a [`Lti`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    c: [f64; MAX_ORDER],
    d: f64,
}

/// A discretised linear filter: its state and its one-tick transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Lti {
    n: usize,
    ad: [[f64; MAX_ORDER]; MAX_ORDER],
    bd: [f64; MAX_ORDER],
    x: [f64; MAX_ORDER],
    /// The monic denominator's coefficients a0..a(n−1).
    a: [f64; MAX_ORDER],
    lead: f64,
}

fn degree(p: &[f64]) -> usize {
    p.iter().rposition(|c| *c != 0.0).unwrap_or(0)
}

impl Lti {
    /// The filter 1 / `den`, at rest, stepped by `dt`; its outputs are made by
    /// [`Lti::output`].
    pub fn new(den: &[f64], dt: f64) -> Result<Lti, FilterError> {
        if den.iter().any(|c| !c.is_finite()) || !(dt.is_finite() && dt > 0.0) {
            return Err(FilterError::Coefficients);
        }
        let n = degree(den);
        if n == 0 || n > MAX_ORDER {
            return Err(FilterError::Order(n));
        }
        let lead = den[n];
        let mut a = [0.0; MAX_ORDER];
        for i in 0..n {
            a[i] = den[i] / lead;
        }
        // exp([[A, B], [0, 0]]·T), A the companion matrix, B = e_n.
        let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
        for i in 0..n - 1 {
            m[(i, i + 1)] = dt;
        }
        for j in 0..n {
            m[(n - 1, j)] = -a[j] * dt;
        }
        m[(n - 1, n)] = dt;
        let e = m.exp();
        let mut ad = [[0.0; MAX_ORDER]; MAX_ORDER];
        let mut bd = [0.0; MAX_ORDER];
        for i in 0..n {
            for j in 0..n {
                ad[i][j] = e[(i, j)];
            }
            bd[i] = e[(i, n)];
        }
        if ad.iter().flatten().chain(&bd).any(|x| !x.is_finite()) {
            return Err(FilterError::Coefficients);
        }
        Ok(Lti {
            n,
            ad,
            bd,
            x: [0.0; MAX_ORDER],
            a,
            lead,
        })
    }

    /// The output `num` / den (the denominator this filter was built with).
    pub fn output(&self, num: &[f64]) -> Result<Output, FilterError> {
        if num.iter().any(|c| !c.is_finite()) {
            return Err(FilterError::Coefficients);
        }
        let m = degree(num);
        if m > self.n {
            return Err(FilterError::Improper {
                num: m,
                den: self.n,
            });
        }
        let b = |i: usize| num.get(i).copied().unwrap_or(0.0) / self.lead;
        let d = b(self.n);
        let mut c = [0.0; MAX_ORDER];
        for i in 0..self.n {
            c[i] = b(i) - d * self.a[i];
        }
        Ok(Output { c, d })
    }

    /// The value of `out` now, with input `u` held from now.
    pub fn value(&self, out: &Output, u: f64) -> f64 {
        let mut y = out.d * u;
        for i in 0..self.n {
            y += out.c[i] * self.x[i];
        }
        y
    }

    /// Advance one tick with `u` held over it.
    pub fn step(&mut self, u: f64) {
        let mut next = [0.0; MAX_ORDER];
        for i in 0..self.n {
            let mut v = self.bd[i] * u;
            for j in 0..self.n {
                v += self.ad[i][j] * self.x[j];
            }
            next[i] = v;
        }
        self.x = next;
    }
}

/// A single-output filter: a [`Lti`] and its one output.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    lti: Lti,
    out: Output,
}

impl Filter {
    pub fn new(tf: &Tf, dt: f64) -> Result<Filter, FilterError> {
        let lti = Lti::new(&tf.den, dt)?;
        let out = lti.output(&tf.num)?;
        Ok(Filter { lti, out })
    }
    /// The output at this tick for the input `u` held from it, then one tick on.
    pub fn step(&mut self, u: f64) -> f64 {
        let y = self.output(u);
        self.advance(u);
        y
    }
    /// The output now, with the input `u` now (the state does not move).
    pub fn output(&self, u: f64) -> f64 {
        self.lti.value(&self.out, u)
    }
    /// One tick on with `u` held over it.
    pub fn advance(&mut self, u: f64) {
        self.lti.step(u);
    }
}

/// s / (s + ω): the first-order high-pass.
pub fn high_pass_1(omega: f64) -> Tf {
    Tf::new(vec![0.0, 1.0], vec![omega, 1.0])
}

/// s² / (s² + 2ζωs + ω²): the second-order high-pass.
pub fn high_pass_2(omega: f64, zeta: f64) -> Tf {
    Tf::new(vec![0.0, 0.0, 1.0], second_order(omega, zeta))
}

/// ω² / (s² + 2ζωs + ω²): the second-order low-pass.
pub fn low_pass_2(omega: f64, zeta: f64) -> Tf {
    Tf::new(vec![omega * omega], second_order(omega, zeta))
}

/// s² + 2ζωs + ω².
pub fn second_order(omega: f64, zeta: f64) -> Poly {
    vec![omega * omega, 2.0 * zeta * omega, 1.0]
}

/// The washout's translational high-pass, s³ / ((s² + 2ζωs + ω²)(s + ω_b)): a second-order
/// high-pass and a first-order one of the return break ω_b (ω_b = 0: the second order alone).
pub fn translational(omega: f64, zeta: f64, omega_b: f64) -> Tf {
    if omega_b > 0.0 {
        high_pass_2(omega, zeta).then(&high_pass_1(omega_b))
    } else {
        high_pass_2(omega, zeta)
    }
}

/// The rotational high-pass of a channel: first or second order.
pub fn rotational(order: u32, omega: f64, zeta: f64) -> Tf {
    if order == 2 {
        high_pass_2(omega, zeta)
    } else {
        high_pass_1(omega)
    }
}

/// The semicircular canals (Telban & Cardullo 2005): perceived over actual angular velocity,
/// τ_a τ_L s² / ((τ_a s + 1)(τ_L s + 1)(τ_S s + 1)).
pub fn canals(long: f64, short: f64, adaptation: f64) -> Tf {
    Tf::new(
        vec![0.0, 0.0, adaptation * long],
        mul(&mul(&[1.0, adaptation], &[1.0, long]), &[1.0, short]),
    )
}

/// The otoliths (Young & Meiry 1968): perceived over actual specific force,
/// K (τ_a s + 1) / ((τ_L s + 1)(τ_S s + 1)).
pub fn otoliths(gain: f64, lead: f64, long: f64, short: f64) -> Tf {
    Tf::new(vec![gain, gain * lead], mul(&[1.0, long], &[1.0, short]))
}

/// The sinusoid at ω (rad/s) that best fits samples `y` at times `t`, as a phasor: a + jb for
/// a·sin(ωt) + b·cos(ωt), i.e. amplitude |·| and phase arg(·) against sin(ωt). A constant and a
/// linear drift are fitted beside it (least squares), so a window need not hold whole periods.
/// None for fewer than 4 samples or a singular fit.
pub fn sine_fit(t: &[f64], y: &[f64], omega: f64) -> Option<Complex<f64>> {
    use nalgebra::{Matrix4, Vector4};
    if t.len() < 4 || t.len() != y.len() {
        return None;
    }
    // Time from the window's middle keeps the drift column small.
    let mid = 0.5 * (t[0] + t[t.len() - 1]);
    let mut m = Matrix4::<f64>::zeros();
    let mut r = Vector4::<f64>::zeros();
    for (&ti, &yi) in t.iter().zip(y) {
        let (s, c) = (omega * ti).sin_cos();
        let row = Vector4::new(s, c, 1.0, ti - mid);
        m += row * row.transpose();
        r += row * yi;
    }
    let x = m.lu().solve(&r)?;
    Some(Complex::new(x[0], x[1]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_step_gives_the_continuous_step_response_at_every_tick() {
        // s / (s + 2): the step response is e^{−2t}, exactly at the ticks of any length.
        for dt in [1e-3, 0.01, 0.3] {
            let mut f = Filter::new(&high_pass_1(2.0), dt).unwrap();
            for k in 0..50 {
                let t = k as f64 * dt;
                let y = f.step(1.0);
                assert!((y - (-2.0 * t).exp()).abs() < 1e-12, "dt {dt} t {t}: {y}");
            }
        }
    }

    #[test]
    fn improper_and_empty_filters_are_refused() {
        assert_eq!(
            Filter::new(&Tf::new(vec![0.0, 0.0, 1.0], vec![1.0, 1.0]), 0.001),
            Err(FilterError::Improper { num: 2, den: 1 })
        );
        assert_eq!(
            Filter::new(&Tf::new(vec![1.0], vec![1.0]), 0.001),
            Err(FilterError::Order(0))
        );
        assert_eq!(
            Filter::new(&high_pass_1(f64::NAN), 0.001),
            Err(FilterError::Coefficients)
        );
    }

    /// The response of `tf` to a held step, tick by tick.
    fn step_response(tf: &Tf, dt: f64, n: usize) -> Vec<f64> {
        let mut f = Filter::new(tf, dt).unwrap();
        (0..n).map(|_| f.step(1.0)).collect()
    }

    fn assert_step(tf: &Tf, dt: f64, analytic: impl Fn(f64) -> f64) {
        for (k, y) in step_response(tf, dt, 4000).into_iter().enumerate() {
            let t = k as f64 * dt;
            let want = analytic(t);
            assert!(
                (y - want).abs() < 1e-9,
                "{tf:?} at t = {t}: {y} against {want}"
            );
        }
    }

    #[test]
    fn each_washout_filter_has_its_analytic_step_response() {
        let dt = 0.002;
        let (w, b) = (2.5, 0.3);
        // s² / (s + ω)²: (1 − ωt) e^{−ωt}.
        assert_step(&high_pass_2(w, 1.0), dt, |t| (1.0 - w * t) * (-w * t).exp());
        // ζ = 0.5: e^{−ζωt} (cos ω_d t − ζ / √(1 − ζ²) sin ω_d t).
        let z: f64 = 0.5;
        let wd = w * (1.0 - z * z).sqrt();
        assert_step(&high_pass_2(w, z), dt, |t| {
            (-z * w * t).exp() * ((wd * t).cos() - z / (1.0 - z * z).sqrt() * (wd * t).sin())
        });
        // ω² / (s + ω)²: 1 − (1 + ωt) e^{−ωt}.
        assert_step(&low_pass_2(w, 1.0), dt, |t| {
            1.0 - (1.0 + w * t) * (-w * t).exp()
        });
        // The translational filter over s²: 1 / ((s + ω)²(s + b)), by partial fractions
        // A e^{−bt} − A e^{−ωt} + C t e^{−ωt}, A = 1 / (ω − b)², C = 1 / (b − ω): the position
        // of a held unit acceleration, which returns to 0.
        let tr = translational(w, 1.0, b);
        let pos = Tf::new(tr.num[2..].to_vec(), tr.den.clone());
        let (a, c) = (1.0 / (w - b).powi(2), 1.0 / (b - w));
        assert_step(&pos, dt, |t| {
            a * (-b * t).exp() - a * (-w * t).exp() + c * t * (-w * t).exp()
        });
    }

    /// Gain and phase of a filter driven by a sinusoid, fitted after the transient: the state
    /// driven by the value at each tick's middle held over the tick (so that the hold adds no
    /// delay), the output's direct part by the value at the tick.
    fn measured(tf: &Tf, omega: f64, dt: f64) -> Complex<f64> {
        let mut f = Filter::new(tf, dt).unwrap();
        let period = TAU / omega;
        let settle = 60.0f64.max(3.0 * period);
        let n = ((settle + 4.0 * period) / dt) as usize;
        let (mut ts, mut ys) = (Vec::new(), Vec::new());
        for k in 0..n {
            let t = k as f64 * dt;
            let y = f.output((omega * t).sin());
            f.advance((omega * (t + 0.5 * dt)).sin());
            if t >= settle {
                ts.push(t);
                ys.push(y);
            }
        }
        sine_fit(&ts, &ys, omega).unwrap()
    }

    use std::f64::consts::TAU;

    #[test]
    fn each_filter_has_its_analytic_frequency_response() {
        let dt = 0.001;
        let filters = [
            high_pass_1(1.0),
            high_pass_2(2.5, 0.7),
            low_pass_2(5.0, 1.0),
            translational(2.5, 1.0, 0.3),
            canals(5.73, 0.005, 80.0),
            otoliths(0.4, 13.2, 5.33, 0.66),
        ];
        for tf in &filters {
            for omega in [0.1, 0.4, 1.585, 6.31, 15.85] {
                let want = tf.at(omega);
                let got = measured(tf, omega, dt);
                let gain = got.norm() / want.norm();
                let phase = (got / want).arg().to_degrees();
                assert!(
                    (gain - 1.0).abs() < 2e-3 && phase.abs() < 0.05,
                    "{tf:?} at {omega} rad/s: gain ratio {gain}, phase {phase}°"
                );
            }
        }
    }
}
