//! `vmp fit`: the values of named platform parameters that make the model reproduce a
//! recording.
//!
//! ```text
//! vmp fit --config F.toml --recording R.csv --free plate.mass,actuators.viscous_friction \
//!         --output FITTED.toml
//! ```
//!
//! - The recording (`recording`): a `vmp run` output, a `vmp serve --record` file, a shadow
//!   recording, or a plain CSV of a real controller's log — `t`, the commands (targets or
//!   poses) and what was measured. What does not fit the platform is refused with the file and
//!   the line.
//! - The free parameters are the sweep's parameter paths (`plate.mass`, `plate.inertia[0]`,
//!   `actuators.viscous_friction`, `controller.kp`, …), each a real number in the platform
//!   file (its default filled in when the file does not write it).
//! - The model (`model`): the recorded commands replayed through the platform with the
//!   parameters set, each from its row's time plus the command delay (`--delay`, [`Delay`]:
//!   found with `auto`), scored by the NRMSE of the positions and the pose (efforts and speeds
//!   with `--channels`) from `--from` on; the misfit is Σ NRMSE². `docs/fit.md` has the method
//!   and what limits a fit to a live machine.
//! - The search (`solve`): Levenberg–Marquardt with a finite-difference Jacobian, its
//!   model runs in parallel on a rayon pool as a sweep's variants are (`--jobs`).
//! - Before the search, a parameter whose 10 % change moves the misfit less than
//!   [`NO_EFFECT`] has no effect on this recording: it is left at its start and said so.
//!   After it, two parameters whose estimates correlate beyond [`TOLD_APART`] cannot be told
//!   apart, and a parameter whose uncertainty exceeds [`POORLY_DETERMINED`] of its value is
//!   poorly determined: both are warnings.
//! - The rows scored (`rows`): from `--from` on, and only those where the recording's
//!   `state` is the controller's engaged state, the 0.5 s of settling after it came back or
//!   after a pause left out too (`--all-states`: every row); the report counts them by reason.
//! - The fitted values are rounded to 6 significant digits, and the "after" figures are those
//!   of the rounded values. The "before" and "after" figures are both taken at the end, on the
//!   same rows with the same delay and phase, and the verdict compares the two √ΣNRMSE² printed.
//! - The verdict (`verdict`): a channel left over `verdict::NOT_REPRODUCED` times what the
//!   recording's noise and rounding explain does not reproduce the recording (its worst spans
//!   of time named, and what to try); the 1-σ uncertainties are scaled by the residuals'
//!   effective sample size. `--output` gets the platform file with only the fitted values
//!   changed (`output`), written only when the search converged (no move the recording can
//!   tell apart from its noise is left: `solve`), the model reproduces the recording and the
//!   misfit went down.
//!
//! Exit status: 0 fitted (and written), 1 the search did not converge, the model does not
//! reproduce the recording, or the misfit did not go down (nothing written), 2 error.

pub(crate) mod command;
pub(crate) mod model;
pub(crate) mod output;
pub(crate) mod recording;
pub(crate) mod rows;
pub(crate) mod shooting;
pub(crate) mod solve;
pub(crate) mod verdict;

use nalgebra::DMatrix;

pub use command::{render, run, FitRunError, FitSettings};
pub use model::{EvalError, Free, Problem};
pub use recording::{FitInputError, FitRecording};
pub use solve::Status;

/// A parameter whose 10 % change moves √(Σ NRMSE²) less than this (a fraction: 1e-5 is
/// 0.001 %) has no effect on the recording.
pub const NO_EFFECT: f64 = 1e-5;
/// Two estimates correlating beyond this cannot be told apart.
pub const TOLD_APART: f64 = 0.98;
/// A 1-σ uncertainty above this fraction of the value is a poorly determined parameter.
pub const POORLY_DETERMINED: f64 = 0.5;
/// The fitted values are rounded to this many significant digits.
pub const DIGITS: usize = 6;

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub path: String,
    pub start: f64,
    /// Rounded to [`DIGITS`] significant digits.
    pub fitted: f64,
    /// 1-σ, in the parameter's unit (`None`: left out of the search).
    pub sigma: Option<f64>,
}

/// The worst channel: its name and NRMSE, %.
pub type Worst<'a> = Option<(&'a str, f64)>;

