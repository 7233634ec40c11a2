//! The `smc3` dialect (see `protocol/smc3*.md`).
