#!/usr/bin/env bash
# Fuzzing the parsers of outside bytes (docs/fuzzing.md), on the stable toolchain.
#
#   scripts/fuzz.sh build                   # cargo-fuzz (pinned, into target/tools) and the targets
#   scripts/fuzz.sh run TARGET SECONDS      # one target for SECONDS, corpus kept in target/fuzz/corpus
#   scripts/fuzz.sh smoke SECONDS           # every target for SECONDS each (what CI runs)
#   scripts/fuzz.sh list                    # the targets
#
# A crash stops the run and leaves its input in target/fuzz/artifacts/TARGET/; keep it (small)
# in tests/fuzz/TARGET/ once fixed: tests/fuzz_regressions.rs replays every file there.
set -euo pipefail
cd "$(dirname "$0")/.."

CARGO_FUZZ_VERSION=0.13.1
tools="$PWD/target/tools"
out="$PWD/target/fuzz"
bin="$out/x86_64-unknown-linux-gnu/release"
# cargo-fuzz needs nightly flags (-Zsanitizer); the stable compiler accepts them with this.
export RUSTC_BOOTSTRAP=1

targets() { sed -n 's/^name = "\(.*\)"$/\1/p' fuzz/Cargo.toml | grep -v -e '^strajnet-fuzz$' -e '^make_seeds$'; }

build() {
    if ! "$tools/bin/cargo-fuzz" --version 2>/dev/null | grep -q "$CARGO_FUZZ_VERSION"; then
        cargo install --quiet --locked --root "$tools" cargo-fuzz --version "$CARGO_FUZZ_VERSION"
    fi
    # Release with debug assertions (overflow checks) and AddressSanitizer.
    "$tools/bin/cargo-fuzz" build -O -a --fuzz-dir fuzz --target-dir "$out"
    rm -rf "$out/seeds"
    "$bin/make_seeds" "$out/seeds" >/dev/null
}

# run TARGET SECONDS: fuzz from the seeds and the kept corpus; prints libFuzzer's final stats.
run() {
    local t=$1 secs=$2
    mkdir -p "$out/corpus/$t" "$out/artifacts/$t"
    local max_len=()
    case $t in tf_example | scenario) max_len=(-max_len=2000000) ;; esac
    "$bin/$t" "$out/corpus/$t" "$out/seeds/$t" "${max_len[@]}" -max_total_time="$secs" -rss_limit_mb=2048 \
        -print_final_stats=1 -artifact_prefix="$out/artifacts/$t/" 2>"$out/$t.log" || {
        tail -n 40 "$out/$t.log"
        echo "fuzz target $t failed: the input is in $out/artifacts/$t/" >&2
        return 1
    }
    local execs
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$out/$t.log")
    echo "fuzz $t: $execs executions in $secs s, no crash; corpus $(ls "$out/corpus/$t" | wc -l) inputs"
}

case "${1:-}" in
    build) build ;;
    list) targets ;;
    run) run "$2" "$3" ;;
    smoke)
        for t in $(targets); do run "$t" "$2"; done ;;
    *) sed -n '2,10p' "$0"; exit 2 ;;
esac
