//! The solver: Levenberg–Marquardt on the residual vector, with a central-difference Jacobian
//! whose 2p model runs go on the rayon pool together (with the residuals at the start: 2p + 1),
//! as a sweep's variants do, and two damped steps tried side by side each iteration: 2p + 2
//! runs an iteration, an even number, so that two cores share them evenly.
//!
//! The method (Marquardt's, with his scaling):
//!
//! 1. At u (the free parameters in units of their start value, u = 0 at the start), the
//!    residuals r and the Jacobian J, column j = (r(u + h·e_j) − r(u − h·e_j)) / 2h
//!    (h = [`FD_STEP`], large enough to stand above the encoder's quantisation; one-sided from
//!    u where a side is not a valid platform). A forward difference's error is of order h,
//!    and its noise that of one run's rounding over h: at a misfit near the encoder's floor it
//!    pointed each step off the valley of two correlated parameters (friction and inertia),
//!    and the search crawled along it (45 iterations on a 22 s recording).
//! 2. A step δ solves (JᵀJ + λ·diag(JᵀJ))·δ = −Jᵀr, for λ/10 and λ at once; the better of the
//!    two that lowers ‖r‖² is taken, and the next λ is its λ scaled by Nielsen's factor
//!    max(1/3, 1 − (2ρ − 1)³), ρ the gain over the one the local model predicted; when
//!    neither lowers it, λ grows 100-fold and the two are tried again.
//! 3. Converged when a step lowers ‖r‖² by less than [`RELATIVE_DECREASE`] of it with every
//!    |δ_j| < [`SMALL_STEP`], when a step is below [`TINY_STEP`], when the undamped
//!    (Gauss–Newton) step is below [`WITHIN_SIGMA`] of every parameter's 1-σ uncertainty
//!    (below), when ‖r‖² is 0
//!    to rounding (the model reproduces the recording), or when no step lowers it and either the
//!    Gauss–Newton model predicts less than [`PREDICTED_GAIN`] of it to gain (the misfit is
//!    at its floor: encoder quantisation, chatter, jitter), or less than the recording's
//!    rounding floor (the `floor` argument: what the encoder's counts alone put into ‖r‖²,
//!    [`super::model::Problem::rounding_floor`]; a gain below it is a change the recording's
//!    resolution cannot show, and at that level the misfit is a staircase in the parameters
//!    that no smooth local model follows), or the Gauss–Newton step is within every
//!    parameter's 1-σ uncertainty (a live recording's jitter: the data cannot tell the
//!    remaining step from where the search is). Not converged: the iteration limit, or no step
//!    lowers ‖r‖² while the local model points beyond the uncertainty. "Converged" thus means:
//!    no move the recording can tell apart from noise is left to make.
//!
//! Uncertainty: the covariance of the linearised least-squares problem at the solution,
//! s²·(JᵀJ)⁻¹ with s² = ‖r‖² / (m − p). It takes the samples as independent; a recording's
//! residuals are correlated in time, and the report scales it by their effective sample size
//! ([`super::verdict`]).

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// The central-difference step, in units of the start value (2 %: the difference of two runs
/// over 4 % of the value stands well above the encoder's rounding; the error of a central
/// difference is of order h², 4e-4 of the derivative's scale).
pub const FD_STEP: f64 = 2e-2;
/// Converged when a step gains less than this fraction of ‖r‖² …
pub const RELATIVE_DECREASE: f64 = 1e-6;
/// … with every |δ_j| below this (in units of the start value).
pub const SMALL_STEP: f64 = 1e-3;
/// Converged whatever the gain when every |δ_j| is below this (0.01 % of the start values:
/// near the misfit's floor, quantisation lets ever smaller steps gain a little forever).
pub const TINY_STEP: f64 = 1e-4;
/// Converged when no step lowers the misfit and the Gauss–Newton model predicts less than this
/// fraction of it to gain.
pub const PREDICTED_GAIN: f64 = 1e-3;
/// Converged when the Gauss–Newton step moves every parameter by less than this fraction of its
/// 1-σ uncertainty.
pub const WITHIN_SIGMA: f64 = 0.1;
/// The damping λ starts here, and the search gives up above [`MAX_LAMBDA`].
const START_LAMBDA: f64 = 1e-3;
const MAX_LAMBDA: f64 = 1e12;

/// How the search ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    Converged(String),
    NotConverged(String),
}

