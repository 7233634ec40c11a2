//! `vmp compare A.csv B.csv`: how far recording B is from reference A, channel by channel.
//!
//! The figure a validation of a virtual platform against a real one quotes is the NRMSE per
//! channel (RMS of B − A over the peak-to-peak range of A; < 3 % is the published bar). This
//! module is both the CLI and the library the validation tests and sweeps use:
//!
//! ```no_run
//! use vmp::batch::compare::{compare, CompareOptions};
//! use vmp::recording::Recording;
//! let a = Recording::read_csv("reference.csv")?;
//! let b = Recording::read_csv("run.csv")?;
//! let report = compare(&a, &b, &CompareOptions::default())?;
//! if let Some(worst) = report.worst_channel() {
//!     println!("{}: {:.2} %", worst.name, worst.nrmse_pct.unwrap_or(0.0));
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The definitions (alignment, delay sign, smoothing) are in [`analysis`].

pub mod analysis;
pub(crate) mod plot;

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use serde::Serialize;

use crate::recording::{Recording, RecordingError};

pub use analysis::score;
pub use analysis::{
    align, compare, matches_pattern, AlignedChannel, Alignment, ChannelReport, CompareError,
    CompareOptions, Delay, Overlap, Report,
};
pub use plot::{write_svg, PlotError, PlotLabels};

/// `vmp compare`: what to compare and where the report goes (the flags of
/// `vmp compare --help`).
#[derive(Debug, Clone)]
pub struct CompareSettings {
    /// The reference recording (A).
    pub a: PathBuf,
    /// The recording compared against A (B).
    pub b: PathBuf,
    /// How they are compared.
    pub options: CompareOptions,
    /// The verdict's bound: the worst channel's NRMSE at most this, %.
    pub max_pct: Option<f64>,
    /// The report as JSON here too.
    pub json: Option<PathBuf>,
    /// Every channel of A and B and their difference drawn into this SVG too.
    pub plot: Option<PathBuf>,
}

/// The verdict of `--max-pct`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Verdict {
    pub max_pct: f64,
    pub pass: bool,
}

/// Whether `report` is within `max_pct`: its worst NRMSE is at most `max_pct`. A report with no
/// scored channel does not pass (there is nothing to vouch for).
pub fn verdict(report: &Report, max_pct: f64) -> Verdict {
    let pass = report
        .worst_channel()
        .and_then(|c| c.nrmse_pct)
        .is_some_and(|p| p <= max_pct);
    Verdict { max_pct, pass }
}

#[derive(Serialize)]
struct JsonFile {
    path: String,
    samples: usize,
    t_start: f64,
    t_end: f64,
}

impl JsonFile {
    fn of(path: &std::path::Path, r: &Recording) -> Self {
        Self {
            path: path.display().to_string(),
            samples: r.len(),
            t_start: r.t.first().copied().unwrap_or(0.0),
            t_end: r.t.last().copied().unwrap_or(0.0),
        }
    }
}

#[derive(Serialize)]
struct JsonOptions<'a> {
    channels: Option<&'a [String]>,
    max_delay_s: f64,
    smooth_width_s: f64,
    smooth_channels: &'a [String],
    flat_below: f64,
}

#[derive(Serialize)]
struct JsonWorst<'a> {
    name: &'a str,
    nrmse_pct: Option<f64>,
}

#[derive(Serialize)]
struct JsonReport<'a> {
    a: JsonFile,
    b: JsonFile,
    options: JsonOptions<'a>,
    worst_channel: Option<JsonWorst<'a>>,
    verdict: Option<Verdict>,
    #[serde(flatten)]
    report: &'a Report,
}

