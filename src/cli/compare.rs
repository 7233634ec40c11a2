//! `vmp compare A.csv B.csv`: two recordings channel by channel.

use std::path::PathBuf;
use std::process::ExitCode;

use vmp::batch::compare::{analysis, CompareOptions, CompareSettings};

const AFTER_HELP: &str = "\
Definitions (A is the reference, B the recording under test):
  Both files: CSV with a header; first column `t` (s, strictly increasing), then channels by
  name; `#` lines are comments. Channels compared: those both files have (or --channels).
  B is interpolated linearly onto A's times inside the overlap of the two; every figure is over
  those samples.
  NRMSE %     RMS(B - A) / peak-to-peak(A) * 100. `flat` = peak-to-peak(A) < --flat-below:
              not scored.
  max |B-A|   largest absolute difference, and the first time (s) it occurs.
  delay s     the shift that best aligns B with A: maximum of the Pearson cross-correlation
              of A and B on a uniform grid within +-max-delay, refined by a parabola.
              POSITIVE = B LAGS A, i.e. B(t) ~ A(t - delay). `!` = at the window's edge.
  offset      mean of B - A.
  Smoothing   a centred moving average (the mean of the linearly interpolated signal over
              t +- W/2; it adds no delay) applied to A and B before all of the above, for the
              channels --smooth selects. Default: 10 ms on tau* only (motor torque chatters by
              about +-10 N*m tick to tick).
  Patterns    `name`, `prefix*`, `*` (all); --smooth also takes `none`.

Exit status: 0 = compared (and within --max-pct), 1 = the worst channel's NRMSE exceeds
--max-pct (or no channel could be scored), 2 = error (bad file, no overlap, bad option).";

/// `vmp compare`: arguments.
#[derive(clap::Args, Debug, Clone)]
#[command(after_help = AFTER_HELP)]
pub struct CompareArgs {
    /// Reference recording (A).
    #[arg(value_name = "A.csv")]
    a: PathBuf,
    /// Recording compared against A (B).
    #[arg(value_name = "B.csv")]
    b: PathBuf,
    /// Compare only these channels (comma-separated names or `prefix*` patterns).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    channels: Option<Vec<String>>,
    /// Largest delay searched, in s, either sign; 0 turns the delay estimate off.
    #[arg(long, value_name = "S", default_value_t = analysis::default_max_delay_s(),
          value_parser = non_negative)]
    max_delay: f64,
    /// Width of the moving average, in ms; 0 turns smoothing off.
    #[arg(long, value_name = "W", default_value_t = analysis::default_smooth_width_s() * 1e3,
          value_parser = non_negative)]
    smooth_ms: f64,
    /// Channels the moving average applies to (comma-separated names or `prefix*` patterns,
    /// `*` for all, `none` for none).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "LIST",
        default_value = "tau*"
    )]
    smooth: Vec<String>,
    /// A channel whose peak-to-peak range in A is below this (in its own unit) is flat and
    /// not scored.
    #[arg(long, value_name = "X", default_value_t = analysis::default_flat_below(),
          value_parser = non_negative)]
    flat_below: f64,
    /// Exit with status 1 when the worst channel's NRMSE exceeds P percent.
    #[arg(long, value_name = "P", value_parser = non_negative)]
    max_pct: Option<f64>,
    /// Also write the report as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also draw every channel of A and B and their difference into an SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

fn non_negative(s: &str) -> anyhow::Result<f64> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(v) => anyhow::bail!("must be a finite number >= 0, got {v}"),
        Err(e) => anyhow::bail!("not a number: {e}"),
    }
}

impl CompareArgs {
    /// The settings these arguments stand for.
    fn settings(&self) -> CompareSettings {
        CompareSettings {
            a: self.a.clone(),
            b: self.b.clone(),
            options: CompareOptions {
                channels: self.channels.clone(),
                max_delay_s: self.max_delay,
                smooth_width_s: self.smooth_ms * 1e-3,
                smooth_channels: self.smooth.clone(),
                flat_below: self.flat_below,
            },
            max_pct: self.max_pct,
            json: self.json.clone(),
            plot: self.plot.clone(),
        }
    }
}

pub fn run(args: &CompareArgs) -> anyhow::Result<ExitCode> {
    Ok(vmp::batch::compare::run(&args.settings())?)
}
