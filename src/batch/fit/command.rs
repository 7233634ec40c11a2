//! `vmp fit` as a command: its settings, the checks of its arguments, the search run on a
//! pool, the report printed and the fitted file written.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use super::model::{EvalError, FreeError};
use super::output::{self, OutputError};
use super::verdict::{self, Assessment};
use super::{fit, fmt_num, recording, Delay, FitInputError, FitRecording, FitReport, Problem};
use super::{rows, Status};
use crate::config::ConfigError;

/// `vmp fit`: its settings, one per flag of `vmp fit --help`.
#[derive(Debug, Clone)]
pub struct FitSettings {
    /// The platform file to start from.
    pub config: PathBuf,
    /// The recording to reproduce.
    pub recording: PathBuf,
    /// The parameters to fit, by their path in the platform file (comma-separated).
    pub free: Vec<String>,
    /// Write the platform file with the fitted values here (only when the fit converged).
    pub output: Option<PathBuf>,
    /// Score only these channels (comma-separated names or `prefix*` patterns; default: every
    /// measured channel, `theta*` left out when `thetam*` is there).
    pub channels: Option<Vec<String>>,
    /// Most Jacobians the search computes.
    pub max_iterations: usize,
    /// Worker threads (default: all cores).
    pub jobs: Option<u64>,
    /// Score only the rows from this time on, s; the rows before are replayed, not scored (a
    /// live session's start: parked, engaging).
    pub from: f64,
    /// When a row's command takes effect: at the first tick at or after its time plus this
    /// many seconds, or `auto`: the best of 0 … 3 ticks (rows on the tick grid) or of −1 … +3
    /// ticks to an eighth, then fitted with the parameters (rows timed by their arrival).
    pub delay: Delay,
    /// A step in `t` up to this long (s) is not a gap (default: up to 3 median steps).
    pub max_gap: Option<f64>,
    /// Score the rows where the controller reports a state the replay does not model (parked,
    /// parking, a fault, …) and their settling too (`rows`).
    pub all_states: bool,
    /// Multiple shooting: the recording fitted in windows (`super::shooting`).
    pub windows: bool,
}

/// The report as text: parameters, channels, warnings.
pub fn render(report: &FitReport, rec: &FitRecording) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} rows, {:.3} s",
        rec.origin,
        rec.t.len(),
        rec.duration()
    );
    let _ = writeln!(
        s,
        "\n| parameter | start | fitted | ± 1σ | change |\n| --- | ---: | ---: | ---: | ---: |"
    );
    for e in &report.estimates {
        let change = if e.start != 0.0 {
            format!("{:+.2} %", 100.0 * (e.fitted - e.start) / e.start.abs())
        } else {
            fmt_num(e.fitted - e.start)
        };
        let sigma = match e.sigma {
            Some(sg) if e.fitted != 0.0 => {
                let pct = 100.0 * sg / e.fitted.abs();
                if pct >= 0.01 {
                    format!("{} ({pct:.2} %)", fmt_num(sg))
                } else {
                    format!("{} ({pct:.1e} %)", fmt_num(sg))
                }
            }
            Some(sg) => fmt_num(sg),
            None => "not fitted".into(),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {sigma} | {change} |",
            e.path,
            fmt_num(e.start),
            fmt_num(e.fitted)
        );
    }
    let _ = writeln!(
        s,
        "\n| channel | NRMSE before % | after % | noise and rounding % |\n| --- | ---: | ---: | ---: |"
    );
    let floors = report.assessment.channels.iter().map(|c| c.floor);
    for ((name, b, a), f) in report.channels.iter().zip(floors) {
        let _ = writeln!(s, "| {name} | {b:.4} | {a:.4} | {:.4} |", 100.0 * f);
    }
    let (mb, ma) = report.misfits();
    let _ = writeln!(
        s,
        "\nmisfit √ΣNRMSE²: {mb:.4} % with the start values, {ma:.4} % fitted (the same rows, delay and phase); noise and rounding explain {:.4} %",
        100.0 * report.assessment.floor()
    );
    if let (Some((bn, b)), Some((an, a))) = report.worst() {
        let _ = writeln!(
            s,
            "\nworst channel: {bn} {b:.4} % before, {an} {a:.4} % after"
        );
    }
    for w in &report.warnings {
        let _ = writeln!(s, "warning: {w}");
    }
    for n in &report.notes {
        let _ = writeln!(s, "note: {n}");
    }
    s
}

