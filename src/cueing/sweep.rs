//! Sweeps over vehicle logs: each run a `vmp cue` run, the scores
//! ([`CueReport::columns`](super::cue::CueReport::columns)) as the summary's columns, so that
//! every `cueing.*` key is a sweep parameter and `--find-min`/`--where` work on the scores.

use std::io::Write;

use super::cue;
use super::score;
use super::vehicle;
use crate::batch::sweep::spec::Input;
use crate::batch::sweep::{Runner, RunnerError};
use crate::config::Platform;

/// The cue runner `vmp sweep` is given.
pub static CUE: CueRunner = CueRunner;

/// Runs vehicle logs through `vmp cue`.
#[derive(Debug)]
pub struct CueRunner;

fn read(platform: &Platform, input: &Input) -> Result<vehicle::Vehicle, String> {
    vehicle::parse(
        &input.text,
        &input.path.display().to_string(),
        platform.file.cueing.min_vehicle_rate_hz,
        platform.file.controller.rate_hz,
    )
    .map_err(|e| e.to_string())
}

impl Runner for CueRunner {
    fn takes(&self, inputs: &[Input]) -> bool {
        inputs
            .first()
            .is_some_and(|i| vehicle::is_vehicle_log(&i.text))
    }

    fn columns(&self, _n: usize) -> Vec<String> {
        cue::column_names()
    }

    fn check(&self, platform: &Platform, input: &Input) -> Result<(), String> {
        read(platform, input).map(|_| ())
    }

    fn run(
        &self,
        platform: &Platform,
        input: &Input,
        mut record: Option<&mut dyn Write>,
        progress: &mut dyn FnMut(u64),
    ) -> Result<(Vec<String>, u64), RunnerError> {
        let v = read(platform, input).map_err(RunnerError::Failed)?;
        let rate = platform.file.controller.rate_hz;
        if let Some(w) = record.as_mut() {
            writeln!(w, "{}", cue::header(platform.actuator_count()))?;
        }
        let mut row = Vec::new();
        let result = cue::simulate(platform, &v, |t| {
            if let Some(w) = record.as_mut() {
                cue::write_row(w, &mut row, rate, t)?;
            }
            if t.snapshot.tick % 1000 == 999 {
                progress(1000);
            }
            Ok(())
        });
        let report = match result {
            Ok(r) => r,
            Err(cue::CueError::Write(e)) => return Err(RunnerError::Write(e)),
            Err(e) => return Err(RunnerError::Failed(e.to_string())),
        };
        progress(report.ticks % 1000);
        let cells = report
            .columns()
            .into_iter()
            .map(|(_, x)| score::cell(x))
            .collect();
        Ok((cells, report.ticks))
    }
}
