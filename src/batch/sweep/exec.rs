//! Validating every variant, then running them in parallel.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use super::metrics::{self, Metrics};
use super::runner::{run_other, runner_of, Runner};
use super::spec::{fmt_value, Input, Sweep, Unreachable, Variant};
use super::table::{Comment, Table};
use crate::batch::run::{self, Commands, InputError, InputKind, RunOptions};
use crate::config::Platform;
use crate::kinematics::Pose;

/// Why a sweep did not run (or stopped).
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{}", fmt_invalid(.invalid, *.total))]
    Invalid {
        /// (variant index, name, error) of every invalid variant, in index order.
        invalid: Vec<(usize, String, String)>,
        total: usize,
    },
    #[error("shard {index}/{count}: expected 0 ≤ I < N")]
    Shard { index: usize, count: usize },
    #[error("--jobs: {0}")]
    Jobs(String),
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("--record-dir needs input files with distinct names; `{0}` appears twice")]
    RecordNames(String),
}

fn fmt_invalid(invalid: &[(usize, String, String)], total: usize) -> String {
    let mut s = format!(
        "{} of {} variants are invalid; nothing was run:",
        invalid.len(),
        total
    );
    for (i, name, e) in invalid.iter().take(20) {
        s.push_str(&format!("\n  variant {i} `{name}`: {e}"));
    }
    if invalid.len() > 20 {
        s.push_str(&format!("\n  … and {} more", invalid.len() - 20));
    }
    s
}

/// How to run a sweep.
#[derive(Debug, Clone, Default)]
pub struct SweepOptions {
    /// Worker threads (default: all cores).
    pub jobs: Option<usize>,
    /// `(I, N)`: run only the variants with index ≡ I (mod N).
    pub shard: Option<(usize, usize)>,
    /// Write the `wall_s` column.
    pub timing: bool,
    /// Write each run's full recording (`vmp run` columns) here.
    pub record_dir: Option<PathBuf>,
    /// Show a progress bar (only drawn on a terminal).
    pub progress: bool,
    /// Runs of another kind, for the inputs it takes ([`Runner`]).
    pub runner: Option<&'static dyn Runner>,
}

/// A command file made ready for one variant.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub commands: Commands,
    /// Every row's (tick, commanded pose), reachable or not (pose inputs).
    pub schedule: Option<Vec<(u64, Pose)>>,
    pub unreachable: u64,
    /// Simulated duration, s.
    pub duration: f64,
}

/// Why an input cannot be run by a variant.
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("{origin}:{line}: t = {t} is not after the previous row's {prev}")]
    RowNotAfter {
        origin: String,
        line: usize,
        t: f64,
        prev: f64,
    },
    #[error("{origin}: t = {first} is not after the previous row's {prev}")]
    SegmentNotAfter {
        origin: String,
        first: f64,
        prev: f64,
    },
    #[error("{origin}:{line}: expected 7 numbers")]
    NotSevenNumbers { origin: String, line: usize },
}

/// Parse an input for a variant (IK per row for pose inputs), as the sweep's `unreachable`
/// setting says.
pub fn prepare(
    sweep: &Sweep,
    platform: &Platform,
    input: &Input,
) -> Result<Prepared, PrepareError> {
    let origin = input.path.display().to_string();
    let (commands, unreachable, all) = match sweep.unreachable {
        Unreachable::Refuse => {
            let c = run::parse_commands(&input.text, &origin, platform)?;
            let all: Vec<(f64, Pose)> = c
                .times
                .iter()
                .copied()
                .zip(c.poses.iter().copied())
                .collect();
            (c, 0, all)
        }
        Unreachable::Hold => parse_holding(&input.text, &origin, platform)?,
    };
    let rate = platform.file.controller.rate_hz;
    let last = all
        .last()
        .map(|r| r.0)
        .unwrap_or_else(|| commands.last_time());
    let schedule = (commands.kind == InputKind::Poses).then(|| {
        all.iter()
            .map(|(t, p)| (run::tick_of(*t, rate), *p))
            .collect()
    });
    Ok(Prepared {
        commands,
        schedule,
        unreachable,
        duration: sweep.duration.unwrap_or(last),
    })
}

