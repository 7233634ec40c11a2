//! `vmp sweep`: many variants of a platform over the same inputs, in parallel, one summary row
//! per variant × input.
//!
//! ```text
//! vmp sweep examples/t1r2_torque.sweep.toml --output torque.csv
//! vmp sweep FILE.sweep.toml --output part0.csv --shard 0/4 --no-timing
//! vmp sweep merge part*.csv --output all.csv
//! vmp sweep FILE.sweep.toml --output t.csv --find-min actuators.torque_peak --where "saturated_pct < 1"
//! ```
//!
//! - The sweep file: `spec` (base config, inputs, `[[vary]]` parameters by config path,
//!   `grid` or `one-at-a-time`).
//! - Every variant is checked first — config validation, the actuator count, every input
//!   parsed (IK for pose inputs) — and if any is invalid the sweep lists them by name
//!   (`actuators.torque_peak=-5`) and does not start.
//! - The runs go on a rayon pool (`--jobs N`, default all cores); each is a fresh [`Sim`]
//!   and deterministic, so the summary is the same whatever the thread count (apart from
//!   `wall_s`; `--no-timing` leaves that column out and the file is then byte for byte
//!   reproducible).
//! - The summary columns: `metrics`; the file format, `merge` and `--find-min`: `table`.
//! - `--shard I/N` runs the variants with index ≡ I (mod N), 0 ≤ I < N (shard 0 of 4 runs
//!   variants 0, 4, 8, …); every shard still validates every variant, so all shards refuse
//!   the same bad sweep.
//! - A run that fails midway (the physics diverged) is a row with that `status` and the
//!   figures of the ticks it ran; it does not stop the sweep.
//!
//! [`Sim`]: crate::sim::Sim

pub(crate) mod exec;
pub(crate) mod metrics;
pub(crate) mod path;
pub(crate) mod runner;
pub(crate) mod spec;
pub(crate) mod table;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

pub use exec::{prepare, run_sweep, validate, PrepareError, SweepError, SweepOptions};
pub use runner::{Runner, RunnerError};
pub use spec::{Mode, SpecError, Sweep, Variant};
pub use table::{
    check_query, find_min, merge, parse_shard, parse_where, ConditionError, MergeOptions,
    ShardError, Table, TableError,
};

/// `vmp sweep`: its settings, one per flag of `vmp sweep --help`.
#[derive(Debug, Clone)]
pub struct SweepSettings {
    /// The sweep file.
    pub file: PathBuf,
    /// The summary CSV (required unless `dry_run`).
    pub output: Option<PathBuf>,
    /// Worker threads (default: all cores).
    pub jobs: Option<u64>,
    /// Only the variants with index ≡ I (mod N).
    pub shard: Option<(usize, usize)>,
    /// Leave out the wall-time column.
    pub no_timing: bool,
    /// Each run's full recording into this directory too.
    pub record_dir: Option<PathBuf>,
    /// Check every variant and list them, run nothing.
    pub dry_run: bool,
    /// The parameter whose smallest qualifying value is printed (with `where_`).
    pub find_min: Option<String>,
    /// The conditions for `find_min`: `column OP number`, joined by `&&`.
    pub where_: Option<String>,
    /// No progress bar and no table on stdout.
    pub quiet: bool,
    /// Runs the inputs that are not command files (the CLI hands in the cue runner, so a
    /// sweep over vehicle logs is a sweep of `vmp cue` runs, the scores its columns).
    pub runner: Option<&'static dyn Runner>,
}

/// `vmp sweep merge`: its settings, one per flag of `vmp sweep merge --help`.
#[derive(Debug, Clone)]
pub struct MergeSettings {
    /// Shard summaries.
    pub files: Vec<PathBuf>,
    /// The merged summary.
    pub output: PathBuf,
    /// Merge even if variants are missing.
    pub allow_gaps: bool,
    /// Merge even if a variant × input appears twice (the first one is kept).
    pub allow_duplicates: bool,
    /// As for `vmp sweep`.
    pub find_min: Option<String>,
    /// As for `vmp sweep`.
    pub where_: Option<String>,
}

