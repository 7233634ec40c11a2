//! `vmp fit`: platform parameters fitted to a recording.

use std::path::PathBuf;
use std::process::ExitCode;

use vmp::batch::fit::{Delay, FitSettings};

const AFTER_HELP: &str = "\
The recording: CSV, first column `t` (s, increasing, no gaps), then the commands, one of
`target1..N` (vmp run / vmp serve --record), `m1..mN`, or `cmd_x,cmd_y,cmd_z,cmd_roll,
cmd_pitch,cmd_yaw` (poses sent), and what was measured, any of `thetam1..N`, `theta1..N`,
`tau1..N`, `omega1..N`, `x,y,z,roll,pitch,yaw`. The replay starts at home at t = 0, as every
run does; a row's command takes effect at the first tick at or after its time plus the delay
(--delay: 0 for a per-tick file, 2 ticks for a vmp controller's replies, estimated with auto).
A live session: --from S scores only the rows from S on (the start parked or engaging is
replayed, not scored), --max-gap S accepts the network's pauses up to S s. Rows whose `state`
(a vmp shadow recording's) is not the controller's engaged state, and the 0.5 s after it came
back or after a pause, are replayed, not scored (--all-states scores them); the report counts
the rows scored and left out, by reason.

Parameters: the sweep's paths (`plate.mass`, `plate.inertia[2]`, `actuators.viscous_friction`,
`controller.kd`, ...), each a real number.

Converged means no move the recording can tell apart from its noise is left: the undamped
step from there is below a tenth of every parameter's 1-σ uncertainty (or the last step below
0.01 % of its value), or no step lowers the misfit and what is left to gain is within the
uncertainty. A fit whose channels stay over 10 times what the recording's noise and rounding
explain does not reproduce the recording: it names them, their worst times and what to try.
The 1-σ uncertainties account for the residuals' correlation in time (an effective sample size).

Exit status: 0 = fitted (and --output written), 1 = did not converge, does not reproduce the
recording, or the misfit did not go down (nothing written), 2 = error (bad file, bad path, a
recording that does not fit the platform).";

/// `vmp fit`: arguments.
#[derive(clap::Args, Debug, Clone)]
#[command(after_help = AFTER_HELP)]
pub struct FitArgs {
    /// The platform file to start from.
    #[arg(long, value_name = "F.toml")]
    config: PathBuf,
    /// The recording to reproduce.
    #[arg(long, value_name = "R.csv")]
    recording: PathBuf,
    /// The parameters to fit, by their path in the platform file (comma-separated).
    #[arg(long, value_delimiter = ',', value_name = "PATH", required = true)]
    free: Vec<String>,
    /// Write the platform file with the fitted values here (only when the fit converged).
    #[arg(long, value_name = "FITTED.toml")]
    output: Option<PathBuf>,
    /// Score only these channels (comma-separated names or `prefix*` patterns; default: every
    /// measured channel, `theta*` left out when `thetam*` is there).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    channels: Option<Vec<String>>,
    /// Most Jacobians the search computes.
    #[arg(long, default_value_t = 30, value_name = "N")]
    max_iterations: usize,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    jobs: Option<u64>,
    /// Score only the rows from this time on, s; the rows before are replayed, not scored (a
    /// live session's start: parked, engaging).
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    from: f64,
    /// When a row's command takes effect: at the first tick at or after its time plus this
    /// many seconds, or `auto`: the best of 0 … 3 ticks (rows on the tick grid) or of −1 … +3
    /// ticks to an eighth, then fitted with the parameters (rows timed by their arrival).
    #[arg(long, default_value = "auto", value_name = "S|auto")]
    delay: Delay,
    /// A step in `t` up to this long (s) is not a gap (default: up to 3 median steps).
    #[arg(long, value_name = "S")]
    max_gap: Option<f64>,
    /// Score the rows where the recording's `state` is not the controller's engaged state
    /// (parked, parking, a fault, idle) and the 0.5 s of settling after it or after a pause too
    /// (default: replayed, not scored).
    #[arg(long)]
    all_states: bool,
    /// Multiple shooting: fit in windows replayed from the recording's state at their start
    /// (0.2 … 0.5 s, chosen from how fast two nearby models part ways; default: one free
    /// replay from home). For a recording that saturates, which the free replay does not
    /// reproduce.
    #[arg(long)]
    windows: bool,
}

impl FitArgs {
    /// The settings these arguments stand for.
    fn settings(&self) -> FitSettings {
        FitSettings {
            config: self.config.clone(),
            recording: self.recording.clone(),
            free: self.free.clone(),
            output: self.output.clone(),
            channels: self.channels.clone(),
            max_iterations: self.max_iterations,
            jobs: self.jobs,
            from: self.from,
            delay: self.delay,
            max_gap: self.max_gap,
            all_states: self.all_states,
            windows: self.windows,
        }
    }
}

pub fn run(args: &FitArgs) -> anyhow::Result<ExitCode> {
    Ok(vmp::batch::fit::run(&args.settings())?)
}
