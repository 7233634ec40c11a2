//! The `vmp` dialect (see `protocol/vmp*.md`).
