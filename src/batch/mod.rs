//! Batch work without a clock: `vmp run`, `vmp sweep`, `vmp compare`.

pub mod check;
pub mod compare;
pub mod run;
pub mod sweep;
