#![no_main]
//! A motion program's output string through the output-string controller, as one stream whole
//! and in chunks (or as datagrams): same result, never an answer, demands in limits
//! (`vmp_protocol::output_string::fuzzing`).
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vmp_protocol::output_string::fuzzing::output_string_stream(data));
