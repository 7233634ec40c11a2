//! The `vmp` dialect: vmp's own wire protocol, for platforms whose controller takes target
//! actuator positions. Specification: `protocol/vmp.md`; vectors: `protocol/vectors/vmp/`.
//!
//! - [`wire`]: byte layouts (little-endian), checked views, `parse`/`emit`, TCP framing.
//! - [`VmpDialect`]: the controller (parked → engaging → engaged → parking, fault), safety
//!   checks, one commanding host, feedback replies and streams; [`Rule`]: its host conformance
//!   rules.
//! - [`VmpSettings`]: its configuration.
//! - `testkit`, `fuzzing` (feature `testkit`): the fixture, the vector runner and the fuzz
//!   targets' bodies (for `fuzz/` and the tests).

mod dialect;
#[cfg(feature = "testkit")]
pub mod fuzzing;
mod settings;
#[cfg(feature = "testkit")]
pub mod testkit;
pub mod wire;

pub use dialect::{
    fault_name, Rule, State, VmpDialect, MAX_PEERS, NOTICE_AFTER_MS, NOTICE_PERIOD_MS,
};
pub use settings::{SettingsError, VmpSettings};