/// The reachable commands, the count of rows skipped, and every row's (t, pose).
type Holding = (Commands, u64, Vec<(f64, Pose)>);

/// Parse a command file, skipping (and counting) the pose rows the IK refuses. Returns the
/// reachable commands, the count, and every row's (t, pose).
fn parse_holding(text: &str, origin: &str, platform: &Platform) -> Result<Holding, PrepareError> {
    let lines: Vec<&str> = text.lines().collect();
    let Some(h) = lines.iter().position(|l| !l.trim().is_empty()) else {
        return Ok((run::parse_commands(text, origin, platform)?, 0, Vec::new()));
    };
    let parse = |from: usize, to: usize| {
        run::parse_commands(&segment(&lines, h, from, to), origin, platform)
    };
    let mut held = Held::default();
    let mut from = h + 1;
    let has_rows = |from: usize, to: usize| lines[from..to].iter().any(|l| !l.trim().is_empty());
    loop {
        match parse(from, lines.len()) {
            Ok(c) => {
                held.append(origin, c)?;
                break;
            }
            Err(InputError::NoRows { .. }) if held.out.is_some() || held.skipped > 0 => break,
            Err(InputError::Unreachable { line, t, .. }) => {
                let at = line - 1;
                if has_rows(from, at) {
                    held.append(origin, parse(from, at)?)?;
                } else if let Some(&(prev, _)) = held.rows.last() {
                    if t <= prev {
                        return Err(PrepareError::RowNotAfter {
                            origin: origin.to_string(),
                            line,
                            t,
                            prev,
                        });
                    }
                }
                held.skip(origin, (line, t), lines[at])?;
                from = at + 1;
            }
            Err(e) => return Err(e.into()),
        }
    }
    let commands = held.out.unwrap_or(Commands {
        kind: InputKind::Poses,
        times: Vec::new(),
        ticks: Vec::new(),
        targets: Vec::new(),
        poses: Vec::new(),
    });
    Ok((commands, held.skipped, held.rows))
}

/// The text of `lines[from..to]` after the header `lines[h]`, each on its own line number.
fn segment(lines: &[&str], h: usize, from: usize, to: usize) -> String {
    let mut s = String::with_capacity(16 + (to - from) * 64);
    for _ in 0..h {
        s.push('\n');
    }
    s.push_str(lines[h]);
    s.push('\n');
    for _ in h + 1..from {
        s.push('\n');
    }
    for l in &lines[from..to] {
        s.push_str(l);
        s.push('\n');
    }
    s
}

/// What [`parse_holding`] has gathered: the reachable commands, every row's (t, pose), and
/// how many rows it skipped.
#[derive(Default)]
struct Held {
    out: Option<Commands>,
    rows: Vec<(f64, Pose)>,
    skipped: u64,
}

impl Held {
    /// Reachable rows after the ones so far.
    fn append(&mut self, origin: &str, c: Commands) -> Result<(), PrepareError> {
        if let (Some(&(prev, _)), Some(&first)) = (self.rows.last(), c.times.first()) {
            if first <= prev {
                return Err(PrepareError::SegmentNotAfter {
                    origin: origin.to_string(),
                    first,
                    prev,
                });
            }
        }
        self.rows
            .extend(c.times.iter().copied().zip(c.poses.iter().copied()));
        match &mut self.out {
            None => self.out = Some(c),
            Some(o) => {
                o.times.extend(c.times);
                o.ticks.extend(c.ticks);
                o.targets.extend(c.targets);
                o.poses.extend(c.poses);
            }
        }
        Ok(())
    }

    /// The unreachable row `text` (file line `line`, time `t`): its pose counts, it is not run.
    fn skip(
        &mut self,
        origin: &str,
        (line, t): (usize, f64),
        text: &str,
    ) -> Result<(), PrepareError> {
        let cells: Vec<f64> = text
            .split(',')
            .filter_map(|c| c.trim().parse().ok())
            .collect();
        let [_, x, y, z, r, p, w] = cells[..] else {
            return Err(PrepareError::NotSevenNumbers {
                origin: origin.to_string(),
                line,
            });
        };
        self.rows.push((t, [x, y, z, r, p, w]));
        self.skipped += 1;
        Ok(())
    }
}

