//! The output-string fuzz target (`fuzz/`: `output_string_stream`) over its seeds (from the
//! vectors in `protocol/vectors/output-string/`) and over whatever corpus and crash artifacts
//! `fuzz/` holds.

use crate::fuzz_corpus::{replay_dir, vector_seeds};
use vmp_protocol::output_string::fuzzing::{output_string_stream, stream_seed};

#[test]
fn stream_target_over_vector_seeds_and_corpus() {
    let seeds = vector_seeds("output-string", stream_seed);
    for s in &seeds {
        // Every chunk size the target can pick, and every set-up at one chunk size.
        for c in 0..13u8 {
            let mut v = s.clone();
            v[0] = c;
            output_string_stream(&v);
        }
        for flags in 0..128u8 {
            let mut v = s.clone();
            v[0] = 4;
            v[1] = flags;
            output_string_stream(&v);
        }
    }
    assert!(seeds.len() >= 14, "only {} seeds", seeds.len());
    replay_dir("output_string_stream", output_string_stream);
}