/// The comment at the top of the fitted file.
fn provenance(report: &FitReport, args: &FitSettings, rec: &FitRecording) -> String {
    let mut s = format!(
        "Fitted by `vmp fit` from {} to the recording {} ({} rows, {:.3} s):\n",
        args.config.display(),
        rec.origin,
        rec.t.len(),
        rec.duration()
    );
    for e in report.estimates.iter() {
        match e.sigma {
            Some(sg) => {
                let _ = writeln!(
                    s,
                    "  {}: {} -> {} (± {})",
                    e.path,
                    fmt_num(e.start),
                    fmt_num(e.fitted),
                    fmt_num(sg)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "  {}: {} (no effect, not fitted)",
                    e.path,
                    fmt_num(e.start)
                );
            }
        }
    }
    if let (Some((bn, b)), Some((an, a))) = report.worst() {
        let _ = writeln!(
            s,
            "Worst channel NRMSE: {bn} {b:.4} % with the start values, {an} {a:.4} % fitted."
        );
    }
    let _ = writeln!(
        s,
        "Commands taken to act {} ms after their rows; rows from {} s scored.",
        1e3 * report.delay,
        args.from
    );
    s.push_str("Every other value is the original file's.");
    s
}

/// Why `vmp fit` stopped before a verdict.
#[derive(Debug, thiserror::Error)]
pub enum FitRunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{path}: cannot read")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("--from {0}: a time in s, ≥ 0")]
    From(f64),
    #[error("--max-gap {0}: a duration in s, > 0")]
    MaxGap(f64),
    #[error(transparent)]
    Input(#[from] FitInputError),
    #[error(transparent)]
    Free(#[from] FreeError),
    #[error("{origin}: {summary} (the recording ends at {end} s); a fit needs at least {min} (--from, --all-states)")]
    TooFewRows {
        origin: String,
        summary: String,
        end: f64,
        min: usize,
    },
    #[error("{origin}: no channel to score ({why})")]
    NoChannel { origin: String, why: String },
    #[error("--output {output}: no directory {dir}")]
    NoOutputDir { output: String, dir: String },
    #[error("--jobs: cannot start the worker threads")]
    Jobs(#[source] rayon::ThreadPoolBuildError),
    #[error("the model does not run with the start values")]
    Start(#[source] EvalError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("cannot write {path}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// `vmp fit …`.
pub fn run(args: &FitSettings) -> Result<ExitCode, FitRunError> {
    let platform = crate::config::load(&args.config)?;
    let text = std::fs::read_to_string(&args.config).map_err(|source| FitRunError::Read {
        path: args.config.display().to_string(),
        source,
    })?;
    if !(args.from.is_finite() && args.from >= 0.0) {
        return Err(FitRunError::From(args.from));
    }
    if let Some(g) = args.max_gap {
        if !(g.is_finite() && g > 0.0) {
            return Err(FitRunError::MaxGap(g));
        }
    }
    let rec = FitRecording::read_with(&args.recording, platform.actuator_count(), args.max_gap)?;
    rec.check_travel(platform.kinematics.limits())?;
    let selection = rows::select(&rec, args.from, platform.server.dialect, args.all_states);
    if selection.rows.len() < recording::MIN_ROWS {
        return Err(FitRunError::TooFewRows {
            origin: rec.origin.clone(),
            summary: selection.summary(),
            end: rec.duration(),
            min: recording::MIN_ROWS,
        });
    }
    let (mut problem, mut notes) = Problem::new(
        &platform,
        &args.free,
        &rec,
        args.channels.as_deref(),
        selection.rows.clone(),
    )?;
    if !selection.left_out.is_empty() {
        notes.push(format!(
            "{} (replayed, not scored{})",
            selection.summary(),
            if args.all_states {
                ""
            } else {
                "; --all-states scores the rows of every state"
            }
        ));
    }
    if problem.scored.is_empty() {
        return Err(FitRunError::NoChannel {
            origin: rec.origin.clone(),
            why: if notes.is_empty() {
                "--channels selects none".to_string()
            } else {
                notes.join("; ")
            },
        });
    }
    if let Some(out) = &args.output {
        check_output_dir(out)?;
    }
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = args.jobs {
        b = b.num_threads(j as usize);
    }
    let pool = b.build().map_err(FitRunError::Jobs)?;
    let fitted = pool.install(|| {
        if args.windows {
            notes.push(super::shooting::choose(&mut problem)?);
        }
        fit(&mut problem, args.max_iterations, args.delay)
    });
    let mut report = match fitted {
        Err(EvalError::NotThisMachine { t, reason }) => {
            println!("{}", not_this_machine(t, &reason, args));
            return Ok(ExitCode::from(1));
        }
        r => r.map_err(FitRunError::Start)?,
    };
    notes.append(&mut report.notes);
    report.notes = notes;
    print!("{}", render(&report, &rec));
    let (before, after) = report.misfits();
    let failing = report.assessment.failing();
    match (&report.status, after < before) {
        (Status::Converged(_), _) if !failing.is_empty() => {
            println!("{}", not_reproducing(&report.assessment, args));
            Ok(ExitCode::from(1))
        }
        (Status::Converged(why), true) => {
            println!("converged: {why}");
            if let Some(out) = &args.output {
                let fitted_tree = problem.tree(
                    &report
                        .estimates
                        .iter()
                        .map(|e| e.fitted)
                        .collect::<Vec<_>>(),
                );
                let body = output::fitted_text(
                    &text,
                    &out.display().to_string(),
                    &report.fitted_values(),
                    &fitted_tree,
                    &provenance(&report, args, &rec),
                )?;
                std::fs::write(out, body).map_err(|source| FitRunError::Write {
                    path: out.display().to_string(),
                    source,
                })?;
                println!("wrote {}", out.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        (Status::Converged(why), false) => {
            println!("converged ({why}), but the misfit did not go down ({before:.4} % with the start values, {after:.4} % fitted): nothing written");
            Ok(ExitCode::from(1))
        }
        (Status::NotConverged(why), _) => {
            println!(
                "did not converge: {why}; nothing written (the figures above are where the search stopped)"
            );
            if !failing.is_empty() {
                println!("{}", not_reproducing(&report.assessment, args));
            }
            Ok(ExitCode::from(1))
        }
    }
}

/// `--output`'s folder exists (checked before the fit, not after its minutes).
fn check_output_dir(out: &std::path::Path) -> Result<(), FitRunError> {
    match out.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) if !dir.is_dir() => Err(FitRunError::NoOutputDir {
            output: out.display().to_string(),
            dir: dir.display().to_string(),
        }),
        _ => Ok(()),
    }
}

/// The verdict of a fit in windows whose model cannot start a window from the recorded state:
/// the machine's geometry is not the file's (a rod, a crank, a joint's place), and no value of
/// the free parameters makes up for it.
fn not_this_machine(t: f64, reason: &str, args: &FitSettings) -> String {
    format!(
        "does not reproduce the recording: the window from t = {t:.3} s cannot start from the recorded state ({reason}): {} does not have the recorded pose at the recorded actuator positions; nothing written\nwhat to try: check that {} is this machine (its geometry: rod and crank lengths, the joints' places, the home height), or free the geometry it differs in (--free); `vmp fit` without --windows shows where the free replay parts from the recording",
        args.config.display(),
        args.config.display()
    )
}

/// The verdict of a fit that does not reproduce the recording: by how much, the channels and
/// times where it does not, and what to try.
fn not_reproducing(a: &Assessment, args: &FitSettings) -> String {
    let (misfit, floor) = (a.misfit(), a.floor());
    let mut s = format!(
        "does not reproduce the recording: the misfit left, {:.4} %, is {:.0} times what its noise and rounding explain ({:.4} %); nothing written",
        100.0 * misfit,
        misfit / floor.max(f64::MIN_POSITIVE),
        100.0 * floor
    );
    for c in a.failing() {
        let spans: Vec<String> = c
            .spans
            .iter()
            .map(|(from, to, local)| format!("{from:.1}–{to:.1} s ({:.4} %)", 100.0 * local))
            .collect();
        let _ = write!(
            s,
            "\n  `{}`: {:.4} %, over {} times its noise and rounding ({:.4} %){}",
            c.name,
            100.0 * c.nrmse,
            verdict::NOT_REPRODUCED,
            100.0 * c.floor,
            if spans.is_empty() {
                String::new()
            } else {
                format!(", worst at {}", spans.join(", "))
            }
        );
    }
    let _ = write!(
        s,
        "\nwhat to try: compare the two there (`vmp view`, `vmp compare`); free the parameters this machine differs in (--free); check that {} is this machine (its geometry, its travel, its controller); fix the command delay (--delay); score only what the model can follow (--from, --channels{}){}",
        args.config.display(),
        if args.all_states {
            "; without --all-states the rows of other states are left out"
        } else {
            ""
        },
        if args.windows {
            ""
        } else {
            "; a recording that saturates, or of a machine whose motion is sensitive to its parameters: fit it in windows (--windows)"
        }
    );
    s
}