/// The outcome of `vmp fit`.
#[derive(Debug, Clone)]
pub struct FitReport {
    pub estimates: Vec<Estimate>,
    /// (channel, NRMSE % before, after).
    pub channels: Vec<(String, f64, f64)>,
    pub warnings: Vec<String>,
    pub notes: Vec<String>,
    pub status: Status,
    pub iterations: usize,
    pub evaluations: usize,
    /// The command delay the figures are for, s.
    pub delay: f64,
    /// The channels after the fit against what the recording's noise and rounding explain.
    pub assessment: verdict::Assessment,
    /// The covariance of the searched parameters' estimates (solver units), the correlation of
    /// the residuals accounted for (`verdict`).
    pub covariance: DMatrix<f64>,
    /// The parameters searched (indices into [`FitReport::estimates`]).
    pub active: Vec<usize>,
}

impl FitReport {
    /// The worst channel before and after: (name, %).
    pub fn worst(&self) -> (Worst<'_>, Worst<'_>) {
        let pick = |f: fn(&(String, f64, f64)) -> f64| {
            self.channels
                .iter()
                .max_by(|a, b| f(a).total_cmp(&f(b)))
                .map(|c| (c.0.as_str(), f(c)))
        };
        (pick(|c| c.1), pick(|c| c.2))
    }

    /// √ΣNRMSE² (%) with the start values and with the fitted ones, on the same rows with the
    /// same delay and phase: the two figures the verdict compares.
    pub fn misfits(&self) -> (f64, f64) {
        let root = |f: fn(&(String, f64, f64)) -> f64| {
            self.channels
                .iter()
                .map(|c| f(c) * f(c))
                .sum::<f64>()
                .sqrt()
        };
        (root(|c| c.1), root(|c| c.2))
    }

    /// The fitted values of the parameters the search moved.
    pub fn fitted_values(&self) -> Vec<(String, f64)> {
        self.estimates
            .iter()
            .filter(|e| e.sigma.is_some())
            .map(|e| (e.path.clone(), e.fitted))
            .collect()
    }
}

/// Round to `DIGITS` significant digits.
fn round_digits(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    format!("{x:.*e}", DIGITS - 1).parse().unwrap_or(x)
}

/// The command delay of a fit (`--delay`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delay {
    /// This many seconds.
    Fixed(f64),
    /// The best of [`delay_candidates`] at the start values, checked again at the fitted ones.
    Auto,
}

/// Why a `--delay` is not a delay.
#[derive(Debug, thiserror::Error)]
pub enum DelayError {
    #[error("`{0}` is neither `auto` nor a number of seconds")]
    NotANumber(String),
    #[error("{0} s: a delay is a finite number of seconds within ±1")]
    OutOfRange(String),
}

impl std::str::FromStr for Delay {
    type Err = DelayError;
    fn from_str(s: &str) -> Result<Delay, DelayError> {
        if s == "auto" {
            return Ok(Delay::Auto);
        }
        let v: f64 = s
            .parse()
            .map_err(|_| DelayError::NotANumber(s.to_string()))?;
        if !v.is_finite() || v.abs() > 1.0 {
            return Err(DelayError::OutOfRange(s.to_string()));
        }
        Ok(Delay::Fixed(v))
    }
}

/// The command delays `--delay auto` tries first, s: 0 … 3 whole ticks when every row is on
/// the controller's tick grid (a per-tick file: 0; a vmp controller's replies, timed by its own
/// clock: 2, the drive's fixed latency after the tick a reply reports; a controller with a
/// tick more), else −1 … +3 whole ticks, refined by [`best_delay`] to [`DELAY_RESOLUTION`] of a
/// tick around the best (rows timed by their arrival: the sample was taken before the row's
/// time, and the command took effect a tick or two after it).
pub fn delay_candidates(t: &[f64], rate: f64) -> Vec<f64> {
    let dt = 1.0 / rate;
    let first = if on_tick_grid(t, rate) { 0 } else { -1 };
    (first..=3).map(|k| f64::from(k) * dt).collect()
}

/// Off the tick grid the delay scan halves its step from half a tick down to this fraction of
/// a tick around the best delay: the search then fits the delay with the parameters, so it
/// needs a start, not the answer (the misfit is smooth in the delay, one minimum over −1 … +3
/// ticks; 5 whole ticks and 3 pairs of refinements: 11 runs, where 17 quarter ticks and
/// refinements to 1/32 took 23).
pub const DELAY_RESOLUTION: f64 = 1.0 / 8.0;

