//! The batch commands as a black box and through the library: `vmp run`'s input checks,
//! `vmp check`, `vmp cue`, `vmp compare`, `vmp sweep` (variants, shards, recordings, torque), `vmp fit`. One test
//! binary (each `tests/*.rs` would link rapier and tokio again); one module per topic.

#[path = "../common/mod.rs"]
mod common;

mod compare_cli;
mod compare_library;
mod compare_validation;
mod cue;
mod cue_omct;
mod cue_sweep;
mod fit;
mod fit_saturating;
mod run_from_state;
mod run_input;
mod sweep_record;
mod sweep_shards;
mod sweep_torque;
mod sweep_validation;
mod sweep_variants;

// Regressions, one module each, named after what broke.
// `vmp check` reported a file OK whose `[server]` table `vmp serve` refuses.
mod regression_check_accepted_a_bad_server_table;
// `vmp sweep --where` with a column the summary lacks was refused only after every run.
mod regression_sweep_where_typo_found_after_the_run;
// A shipped sweep summary had drifted from what its sweep file now gives.
mod regression_shipped_summary_went_stale;
// `vmp run`, `compare`, `fit` and `view` refused a file in three formats, the OS error twice.
mod regression_errors_had_three_formats;