/// Check every variant (config, actuator count, each input) before anything runs; the
/// inputs by `runner` when it takes them.
pub fn validate(
    sweep: &Sweep,
    jobs: Option<usize>,
    runner: Option<&'static dyn Runner>,
) -> Result<(), SweepError> {
    let runner = runner_of(sweep, runner);
    let variants = sweep.variants();
    let n0 = match variants.first().map(|v| sweep.platform(v)) {
        Some(Ok(p)) => Some(p.actuator_count()),
        _ => None,
    };
    let check = |v: &Variant| -> Option<(usize, String, String)> {
        let fail = |e: String| Some((v.index, sweep.name(v), e));
        let p = match sweep.platform(v) {
            Ok(p) => p,
            Err(e) => return fail(crate::error::chain(&e)),
        };
        if let Some(n) = n0 {
            if p.actuator_count() != n {
                return fail(format!(
                    "{} actuators where variant 0 has {n}: a sweep's summary needs one count",
                    p.actuator_count()
                ));
            }
        }
        for i in &sweep.inputs {
            let checked = match runner {
                Some(r) => r.check(&p, i),
                None => prepare(sweep, &p, i).map(|_| ()).map_err(|e| e.to_string()),
            };
            if let Err(e) = checked {
                return fail(e);
            }
        }
        None
    };
    let invalid: Vec<_> = pool(jobs)?.install(|| variants.par_iter().filter_map(check).collect());
    if invalid.is_empty() {
        Ok(())
    } else {
        Err(SweepError::Invalid {
            invalid,
            total: variants.len(),
        })
    }
}

fn pool(jobs: Option<usize>) -> Result<rayon::ThreadPool, SweepError> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = jobs {
        b = b.num_threads(j);
    }
    b.build().map_err(|e| SweepError::Jobs(e.to_string()))
}

/// The outcome of one run.
pub(super) struct RunResult {
    pub(super) cells: Vec<String>,
    pub(super) status: String,
    pub(super) wall_s: f64,
    pub(super) ticks: u64,
}

impl Sweep {
    /// Every column the sweep's summary will have (the actuator count from its first variant
    /// that loads; an invalid sweep is refused by [`validate`] with its reasons), `runner`'s
    /// metrics when it takes the inputs.
    pub fn summary_columns(
        &self,
        timing: bool,
        runner: Option<&'static dyn Runner>,
    ) -> Vec<String> {
        let n = self
            .variants()
            .first()
            .and_then(|v| self.platform(v).ok())
            .map_or(0, |p| p.actuator_count());
        header(self, n, timing, runner_of(self, runner))
    }
}

/// The summary's metric columns: the run metrics, or the runner's.
fn metric_columns(runner: Option<&dyn Runner>, n: usize) -> Vec<String> {
    match runner {
        Some(r) => r.columns(n),
        None => metrics::columns(n),
    }
}

/// The summary's columns (the metrics `runner`'s when given).
pub fn header(sweep: &Sweep, n: usize, timing: bool, runner: Option<&dyn Runner>) -> Vec<String> {
    let mut h = vec!["variant".to_string()];
    h.extend(sweep.parameters.iter().map(|p| p.path.clone()));
    h.extend(["input", "status", "ticks"].map(String::from));
    h.extend(metric_columns(runner, n));
    if timing {
        h.push("wall_s".to_string());
    }
    h
}

fn record_path(dir: &Path, variant: usize, width: usize, input: &Input) -> PathBuf {
    let stem = input
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "input".into());
    dir.join(format!("{variant:0width$}_{stem}.csv"))
}