/// Every time a whole number of ticks at `rate` (to 1e-6 tick).
pub fn on_tick_grid(t: &[f64], rate: f64) -> bool {
    t.iter().all(|&t| {
        let k = t * rate;
        (k - k.round()).abs() < 1e-6
    })
}

/// √ΣNRMSE² (%) at `values` for each of `delays`, in parallel.
fn misfits(
    problem: &Problem<'_>,
    values: &[f64],
    delays: &[f64],
) -> Result<Vec<(f64, f64)>, EvalError> {
    use rayon::prelude::*;
    let costs: Vec<Result<f64, EvalError>> = delays
        .par_iter()
        .map(|&d| {
            problem
                .residuals_with(values, d)
                .map(|r| 100.0 * r.iter().map(|x| x * x).sum::<f64>().sqrt())
        })
        .collect();
    let mut out = Vec::with_capacity(delays.len());
    for (d, c) in delays.iter().zip(costs) {
        out.push((*d, c?));
    }
    Ok(out)
}

/// The delay with the lowest misfit at `values`: the best of [`delay_candidates`] (whole ticks),
/// refined off the grid by halving steps around it from half a tick to [`DELAY_RESOLUTION`];
/// every delay tried with its √ΣNRMSE² (%).
fn best_delay(problem: &Problem<'_>, values: &[f64]) -> Result<(f64, Vec<(f64, f64)>), EvalError> {
    let rate = problem.rate_hz();
    let dt = 1.0 / rate;
    let candidates = delay_candidates(problem.times(), rate);
    let mut tried = misfits(problem, values, &candidates)?;
    let best_of = |tried: &[(f64, f64)]| {
        tried
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .copied()
            .unwrap_or((0.0, f64::INFINITY))
    };
    // Rows on the tick grid took effect at whole ticks: no refinement.
    let on_grid = on_tick_grid(problem.times(), rate);
    let mut h = 0.5 * dt;
    while !on_grid && h >= DELAY_RESOLUTION * dt - 1e-15 {
        let (b, _) = best_of(&tried);
        let more: Vec<f64> = [b - h, b + h]
            .into_iter()
            .filter(|d| {
                *d >= candidates[0] - 1e-12 && !tried.iter().any(|t| (t.0 - d).abs() < 1e-12)
            })
            .collect();
        tried.extend(misfits(problem, values, &more)?);
        h *= 0.5;
    }
    tried.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok((best_of(&tried).0, tried))
}

/// Delays tried, each with its √ΣNRMSE² (%).
type Scan = Vec<(f64, f64)>;

/// The phases `best_phase` tells apart, over one tick.
pub const PHASES: usize = 16;

/// The phases the first scan tries, every [`PHASES`] / this of a tick; then the two either
/// side of the best. The misfit over the phases is one valley (the rows each on their sample's
/// tick at the right phase, ever more of them a tick off either way from it), so the best of
/// the coarse phases is next to its floor: 10 phases, where trying all 16 took 64 runs.
pub const COARSE_PHASES: usize = 8;

/// The best of [`best_phase`]'s phases.
struct Phase {
    phase: f64,
    delay: f64,
    /// √ΣNRMSE² (%) at that phase and delay.
    misfit: f64,
    /// Its whole-tick delays, each with its √ΣNRMSE² (%).
    scan: Scan,
}

/// Phases either side of the current one `best_phase` tries once the rows are on the ticks.
pub const NEAR_PHASES: usize = 1;

/// The rows put on the controller's ticks at [`COARSE_PHASES`] phases over one tick and the
/// two of [`PHASES`] either side of the best (or, with `near`, the [`NEAR_PHASES`] either side
/// of that one: the phase moves little as the fitted values do), each with its best whole-tick
/// delay at `values`: the best phase. Leaves the problem on it.
fn best_phase(
    problem: &mut Problem<'_>,
    values: &[f64],
    near: Option<f64>,
) -> Result<Phase, EvalError> {
    let dt = 1.0 / problem.rate_hz();
    let around = |q0: usize, k: usize| -> Vec<usize> {
        (0..=2 * k)
            .map(|i| (q0 + PHASES + i - k) % PHASES)
            .collect()
    };
    let mut best: Option<(usize, Phase)> = None;
    let mut tried = Vec::new();
    match near {
        None => {
            let coarse = (0..PHASES).step_by(PHASES / COARSE_PHASES).collect();
            try_phases(problem, values, coarse, &mut tried, &mut best)?;
            let q0 = best.as_ref().map_or(0, |b| b.0);
            let fine = around(q0, PHASES / COARSE_PHASES / 2);
            try_phases(problem, values, fine, &mut tried, &mut best)?;
        }
        Some(ph) => {
            let q0 = (ph / dt * PHASES as f64).round() as usize % PHASES;
            try_phases(
                problem,
                values,
                around(q0, NEAR_PHASES),
                &mut tried,
                &mut best,
            )?;
        }
    }
    let (_, best) = best.ok_or_else(|| EvalError::Run("no phase to try".into()))?;
    problem.set_phase(Some(best.phase));
    Ok(best)
}

