#!/usr/bin/env bash
# The CPU path against the machine's own limit, in one run: numpy's OpenBLAS SGEMM
# (shared/bench/cpu_peak.py) before and after each `strajnet bench --backend cpu`, for every
# CPU kernel set this CPU runs and both presets, and the ratio of the executed rate to the SGEMM
# 4096^3 rate measured around it. Timings on shared machines move by tens of percent from
# minute to minute, so only the figures of one run are compared with each other.
#
#   scripts/cpu-vs-peak.sh [--rounds N] [--repeat N] [--presets "paper challenge"]
#                          [--kernels "avx2 fallback"] [--batches "1 2 4"]
#                          [--cpu-batches "per-scene whole"]
#                          [--baseline BIN] [--bin BIN] [--python PY] [--out DIR]
#
# --python: a Python with numpy (and threadpoolctl, to name OpenBLAS's kernel) [default:
#   $PEAK_PYTHON, else /work/venvs/peak/bin/python, else target/peak-venv/bin/python, else python3].
#   To make one: python3 -m venv target/peak-venv && target/peak-venv/bin/pip install numpy threadpoolctl
# --baseline BIN: also time an older strajnet binary (its `bench --backend cpu` text output) in
#   the same rounds, e.g. a build of main before a change.
# --batches: batch sizes to time (throughput per scene), default 1.
# --cpu-batches: how batches of more than one scene run (`bench --cpu-batch`), default per-scene;
#   "per-scene whole" times both (their rows say kernels/whole for the whole-batch passes).
# Writes DIR (default target/cpu-vs-peak)/runs.json (every bench run, strajnet's JSON) and
# summary.md, and prints the summary.
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=2
repeat=5
presets="paper challenge"
kernels=""
batches="1"
cpu_batches="per-scene"
baseline=""
bin=target/release/strajnet
python=""
out=target/cpu-vs-peak
while [ $# -gt 0 ]; do
    case "$1" in
    --rounds) rounds=$2; shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    --presets) presets=$2; shift 2 ;;
    --kernels) kernels=$2; shift 2 ;;
    --batches) batches=$2; shift 2 ;;
    --cpu-batches) cpu_batches=$2; shift 2 ;;
    --baseline) baseline=$2; shift 2 ;;
    --bin) bin=$2; shift 2 ;;
    --python) python=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    *) echo "unknown option $1 (see the comment at the top of $0)" >&2; exit 2 ;;
    esac
done
peak_script=$(cd .. && pwd)/shared/bench/cpu_peak.py
[ -f "$peak_script" ] || { echo "no $peak_script (the shared checkout's bench scripts)" >&2; exit 2; }
if [ -z "$python" ]; then
    for p in "${PEAK_PYTHON:-}" /work/venvs/peak/bin/python target/peak-venv/bin/python python3; do
        if [ -n "$p" ] && "$p" -c "import numpy" 2>/dev/null; then python=$p; break; fi
    done
fi
[ -n "$python" ] || { echo "no Python with numpy: pass --python (see the comment at the top of $0)" >&2; exit 2; }
[ -x "$bin" ] || { echo "no $bin: cargo build --release" >&2; exit 2; }
if [ -z "$kernels" ]; then
    grep -qw avx512f /proc/cpuinfo && kernels="avx512"
    grep -qw avx2 /proc/cpuinfo && grep -qw fma /proc/cpuinfo && kernels="$kernels avx2"
    kernels="$kernels fallback"
