//! `vmp serve`, the real binary on loopback and on pseudo-terminals: raw bytes in, raw bytes
//! checked, per dialect (vmp, Moog 6DOF2000E, SMC3), plus its configuration, faults, signals and
//! recordings. One test binary (each `tests/*.rs` would link rapier and tokio again); one module
//! per topic.

#[path = "../common/mod.rs"]
mod common;
mod serve_common;

// `vmp fit` against a live daemon (issue 14).
mod fit_live;

mod serve_clients;
mod serve_config;
mod serve_exhaustion;
mod serve_faults;
mod serve_hardening;
mod serve_moog_reference_host;
mod serve_moog_sighup_restarts_a_disabled_base;
mod serve_net;
mod serve_output_string;
mod serve_session;
mod serve_smc3;
mod serve_vmp;
// `vmp shadow` in front of a `vmp serve` daemon playing the real controller.
mod shadow;
// The live view, /metrics, /health and `vmp view` (the HTTP side, the real daemon, Chromium).
mod web;

// Regressions, one module each, named after what broke.
// A busy physics thread spawned from a SCHED_FIFO thread inherited SCHED_FIFO and was throttled.
mod regression_busy_worker_inherited_fifo;
// `vmp fit` on a Moog session with faults, pauses and a park said the misfit did not go down
// (issue 27).
mod regression_fit_said_not_down_on_a_moog_session;