fn run_one(
    sweep: &Sweep,
    (v, runner): (&Variant, Option<&dyn Runner>),
    input: &Input,
    record: Option<PathBuf>,
    mut progress: impl FnMut(u64),
) -> Result<RunResult, SweepError> {
    let started = Instant::now();
    // Validated before: these cannot fail now, but a failure is still a row, not a panic.
    let platform = match sweep.platform(v) {
        Ok(p) => p,
        Err(e) => return Ok(failed(format!("{e}"), started)),
    };
    if let Some(r) = runner {
        return run_other(r, &platform, input, record, &mut progress);
    }
    let prep = match prepare(sweep, &platform, input) {
        Ok(p) => p,
        Err(e) => return Ok(failed(e.to_string(), started)),
    };
    let n = platform.actuator_count();
    let rate = platform.file.controller.rate_hz;
    let mut m = Metrics::new(n, platform.dt());
    m.unreachable = prep.unreachable;
    let mut writer = match &record {
        Some(path) => Some(open_record(path, n)?),
        None => None,
    };
    let mut schedule = prep.schedule.as_deref().map(Commanded::new);
    let opts = RunOptions {
        duration: Some(prep.duration),
        every: 1,
    };
    let result = run::simulate(&platform, &prep.commands, &opts, |s, _| {
        m.add(s, schedule.as_mut().map(|c| c.at(s.tick)));
        if let Some(w) = writer.as_mut() {
            crate::recording::write_row(w, s, rate)?;
        }
        if s.tick % 1000 == 999 {
            progress(1000);
        }
        Ok(())
    });
    progress(m.ticks % 1000);
    if let (Some(w), Some(path)) = (writer.as_mut(), &record) {
        w.flush().map_err(|source| SweepError::Write {
            path: path.clone(),
            source,
        })?;
    }
    let status = match result {
        Ok(_) => "ok".to_string(),
        Err(run::RunError::Write(source)) => {
            return Err(SweepError::Write {
                path: record.unwrap_or_default(),
                source,
            })
        }
        Err(e) => e.to_string(),
    };
    let mut cells = Vec::new();
    m.write_cells(&mut cells, prep.schedule.is_some());
    Ok(RunResult {
        cells,
        status,
        wall_s: started.elapsed().as_secs_f64(),
        ticks: m.ticks,
    })
}

/// A recording file with its header written.
fn open_record(path: &Path, n: usize) -> Result<BufWriter<File>, SweepError> {
    let write_error = |source| SweepError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut w = BufWriter::new(File::create(path).map_err(write_error)?);
    writeln!(w, "{}", crate::recording::header(n)).map_err(write_error)?;
    Ok(w)
}

/// The pose commanded at each tick, from the (tick, pose) rows of a pose input.
struct Commanded<'a> {
    rows: &'a [(u64, Pose)],
    next: usize,
    pose: Pose,
}