/// The phases `qs` (in [`PHASES`] of a tick) not yet `tried`, each with its best whole-tick
/// delay at `values`; `best` (its phase index) kept the lowest misfit's.
fn try_phases(
    problem: &mut Problem<'_>,
    values: &[f64],
    qs: Vec<usize>,
    tried: &mut Vec<usize>,
    best: &mut Option<(usize, Phase)>,
) -> Result<(), EvalError> {
    let dt = 1.0 / problem.rate_hz();
    for q in qs {
        if tried.contains(&q) {
            continue;
        }
        tried.push(q);
        let phase = q as f64 * dt / PHASES as f64;
        problem.set_phase(Some(phase));
        let (delay, scan) = best_delay(problem, values)?;
        let misfit = scan
            .iter()
            .find(|x| x.0 == delay)
            .map_or(f64::INFINITY, |x| x.1);
        if best.as_ref().is_none_or(|b| misfit < b.1.misfit) {
            let phase = Phase {
                phase,
                delay,
                misfit,
                scan,
            };
            *best = Some((q, phase));
        }
    }
    Ok(())
}

/// A delay in ms, with its ticks.
fn fmt_delay(d: f64, rate: f64) -> String {
    let ticks = d * rate;
    let ms = 1e3 * d;
    let ms = if ms == 0.0 { 0.0 } else { ms };
    format!("{:.4} ms ({:.3} ticks)", ms, ticks)
}

