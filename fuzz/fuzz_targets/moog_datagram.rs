#![no_main]
//! Records of datagrams from several peers, time steps, plant snapshots, shutdown and restart
//! through a Moog 6DOF2000E base (format and checks: `vmp_protocol::moog::fuzzing`).
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vmp_protocol::moog::fuzzing::moog_datagram(data));
