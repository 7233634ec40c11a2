//! `--record R.csv`: one row per decoded real feedback, and `R.model.csv` beside it with the
//! same columns from the shadow's model at the same rows (the contract is in
//! [`crate::shadow`]'s documentation and `docs/shadow.md`).
//!
//! The rows are also kept in memory (up to [`MAX_MEMORY_ROWS`]) for the final `vmp compare`
//! table and the sliding window of the per-second line.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::config::DialectKind;
use crate::recording::{col, Recording};
use crate::sim::Snapshot;

use super::decode::Observation;
use super::ShadowError;

/// Rows kept in memory for the final report (about 10 minutes at 1 kHz of feedback); later
/// rows are still written to the files.
pub const MAX_MEMORY_ROWS: usize = 600_000;

/// Which channels a dialect's feedback carries, and their order in the files.
#[derive(Clone, Debug)]
pub struct Layout {
    pub kind: DialectKind,
    /// Column names after `t`.
    pub names: Vec<String>,
    /// Which of them are measured channels (scored on the per-second line).
    pub measured: Vec<bool>,
}

impl Layout {
    pub fn new(kind: DialectKind, n: usize) -> Layout {
        let per = |p: &'static str| col::per_actuator(p, n);
        let mut names: Vec<String> = per(col::TARGET).collect();
        match kind {
            DialectKind::Vmp => {
                names.extend(per(col::MEASURED));
                names.extend(per(col::SPEED));
                names.extend(per(col::EFFORT));
                names.extend(col::POSE.iter().map(|s| s.to_string()));
                names.push("state".into());
            }
            DialectKind::Moog6dof2000e => {
                names.extend(col::POSE.iter().map(|s| s.to_string()));
                names.push("state".into());
            }
            DialectKind::Smc3 | DialectKind::OutputString => names.extend(per(col::MEASURED)),
        }
        let measured = names
            .iter()
            .map(|s| !s.starts_with(col::TARGET) && s != "state")
            .collect();
        Layout {
            kind,
            names,
            measured,
        }
    }

    /// The real row of `obs` (None when it lacks a channel this layout has). `model_target`
    /// is the model's demand in force, the `target` of dialects whose feedback has none.
    pub fn real_row(&self, obs: &Observation, model_target: &[f64]) -> Option<Vec<f64>> {
        let mut row = Vec::with_capacity(self.names.len());
        row.extend_from_slice(obs.targets.as_deref().unwrap_or(model_target));
        match self.kind {
            DialectKind::Vmp => {
                row.extend_from_slice(obs.measured.as_deref()?);
                row.extend_from_slice(obs.speed.as_deref()?);
                row.extend_from_slice(obs.effort.as_deref()?);
                row.extend_from_slice(obs.pose.as_ref()?);
                row.push(f64::from(obs.state?));
            }
            DialectKind::Moog6dof2000e => {
                row.extend_from_slice(obs.pose.as_ref()?);
                row.push(f64::from(obs.state?));
            }
            DialectKind::Smc3 | DialectKind::OutputString => {
                row.extend_from_slice(obs.measured.as_deref()?)
            }
        }
        (row.len() == self.names.len()).then_some(row)
    }

    /// The model's row: its snapshot, its dialect's demand in force and its state code.
    pub fn model_row(&self, s: &Snapshot, target: &[f64], state: u32) -> Vec<f64> {
        let mut row = Vec::with_capacity(self.names.len());
        row.extend_from_slice(target);
        match self.kind {
            DialectKind::Vmp => {
                row.extend_from_slice(s.measured());
                row.extend_from_slice(s.speed());
                row.extend_from_slice(s.torque());
                row.extend_from_slice(&s.pose);
                row.push(f64::from(state));
            }
            DialectKind::Moog6dof2000e => {
                row.extend_from_slice(&s.pose);
                row.push(f64::from(state));
            }
            DialectKind::Smc3 | DialectKind::OutputString => row.extend_from_slice(s.measured()),
        }
        row
    }
}

/// The path of the model's file beside `real`: `R.csv` → `R.model.csv`.
pub fn model_path(real: &Path) -> PathBuf {
    let stem = real
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "shadow".into());
    let ext = real
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_else(|| "csv".into());
    real.with_file_name(format!("{stem}.model.{ext}"))
}

