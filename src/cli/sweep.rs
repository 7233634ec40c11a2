//! `vmp sweep` and `vmp sweep merge`: many variants of a platform, in parallel (over vehicle
//! logs: of `vmp cue` runs, the cue scores as the summary's columns).

use std::path::PathBuf;
use std::process::ExitCode;

use vmp::batch::sweep::{parse_shard, MergeSettings, SweepSettings};

const AFTER_HELP: &str = "\
The sweep file (TOML; paths relative to it):
  base = \"../config/t1r2.toml\"     inputs = [\"a.csv\", \"b.csv\"]
  mode = \"grid\" | \"one-at-a-time\"  duration = 10.0 (optional)
  unreachable = \"refuse\" | \"hold\"  unset = [\"geometry.home_height\"]   [set] \"controller.kd\" = 120.0
  [[vary]] path = \"actuators.torque_peak\"  values = [100, 200]  | from = 100, to = 400, step = 25 | count = 13

Summary (--output): a `# vmp sweep:` comment line, then CSV: variant, the parameters, input,
status, ticks, per actuator i track_rms/track_max (rad), tau_peak/tau_rms (N*m), sat_pct,
speed_pct (% of ticks), endstop_ticks (ticks), endstop_hits (entries), omega_peak (rad/s); the
same overall (saturated_pct/speed_limited_pct: ticks with any actuator so), pose_pos_rms/max
(m), pose_ang_rms/max (rad) against the commanded pose (pose inputs), unreachable (rows skipped
with unreachable = \"hold\"), lin_acc_peak (m/s^2), ang_acc_peak (rad/s^2), rod_err_max (m),
wall_s. Rows in variant order, then input order.

Over vehicle logs (`t,fx,fy,fz,p,q,r`) each run is a `vmp cue` run: every `cueing.*` key is a
parameter and the columns after `ticks` are the cue scores (cue_* the simulated machine,
ideal_* the ideal one: false_pct, missing_pct, workspace_pct, unreachable_ticks, per axis
<axis>_rms/_corr/_delay_s/_false_pct/_missing_pct; docs/cueing.md).

Exit status: 0 = done (and --find-min found a variant), 1 = --find-min found none,
2 = error (bad sweep file, invalid variant, unknown parameter path, ...).";

/// `vmp sweep`: arguments.
#[derive(clap::Args, Debug, Clone)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = AFTER_HELP
)]
pub struct SweepArgs {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    /// The sweep file.
    #[arg(value_name = "FILE.sweep.toml", required = true)]
    file: Option<PathBuf>,
    /// The summary CSV.
    #[arg(long, value_name = "FILE.csv", required_unless_present = "dry_run")]
    output: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    jobs: Option<u64>,
    /// Run only every N-th variant starting at I (0-based): indices ≡ I (mod N).
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Leave out the wall-time column (the file is then reproducible byte for byte).
    #[arg(long)]
    no_timing: bool,
    /// Also write each run's full recording (`vmp run` columns) into DIR as
    /// `<variant>_<input stem>.csv`.
    #[arg(long, value_name = "DIR")]
    record_dir: Option<PathBuf>,
    /// Check every variant and list them, run nothing.
    #[arg(long)]
    dry_run: bool,
    /// Print the variant whose value of this parameter is smallest among those meeting
    /// --where on every input.
    #[arg(long, value_name = "PATH", requires = "where_")]
    find_min: Option<String>,
    /// Conditions for --find-min: `column OP number`, joined by `&&`, e.g. "saturated_pct < 1".
    #[arg(long = "where", value_name = "EXPR", requires = "find_min")]
    where_: Option<String>,
    /// No progress bar and no table on stdout.
    #[arg(long)]
    quiet: bool,
}

/// `vmp sweep merge`.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum SweepCommand {
    /// Join shard summaries into one (checks they are of one sweep, orders rows by variant).
    Merge(MergeArgs),
}

/// `vmp sweep merge`: arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// Shard summaries.
    #[arg(value_name = "A.csv", required = true)]
    files: Vec<PathBuf>,
    /// The merged summary.
    #[arg(long, value_name = "ALL.csv")]
    output: PathBuf,
    /// Merge even if variants are missing.
    #[arg(long)]
    allow_gaps: bool,
    /// Merge even if a variant × input appears twice (the first one is kept).
    #[arg(long)]
    allow_duplicates: bool,
    /// As for `vmp sweep`.
    #[arg(long, value_name = "PATH", requires = "where_")]
    find_min: Option<String>,
    /// As for `vmp sweep`.
    #[arg(long = "where", value_name = "EXPR", requires = "find_min")]
    where_: Option<String>,
}

pub fn run(args: &SweepArgs) -> anyhow::Result<ExitCode> {
    if let Some(SweepCommand::Merge(m)) = &args.command {
        return Ok(vmp::batch::sweep::run_merge(&MergeSettings {
            files: m.files.clone(),
            output: m.output.clone(),
            allow_gaps: m.allow_gaps,
            allow_duplicates: m.allow_duplicates,
            find_min: m.find_min.clone(),
            where_: m.where_.clone(),
        })?);
    }
    let Some(file) = &args.file else {
        anyhow::bail!("expected a sweep file (or `vmp sweep merge`)");
    };
    Ok(vmp::batch::sweep::run(&SweepSettings {
        file: file.clone(),
        output: args.output.clone(),
        jobs: args.jobs,
        shard: args.shard,
        no_timing: args.no_timing,
        record_dir: args.record_dir.clone(),
        dry_run: args.dry_run,
        find_min: args.find_min.clone(),
        where_: args.where_.clone(),
        quiet: args.quiet,
        runner: Some(&vmp::cueing::sweep::CUE),
    })?)
}