impl Status {
    pub fn converged(&self) -> bool {
        matches!(self, Status::Converged(_))
    }
}

/// The result of a search.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The solution, in solver units.
    pub u: Vec<f64>,
    /// ‖r‖² at the solution.
    pub cost: f64,
    pub iterations: usize,
    /// Model runs.
    pub evaluations: usize,
    pub status: Status,
    /// The Jacobian at the solution (m × p).
    pub jacobian: DMatrix<f64>,
}

/// A residual function: `None` where the parameters are not a valid platform or the run
/// failed.
pub trait Residuals: Sync {
    fn residuals(&self, u: &[f64]) -> Option<Vec<f64>>;
}

impl<F: Fn(&[f64]) -> Option<Vec<f64>> + Sync> Residuals for F {
    fn residuals(&self, u: &[f64]) -> Option<Vec<f64>> {
        self(u)
    }
}

fn cost(r: &[f64]) -> f64 {
    r.iter().map(|x| x * x).sum()
}

/// Evaluate several points at once, on the current rayon pool.
fn evaluate_all<R: Residuals>(f: &R, points: &[Vec<f64>]) -> Vec<Option<Vec<f64>>> {
    points.par_iter().map(|u| f.residuals(u)).collect()
}

/// The points a central-difference Jacobian at `u` is made of: u ± h·e_j for every j, the
/// + side first.
fn shifted(u: &[f64]) -> Vec<Vec<f64>> {
    [FD_STEP, -FD_STEP]
        .iter()
        .flat_map(|&h| {
            (0..u.len()).map(move |j| {
                let mut v = u.to_vec();
                v[j] += h;
                v
            })
        })
        .collect()
}

/// The Jacobian from the residuals at `sides` (as [`shifted`] lists them) and, where one side
/// did not run (not a valid platform), at the `centre`: column j =
/// (r(u + h·e_j) − r(u − h·e_j)) / 2h, or the one-sided difference from the centre; a column
/// neither side of which runs stays 0 (the parameter cannot move here). `m` rows.
fn columns(m: usize, centre: Option<&[f64]>, sides: &[Option<Vec<f64>>]) -> DMatrix<f64> {
    let p = sides.len() / 2;
    let ok = |k: usize| sides[k].as_deref().filter(|s| s.len() == m);
    let centre = centre.filter(|c| c.len() == m);
    let mut j = DMatrix::zeros(m, p);
    for col in 0..p {
        let (a, b, h) = match (ok(col), ok(p + col), centre) {
            (Some(plus), Some(minus), _) => (plus, minus, 2.0 * FD_STEP),
            (Some(plus), None, Some(c)) => (plus, c, FD_STEP),
            (None, Some(minus), Some(c)) => (c, minus, FD_STEP),
            _ => continue,
        };
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            j[(i, col)] = (x - y) / h;
        }
    }
    j
}

/// The Jacobian's runs around `centre`, side by side on the pool, the centre's with them
/// when `r` is `None` (else `r` is the residuals there); the residuals at the centre, the
/// Jacobian, the number of runs. The residuals at the centre are `None` when the model does
/// not run there.
fn jacobian_runs<R: Residuals>(
    f: &R,
    centre: &[f64],
    r: Option<&[f64]>,
) -> (Option<Vec<f64>>, DMatrix<f64>, usize) {
    let mut points = shifted(centre);
    if r.is_none() {
        points.insert(0, centre.to_vec());
    }
    let mut sides = evaluate_all(f, &points);
    let r = match r {
        Some(r) => Some(r.to_vec()),
        None => sides.remove(0),
    };
    let m = r
        .as_ref()
        .or(sides.iter().flatten().next())
        .map_or(0, Vec::len);
    (r.clone(), columns(m, r.as_deref(), &sides), points.len())
}

/// The central-difference Jacobian at `u` (residuals `r`, the shape the columns must have);
/// the number of runs it took (2 per parameter, side by side on the pool).
pub fn jacobian<R: Residuals>(f: &R, u: &[f64], r: &[f64]) -> (DMatrix<f64>, usize) {
    let (_, j, runs) = jacobian_runs(f, u, Some(r));
    if j.nrows() == r.len() {
        (j, runs)
    } else {
        // No side ran, or none with the residuals' shape: nothing moves.
        (DMatrix::zeros(r.len(), u.len()), runs)
    }
}

