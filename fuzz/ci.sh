#!/usr/bin/env bash
# What CI runs for the fuzz crate (stable toolchain only, no nightly):
#   1. builds the stable replay tool (no libFuzzer, no C++), writes the seed corpus from the
#      conformance vectors and replays every target over seeds, corpus/ and artifacts/;
#   2. with cargo-fuzz (installed if missing, below), builds the libFuzzer targets
#      (RUSTC_BOOTSTRAP=1 lets the stable compiler take cargo-fuzz's -Z sanitizer flags) and runs
#      each for a bounded, SEEDED number of inputs: FUZZ_RUNS inputs (default: the per-target
#      counts below, ~20 s each here) from the vector seeds alone, with libFuzzer's -seed=FUZZ_SEED
#      (default 1), -reload=0 and -use_cmp=0, into a fresh scratch corpus. Same seeds, same
#      seed, same count: the same inputs every run (the run prints its inputs' count and a digest
#      of the corpus it wrote, which match from run to run). -use_cmp=0 because libFuzzer's
#      table of compared values takes in values that depend on memory addresses (ASLR, the
#      environment's size), which made the vmp targets' inputs differ from run to run
#      (README.md, "Determinism"); FUZZ_CMP=1 turns it back on (the long run does). Then it
#      replays whatever they found on the stable build.
#   FUZZ_RUNS=1000000 FUZZ_CMP=1 ./ci.sh is the documented longer run (README.md, "Long run");
#   FUZZ_TARGETS="a b" runs only those targets (default: every target).
# If cargo-fuzz is missing it is installed from crates.io (pinned, --locked): measured here at
# 1 min 35 s wall (54 s CPU) on 2 shared, busy cores, within the ~2 min allowed for it; the
# install is bounded by FUZZ_INSTALL_TIMEOUT (default 300 s) and FUZZ_INSTALL=0 skips it. If it
# cannot be installed, step 2 is skipped with a message and step 1 decides. FUZZ_RUNS=0: step 1
# only.
# Exit status: non-zero on a failed replay, a crash (artifacts/<target>/crash-* kept for upload)
# or a build error.
set -euo pipefail
runs_override="${FUZZ_RUNS:-}"
seed="${FUZZ_SEED:-1}"
only="${FUZZ_TARGETS:-}"
cmp="${FUZZ_CMP:-0}"
case "$runs_override$seed$cmp" in (*[!0-9]*) echo "FUZZ_RUNS, FUZZ_SEED and FUZZ_CMP must be numbers" >&2; exit 2;; esac
cd "$(dirname "$0")"
start=$(date +%s)
elapsed() { echo "$(( $(date +%s) - start )) s"; }

# Inputs per target in CI: about 5 s of CPU each at the rates measured here (inputs per CPU
# second over the first ~40 000 inputs, ASan build: vmp_datagram 6 500, vmp_stream 3 800,
# moog_datagram 6 000, moog_packet 71 000, smc3_stream 4 500), so well under 30 s per target
# even on a shared core; a target missing here gets 20000. output_string_stream runs at about
# 66 inputs a second (20000 took 302 s in CI on the idle machine): its 64 kB garbage seed is fed
# in reads of 1-13 bytes and every read pays allocations, so it gets
# 2000 (~30 s) until that cost is cut; the replay still runs every seed and corpus entry whole.
ci_runs() {
    case "$1" in
        vmp_datagram) echo 30000 ;;
        vmp_stream) echo 20000 ;;
        moog_datagram) echo 30000 ;;
        moog_packet) echo 300000 ;;
        smc3_stream) echo 20000 ;;
        output_string_stream) echo 2000 ;;
        *) echo 20000 ;;
    esac
}

echo "== stable replay tool"
cargo build --release --locked --no-default-features --features tool --bin fuzz-tool
tool=target/release/fuzz-tool
"$tool" seed
"$tool" replay
echo "== replay done after $(elapsed)"

if [ "$runs_override" = 0 ]; then
    echo "== FUZZ_RUNS=0: replay only, no libFuzzer runs (replay passed) after $(elapsed)"
    exit 0
fi
if ! command -v cargo-fuzz >/dev/null 2>&1 && [ "${FUZZ_INSTALL:-1}" = 1 ]; then
    echo "== installing cargo-fuzz 0.13.2 from crates.io"
    timeout "${FUZZ_INSTALL_TIMEOUT:-300}" cargo install cargo-fuzz --version 0.13.2 --locked \
        || echo "== cargo-fuzz could not be installed" >&2
    echo "== install done after $(elapsed)"
fi
if ! command -v cargo-fuzz >/dev/null 2>&1; then
    echo "== cargo-fuzz not installed: fuzz runs skipped (replay passed) after $(elapsed)"
    exit 0
fi

echo "== libFuzzer build"
RUSTC_BOOTSTRAP=1 cargo fuzz build -O --fuzz-dir "$PWD"
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
for t in $("$tool" list); do
    if [ -n "$only" ] && ! [[ " $only " == *" $t "* ]]; then
        continue
    fi
    runs="${runs_override:-$(ci_runs "$t")}"
    # Only the vector seeds (vec-*), copied: what earlier runs left in corpus/ does not change
    # this run's inputs.
    mkdir -p "$scratch/$t/seeds" "$scratch/$t/new" "artifacts/$t"
    cp corpus/"$t"/vec-* "$scratch/$t/seeds/"
    echo "== fuzzing $t: $runs inputs, seed $seed, use_cmp $cmp"
    t0=$(date +%s)
    status=0
    RUSTC_BOOTSTRAP=1 cargo fuzz run -O --fuzz-dir "$PWD" "$t" "$scratch/$t/new" "$scratch/$t/seeds" -- \
        -seed="$seed" -runs="$runs" -reload=0 -use_cmp="$cmp" -print_final_stats=1 \
        -artifact_prefix="artifacts/$t/" >"$scratch/$t.log" 2>&1 || status=$?
    grep -E "^#[0-9]+[[:space:]]+(INITED|DONE)|^stat::(number_of_executed_units|new_units_added|peak_rss)|^Done" "$scratch/$t.log" || true
    if [ "$status" != 0 ]; then
        tail -40 "$scratch/$t.log" >&2
        echo "== $t failed (exit $status); a crash is in artifacts/$t/" >&2
        exit 1
    fi
    # The corpus it wrote, by name (a name is its content's SHA-1): equal digests, equal inputs.
    digest=$(ls "$scratch/$t/new" | LC_ALL=C sort | sha1sum | cut -c1-12)
    echo "== $t: $runs inputs in $(( $(date +%s) - t0 )) s, $(ls "$scratch/$t/new" | wc -l) new corpus entries, corpus digest $digest"
done
"$tool" replay
echo "== fuzz/ci.sh passed after $(elapsed)"
