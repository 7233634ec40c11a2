#![no_main]
//! One serial byte stream through an SMC3 controller, whole and in chunks: same result, whole
//! reply frames, demands in limits (`vmp_protocol::smc3::fuzzing`).
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vmp_protocol::smc3::fuzzing::smc3_stream(data));