/// The residuals at `u` and the Jacobian there, all 2p + 1 runs side by side; the number of
/// runs. `None` when the model does not run at `u`.
pub fn residuals_and_jacobian<R: Residuals>(
    f: &R,
    u: &[f64],
) -> Option<(Vec<f64>, DMatrix<f64>, usize)> {
    let (r, j, runs) = jacobian_runs(f, u, None);
    let r = r?;
    let j = if j.nrows() == r.len() {
        j
    } else {
        DMatrix::zeros(r.len(), u.len())
    };
    Some((r, j, runs))
}

/// The damped step for `lambda`, or `None` when the system is singular.
fn step(a: &DMatrix<f64>, g: &DVector<f64>, lambda: f64) -> Option<DVector<f64>> {
    let p = a.nrows();
    let top = (0..p).map(|i| a[(i, i)]).fold(0.0_f64, f64::max);
    let mut m = a.clone();
    for i in 0..p {
        m[(i, i)] += lambda * a[(i, i)].max(1e-12 * top).max(1e-300);
    }
    m.cholesky().map(|c| -c.solve(g))
}

/// Why the search cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("the Jacobian does not match the residuals")]
    Shape,
}

/// How a search that its caller stopped ends ([`minimise`]'s `progress` returned false).
pub const STOPPED: &str = "stopped by the caller";

/// Levenberg–Marquardt from u = 0, where the residuals and the Jacobian are `start`, at most
/// `max_iterations` Jacobians; `floor` is the part of ‖r‖² the recording's rounding puts there
/// (0: none known). After each step, `progress` gets the iteration, ‖r‖², the largest |δ_j|
/// and u; when it returns false the search stops there, not converged ([`STOPPED`]).
pub fn minimise<R: Residuals>(
    f: &R,
    start: (Vec<f64>, DMatrix<f64>),
    max_iterations: usize,
    floor: f64,
    mut progress: impl FnMut(usize, f64, f64, &[f64]) -> bool,
) -> Result<Outcome, SolveError> {
    let (mut r, j0) = start;
    let p = j0.ncols();
    if j0.nrows() != r.len() {
        return Err(SolveError::Shape);
    }
    let mut u = vec![0.0; p];
    let mut first = Some(j0);
    let cost_start = cost(&r);
    let mut c = cost_start;
    let mut evaluations = 0;
    let mut lambda = START_LAMBDA;
    let mut iterations = 0;
    let mut last_j: Option<DMatrix<f64>> = None;
    let status = loop {
        if c <= f64::EPSILON * f64::EPSILON * cost_start.max(1e-300) || c == 0.0 {
            break Status::Converged("the model reproduces the recording".into());
        }
        if iterations == max_iterations {
            break Status::NotConverged(format!(
                "{max_iterations} iterations (--max-iterations) without meeting the convergence test"
            ));
        }
        iterations += 1;
        let j = match first.take() {
            Some(j) => j,
            None => {
                let (j, runs) = jacobian(f, &u, &r);
                evaluations += runs;
                j
            }
        };
        let rv = DVector::from_column_slice(&r);
        let a = j.transpose() * &j;
        let g = j.transpose() * rv;
        let gauss_newton = step(&a, &g, 0.0);
        let predicted = gauss_newton
            .as_ref()
            .map(|d| -(g.dot(d) + 0.5 * d.dot(&(&a * d))))
            .unwrap_or(f64::INFINITY);
        last_j = Some(j);
        // The undamped step from here is lost in the estimates' noise: this is the minimum as
        // far as the recording can tell (a damped step may be small far from it).
        let sigma = sigmas(last_j.as_ref(), c);
        if let Some(gn) = gauss_newton.as_ref() {
            if within(gn, &sigma, WITHIN_SIGMA) {
                break Status::Converged(
                    "the Gauss–Newton step from here is below a tenth of every parameter's 1-σ uncertainty".into(),
                );
            }
        }
        let here = Point {
            u: &u,
            r: &r,
            cost: c,
        };
        let Some((d, cc, rr)) = damped_step(f, &here, (&a, &g), &mut lambda, &mut evaluations)
        else {
            break stuck(c, predicted, floor, gauss_newton.as_ref(), &sigma);
        };
        let gain = c - cc;
        let largest = d.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        for (x, dx) in u.iter_mut().zip(d.iter()) {
            *x += dx;
        }
        r = rr;
        c = cc;
        last_j = None;
        let go_on = progress(iterations, c, largest, &u);
        if largest < TINY_STEP {
            break Status::Converged(
                "the last step moved every parameter by less than 0.01 % of its start value".into(),
            );
        }
        if gain <= RELATIVE_DECREASE * (c + gain) && largest < SMALL_STEP {
            break Status::Converged("the last step gained less than 1e-6 of the misfit".into());
        }
        if !go_on {
            break Status::NotConverged(STOPPED.into());
        }
    };
    let jacobian = match last_j.or(first) {
        Some(j) => j,
        None => {
            let (j, runs) = jacobian(f, &u, &r);
            evaluations += runs;
            j
        }
    };
    Ok(Outcome {
        u,
        cost: c,
        iterations,
        evaluations,
        status,
        jacobian,
    })
}

