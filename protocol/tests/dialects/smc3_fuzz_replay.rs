//! The SMC3 fuzz target (`fuzz/`: `smc3_stream`) over its seeds (from the vectors in
//! `protocol/vectors/smc3/`) and over whatever corpus and crash artifacts `fuzz/` holds: the
//! stable, no-nightly check that CI runs with the tests.

use crate::fuzz_corpus;

use fuzz_corpus::{replay_dir, vector_seeds};
use vmp_protocol::smc3::fuzzing::{smc3_stream, stream_seed};

#[test]
fn stream_target_over_vector_seeds_and_corpus() {
    let seeds = vector_seeds("smc3", stream_seed);
    for s in &seeds {
        // Every chunk size the target can pick, and every set-up.
        for c in 0..13u8 {
            let mut v = s.clone();
            v[0] = c;
            smc3_stream(&v);
        }
        for flags in 0..32u8 {
            let mut v = s.clone();
            v[0] = 2;
            v[1] = flags;
            smc3_stream(&v);
        }
    }
    assert!(seeds.len() >= 18, "only {} seeds", seeds.len());
    replay_dir("smc3_stream", smc3_stream);
}
