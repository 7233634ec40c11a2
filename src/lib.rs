//! vmp: a virtual motion platform.
//!
//! - [`config`]: TOML → validated platform, controller and server settings.
//! - [`kinematics`]: closed-form inverse and Newton forward kinematics.
//! - [`sim`]: the rapier world, the actuator model and the fixed-step worker.
//! - [`recording`]: the recording CSV: its columns, writer and reader.
//! - [`batch`]: `vmp run`, `vmp sweep` and `vmp compare`, without a clock.
//! - [`cueing`]: motion cueing, perception and its scores (`vmp cue`).
//! - [`server`]: the real-time daemon (`vmp serve`).
//! - [`shadow`]: `vmp shadow`, a relay to a real controller with the model compared beside it.
//! - [`client`]: hosts of the daemon's dialects (the benchmark's and the tests').
//! - [`bench`](mod@bench): `vmp bench-serve`, the daemon's latency and memory on this machine.
//! - [`error`]: what the rooms' errors share (an error with its causes in one line).
//! - [`telemetry`]: what a running platform shows (the [`telemetry::LiveSource`] the daemon
//!   implements and `web` serves), the page's scene, the Prometheus format.
//! - [`web`]: the live view in the browser, `/metrics`, `/health`, and `vmp view`.
//! - [`sys`]: the one room that talks to the operating system (every `unsafe` is there).

#![deny(unsafe_code)]

pub mod batch;
pub mod bench;
pub mod client;
pub mod config;
pub mod cueing;
pub mod error;
pub mod kinematics;
pub mod recording;
pub mod server;
pub mod shadow;
pub mod sim;
#[allow(unsafe_code)]
pub mod sys;
pub mod telemetry;
pub mod web;
