//! The sans-IO dialects (vmp, Moog 6DOF2000E, SMC3, output strings): conformance vectors, behaviour, settings,
//! properties, the fuzz targets over their corpora, and the spec documents against the code.
//! One test binary; one module per topic, shared fixtures first.

mod fuzz_corpus;
mod moog_common;
mod smc3_fixture;

mod moog_behaviour;
mod moog_fuzz_replay;
mod moog_proptest;
mod moog_reference_host;
mod moog_vectors;
mod output_string_decoded;
mod output_string_fuzz_replay;
mod output_string_template;
mod output_string_vectors;
mod smc3_fuzz_replay;
mod smc3_proptest;
mod smc3_settings;
mod smc3_vectors;
mod vmp_dialect;
mod vmp_fuzz_replay;
mod vmp_props;
mod vmp_settings;
mod vmp_spec;
mod vmp_vectors;

// Regressions, one module each, named after what broke.
// A homing took its start point from the plant snapshot held when it started (a 0.18 m jump).
mod moog_homing_starts_from_a_stale_plant_snapshot;
mod output_string_harness_lost_the_shutdown_demand;
// A NaN or out-of-stroke plant snapshot before the first call made every homing demand NaN.
mod moog_nonfinite_plant_reaches_the_demand;
// After FAULT 3 → DISABLE → restart the homing ramped from the latched setpoint, not the plant.
mod moog_restart_after_disable_in_fault3_jumps;
// The default SMC3 scale read a rig parked at its minimum as pot 0 and cut every motor off.
mod smc3_parked_at_min_is_not_cut_off;
// An oversize datagram with a wrong magic was answered with frame_too_long.
mod vmp_regression_oversize_garbage_answered;
