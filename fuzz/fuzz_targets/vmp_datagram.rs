#![no_main]
//! Records of datagrams, time steps, plant snapshots and shutdown through the vmp controller
//! (format: `vmp_protocol::vmp::fuzzing`).
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vmp_protocol::vmp::fuzzing::vmp_datagram(data));
