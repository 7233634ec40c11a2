//! Multiple shooting: the recording fitted in windows, and how long they are.
//!
//! A free replay from home follows the whole recording with one trajectory. On a recording that
//! saturates (the drives at their torque or speed limits) or of a mechanism whose motion is
//! sensitive to its parameters, two nearby models part ways within seconds, and the misfit of
//! a free replay is then no longer a smooth function of the parameters that a local model
//! follows: the search stalls far from the truth. Cut into windows, each replayed from the
//! state the recording shows at its start ([`crate::batch::run::state`]: positions, speeds,
//! pose, the integrators from the efforts), the model parts from the recording only by what a
//! window lets it, and the shared parameters are fitted to every window at once (the residuals
//! of all windows together, in the rows' order: the verdict and the uncertainties take them as
//! they take a free run's). The windows' runs go side by side on the rayon pool.
//!
//! Whether to cut, and how long the windows are, is read from the recording: the free replay
//! with the start values and with every free parameter [`PERTURBATION`] higher, and the time
//! from the first scored row until a scored channel of the two parts by [`DIVERGENCE`] of its
//! range: the windows are that long, within [`MIN_WINDOW_S`] … [`MAX_WINDOW_S`] (the longest
//! when the two never part that far). The report says how many, how long, and why.
//!
//! Windows are asked for (`--windows`), not chosen: the free replay is the better fit when it
//! follows the recording (it has no start to get wrong, and the model's own recording it
//! reproduces exactly), the windows when it does not (a saturating T3R3: the free replay's
//! search stalls at friction +350 %, the windows' comes within 3 %). Whether it does shows in
//! the free replay's verdict, whose advice names `--windows` (`docs/fit.md`).
//!
//! The upper bound is there because a window is started from a state the recording shows only
//! in part (not rapier's warm-start impulses, a rod's stretch), and on a saturating machine that
//! difference grows as a parameter's does: a T3R3 on set C (18 % of ticks torque-saturated)
//! replayed with its true parameters from the recorded state parts from its own recording by
//! 0.05 % √ΣNRMSE² in windows of 0.5 or 1 s, below the encoder's 0.07 %, but by 0.34 % in
//! windows of 1.5 s; and the start values' windows of 1.5 s are as far from it (22 %) as their
//! free replay (26 %): they have parted ways too. 0.5 s is the longest measured to fit
//! (`docs/fit.md`, "Multiple shooting").

use std::ops::Range;

use super::model::{EvalError, Problem};

/// The perturbation of every free parameter (a fraction of its start value) whose replay is
/// compared with the start's.
pub const PERTURBATION: f64 = 1e-2;
/// Two replays apart by this share of a channel's range have parted ways.
pub const DIVERGENCE: f64 = 5e-3;
/// The shortest window, s.
pub const MIN_WINDOW_S: f64 = 0.2;
/// The longest window, s (the module's documentation: how far a window started from the
/// recorded state follows the recording with the true parameters).
pub const MAX_WINDOW_S: f64 = 0.5;

/// Cut `problem`'s scored rows into windows (setting [`Problem::windows`]); the note the
/// report prints.
pub fn choose(problem: &mut Problem<'_>) -> Result<String, EvalError> {
    problem.windows = None;
    let p = problem.free.len();
    let start = problem.values(&vec![0.0; p]);
    let perturbed = problem.values(&vec![PERTURBATION; p]);
    let (a, b) = rayon::join(|| problem.model(&start), || problem.model(&perturbed));
    let (a, b) = (a?, b?);
    let times = problem.scored_times();
    let parted = (0..times.len()).find_map(|k| {
        problem
            .scored
            .iter()
            .enumerate()
            .find(|(c, sc)| (a[*c][k] - b[*c][k]).abs() > DIVERGENCE * sc.range)
            .map(|(_, sc)| (k, sc.name.clone()))
    });
    let first = times.first().copied().unwrap_or(0.0);
    let (length, why) = match parted {
        Some((k, channel)) => {
            let parted_s = times[k] - first;
            (
                parted_s.clamp(MIN_WINDOW_S, MAX_WINDOW_S),
                format!(
                    "with every free parameter {:.0} % higher the model parts from the start's by {:.1} % of `{channel}`'s range {parted_s:.3} s after the first scored row",
                    100.0 * PERTURBATION,
                    100.0 * DIVERGENCE
                ),
            )
        }
        None => (
            MAX_WINDOW_S,
            format!(
                "with every free parameter {:.0} % higher the model stays within {:.1} % of every channel's range over the scored rows",
                100.0 * PERTURBATION,
                100.0 * DIVERGENCE
            ),
        ),
    };
    let windows = cut(&times, length);
    let note = format!(
        "multiple shooting: {} windows of {length:.3} s, each replayed from the recording's state at its start ({why}; windows of {MIN_WINDOW_S} … {MAX_WINDOW_S} s)",
        windows.len(),
    );
    problem.windows = Some(windows);
    Ok(note)
}

/// The scored rows at `times` cut into windows of `length` s (indices into them); a last
/// window shorter than half that joins the one before.
pub fn cut(times: &[f64], length: f64) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    let mut s = 0;
    for k in 1..times.len() {
        if times[k] - times[s] >= length {
            out.push(s..k);
            s = k;
        }
    }
    if s < times.len() {
        let short = times[times.len() - 1] - times[s] < 0.5 * length;
        match out.last_mut() {
            Some(last) if short => last.end = times.len(),
            _ => out.push(s..times.len()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_every_row_once_and_a_short_tail_joins_the_last() {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
        let w = cut(&t, 0.3);
        assert_eq!(w, vec![0..30, 30..60, 60..101]);
        let w = cut(&t, 0.25);
        assert_eq!(w, vec![0..25, 25..50, 50..75, 75..101]);
        assert_eq!(cut(&t, 5.0), vec![0..101]);
    }
}
