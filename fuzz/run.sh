#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600), JOBS at a time (default 2, this is a 2-core
# machine), niced, from the seed corpus (seeds.sh, run first if fuzz/corpus is missing), and writes
# a summary table (fuzz/out/summary.md): target, seconds, executions, exec/s, cov and ft (libFuzzer's
# last status line), corpus size, crashes (crash-, timeout-, oom-, leak- artifacts).
# Exits non-zero if any target crashed, hung (-timeout=10 per input) or went past -rss_limit_mb=2048.
#
#   fuzz/run.sh [SECONDS] [TARGET...]
#
# Stable toolchain: cargo-fuzz passes -Z flags, so the build runs with RUSTC_BOOTSTRAP=1.
# The targets are built without a sanitizer (-s none: the code under test is safe Rust, and
# overflow checks and debug assertions stay on) which doubles the executions per second.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here"
secs=${1:-600}
shift || true
all=(exo1_stream cyberglove_stream opengloves_line fivedt_report exo1_driver mcap_take bvh gltf_character
    leap_json calibration_json bonemap_toml studio_toml)
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=("${all[@]}")
jobs=${JOBS:-2}
# Where the logs and the summary go (fuzz/out); the summary lists every target with a log there.
out=${OUT_DIR:-$here/out}
mkdir -p "$out"

if [ ! -d corpus ]; then
    ./seeds.sh || exit 1
fi
export RUSTC_BOOTSTRAP=1
# NO_BUILD=1 runs the targets as last built (another run may be rebuilding them).
if [ -z "${NO_BUILD:-}" ]; then
    nice -n 19 cargo fuzz build -s none 2>"$out/build.log" || {
        tail -30 "$out/build.log"
        exit 1
    }
fi
bin=$here/target/x86_64-unknown-linux-gnu/release

# Inputs longer than this are cut to it (seeds too): frames for the stream decoders, whole files
# for the readers (the glTF seeds are up to 1 MB, the small synthesized takes 300 KB).
max_len() {
    case $1 in
        exo1_stream | exo1_driver | cyberglove_stream | opengloves_line | fivedt_report) echo 4096 ;;
        gltf_character) echo 1100000 ;;
        mcap_take) echo 300000 ;;
        *) echo 65536 ;;
    esac
}

run_one() {
    local t=$1
    mkdir -p "corpus/$t" "artifacts/$t"
    rm -f "artifacts/$t"/crash-* "artifacts/$t"/timeout-* "artifacts/$t"/oom-* "artifacts/$t"/leak-* "$out/$t.rc"
    local start=$(date +%s)
    nice -n 19 "$bin/$t" "corpus/$t" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 \
        -max_len="$(max_len "$t")" -print_final_stats=1 -artifact_prefix="artifacts/$t/" \
        >"$out/$t.log" 2>&1
    echo $? >"$out/$t.rc"
    echo $(($(date +%s) - start)) >"$out/$t.secs"
}

# A simple job pool.
running=0
for t in "${targets[@]}"; do
    run_one "$t" &
    running=$((running + 1))
    if [ "$running" -ge "$jobs" ]; then
        wait -n
        running=$((running - 1))
    fi
done
wait

status=0
{
    echo "| target | seconds | executions | exec/s | cov | ft | corpus | crashes | result |"
    echo "|---|---:|---:|---:|---:|---:|---:|---:|---|"
    for t in "${all[@]}"; do
        [ -f "$out/$t.rc" ] || continue
        log=$out/$t.log
        rc=$(cat "$out/$t.rc" 2>/dev/null || echo 1)
        s=$(cat "$out/$t.secs" 2>/dev/null || echo 0)
        execs=$(grep -oE 'stat::number_of_executed_units: *[0-9]+' "$log" | awk '{print $2}' | tail -1)
        eps=$(grep -oE 'stat::average_exec_per_sec: *[0-9]+' "$log" | awk '{print $2}' | tail -1)
        last=$(grep -E '^#[0-9]+' "$log" | grep 'cov:' | tail -1)
        # A crashed run has no final stats: its last status line says how far it got.
        [ -z "$execs" ] && execs=$(echo "$last" | grep -oE '^#[0-9]+' | tr -d '#')
        [ -z "$eps" ] && [ -n "$execs" ] && [ "$s" -gt 0 ] && eps=$((execs / s))
        cov=$(echo "$last" | grep -o 'cov: [0-9]*' | awk '{print $2}')
        ft=$(echo "$last" | grep -o 'ft: [0-9]*' | awk '{print $2}')
        corp=$(find "corpus/$t" -type f | wc -l)
        crashes=$(find "artifacts/$t" -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)
        result=ok
        if [ "$rc" != 0 ] || [ "$crashes" != 0 ]; then
            result="FAILED (exit $rc; $(grep -m1 -oE 'ERROR: libFuzzer: [a-z-]+|panicked at [^,]*' "$log"))"
            status=1
        fi
        echo "| $t | $s | ${execs:-?} | ${eps:-?} | ${cov:-?} | ${ft:-?} | $corp | $crashes | $result |"
    done
} | tee "$out/summary.md"
exit $status
