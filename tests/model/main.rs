//! The machine model through the library and `vmp check`: platform files, kinematics, the
//! simulated physics, and `vmp run` against the independent validation models. One test binary
//! (each `tests/*.rs` would link rapier and tokio again); one module per topic.

#[path = "../common/mod.rs"]
mod common;

mod config;
mod config_linear;
mod kinematics;
mod layering;
mod linear_kinematics;
mod linear_physics;
mod physics;
mod sensor;
mod validation;

// Regressions, one module each, named after what broke.
// The solver's joint corrections spun the Moog platform's linear actuators about their axes.
mod linear_spin_about_own_axis;
// A flaky serve test read the plate's settling after ENGAGED as a second host moving it.
mod regression_settling_is_not_a_second_host;
