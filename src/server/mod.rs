//! The real-time daemon.

pub mod serial;
