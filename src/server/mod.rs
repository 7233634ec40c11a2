//! The real-time daemon.