/// Why `vmp sweep` or `vmp sweep merge` stopped.
#[derive(Debug, thiserror::Error)]
pub enum SweepRunError {
    #[error("--where: {0}")]
    Where(ConditionError),
    #[error("--find-min: `{0}` is not a parameter the sweep varies")]
    FindMinNotVaried(String),
    #[error("expected --output FILE.csv")]
    NoOutput,
    #[error("--output {output}: no directory {dir}")]
    NoOutputDir { output: String, dir: String },
    #[error("merge into {path}")]
    MergeInto {
        path: String,
        #[source]
        source: TableError,
    },
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Sweep(#[from] SweepError),
    #[error(transparent)]
    Table(#[from] TableError),
}

/// `vmp sweep`.
pub fn run(args: &SweepSettings) -> Result<ExitCode, SweepRunError> {
    let file = &args.file;
    let conds = match &args.where_ {
        Some(w) => Some(parse_where(w).map_err(SweepRunError::Where)?),
        None => None,
    };
    let sweep = Sweep::load(file)?;
    if let Some(p) = &args.find_min {
        if !sweep.parameters.iter().any(|q| q.path == *p) {
            return Err(SweepRunError::FindMinNotVaried(p.clone()));
        }
    }
    if let (Some(p), Some(c)) = (&args.find_min, &conds) {
        check_query(&sweep.summary_columns(!args.no_timing, args.runner), p, c)?;
    }
    let jobs = args.jobs.map(|j| j as usize);
    let variants = sweep.variants();
    if args.dry_run {
        validate(&sweep, jobs, args.runner)?;
        for v in &variants {
            println!("{:>4}  {}", v.index, sweep.name(v));
        }
        eprintln!(
            "{} variants × {} inputs: all valid",
            variants.len(),
            sweep.inputs.len()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let Some(output) = &args.output else {
        return Err(SweepRunError::NoOutput);
    };
    check_output_dir(output)?;
    let opts = SweepOptions {
        jobs,
        shard: args.shard,
        timing: !args.no_timing,
        record_dir: args.record_dir.clone(),
        progress: !args.quiet,
        runner: args.runner,
    };
    let threads = jobs.unwrap_or_else(rayon::current_num_threads);
    let started = Instant::now();
    let table = run_sweep(&sweep, &opts)?;
    let wall = started.elapsed().as_secs_f64();
    table.write(output)?;
    if !args.quiet {
        if table.rows.len() <= 200 {
            print!("{}", table.markdown(sweep.parameters.len()));
        } else {
            println!("{} rows written to {}", table.rows.len(), output.display());
        }
    }
    print_totals(
        &table,
        &sweep,
        (args.shard, variants.len()),
        (wall, threads),
    );
    match (&args.find_min, conds) {
        (Some(p), Some(c)) => report_min(&table, p, &c),
        _ => Ok(ExitCode::SUCCESS),
    }
}

/// Fail before the runs, not after, when the summary cannot be written there.
fn check_output_dir(output: &std::path::Path) -> Result<(), SweepRunError> {
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            return Err(SweepRunError::NoOutputDir {
                output: output.display().to_string(),
                dir: dir.display().to_string(),
            });
        }
    }
    Ok(())
}

/// The runs, the time they took and how many did not finish, on stderr.
fn print_totals(
    table: &Table,
    sweep: &Sweep,
    (shard, variants): (Option<(usize, usize)>, usize),
    (wall, threads): (f64, usize),
) {
    let runs = table.rows.len();
    let bad = table
        .column("status")
        .map(|c| table.rows.iter().filter(|r| r[c] != "ok").count())
        .unwrap_or(0);
    eprintln!(
        "{runs} runs ({} variants × {} inputs{}) in {wall:.2} s on {threads} threads: {:.2} runs/s{}",
        runs / sweep.inputs.len().max(1),
        sweep.inputs.len(),
        match shard {
            Some((i, n)) => format!("; shard {i}/{n} of {variants} variants"),
            None => String::new(),
        },
        runs as f64 / wall.max(1e-9),
        if bad > 0 {
            format!("; {bad} runs did not finish (see `status`)")
        } else {
            String::new()
        }
    );
}

fn report_min(
    table: &Table,
    param: &str,
    conds: &[table::Condition],
) -> Result<ExitCode, SweepRunError> {
    let r = find_min(table, param, conds)?;
    let cond = conds
        .iter()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(" && ");
    let inputs = table.comment.inputs;
    match r.best {
        Some((x, v)) => {
            println!(
                "smallest {param} with {cond} on every input ({inputs}): {x} (variant {v}; {} of {} variants qualify)",
                r.qualifying, r.variants
            );
            if r.larger_failing.is_empty() {
                println!("every variant with a larger {param} also qualifies");
            } else {
                let list: Vec<String> = r
                    .larger_failing
                    .iter()
                    .take(10)
                    .map(|(v, x)| format!("variant {v} ({param}={x})"))
                    .collect();
                println!(
                    "note: {} variants with a larger {param} do not qualify: {}",
                    r.larger_failing.len(),
                    list.join(", ")
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        None => {
            println!(
                "no variant has {cond} on every input ({} variants)",
                r.variants
            );
            Ok(ExitCode::from(1))
        }
    }
}

/// `vmp sweep merge`.
pub fn run_merge(m: &MergeSettings) -> Result<ExitCode, SweepRunError> {
    let conds = match &m.where_ {
        Some(w) => Some(parse_where(w).map_err(SweepRunError::Where)?),
        None => None,
    };
    let mut tables = Vec::new();
    for f in &m.files {
        tables.push((f.display().to_string(), Table::read(f)?));
    }
    let (t, dups) = merge(
        &tables,
        MergeOptions {
            allow_gaps: m.allow_gaps,
            allow_duplicates: m.allow_duplicates,
        },
    )?;
    t.write(&m.output)
        .map_err(|source| SweepRunError::MergeInto {
            path: m.output.display().to_string(),
            source,
        })?;
    eprintln!(
        "merged {} files: {} rows of {} variants × {} inputs{}",
        m.files.len(),
        t.rows.len(),
        t.comment.variants,
        t.comment.inputs,
        if dups > 0 {
            format!(" ({dups} duplicate rows dropped)")
        } else {
            String::new()
        }
    );
    match (&m.find_min, conds) {
        (Some(p), Some(c)) => report_min(&t, p, &c),
        _ => Ok(ExitCode::SUCCESS),
    }
}