/// Both sides' rows in memory, column-wise.
#[derive(Clone, Debug, Default)]
pub struct Side {
    pub t: Vec<f64>,
    pub columns: Vec<Vec<f64>>,
}

impl Side {
    fn push(&mut self, t: f64, row: &[f64]) {
        if self.columns.len() != row.len() {
            self.columns = vec![Vec::new(); row.len()];
        }
        self.t.push(t);
        for (c, &v) in self.columns.iter_mut().zip(row) {
            c.push(v);
        }
    }

    pub fn recording(&self, names: &[String]) -> Option<Recording> {
        Recording::new(names.to_vec(), self.t.clone(), self.columns.clone()).ok()
    }
}

/// Counts of rows not written.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Skipped {
    /// A decoded value was NaN or infinite (vmp: targets are NaN before the first demand),
    /// or the feedback lacks a channel of the layout (another actuator count).
    pub non_finite: u64,
    /// Before the previous row's time (a feedback that arrived out of order).
    pub not_later: u64,
    /// Replaced by a later feedback of the same time (two feedbacks of one controller tick:
    /// the later one is kept, it reports the newer setpoint).
    pub superseded: u64,
    /// Before the model had ticked (cannot happen after the first event) or with the model
    /// failed.
    pub no_model: u64,
}

/// Writes the rows (files optional) and keeps them in memory.
pub struct Recorder {
    pub layout: Layout,
    files: Option<(BufWriter<File>, BufWriter<File>)>,
    pub paths: Option<(PathBuf, PathBuf)>,
    pub real: Side,
    pub model: Side,
    pub rows: u64,
    pub skipped: Skipped,
    last_t: Option<f64>,
    /// The latest row, held until a row of a later time (or the end) shows it is the last of
    /// its time.
    pending: Option<(f64, Vec<f64>, Vec<f64>)>,
    pub error: Option<String>,
}

impl Recorder {
    /// `path`: where the real rows go (`R.model.csv` beside it for the model's); none keeps
    /// them in memory only.
    pub fn new(layout: Layout, path: Option<&Path>) -> Result<Recorder, ShadowError> {
        let (files, paths) = match path {
            Some(p) => {
                let mp = model_path(p);
                let open = |q: &Path| -> Result<BufWriter<File>, ShadowError> {
                    let path = || q.display().to_string();
                    let f = File::create(q).map_err(|source| ShadowError::CreateRecording {
                        path: path(),
                        source,
                    })?;
                    let mut w = BufWriter::new(f);
                    writeln!(w, "t,{}", layout.names.join(",")).map_err(|source| {
                        ShadowError::Write {
                            path: path(),
                            source,
                        }
                    })?;
                    Ok(w)
                };
                (Some((open(p)?, open(&mp)?)), Some((p.to_path_buf(), mp)))
            }
            None => (None, None),
        };
        Ok(Recorder {
            layout,
            files,
            paths,
            real: Side::default(),
            model: Side::default(),
            rows: 0,
            skipped: Skipped::default(),
            last_t: None,
            pending: None,
            error: None,
        })
    }

    /// One decoded feedback, recorded at shadow time `t_relay` (s) unless it has a time of its own, with the model's snapshot, its
    /// dialect's demand in force and its state code. Returns the rows written, if any.
    pub fn row(
        &mut self,
        obs: &Observation,
        t_relay: f64,
        model: Option<(&Snapshot, &[f64], u32)>,
    ) -> Option<(f64, Vec<f64>, Vec<f64>)> {
        let Some((snap, target, state)) = model else {
            self.skipped.no_model += 1;
            return None;
        };
        let t = obs.sim_time.unwrap_or(t_relay);
        let Some(real) = self.layout.real_row(obs, target) else {
            self.skipped.non_finite += 1;
            return None;
        };
        if !t.is_finite() || real.iter().any(|v| !v.is_finite()) {
            self.skipped.non_finite += 1;
            return None;
        }
        if self.last_t.is_some_and(|l| t < l) {
            self.skipped.not_later += 1;
            return None;
        }
        let model = self.layout.model_row(snap, target, state);
        if model.iter().any(|v| !v.is_finite()) {
            self.skipped.non_finite += 1;
            return None;
        }
        if self.last_t == Some(t) {
            // The same controller tick again: this later feedback replaces the held row.
            self.skipped.superseded += 1;
        } else {
            self.flush_pending();
        }
        self.last_t = Some(t);
        self.pending = Some((t, real.clone(), model.clone()));
        Some((t, real, model))
    }

