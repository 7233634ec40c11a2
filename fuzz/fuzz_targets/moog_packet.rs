#![no_main]
//! The Moog decoders `parse_command` / `parse_feedback` on arbitrary bytes; round trip when
//! they parse (`vmp_protocol::moog::fuzzing`).
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vmp_protocol::moog::fuzzing::moog_packet(data));
