//! The `moog` dialect (see `protocol/moog*.md`).
