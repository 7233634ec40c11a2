//! Multiple shooting: when to fit the recording in windows, and how long they are.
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
//! The window length is read from the recording: the free replay with the start values and
//! with every free parameter [`PERTURBATION`] higher, and the time from the first scored row
//! until a scored channel of the two parts by [`DIVERGENCE`] of its range. When they never do,
//! the free replay is kept (one window: the whole recording, from home); else the windows are
//! that long (at least [`MIN_WINDOW_S`]). The report says which, and the length.

use std::ops::Range;

use super::model::{EvalError, Problem};

/// The perturbation of every free parameter (a fraction of its start value) whose replay is
/// compared with the start's.
pub const PERTURBATION: f64 = 1e-2;
/// Two replays apart by this share of a channel's range have parted ways.
pub const DIVERGENCE: f64 = 5e-3;
/// The shortest window, s.
pub const MIN_WINDOW_S: f64 = 0.2;

/// Decide between the free replay and windows for `problem` (setting
/// [`Problem::windows`]); the note the report prints.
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
    let Some((k, channel)) = parted else {
        return Ok(format!(
            "one free replay from home: with every free parameter {:.0} % higher the model stays within {:.1} % of every channel's range over the scored rows",
            100.0 * PERTURBATION,
            100.0 * DIVERGENCE
        ));
    };
    let parted_s = times[k] - first;
    let length = parted_s.max(MIN_WINDOW_S);
    let windows = cut(&times, length);
    let note = format!(
        "multiple shooting: {} windows of {length:.3} s, each replayed from the recording's state at its start (with every free parameter {:.0} % higher the model parts from the start's by {:.1} % of `{channel}`'s range {parted_s:.3} s after the first scored row)",
        windows.len(),
        100.0 * PERTURBATION,
        100.0 * DIVERGENCE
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
