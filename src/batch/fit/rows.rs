//! Which rows of a recording a fit scores, and why the others are not.
//!
//! The replay is a machine following its demands, as an engaged controller does. A live
//! session also has rows where the real controller does something else of its own: parked,
//! engaging or parking on its own ramps, in a fault (parking at its own pace), idle. By
//! default those rows are replayed but not scored, nor the rows within [`SETTLE_S`] after the
//! controller came back to its engaged state or after a pause in the rows (a step over
//! [`super::recording::GAP_FACTOR`] median steps: the host stopped sending), while what the
//! pause or the other state left behind dies out. `--all-states` scores every row from
//! `--from` on.
//!
//! The state is the recording's `state` column read as the platform's dialect writes it
//! (`vmp shadow --record`): vmp's wire state (2 engaged), Moog's machine state (3 engaged). A
//! recording without one (a `vmp run` output, a controller's log) is scored from `--from` on.

use crate::config::DialectKind;

use super::recording::{FitRecording, GAP_FACTOR};

/// Rows within this long (s) after the controller came back to its engaged state, or after a
/// pause, are settling: not scored by default.
pub const SETTLE_S: f64 = 0.5;

/// The rows a fit scores, and how many of the others were left out for each reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Indices of the scored rows, increasing.
    pub rows: Vec<usize>,
    /// (why, how many rows), in the order the reasons first occur.
    pub left_out: Vec<(String, usize)>,
    /// Rows in the recording.
    pub total: usize,
}

impl Selection {
    /// "scored 1234 of 2000 rows; not scored: 300 before --from 2 s, …".
    pub fn summary(&self) -> String {
        let mut s = format!("scored {} of {} rows", self.rows.len(), self.total);
        if !self.left_out.is_empty() {
            let parts: Vec<String> = self
                .left_out
                .iter()
                .map(|(why, n)| format!("{n} {why}"))
                .collect();
            s.push_str(&format!("; not scored: {}", parts.join(", ")));
        }
        s
    }
}

/// A state code's name.
type StateName = fn(u32) -> String;

/// The engaged state's code in the `state` column of a recording of a `dialect` controller,
/// and the name of any code; `None` for a dialect whose recordings have no state.
fn engaged_code(dialect: DialectKind) -> Option<(u32, StateName)> {
    use vmp_protocol::moog::MachineState;
    use vmp_protocol::vmp::wire::WireState;
    match dialect {
        DialectKind::Vmp => Some((u32::from(u8::from(WireState::Engaged)), |c| {
            let st = WireState::from(u8::try_from(c).unwrap_or(u8::MAX));
            format!("{st:?}").to_lowercase()
        })),
        DialectKind::Moog6dof2000e => Some((3, |c| MachineState::from_code(c).name().into())),
        DialectKind::Smc3 | DialectKind::OutputString => None,
    }
}

/// The rows of `rec` to score: from `from` (s) on, and (unless `all_states`) only those where
/// the controller of `dialect` reports its engaged state, settled (module documentation).
pub fn select(rec: &FitRecording, from: f64, dialect: DialectKind, all_states: bool) -> Selection {
    let n = rec.t.len();
    let states = match (&rec.state, engaged_code(dialect)) {
        (Some(s), Some(code)) if !all_states => Some((s.as_slice(), code)),
        _ => None,
    };
    let mut steps: Vec<f64> = rec.t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let pause = GAP_FACTOR * steps.get(steps.len() / 2).copied().unwrap_or(f64::INFINITY);
    let mut rows = Vec::with_capacity(n);
    let mut left_out: Vec<(String, usize)> = Vec::new();
    let mut count = |why: String| match left_out.iter_mut().find(|(w, _)| *w == why) {
        Some(entry) => entry.1 += 1,
        None => left_out.push((why, 1)),
    };
    let mut settling: Option<(f64, &'static str)> = None;
    let mut was_engaged = true;
    for k in 0..n {
        let t = rec.t[k];
        let (engaged, why_not) = match states {
            Some((s, (code, name))) => {
                let c = s[k];
                let engaged = c == f64::from(code);
                let why = (!engaged).then(|| {
                    let name = if c >= 0.0 && c.fract() == 0.0 && c <= f64::from(u32::MAX) {
                        name(c as u32)
                    } else {
                        "unknown".into()
                    };
                    format!(
                        "with the controller `{name}` (state {c}), which the replay does not model"
                    )
                });
                (engaged, why)
            }
            None => (true, None),
        };
        if states.is_some() {
            if engaged && !was_engaged && k > 0 {
                settling = Some((t + SETTLE_S, "the controller came back to engaged"));
            } else if k > 0 && t - rec.t[k - 1] > pause {
                settling = Some((t + SETTLE_S, "a pause in the rows"));
            }
        }
        was_engaged = engaged;
        if t < from {
            count(format!("before --from {from} s"));
        } else if let Some(why) = why_not {
            count(why);
        } else if let Some((_, after)) = settling.filter(|(until, _)| t < *until) {
            count(format!("settling (the first {SETTLE_S} s after {after})"));
        } else {
            rows.push(k);
        }
    }
    Selection {
        rows,
        left_out,
        total: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 100 rows at 10 ms: engaged (3) but for 20 rows in FAULT 1 (8) from row 40, and a
    /// 0.1 s pause before row 80.
    fn moog_rows() -> FitRecording {
        let mut s = String::from("t,target1,target2,target3,x,state\n");
        for k in 0..100 {
            let t = k as f64 * 0.01 + if k >= 80 { 0.1 } else { 0.0 };
            let state = if (40..60).contains(&k) { 8 } else { 3 };
            s.push_str(&format!("{t},0,0,0,{k},{state}\n"));
        }
        FitRecording::parse_with(&s, "m.csv", 3, Some(0.5)).unwrap()
    }

    #[test]
    fn rows_the_replay_does_not_model_and_their_settling_are_left_out_and_counted() {
        let rec = moog_rows();
        let sel = select(&rec, 0.05, DialectKind::Moog6dof2000e, false);
        assert_eq!(
            sel.left_out,
            [
                ("before --from 0.05 s".to_string(), 5),
                (
                    "with the controller `fault_1` (state 8), which the replay does not model"
                        .to_string(),
                    20
                ),
                (
                    "settling (the first 0.5 s after the controller came back to engaged)"
                        .to_string(),
                    20
                ),
                (
                    "settling (the first 0.5 s after a pause in the rows)".to_string(),
                    20
                ),
            ]
        );
        assert_eq!(sel.rows.len(), 35);
        assert_eq!(sel.rows[..2], [5, 6]);
        assert!(sel
            .summary()
            .starts_with("scored 35 of 100 rows; not scored: 5 before"));
        // --all-states: every row from --from on; another dialect's codes are not read.
        let all = select(&rec, 0.05, DialectKind::Moog6dof2000e, true);
        assert_eq!(all.rows.len(), 95);
        let smc3 = select(&rec, 0.0, DialectKind::Smc3, false);
        assert_eq!(smc3.rows.len(), 100);
        assert_eq!(smc3.summary(), "scored 100 of 100 rows");
        // vmp's wire states: 3 is parking there.
        let vmp = select(&rec, 0.0, DialectKind::Vmp, false);
        assert!(vmp.left_out[0].0.contains("`parking` (state 3)"), "{vmp:?}");
    }
}
