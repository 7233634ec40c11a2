//! Found by the `output_string_stream` fuzz target in CI's first bounded run (2026-12-25): the
//! input `1x` (chunk 1, the shutdown flag set, no stream bytes) failed "chunking changed the
//! latest demand". The dialect was right: its `shutdown` queues the park demand at once. The
//! harness drained the chunked copy only after each chunk, and an empty stream has none, so the
//! park demand was never read there; it now drains what the set-up queued first.

use vmp_protocol::output_string::fuzzing::output_string_stream;

/// The fuzzer's input, as it was found.
const FOUND: &[u8] = include_bytes!("data/output_string_stream-empty-after-shutdown.bin");

#[test]
fn an_empty_stream_after_shutdown_gives_the_same_park_demand_whole_and_chunked() {
    assert_eq!(FOUND, b"1x");
    output_string_stream(FOUND);
    // Every chunk size, with and without the shutdown flag, on an empty stream.
    for sel in 0..13u8 {
        for flags in [0x38u8, 0x78] {
            output_string_stream(&[sel, flags]);
        }
    }
}
