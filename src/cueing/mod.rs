//! Motion cueing on the simulated machine (docs/cueing.md): what a vehicle's motion becomes at
//! the rider's head on this platform, and what the rider perceives of it.
//!
//! Plain, clock-free Rust like the dialects: every part is stepped one controller tick at a
//! time with its input passed in, so that a live feed could drive it as a log does.
//!
//! - `filter`: transfer functions, discretised exactly for a held input (zero-order hold).
//! - `washout`: the classical washout, per axis, with tilt coordination.
//! - `perception`: the semicircular canals and the otoliths, with thresholds.
//! - [`score`]: RMS perceived error, correlation, delay, false and missing cues, workspace.
//! - [`vehicle`]: the vehicle log.
//! - [`cue`]: `vmp cue`, the washout driving the simulated machine and an ideal one.
//! - [`omct`]: `vmp omct`, the Objective Motion Cueing Test; [`boundary`]: the user's bounds
//!   on its gain and phase.
//! - [`plot`]: `--plot` of both.
//! - [`sweep`]: sweeps over vehicle logs, the scores as summary columns.

pub mod boundary;
pub mod cue;
pub(crate) mod filter;
pub mod omct;
pub(crate) mod perception;
pub mod plot;
pub mod score;
pub mod sweep;
pub mod vehicle;
pub(crate) mod washout;