fi
mkdir -p "$out"
rm -f "$out"/bench-*.json "$out"/peak.txt "$out"/baseline.txt
log=$out/log.txt
: >"$log"
say() { echo "$*" | tee -a "$log"; }
peak() {
    local r
    r=$("$python" "$peak_script" 2>&1 | tee -a "$log" | grep '^sgemm 4096' | sed 's/^sgemm 4096: \([0-9.]*\) GFLOP.*/\1/')
    echo "$1 $r" >>"$out/peak.txt"
    say "   SGEMM 4096: $r GFLOP/s"
}
say "machine: $(lscpu | sed -n 's/^Model name: *//p'), family $(lscpu | sed -n 's/^CPU family: *//p') model $(lscpu | sed -n 's/^Model: *//p'), $(nproc) CPUs"
say "date: $(date -u +%Y-%m-%dT%H:%M:%SZ); binary: $bin; kernel sets: $kernels; presets: $presets; batches: $batches"
n=0
for round in $(seq 1 "$rounds"); do
    for preset in $presets; do
        for batch in $batches; do
            modes=$cpu_batches
            [ "$batch" -gt 1 ] || modes=per-scene
            for k in $kernels; do
                for mode in $modes; do
                    say "== round $round, $preset batch $batch ($mode), kernels $k ($(uptime | sed 's/.*load average/load average/'))"
                    peak "$n"
                    "$bin" bench --backend cpu --cpu-kernels "$k" --cpu-batch "$mode" --preset "$preset" --batch "$batch" \
                        --repeat "$repeat" --json "$out/bench-$n.json" >>"$log" 2>&1 || say "   (bench failed; see $log)"
                    n=$((n + 1))
                done
            done
            if [ -n "$baseline" ]; then
                say "== round $round, $preset batch $batch, baseline $baseline"
                peak "$n"
                med=$("$baseline" bench --backend cpu --preset "$preset" --batch "$batch" --repeat "$repeat" 2>&1 |
                    tee -a "$log" | sed -n 's/.*latency: median \([0-9.]*\) s.*/\1/p' | head -1)
                echo "$n $preset $batch $med" >>"$out/baseline.txt"
                n=$((n + 1))
            fi
        done
    done
done
peak "$n"
say "done ($(uptime | sed 's/.*load average/load average/'))"

"$python" - "$out" <<'PY'
import json, os, statistics, sys
out = sys.argv[1]
peaks = {}
for line in open(os.path.join(out, "peak.txt")):
    i, r = line.split()[:2] if len(line.split()) > 1 else (line.split()[0], "nan")
    peaks[int(i)] = float(r) if r else float("nan")
def around(i):
    # The SGEMM rate around run i: the mean of the measurement before it and the next one.
    xs = [peaks[j] for j in (i, i + 1) if j in peaks and peaks[j] == peaks[j]]
    return sum(xs) / len(xs) if xs else float("nan")
rows, runs = [], []
for f in sorted(os.listdir(out)):
    if f.startswith("bench-") and f.endswith(".json"):
        i = int(f[6:-5])
        for r in json.load(open(os.path.join(out, f))):
            r["run_index"] = i
            runs.append(r)
            rate = r["executed_flops"] / 1e9 / r["latency_s"]["median"]
            k = r["kernels"] + ("/whole" if r["batch"] > 1 and r.get("cpu_batch") == "whole" else "")
            rows.append((r["preset"], r["batch"], k, r["latency_s"]["median"], rate, around(i), r["batch"] / r["latency_s"]["median"]))
base = os.path.join(out, "baseline.txt")
flops = {"paper": 90.697624128, "challenge": 115.63459232}
if os.path.exists(base):
    for line in open(base):
        p = line.split()
        if len(p) == 4:
            i, preset, batch, med = int(p[0]), p[1], int(p[2]), float(p[3])
            rows.append((preset, batch, "baseline", med, flops[preset] * batch / med, around(i), batch / med))
json.dump(runs, open(os.path.join(out, "runs.json"), "w"), indent=2)
lines = ["| preset | batch | kernels | median latency (s) | executed GFLOP/s | SGEMM 4096 around it | ratio | scenes/s |",
         "|---|---|---|---|---|---|---|---|"]
for row in rows:
    preset, batch, k, med, rate, pk, sps = row
    lines.append(f"| {preset} | {batch} | {k} | {med:.3f} | {rate:.1f} | {pk:.1f} | {100 * rate / pk:.0f} % | {sps:.2f} |")
lines.append("")
lines.append("Per preset, batch and kernel set (median over the rounds):")
lines.append("")
lines.append("| preset | batch | kernels | median latency (s) | executed GFLOP/s | ratio to SGEMM |")
lines.append("|---|---|---|---|---|---|")
keys = sorted({(r[0], r[1], r[2]) for r in rows})
for key in keys:
    sel = [r for r in rows if (r[0], r[1], r[2]) == key]
    med = statistics.median(r[3] for r in sel)
    rate = statistics.median(r[4] for r in sel)
    ratio = statistics.median(r[4] / r[5] for r in sel)
    lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {med:.3f} | {rate:.1f} | {100 * ratio:.0f} % |")
text = "\n".join(lines) + "\n"
open(os.path.join(out, "summary.md"), "w").write(text)
print(text)
PY
say "wrote $out/summary.md, $out/runs.json and $out/log.txt"