fn fmt_scan(scan: &[(f64, f64)]) -> String {
    scan.iter()
        .map(|(d, c)| format!("{:.4} ms {c:.4} %", 1e3 * d))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Fit with the command delay `delay`: with [`Delay::Auto`] the best delay at the start values
/// is taken, the search run, and the delay estimated again at the fitted values; while it
/// moves by more than 1/16 tick, the search runs on from where it was with the new one (at
/// most three times). Rows off the tick grid are fitted with a fractional delay first; then,
/// at the fitted values, put on the controller's ticks at the best of [`PHASES`] phases
/// ([`Problem::set_phase`]): when that reproduces the recording better, the search goes on
/// with the rows there (a row timed by the command it answers, as a Moog shadow recording's,
/// shows the controller's latest tick before it, and the command acts whole ticks later; the
/// phase is chosen at the fitted values because at the start values the parameters' error
/// hides it). Runs on the current rayon pool.
pub fn fit(
    problem: &mut Problem<'_>,
    max_iterations: usize,
    delay: Delay,
) -> Result<FitReport, EvalError> {
    let rate = problem.rate_hz();
    let p = problem.free.len();
    let start: Vec<f64> = problem.free.iter().map(|f| f.start).collect();
    let (d, scan) = match delay {
        Delay::Fixed(d) => {
            problem.delay = d;
            let mut report = search(problem, max_iterations, &vec![0.0; p], (false, false))?;
            report.delay = d;
            finalize(problem, &mut report)?;
            report.notes.insert(
                0,
                format!(
                    "commands take effect {} after their rows (--delay)",
                    fmt_delay(d, rate)
                ),
            );
            return Ok(report);
        }
        Delay::Auto => best_delay(problem, &start)?,
    };
    problem.delay = d;
    let mut notes = vec![format!(
        "--delay auto: {} at the start values (√ΣNRMSE²: {})",
        fmt_delay(d, rate),
        fmt_scan(&scan)
    )];
    let mut on_ticks = false;
    let mut report = if on_tick_grid(problem.times(), rate) {
        let report = search(problem, max_iterations, &vec![0.0; p], (false, true))?;
        probed(problem, report, max_iterations, &mut notes)?
    } else {
        // Off the grid the misfit is a continuous function of the delay: searched for with
        // the parameters (a delay and a friction or an inertia can stand in for each other).
        let mut report = search(problem, max_iterations, &vec![0.0; p], (true, false))?;
        problem.delay = report.delay;
        let fitted: Vec<f64> = report.estimates.iter().map(|e| e.fitted).collect();
        let at_times = misfits(problem, &fitted, &[problem.delay])?
            .first()
            .map_or(f64::INFINITY, |x| x.1);
        let best = best_phase(problem, &fitted, None)?;
        on_ticks = best.misfit < at_times;
        notes.push(format!(
            "--delay auto: at the fitted values, on the ticks (each row at the latest tick {:.4} ms or more before it, the best of {COARSE_PHASES} phases and the two either side, to 1/{PHASES} tick) {} (√ΣNRMSE² {:.4} %), against {at_times:.4} % at their own times: {}",
            1e3 * best.phase,
            fmt_delay(best.delay, rate),
            best.misfit,
            if on_ticks { "the search goes on with the rows on the ticks" } else { "rows kept at their times" }
        ));
        if !on_ticks {
            problem.set_phase(None);
            finalize(problem, &mut report)?;
            notes.append(&mut report.notes);
            report.notes = notes;
            return Ok(report);
        }
        problem.delay = best.delay;
        resume(problem, report, max_iterations)?
    };
    for _ in 0..3 {
        let fitted: Vec<f64> = report.estimates.iter().map(|e| e.fitted).collect();
        let (ph2, d2, scan2) = if on_ticks {
            let b = best_phase(problem, &fitted, problem.phase())?;
            (b.phase, b.delay, b.scan)
        } else {
            let (d2, scan2) = best_delay(problem, &fitted)?;
            (0.0, d2, scan2)
        };
        let phase_moved = on_ticks && problem.phase() != Some(ph2);
        if (d2 - problem.delay).abs() * rate <= 1.0 / 16.0 + 1e-9 && !phase_moved {
            break;
        }
        notes.push(format!(
            "--delay auto: {}{} at the fitted values (√ΣNRMSE²: {}): the search goes on with it",
            fmt_delay(d2, rate),
            if on_ticks {
                format!(", rows on the ticks at phase {:.4} ms", 1e3 * ph2)
            } else {
                String::new()
            },
            fmt_scan(&scan2)
        ));
        if on_ticks {
            problem.set_phase(Some(ph2));
        }
        problem.delay = d2;
        report = resume(problem, report, max_iterations)?;
    }
    report.delay = problem.delay;
    finalize(problem, &mut report)?;
    notes.push(match problem.phase() {
        Some(ph) => format!(
            "rows put on the controller's ticks (each at the latest tick {:.4} ms or more before its time); commands take effect {} after them (--delay auto)",
            1e3 * ph,
            fmt_delay(problem.delay, rate)
        ),
        None => format!(
            "commands take effect {} after their rows (--delay auto)",
            fmt_delay(problem.delay, rate)
        ),
    });
    notes.append(&mut report.notes);
    report.notes = notes;
    Ok(report)
}

/// After a probing search (`search`'s `probe`): when it found a better whole-tick delay, the
/// note and the search resumed with that delay; else its report.
fn probed(
    problem: &mut Problem<'_>,
    report: FitReport,
    max_iterations: usize,
    notes: &mut Vec<String>,
) -> Result<FitReport, EvalError> {
    if report.delay == problem.delay {
        return Ok(report);
    }
    notes.push(format!(
        "--delay auto: {} after {PROBE_ITERATIONS} iterations (the whole ticks either side tried): the search goes on with it",
        fmt_delay(report.delay, problem.rate_hz())
    ));
    problem.delay = report.delay;
    // From the start values again: the steps at the other delay traded the parameters for it
    // (coverage case 0 of benches/fit.rs: the friction 98 % low after 3 iterations a tick
    // late), and a search from there crawled back in 24 short Gauss–Newton steps.
    let start = vec![0.0; problem.free.len()];
    let mut next = search(problem, max_iterations, &start, (false, false))?;
    next.evaluations += report.evaluations;
    next.iterations += report.iterations;
    Ok(next)
}

/// The search again, from where `report`'s stopped (with the problem's delay and phase as
/// they are now); the model runs of both counted.
fn resume(
    problem: &Problem<'_>,
    report: FitReport,
    max_iterations: usize,
) -> Result<FitReport, EvalError> {
    let init: Vec<f64> = problem
        .free
        .iter()
        .zip(&report.estimates)
        .map(|(f, e)| (e.fitted - f.start) / f.scale)
        .collect();
    let mut next = search(problem, max_iterations, &init, (false, false))?;
    next.evaluations += report.evaluations;
    next.iterations += report.iterations;
    Ok(next)
}

/// The iterations after which a search from a delay chosen at the start values tries the
/// whole ticks either side (`search`'s `probe`): by then the misfit is mostly what the delay
/// leaves. Measured on a live vmp session (tests/serve/fit_live.rs, the shipped file 13–20 %
/// off): 3 ticks looked best at the start values, the search at them took 22 iterations, and
/// only then did 2 ticks show.
pub const PROBE_ITERATIONS: usize = 3;

/// The whole-tick delay either side of the problem's (within [`delay_candidates`]) that
/// lowers the misfit ‖r‖² `cost` at `values`, if one does: one round of two runs.
fn probe_delay(problem: &Problem<'_>, values: &[f64], cost: f64) -> Option<f64> {
    let rate = problem.rate_hz();
    let candidates = delay_candidates(problem.times(), rate);
    let (lo, hi) = (
        candidates[0] - 1e-12,
        candidates[candidates.len() - 1] + 1e-12,
    );
    let near: Vec<f64> = [problem.delay - 1.0 / rate, problem.delay + 1.0 / rate]
        .into_iter()
        .filter(|d| (lo..=hi).contains(d))
        .collect();
    let here = 100.0 * cost.sqrt();
    misfits(problem, values, &near)
        .ok()?
        .into_iter()
        .filter(|x| x.1 < here)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|x| x.0)
}