/// Why `vmp compare` could not report.
#[derive(Debug, thiserror::Error)]
pub enum CompareRunError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(transparent)]
    Compare(#[from] CompareError),
    #[error("encoding the JSON report")]
    EncodeJson(#[source] serde_json::Error),
    #[error("{path}: cannot write the JSON report")]
    WriteJson {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// `vmp compare`.
pub fn run(args: &CompareSettings) -> Result<ExitCode, CompareRunError> {
    let opts = &args.options;
    let a = Recording::read_csv(&args.a)?;
    let b = Recording::read_csv(&args.b)?;
    let al = align(&a, &b, opts)?;
    let report = score(&al, opts);
    let verdict = args.max_pct.map(|p| verdict(&report, p));

    if let Some(path) = &args.json {
        let doc = JsonReport {
            a: JsonFile::of(&args.a, &a),
            b: JsonFile::of(&args.b, &b),
            options: JsonOptions {
                channels: opts.channels.as_deref(),
                max_delay_s: opts.max_delay_s,
                smooth_width_s: opts.smooth_width_s,
                smooth_channels: &opts.smooth_channels,
                flat_below: opts.flat_below,
            },
            worst_channel: report.worst_channel().map(|c| JsonWorst {
                name: &c.name,
                nrmse_pct: c.nrmse_pct,
            }),
            verdict,
            report: &report,
        };
        let mut text = serde_json::to_string_pretty(&doc).map_err(CompareRunError::EncodeJson)?;
        text.push('\n');
        std::fs::write(path, text).map_err(|source| CompareRunError::WriteJson {
            path: path.display().to_string(),
            source,
        })?;
    }
    if let Some(path) = &args.plot {
        let labels = PlotLabels {
            a: args.a.display().to_string(),
            b: args.b.display().to_string(),
        };
        write_svg(path, &al, &report, &labels)?;
    }

    let labels = (args.a.display().to_string(), args.b.display().to_string());
    print!(
        "{}",
        render_table((&labels.0, &labels.1), (&a, &b), opts, &report, verdict)
    );
    Ok(match verdict {
        Some(Verdict { pass: false, .. }) => ExitCode::from(1),
        _ => ExitCode::SUCCESS,
    })
}

/// The human-readable report `vmp compare` prints, for recordings `a` and `b` named by
/// `labels` (their paths; `vmp shadow` names its two sides).
pub fn render_table(
    labels: (&str, &str),
    (a, b): (&Recording, &Recording),
    opts: &CompareOptions,
    report: &Report,
    verdict: Option<Verdict>,
) -> String {
    let mut out = String::new();
    render_inputs(&mut out, labels, (a, b), opts, report);
    render_channels(&mut out, report);
    render_verdict(&mut out, report, verdict);
    out
}

/// The two recordings, the overlap compared, the delay search and the smoothing.
fn render_inputs(
    out: &mut String,
    labels: (&str, &str),
    (a, b): (&Recording, &Recording),
    opts: &CompareOptions,
    report: &Report,
) {
    let span = |r: &Recording| {
        format!(
            "{} samples, {}..{} s",
            r.len(),
            format_sig(r.t.first().copied().unwrap_or(0.0)),
            format_sig(r.t.last().copied().unwrap_or(0.0))
        )
    };
    let _ = writeln!(out, "A: {}  ({})", labels.0, span(a));
    let _ = writeln!(out, "B: {}  ({})", labels.1, span(b));
    let _ = writeln!(
        out,
        "overlap {}..{} s, {} samples of A; delay {}; smoothing {}",
        format_sig(report.overlap.t_start),
        format_sig(report.overlap.t_end),
        report.overlap.samples,
        match report.delay_step_s {
            Some(dt) => format!(
                "searched within ±{} s on a {} ms grid",
                format_sig(opts.max_delay_s),
                format_sig(dt * 1e3)
            ),
            None => "not searched".to_string(),
        },
        if opts.smooth_width_s > 0.0 && report.channels.iter().any(|c| c.smoothing_s.is_some()) {
            format!(
                "{} ms on {}",
                format_sig(opts.smooth_width_s * 1e3),
                opts.smooth_channels.join(",")
            )
        } else {
            "off".to_string()
        }
    );
    let _ = writeln!(out);
}

/// One row per channel, in aligned columns, and the legend.
fn render_channels(out: &mut String, report: &Report) {
    let header = [
        "channel",
        "NRMSE %",
        "p-p A",
        "max |B-A|",
        "at t s",
        "delay s",
        "offset",
    ];
    let rows: Vec<[String; 7]> = report
        .channels
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut name = c.name.clone();
            if c.smoothing_s.is_some() {
                name.push('~');
            }
            if report.worst == Some(i) {
                name.push_str(" <");
            }
            [
                name,
                c.nrmse_pct
                    .map_or_else(|| "flat".to_string(), |p| format!("{p:.3}")),
                format_sig(c.peak_to_peak_a),
                format_sig(c.max_abs_diff),
                format!("{:.3}", c.max_abs_diff_t),
                match c.delay {
                    Some(d) => format!("{:+.5}{}", d.seconds, if d.at_limit { "!" } else { "" }),
                    None => "-".to_string(),
                },
                format_sig(c.offset),
            ]
        })
        .collect();
    let mut widths = header.map(str::len);
    for r in &rows {
        for (w, cell) in widths.iter_mut().zip(r) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let line = |out: &mut String, cells: &[&str]| {
        for (i, (cell, w)) in cells.iter().zip(widths).enumerate() {
            if i == 0 {
                let _ = write!(out, "{cell:<w$}");
            } else {
                let _ = write!(out, "  {cell:>w$}");
            }
        }
        out.push('\n');
    };
    line(out, &header);
    for r in &rows {
        line(out, &r.each_ref().map(String::as_str));
    }
    let _ = writeln!(out);
    if report.channels.iter().any(|c| c.smoothing_s.is_some()) {
        let _ = writeln!(out, "~ smoothed; < worst; delay > 0: B lags A");
    } else {
        let _ = writeln!(out, "< worst; delay > 0: B lags A");
    }
}

/// The worst channel, the channels not compared, and PASS or FAIL against `--max-pct`.
fn render_verdict(out: &mut String, report: &Report, verdict: Option<Verdict>) {
    match report.worst_channel() {
        Some(c) => {
            let _ = writeln!(
                out,
                "worst: {}  NRMSE {:.3} %",
                c.name,
                c.nrmse_pct.unwrap_or(0.0)
            );
        }
        None => {
            let _ = writeln!(out, "worst: none (every channel is flat in A)");
        }
    }
    let list = |v: &[String]| {
        if v.is_empty() {
            "-".to_string()
        } else {
            v.join(", ")
        }
    };
    let _ = writeln!(out, "only in A (not compared): {}", list(&report.only_in_a));
    let _ = writeln!(out, "only in B (not compared): {}", list(&report.only_in_b));
    if let Some(v) = verdict {
        let max = format_sig(v.max_pct);
        match (v.pass, report.worst_channel()) {
            (true, Some(c)) => {
                let _ = writeln!(
                    out,
                    "PASS: worst NRMSE {:.3} % ({}) is within --max-pct {max} %",
                    c.nrmse_pct.unwrap_or(0.0),
                    c.name
                );
            }
            (false, Some(c)) => {
                let _ = writeln!(
                    out,
                    "FAIL: worst NRMSE {:.3} % ({}) exceeds --max-pct {max} %",
                    c.nrmse_pct.unwrap_or(0.0),
                    c.name
                );
            }
            (_, None) => {
                let _ = writeln!(
                    out,
                    "FAIL: no channel could be scored against --max-pct {max} %"
                );
            }
        }
    }
}

/// `x` with about 4 significant digits, trailing zeros dropped; scientific when very small or
/// large.
pub fn format_sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return if x == 0.0 {
            "0".to_string()
        } else {
            x.to_string()
        };
    }
    let mag = x.abs().log10().floor();
    if !(-3.0..5.0).contains(&mag) {
        return format!("{x:.3e}");
    }
    let decimals = (3.0 - mag).max(0.0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_digits() {
        assert_eq!(format_sig(0.0), "0");
        assert_eq!(format_sig(0.5), "0.5");
        assert_eq!(format_sig(123.456), "123.5");
        assert_eq!(format_sig(-0.0012346), "-0.001235");
        assert_eq!(format_sig(12345.0), "12345");
        assert_eq!(format_sig(1.5e-7), "1.500e-7");
        assert_eq!(format_sig(22.0), "22");
    }
}
