//! Batch work without a clock: `vmp run`, `vmp sweep`, `vmp compare`.

pub mod compare;
