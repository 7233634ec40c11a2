#!/usr/bin/env bash
# Build and run every fuzz target (`fuzz-tool list`: vmp, moog, smc3, output-string) for SECONDS each
# (default 60), seeded from the vectors.
# Uses cargo-fuzz (libFuzzer, AddressSanitizer) on the stable toolchain via RUSTC_BOOTSTRAP=1;
# if cargo-fuzz is missing or the build fails, replays the corpus with the stable fuzz-tool
# instead (and says so). FUZZ_REPLAY_ONLY=1 forces the replay (CI without cargo-fuzz).
# Exit status: non-zero on a crash (the fuzzer stops at the first) or a failed replay.
set -euo pipefail
secs="${1:-60}"
case "$secs" in (*[!0-9]*|'') echo "usage: $0 [SECONDS]" >&2; exit 2;; esac
cd "$(dirname "$0")"

cargo run -q --no-default-features --features tool --bin fuzz-tool -- seed
targets=$(cargo run -q --no-default-features --features tool --bin fuzz-tool -- list)

if [ -z "${FUZZ_REPLAY_ONLY:-}" ] && command -v cargo-fuzz >/dev/null 2>&1 \
        && RUSTC_BOOTSTRAP=1 cargo fuzz build -O --fuzz-dir "$PWD"; then
    for t in $targets; do
        echo "== fuzzing $t for ${secs} s"
        RUSTC_BOOTSTRAP=1 cargo fuzz run -O --fuzz-dir "$PWD" "$t" "corpus/$t" -- \
            -max_total_time="$secs" -print_final_stats=1
    done
    # Whatever the fuzzers found, replayed on the stable build too.
    cargo run -q --no-default-features --features tool --bin fuzz-tool -- replay
else
    echo "== cargo-fuzz unavailable or its build failed: replaying the corpus instead" >&2
    cargo run -q --release --no-default-features --features tool --bin fuzz-tool -- replay
fi
