//! Runs of another kind than `vmp run`'s over a sweep's inputs: a room above batch provides
//! them (the CLI hands in `vmp::cueing::sweep::CUE`: vehicle logs through `vmp cue`, the cue
//! scores as the summary's columns); batch knows nothing of what it runs.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use super::exec::{RunResult, SweepError};
use super::spec::{Input, Sweep};
use crate::config::Platform;

/// A kind of run over a sweep's inputs.
pub trait Runner: Sync + std::fmt::Debug {
    /// Whether it runs these inputs (a sweep's inputs are all of one kind: it takes them when
    /// it takes the first).
    fn takes(&self, inputs: &[Input]) -> bool;
    /// The summary's metric columns for `n` actuators.
    fn columns(&self, n: usize) -> Vec<String>;
    /// Whether an input can be run on a variant's platform (its error names file and line).
    fn check(&self, platform: &Platform, input: &Input) -> Result<(), String>;
    /// One run: the cells of [`Runner::columns`] and the ticks run, every tick recorded to
    /// `record` when given, `progress` told of ticks as they run.
    fn run(
        &self,
        platform: &Platform,
        input: &Input,
        record: Option<&mut dyn Write>,
        progress: &mut dyn FnMut(u64),
    ) -> Result<(Vec<String>, u64), RunnerError>;
}

/// Why a [`Runner`]'s run did not finish.
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    /// The run failed: the row's status.
    #[error("{0}")]
    Failed(String),
    /// The recording could not be written.
    #[error(transparent)]
    Write(#[from] std::io::Error),
}

/// The runner of the sweep's inputs, if it is not `vmp run`.
pub(super) fn runner_of(
    sweep: &Sweep,
    runner: Option<&'static dyn Runner>,
) -> Option<&'static dyn Runner> {
    runner.filter(|r| r.takes(&sweep.inputs))
}

/// One run of a [`Runner`]'s, recorded to `record` when given.
pub(super) fn run_other(
    runner: &dyn Runner,
    platform: &Platform,
    input: &Input,
    record: Option<PathBuf>,
    progress: &mut dyn FnMut(u64),
) -> Result<RunResult, SweepError> {
    let started = Instant::now();
    let write_error = |source| SweepError::Write {
        path: record.clone().unwrap_or_default(),
        source,
    };
    let mut writer = match &record {
        Some(path) => Some(BufWriter::new(File::create(path).map_err(write_error)?)),
        None => None,
    };
    let result = runner.run(
        platform,
        input,
        writer.as_mut().map(|w| w as &mut dyn Write),
        progress,
    );
    if let Some(w) = writer.as_mut() {
        w.flush().map_err(write_error)?;
    }
    let (cells, status, ticks) = match result {
        Ok((cells, ticks)) => (cells, "ok".to_string(), ticks),
        Err(RunnerError::Write(source)) => return Err(write_error(source)),
        Err(RunnerError::Failed(status)) => (Vec::new(), status, 0),
    };
    Ok(RunResult {
        cells,
        status,
        wall_s: started.elapsed().as_secs_f64(),
        ticks,
    })
}
