//! Platform configuration.