/// Where the search is: the parameters, their residuals and misfit.
struct Point<'a> {
    u: &'a [f64],
    r: &'a [f64],
    cost: f64,
}

/// The damped steps from `here` for the normal equations `(a, g)`: the first `lambda` (tried
/// with a tenth of it too, raised a hundredfold while nothing improves, up to [`MAX_LAMBDA`])
/// whose step lowers the misfit; the step, its misfit and residuals. `lambda` is left at the
/// one that worked; `evaluations` counts the model runs.
fn damped_step<R: Residuals>(
    f: &R,
    here: &Point<'_>,
    (a, g): (&DMatrix<f64>, &DVector<f64>),
    lambda: &mut f64,
    evaluations: &mut usize,
) -> Option<(DVector<f64>, f64, Vec<f64>)> {
    let p = here.u.len();
    while *lambda <= MAX_LAMBDA {
        let lambdas = [*lambda / 10.0, *lambda];
        let steps: Vec<Option<DVector<f64>>> = lambdas.iter().map(|&l| step(a, g, l)).collect();
        let points: Vec<Vec<f64>> = steps
            .iter()
            .flatten()
            .map(|d| here.u.iter().zip(d.iter()).map(|(x, dx)| x + dx).collect())
            .collect();
        let results = evaluate_all(f, &points);
        *evaluations += points.len();
        let mut best: Option<(usize, f64, Vec<f64>)> = None;
        let mut k = 0;
        for (li, s) in steps.iter().enumerate() {
            if s.is_none() {
                continue;
            }
            if let Some(rr) = results[k].as_ref().filter(|rr| rr.len() == here.r.len()) {
                let cc = cost(rr);
                if cc < here.cost && best.as_ref().is_none_or(|b| cc < b.1) {
                    best = Some((li, cc, rr.clone()));
                }
            }
            k += 1;
        }
        match best {
            Some((li, cc, rr)) => {
                let d = steps[li].clone().unwrap_or_else(|| DVector::zeros(p));
                // Nielsen's rule: the closer the gain to what the local model predicted, the
                // less damping next time (down to a third), more when it did worse.
                let predicted = -(g.dot(&d) + 0.5 * d.dot(&(a * &d)));
                let ratio = if predicted > 0.0 {
                    (here.cost - cc) / predicted
                } else {
                    0.0
                };
                let factor = (1.0 - (2.0 * ratio - 1.0).powi(3)).max(1.0 / 3.0);
                *lambda = (lambdas[li] * factor).max(1e-12);
                return Some((d, cc, rr));
            }
            None => *lambda *= 100.0,
        }
    }
    None
}

/// The verdict when no step lowers the misfit `c`: converged when what the local model still
/// `predicted` to gain is negligible, below the rounding `floor`, or its Gauss–Newton step is
/// within every 1-σ uncertainty; else not converged.
fn stuck(
    c: f64,
    predicted: f64,
    floor: f64,
    gauss_newton: Option<&DVector<f64>>,
    sigma: &[f64],
) -> Status {
    if predicted <= PREDICTED_GAIN * c {
        return Status::Converged(
            "no step lowers the misfit, and the local model predicts less than 0.1 % of it to gain"
                .into(),
        );
    }
    if predicted <= floor {
        return Status::Converged(format!(
            "no step lowers the misfit, and the gain the local model predicts ({predicted:.3e}) is below what the encoder's rounding alone puts into it ({floor:.3e})"
        ));
    }
    if gauss_newton.is_some_and(|gn| within(gn, sigma, 1.0)) {
        return Status::Converged(
            "no step lowers the misfit, and the step the local model still points to is within every parameter's 1-σ uncertainty".into(),
        );
    }
    Status::NotConverged(format!(
        "no step lowers the misfit ({:.3e}), yet the local model predicts {:.3e} to gain",
        c, predicted
    ))
}

