#!/usr/bin/env bash
# Builds the fuzz targets with libFuzzer's coverage instrumentation (what `cargo fuzz build`
# does, without its install; overflow checks and debug assertions on) and runs each on its corpus
# for SECONDS (default 10), new inputs kept in protocol/fuzz/corpus/<target>. A finding (a panic,
# a failed assertion) stops the script non-zero with the input in protocol/fuzz/artifacts/.
#   protocol/fuzz/run.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")"
seconds="${1:-10}"
shift || true
flags="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4"
flags+=" -Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table"
flags+=" -Cllvm-args=-sanitizer-coverage-trace-compares -Cdebug-assertions -Coverflow-checks"
# libFuzzer's build needs nightly features; the pinned stable toolchain allows them here. The
# explicit target keeps the flags off build scripts.
host=$(rustc -vV | sed -n 's/^host: //p')
RUSTC_BOOTSTRAP=1 RUSTFLAGS="$flags" cargo build --locked --release --bins --target "$host" --target-dir ../../target/fuzz -q
bin="../../target/fuzz/$host/release"
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=($(sed -n 's/^name = "\(.*\)"/\1/p' Cargo.toml | grep -v mag-protocol-fuzz))
fi
mkdir -p artifacts logs
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  if ! "$bin/$t" "corpus/$t" -max_total_time="$seconds" -artifact_prefix="artifacts/$t-" \
      -print_final_stats=1 >"logs/$t.log" 2>&1; then
    tail -30 "logs/$t.log" >&2
    echo "fuzz $t: a finding (input in artifacts/), log in protocol/fuzz/logs/$t.log" >&2
    exit 1
  fi
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "logs/$t.log")
  cov=$(grep -o 'cov: [0-9]*' "logs/$t.log" | tail -1)
  echo "fuzz $t: ${seconds}s, $runs executions, $cov, no finding"
done