    /// Write the held row.
    fn flush_pending(&mut self) {
        let Some((t, real, model)) = self.pending.take() else {
            return;
        };
        self.rows += 1;
        if (self.real.t.len()) < MAX_MEMORY_ROWS {
            self.real.push(t, &real);
            self.model.push(t, &model);
        }
        if let Some((rf, mf)) = &mut self.files {
            if let Err(e) = write_row(rf, t, &real).and_then(|()| write_row(mf, t, &model)) {
                self.error
                    .get_or_insert(format!("writing the recording: {e}"));
                self.files = None;
            }
        }
    }

    /// Write the held row and flush the files (at the end).
    pub fn finish(&mut self) {
        self.flush_pending();
        if let Some((rf, mf)) = &mut self.files {
            if let Err(e) = rf.flush().and_then(|()| mf.flush()) {
                self.error
                    .get_or_insert(format!("writing the recording: {e}"));
            }
        }
        self.files = None;
    }
}

/// Numbers in their shortest round-trip form (as `vmp run` writes them).
fn write_row(w: &mut impl Write, t: f64, row: &[f64]) -> std::io::Result<()> {
    write!(w, "{t}")?;
    for v in row {
        write!(w, ",{v}")?;
    }
    writeln!(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vmp_feedback(t: f64, target: f64) -> Observation {
        Observation {
            sim_time: Some(t),
            targets: Some(vec![target; 2]),
            measured: Some(vec![0.0; 2]),
            speed: Some(vec![0.0; 2]),
            effort: Some(vec![0.0; 2]),
            pose: Some([0.0; 6]),
            state: Some(2),
            faults: 0,
        }
    }

    /// A reply and a streamed feedback of one controller tick: the later one reports the newer
    /// setpoint, and `vmp fit` needs that one (keeping the first lost every new target that a
    /// 500 Hz stream reported first).
    #[test]
    fn regression_two_feedbacks_of_one_tick_kept_the_first() {
        let dir = std::env::temp_dir().join(format!("vmp-shadow-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.csv");
        let mut r = Recorder::new(Layout::new(DialectKind::Vmp, 2), Some(&path)).unwrap();
        let s = Snapshot::blank(0, 2, 0.0);
        let m = Some((&s, &[0.0, 0.0][..], 2));
        for (t, target) in [
            (0.001, 1.0),
            (0.002, 1.0),
            (0.002, 2.0),
            (0.0015, 9.0),
            (0.003, 3.0),
        ] {
            r.row(&vmp_feedback(t, target), 0.0, m);
        }
        r.finish();
        assert_eq!(
            (r.rows, r.skipped.superseded, r.skipped.not_later),
            (3, 1, 1)
        );
        let text = std::fs::read_to_string(&path).unwrap();
        let targets: Vec<&str> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap())
            .collect();
        assert_eq!(targets, ["1", "2", "3"], "{text}");
        assert_eq!(r.real.t, [0.001, 0.002, 0.003]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn model_file_sits_beside_the_recording() {
        assert_eq!(
            model_path(Path::new("/tmp/a/run.csv")),
            PathBuf::from("/tmp/a/run.model.csv")
        );
        assert_eq!(model_path(Path::new("x")), PathBuf::from("x.model.csv"));
    }

    #[test]
    fn layouts_name_the_contract_columns() {
        let v = Layout::new(DialectKind::Vmp, 2);
        assert_eq!(
            v.names.join(","),
            "target1,target2,thetam1,thetam2,omega1,omega2,tau1,tau2,x,y,z,roll,pitch,yaw,state"
        );
        let m = Layout::new(DialectKind::Moog6dof2000e, 6);
        assert_eq!(m.names.len(), 6 + 6 + 1);
        let s = Layout::new(DialectKind::Smc3, 3);
        assert_eq!(
            s.names.join(","),
            "target1,target2,target3,thetam1,thetam2,thetam3"
        );
        assert!(!s.measured[0] && s.measured[3]);
    }
}
