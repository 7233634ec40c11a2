#![no_main]
//! One TCP byte stream through the vmp controller, whole and in chunks: same result.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vmp_protocol::vmp::fuzzing::vmp_stream(data));