impl<'a> Commanded<'a> {
    fn new(rows: &'a [(u64, Pose)]) -> Commanded<'a> {
        Commanded {
            rows,
            next: 0,
            pose: [0.0; 6],
        }
    }
    /// The pose in force at `tick` (ticks come in increasing order).
    fn at(&mut self, tick: u64) -> &Pose {
        while self.next < self.rows.len() && self.rows[self.next].0 <= tick {
            self.pose = self.rows[self.next].1;
            self.next += 1;
        }
        &self.pose
    }
}

fn failed(status: String, started: Instant) -> RunResult {
    RunResult {
        cells: Vec::new(),
        status,
        wall_s: started.elapsed().as_secs_f64(),
        ticks: 0,
    }
}

/// The ticks a run of a variant over an input takes (for the progress bar).
fn ticks_of(sweep: &Sweep, input: &Input, rate: f64) -> u64 {
    let last = sweep.duration.unwrap_or_else(|| {
        input
            .text
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .and_then(|l| l.split(',').next())
            .and_then(|c| c.trim().parse::<f64>().ok())
            .unwrap_or(0.0)
    });
    run::tick_of(last, rate) + 1
}

/// Validate, then run the sweep (or its shard). Rows come out in variant order, then input
/// order, whatever order the runs finish in.
pub fn run_sweep(sweep: &Sweep, opts: &SweepOptions) -> Result<Table, SweepError> {
    let (si, sn) = check_options(sweep, opts)?;
    validate(sweep, opts.jobs, opts.runner)?;
    let runner = runner_of(sweep, opts.runner);
    let variants = sweep.variants();
    let base = sweep
        .platform(&variants[0])
        .map_err(|e| SweepError::Invalid {
            invalid: vec![(0, sweep.name(&variants[0]), e.to_string())],
            total: variants.len(),
        })?;
    let n = base.actuator_count();
    let rate = base.file.controller.rate_hz;
    if let Some(dir) = &opts.record_dir {
        std::fs::create_dir_all(dir).map_err(|source| SweepError::Write {
            path: dir.clone(),
            source,
        })?;
    }
    let width = 4.max(variants.len().saturating_sub(1).to_string().len());
    let items: Vec<(usize, usize)> = variants
        .iter()
        .filter(|v| v.index % sn == si)
        .flat_map(|v| (0..sweep.inputs.len()).map(move |j| (v.index, j)))
        .collect();
    let total_ticks: u64 = items
        .iter()
        .map(|&(_, j)| ticks_of(sweep, &sweep.inputs[j], rate))
        .sum();
    let bar = progress_bar(opts.progress, total_ticks);
    let stop = AtomicBool::new(false);
    let results: Vec<Result<RunResult, SweepError>> = pool(opts.jobs)?.install(|| {
        items
            .par_iter()
            .map(|&(vi, j)| {
                if stop.load(Ordering::Relaxed) {
                    return Ok(failed(
                        "not run (an earlier run could not be written)".into(),
                        Instant::now(),
                    ));
                }
                let input = &sweep.inputs[j];
                let record = opts
                    .record_dir
                    .as_ref()
                    .map(|d| record_path(d, vi, width, input));
                let r = run_one(sweep, (&variants[vi], runner), input, record, |k| {
                    if let Some(b) = &bar {
                        b.inc(k);
                    }
                });
                if r.is_err() {
                    stop.store(true, Ordering::Relaxed);
                }
                r
            })
            .collect()
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut rows = Vec::with_capacity(items.len());
    for (&(vi, j), r) in items.iter().zip(results) {
        rows.push(summary_row(
            sweep,
            (&variants[vi], j),
            r?,
            metric_columns(runner, n).len(),
            opts.timing,
        ));
    }
    Ok(Table {
        comment: Comment {
            sweep: sweep_name(&sweep.origin),
            fingerprint: sweep.fingerprint(),
            variants: variants.len(),
            inputs: sweep.inputs.len(),
            shard: opts.shard.filter(|&(_, n)| n > 1),
        },
        header: header(sweep, n, opts.timing, runner),
        rows,
    })
}

/// The shard `(index, count)` of the options, after checking them against the sweep.
fn check_options(sweep: &Sweep, opts: &SweepOptions) -> Result<(usize, usize), SweepError> {
    let (si, sn) = opts.shard.unwrap_or((0, 1));
    if sn == 0 || si >= sn {
        return Err(SweepError::Shard {
            index: si,
            count: sn,
        });
    }
    if let Some(0) = opts.jobs {
        return Err(SweepError::Jobs("expected at least 1".into()));
    }
    if opts.record_dir.is_some() {
        let mut seen = std::collections::HashSet::new();
        for i in &sweep.inputs {
            let stem = i
                .path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !seen.insert(stem.clone()) {
                return Err(SweepError::RecordNames(stem));
            }
        }
    }
    Ok((si, sn))
}

/// The summary row of variant `v` on input `j`, with `metric_count` metric columns.
fn summary_row(
    sweep: &Sweep,
    (v, j): (&Variant, usize),
    r: RunResult,
    metric_count: usize,
    timing: bool,
) -> Vec<String> {
    let mut cells = vec![v.index.to_string()];
    cells.extend((0..sweep.parameters.len()).map(|k| fmt_value(sweep.value(v, k))));
    cells.push(sweep.inputs[j].name.clone());
    cells.push(r.status);
    cells.push(r.ticks.to_string());
    let mut m = r.cells;
    m.resize(metric_count, String::new());
    cells.extend(m);
    if timing {
        cells.push(format!("{:.3}", r.wall_s));
    }
    cells
}

fn sweep_name(origin: &str) -> String {
    Path::new(origin)
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| origin.to_string())
}

fn progress_bar(enabled: bool, total: u64) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if !enabled || !std::io::stderr().is_terminal() {
        return None;
    }
    let b = indicatif::ProgressBar::new(total);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {percent:>3}% of {human_len} ticks, {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(b)
}