/// Screen the parameters, search, estimate the uncertainty, score before and after, at the
/// problem's command delay.
///
/// The search starts from `init` (solver coordinates: 0 is the start values, where the
/// "before" figures are taken).
/// With `free_delay` the command delay is searched for with the parameters (from the
/// problem's, in ticks), and reported in the notes with its uncertainty. With `probe` (a
/// whole-tick delay chosen at the start values, where the parameters' error can hide it), the
/// whole ticks either side are tried after [`PROBE_ITERATIONS`]: when one is better the search
/// stops there, not converged, with that delay as the report's (the caller goes on with it).
fn search(
    problem: &Problem<'_>,
    max_iterations: usize,
    init: &[f64],
    (free_delay, probe): (bool, bool),
) -> Result<FitReport, EvalError> {
    let residuals_all = |u: &[f64]| problem.residuals(&problem.values(u)).ok();
    let (r0, j0, runs) = match solve::residuals_and_jacobian(&residuals_all, init) {
        Some(x) => x,
        // Say why the model does not run there.
        None => {
            return Err(problem
                .residuals(&problem.values(init))
                .err()
                .unwrap_or_else(|| {
                    EvalError::Run("the model does not run at the start values".into())
                }))
        }
    };
    let mut warnings = Vec::new();
    let mut notes = Vec::new();
    let active = screen(problem, &j0, &mut warnings);
    let values_of = |ua: &[f64]| -> Vec<f64> {
        let mut u = init.to_vec();
        for (k, &j) in active.iter().enumerate() {
            u[j] += ua[k];
        }
        problem.values(&u)
    };
    let dt = 1.0 / problem.rate_hz();
    let delay_of = |ua: &[f64]| -> f64 {
        if free_delay {
            problem.delay + dt * ua.get(active.len()).copied().unwrap_or(0.0)
        } else {
            problem.delay
        }
    };
    let f = |ua: &[f64]| problem.residuals_with(&values_of(ua), delay_of(ua)).ok();
    let moved = std::cell::Cell::new(None);
    let (status, ua, jac, cost, iterations, evaluations) = if active.is_empty() {
        (
            Status::NotConverged("no free parameter has an effect on the recording".into()),
            Vec::new(),
            DMatrix::zeros(r0.len(), 0),
            r0.iter().map(|x| x * x).sum(),
            0,
            runs,
        )
    } else {
        let (j_active, extra) = if free_delay {
            solve::jacobian(&f, &vec![0.0; active.len() + 1], &r0)
        } else {
            (j0.select_columns(&active), 0)
        };
        let runs = runs + extra;
        let floor = problem
            .rounding_floor(&problem.values(init))
            .map_err(|e| EvalError::Config(e.to_string()))?;
        let out = solve::minimise(
            &f,
            (r0.clone(), j_active),
            max_iterations,
            floor,
            |k, cost, step, ua| {
                eprintln!(
                    "iteration {k}: misfit √ΣNRMSE² {:.5} %, largest step {step:.2e} of the start values",
                    100.0 * cost.sqrt()
                );
                if !(probe && k == PROBE_ITERATIONS) {
                    return true;
                }
                moved.set(probe_delay(problem, &values_of(ua), cost));
                moved.get().is_none()
            },
        )
        .map_err(|e| EvalError::Run(e.to_string()))?;
        (
            out.status,
            out.u,
            out.jacobian,
            out.cost,
            out.iterations,
            out.evaluations + runs,
        )
    };
    let cov = solve::covariance(&jac, cost);
    let estimates = estimates_of(problem, &active, &values_of(&ua), &cov);
    let delay = moved.get().unwrap_or_else(|| delay_of(&ua));
    if free_delay {
        let k = active.len();
        let sigma = if cov.nrows() > k {
            dt * cov[(k, k)].max(0.0).sqrt()
        } else {
            0.0
        };
        notes.push(format!(
            "command delay fitted with the parameters: {} ± {:.4} ms",
            fmt_delay(delay, problem.rate_hz()),
            1e3 * sigma
        ));
    }
    Ok(FitReport {
        estimates,
        channels: Vec::new(),
        warnings,
        notes,
        status,
        iterations,
        evaluations,
        delay,
        assessment: verdict::Assessment::default(),
        covariance: cov,
        active,
    })
}