/// The 1-σ uncertainties in solver units at a Jacobian `j` and misfit `cost` (empty without a
/// Jacobian).
fn sigmas(j: Option<&DMatrix<f64>>, cost: f64) -> Vec<f64> {
    // Without more residuals than parameters there is no noise to measure an uncertainty by.
    let Some(j) = j.filter(|j| j.nrows() > j.ncols()) else {
        return Vec::new();
    };
    let cov = covariance(j, cost);
    (0..cov.nrows())
        .map(|i| cov[(i, i)].max(0.0).sqrt())
        .collect()
}

/// Every |δ_j| below `fraction`·σ_j (false without uncertainties).
fn within(d: &DVector<f64>, sigma: &[f64], fraction: f64) -> bool {
    !sigma.is_empty()
        && d.len() == sigma.len()
        && d.iter().zip(sigma).all(|(x, s)| x.abs() < fraction * s)
}

/// The covariance of the solution in solver units (s²·(JᵀJ)⁺, the pseudo-inverse where JᵀJ
/// is singular) for `m` residuals with misfit `cost`.
pub fn covariance(j: &DMatrix<f64>, cost: f64) -> DMatrix<f64> {
    let (m, p) = j.shape();
    let dof = m.saturating_sub(p).max(1) as f64;
    let a = j.transpose() * j;
    let inv = a
        .clone()
        .pseudo_inverse(1e-12 * a.norm().max(1e-300))
        .unwrap_or_else(|_| DMatrix::zeros(p, p));
    inv * (cost / dof)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from_zero<R: Residuals>(f: &R, p: usize, max_iterations: usize) -> Outcome {
        let u = vec![0.0; p];
        let r = f.residuals(&u).unwrap();
        let (j, _) = jacobian(f, &u, &r);
        minimise(f, (r, j), max_iterations, 0.0, |_, _, _, _| true).unwrap()
    }

    #[test]
    fn a_linear_problem_is_solved_in_one_step_and_its_uncertainty_is_the_textbook_one() {
        // y = 2 + 3x sampled with a known alternating error: u in units of the start (1, 1).
        let xs: Vec<f64> = (0..20).map(|i| i as f64 / 19.0).collect();
        let noise = |i: usize| if i % 2 == 0 { 0.01 } else { -0.01 };
        let f = |u: &[f64]| -> Option<Vec<f64>> {
            let (a, b) = (1.0 + u[0], 1.0 + u[1]);
            Some(
                xs.iter()
                    .enumerate()
                    .map(|(i, x)| a + b * x - (2.0 + 3.0 * x + noise(i)))
                    .collect(),
            )
        };
        let out = from_zero(&f, 2, 20);
        assert!(out.status.converged(), "{:?}", out.status);
        assert!((1.0 + out.u[0] - 2.0).abs() < 0.01, "{:?}", out.u);
        assert!((1.0 + out.u[1] - 3.0).abs() < 0.02, "{:?}", out.u);
        let cov = covariance(&out.jacobian, out.cost);
        assert!(cov[(0, 0)] > 0.0 && cov[(1, 1)] > cov[(0, 0)]);
    }

    #[test]
    fn the_iteration_limit_is_not_convergence() {
        let f = |u: &[f64]| -> Option<Vec<f64>> {
            // Rosenbrock's valley: many iterations from the start.
            let (x, y) = (u[0] - 1.2, u[1] + 1.0);
            Some(vec![10.0 * (y - x * x), 1.0 - x])
        };
        let out = from_zero(&f, 2, 1);
        assert!(!out.status.converged());
        let out = from_zero(&f, 2, 200);
        assert!(out.status.converged(), "{:?}", out.status);
        assert!(
            (out.u[0] - 2.2).abs() < 1e-3 && (out.u[1]).abs() < 1e-2,
            "{:?}",
            out.u
        );
    }

    #[test]
    fn a_search_its_caller_stops_ends_there_not_converged() {
        // Rosenbrock's valley again: the caller stops it after its second step (as `vmp fit`
        // does to try the delays either side), and it ends there, where the caller saw it.
        let f = |u: &[f64]| -> Option<Vec<f64>> {
            let (x, y) = (u[0] - 1.2, u[1] + 1.0);
            Some(vec![10.0 * (y - x * x), 1.0 - x])
        };
        let u = vec![0.0; 2];
        let r = f.residuals(&u).unwrap();
        let (j, _) = jacobian(&f, &u, &r);
        let mut seen = Vec::new();
        let out = minimise(&f, (r, j), 200, 0.0, |k, _, _, u| {
            seen = u.to_vec();
            k < 2
        })
        .unwrap();
        assert_eq!(out.status, Status::NotConverged(STOPPED.into()));
        assert_eq!(out.iterations, 2);
        assert_eq!(out.u, seen);
    }

    #[test]
    fn a_parameter_with_no_effect_has_a_zero_column() {
        let f = |u: &[f64]| -> Option<Vec<f64>> { Some(vec![u[0] - 1.0, 2.0 * (u[0] - 1.0)]) };
        let out = from_zero(&f, 2, 20);
        assert!(out.status.converged(), "{:?}", out.status);
        assert_eq!(out.jacobian.column(1).norm(), 0.0);
        assert!((out.u[0] - 1.0).abs() < 1e-9);
    }

    /// Why this rule exists: a live vmp fit stopped short of "converged" at the encoder's
    /// floor in 2 of 5 runs ("no step lowers the misfit, yet the local model predicts … to
    /// gain"), with every value within 1.4 % and the misfit below the counts' own rounding.
    /// The misfit of a rounded signal is a staircase in the parameters: no smooth local model
    /// follows it there, and the gain it predicts is smaller than the rounding can show.
    #[test]
    fn a_staircase_misfit_at_the_encoders_floor_is_convergence_not_failure() {
        // Three parameters of a signal recorded in counts of q, fitted by a model that rounds
        // the same way (as a simulated encoder does); u in units of the start (1, 1, 0.25).
        let (n, q) = (500, 2e-3);
        let xs: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let counts = |v: f64| (v / q).round() * q;
        let signal =
            |a: f64, b: f64, c: f64, x: f64| a * (3.0 * x).sin() + b * x * x + c * (7.0 * x).cos();
        let recorded: Vec<f64> = xs
            .iter()
            .map(|&x| counts(signal(1.3, 0.8, 0.2, x)))
            .collect();
        let (lo, hi) = recorded
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        let w = 1.0 / ((hi - lo) * (n as f64).sqrt());
        let f = |u: &[f64]| -> Option<Vec<f64>> {
            Some(
                xs.iter()
                    .zip(&recorded)
                    .map(|(&x, r)| {
                        (counts(signal(1.0 + u[0], 1.0 + u[1], 0.25 * (1.0 + u[2]), x)) - r) * w
                    })
                    .collect(),
            )
        };
        let floor = (q / (hi - lo)).powi(2) / 12.0;
        let search = |floor: f64| {
            let u = vec![0.0; 3];
            let r = f.residuals(&u).unwrap();
            let (j, _) = jacobian(&f, &u, &r);
            minimise(&f, (r, j), 100, floor, |_, _, _, _| true).unwrap()
        };
        let truth = [0.3, -0.2, -0.2];
        // With it: converged at the truth. (With a forward-difference Jacobian the search
        // without the floor stopped here, "no step lowers the misfit", not converged; the
        // central differences' steps now get within 0.01 % first. The rule itself is
        // `stuck`'s, checked below.)
        let out = search(floor);
        assert!(out.status.converged(), "{:?}", out.status);
        assert!(out.cost < floor, "{} against {floor}", out.cost);
        for (u, t) in out.u.iter().zip(truth) {
            assert!((u - t).abs() < 1e-3, "{:?}", out.u);
        }
        // No step lowers the misfit: a gain the local model predicts below the floor is
        // convergence, said why; above it (and beyond the uncertainty) it is not.
        let gn = DVector::from_vec(vec![0.1, 0.1, 0.1]);
        let Status::Converged(why) = stuck(1.0, 0.01, 0.02, Some(&gn), &[0.01; 3]) else {
            panic!("below the floor is convergence");
        };
        assert!(
            why.contains("below what the encoder's rounding alone puts into it"),
            "{why}"
        );
        let status = stuck(1.0, 0.01, 0.005, Some(&gn), &[0.01; 3]);
        assert!(!status.converged(), "{status:?}");
    }
}