/// The figures the verdict compares, at the problem's final delay and phase on its scored
/// rows: each channel's NRMSE with the start values and with the fitted (rounded) ones, the
/// assessment of the latter ([`verdict`]), the uncertainties scaled for the residuals'
/// correlation, and the warnings of the covariance. Two model runs, side by side.
fn finalize(problem: &Problem<'_>, report: &mut FitReport) -> Result<(), EvalError> {
    let start: Vec<f64> = problem.free.iter().map(|f| f.start).collect();
    let fitted: Vec<f64> = report.estimates.iter().map(|e| e.fitted).collect();
    let (before, after) = rayon::join(
        || problem.errors_with(&start, report.delay),
        || problem.errors_with(&fitted, report.delay),
    );
    let (before, after) = (before?, after?);
    let rounding = problem
        .rounding(&fitted)
        .map_err(|e| EvalError::Config(e.to_string()))?;
    let names: Vec<String> = problem.scored.iter().map(|s| s.name.clone()).collect();
    let times: Vec<f64> = problem.rows.iter().map(|&k| problem.rec.t[k]).collect();
    let assessment = verdict::assess(&names, &after, &rounding, &times);
    let pct = |e: &Vec<f64>| {
        100.0 * (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt()
    };
    report.channels = names
        .into_iter()
        .zip(before.iter().zip(&after))
        .map(|(n, (b, a))| (n, pct(b), pct(a)))
        .collect();
    report.evaluations += 2;
    let k = assessment.inflation;
    report.covariance *= k;
    for e in report.estimates.iter_mut() {
        e.sigma = e.sigma.map(|s| s * k.sqrt());
    }
    let warnings = judge(&report.estimates, &report.active, &report.covariance);
    report.warnings.extend(warnings);
    if problem.windows.is_some() {
        report.warnings.push(WINDOWS_SIGMA.into());
    }
    report.assessment = assessment;
    report.notes.push(format!(
        "{} model runs (the delay and phase scans included), {} iterations",
        problem.runs(),
        report.iterations
    ));
    Ok(())
}

/// What a fit in windows' 1-σ leaves out (`docs/fit.md`, "Multiple shooting"): each window
/// starts from a recorded state that is a little off the machine's own (not rapier's
/// warm-start impulses, a rod's stretch), the same way in every window, and that bias is in
/// none of the residuals' spread.
const WINDOWS_SIGMA: &str = "in windows the 1-σ is the residuals' spread only, not the bias the windows' recorded start states put in: on a T3R3 on the whole of set C the friction came back 2.8 % off with a 1-σ of 0.4 %; take a fitted value within a few per cent, and where the free replay reproduces the recording, fit without --windows";

/// Screening: the parameters whose 10 % change moves the misfit (Jacobian `j0`) by at least
/// [`NO_EFFECT`]; a warning for each of the others.
fn screen(problem: &Problem<'_>, j0: &DMatrix<f64>, warnings: &mut Vec<String>) -> Vec<usize> {
    (0..problem.free.len())
        .filter(|&j| {
            let effect = 0.1 * j0.column(j).norm();
            let keep = effect >= NO_EFFECT;
            if !keep {
                warnings.push(format!(
                    "`{}` has no effect on this recording (a 10 % change moves the NRMSE by {:.2e} %): left at its start value",
                    problem.free[j].path,
                    100.0 * effect
                ));
            }
            keep
        })
        .collect()
}

/// Every free parameter's estimate: the `active` ones at their `fitted` value (rounded) with
/// their 1-σ from `cov` (solver units), the others at their start.
fn estimates_of(
    problem: &Problem<'_>,
    active: &[usize],
    fitted: &[f64],
    cov: &DMatrix<f64>,
) -> Vec<Estimate> {
    let mut estimates: Vec<Estimate> = problem
        .free
        .iter()
        .map(|fr| Estimate {
            path: fr.path.clone(),
            start: fr.start,
            fitted: fr.start,
            sigma: None,
        })
        .collect();
    for (k, &j) in active.iter().enumerate() {
        let e = &mut estimates[j];
        e.fitted = round_digits(fitted[j]);
        e.sigma = Some(problem.free[j].scale * cov[(k, k)].max(0.0).sqrt());
    }
    estimates
}

/// The warnings the covariance of the estimates (over the `active` parameters, in solver
/// units) gives: pairs that cannot be told apart, parameters poorly determined.
fn judge(estimates: &[Estimate], active: &[usize], cov: &DMatrix<f64>) -> Vec<String> {
    let mut warnings = Vec::new();
    for (k, &j) in active.iter().enumerate() {
        for (l, &i) in active.iter().enumerate().skip(k + 1) {
            let d = (cov[(k, k)] * cov[(l, l)]).sqrt();
            let rho = if d > 0.0 { cov[(k, l)] / d } else { 0.0 };
            if rho.abs() > TOLD_APART {
                warnings.push(format!(
                    "`{}` and `{}` cannot be told apart on this recording (their estimates correlate {rho:+.3}): one can make up for the other; fix one, or record motion that separates them",
                    estimates[j].path, estimates[i].path
                ));
            }
        }
        let e = &estimates[j];
        if let Some(s) = e.sigma {
            if s > POORLY_DETERMINED * e.fitted.abs() {
                warnings.push(format!(
                    "`{}` is poorly determined: ± {} on {}",
                    e.path,
                    fmt_num(s),
                    fmt_num(e.fitted)
                ));
            }
        }
    }
    warnings
}

/// A number in its shortest round-trip form, or with 4 significant digits when that is long.
pub(crate) fn fmt_num(x: f64) -> String {
    let s = format!("{x}");
    if s.len() <= 10 {
        s
    } else {
        format!("{x:.3e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(path: &str, fitted: f64, sigma: f64) -> Estimate {
        Estimate {
            path: path.into(),
            start: fitted,
            fitted,
            sigma: Some(sigma),
        }
    }

    #[test]
    fn correlated_estimates_cannot_be_told_apart_and_a_wide_one_is_poorly_determined() {
        let est = [
            estimate("a", 1.0, 0.01),
            estimate("b", 2.0, 0.02),
            estimate("c", 3.0, 2.0),
        ];
        // a and b correlate -0.99; c is independent.
        let cov = DMatrix::from_row_slice(
            3,
            3,
            &[1e-4, -0.99e-4, 0.0, -0.99e-4, 1e-4, 0.0, 0.0, 0.0, 0.4],
        );
        let w = judge(&est, &[0, 1, 2], &cov);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].starts_with("`a` and `b` cannot be told apart on this recording (their estimates correlate -0.990)"), "{w:?}");
        assert!(
            w[1].starts_with("`c` is poorly determined: ± 2 on 3"),
            "{w:?}"
        );
        let cov = DMatrix::from_row_slice(2, 2, &[1e-4, 0.5e-4, 0.5e-4, 1e-4]);
        assert!(judge(&est, &[0, 1], &cov).is_empty());
    }

    #[test]
    fn fitted_values_are_rounded_to_six_significant_digits() {
        assert_eq!(round_digits(680.123456789), 680.123);
        assert_eq!(round_digits(1.30000049e-3), 1.3e-3);
        assert_eq!(round_digits(0.0), 0.0);
    }
}
