#!/usr/bin/env bash
# One-command GPU benchmark for a machine with a GPU but no network and no cargo.
#
#   scripts/device-bench.sh prepare          # HERE (with cargo): build the binaries, pack them,
#                                            # the golden fixtures' path and Debian's libvulkan1
#                                            # into .device/ (git-ignored; ~40 MiB)
#   scripts/device-bench.sh run [--repeat N] [--quick] [--skip-golden]
#                                            # THERE: Vulkan loader and NVIDIA ICD, adapters and
#                                            # features, the GPU golden tests, both presets at
#                                            # batch 1 and 8, f32 and f16, each GEMM variant;
#                                            # writes $OUT (or .device/out)/device-bench.json and
#                                            # device-bench.md
#
# `run` also works on a machine with only a software adapter (lavapipe) for a dry run
# (--quick: paper batch 1, the default GEMM only, no warm-up):
#   WGPU_BACKEND=vulkan scripts/device-bench.sh run --repeat 1 --quick --skip-golden
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
DEV=$ROOT/.device
mode=${1:-run}
shift || true

prepare() {
    set -e
    cargo build --release --bin strajnet
    local bins
    bins=$(cargo test --release --no-run --message-format=json --test gpu_golden --test gpu_f16 2>/dev/null |
        python3 -c 'import sys, json
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        print(m["target"]["name"], m["executable"])')
    rm -rf "$DEV/bin" && mkdir -p "$DEV/bin" "$DEV/debs"
    gzip -c target/release/strajnet >"$DEV/bin/strajnet.gz"
    while read -r name exe; do gzip -c "$exe" >"$DEV/bin/$name.gz"; done <<<"$bins"
    # The tests read their fixtures from the path they were compiled in.
    echo "$ROOT" >"$DEV/manifest_dir"
    # Debian's Vulkan loader, for a machine without one.
    if ! ls "$DEV"/debs/libvulkan1_*.deb >/dev/null 2>&1; then
        (cd "$DEV/debs" && apt-get download libvulkan1 2>/dev/null) || echo "warning: could not download libvulkan1 (apt-get download)"
    fi
    du -sh "$DEV"
    echo "prepared: carry .device, then run: bash scripts/device-bench.sh run"
}

if [ "$mode" = prepare ]; then
    prepare
    exit $?
fi

repeat=10
quick=0
skip_golden=0
while [ $# -gt 0 ]; do
    case "$1" in
    --repeat) repeat=$2; shift 2 ;;
    --quick) quick=1; shift ;;
    --skip-golden) skip_golden=1; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
    esac
done
out=${OUT:-$DEV/out}
mkdir -p "$out"
log=$out/device-bench.log
: >"$log"
say() { echo "$@" | tee -a "$log"; }

# Binaries.
work=$(mktemp -d)
for f in "$DEV"/bin/*.gz; do gunzip -c "$f" >"$work/$(basename "$f" .gz)" && chmod +x "$work/$(basename "$f" .gz)"; done
BIN=$work/strajnet
[ -x "$BIN" ] || { echo "no binaries in $DEV/bin: run 'scripts/device-bench.sh prepare' where cargo is" >&2; exit 1; }

# The fixtures' compiled-in path.
want=$(cat "$DEV/manifest_dir" 2>/dev/null || echo "$ROOT")
if [ "$want" != "$ROOT" ] && [ ! -e "$want" ]; then
    mkdir -p "$(dirname "$want")" && ln -s "$ROOT" "$want" && say "linked $want -> $ROOT (the tests' fixture path)"
fi

# A Vulkan loader: the system's, or Debian's libvulkan1 unpacked here.
if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan.so.1'; then
    deb=$(ls "$DEV"/debs/libvulkan1_*.deb 2>/dev/null | head -1)
    if [ -n "$deb" ]; then
        dpkg -x "$deb" "$work/vk"
        export LD_LIBRARY_PATH="$work/vk/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
        say "Vulkan loader: $(basename "$deb") unpacked (LD_LIBRARY_PATH)"
    else
        say "warning: no Vulkan loader and no libvulkan1 .deb in $DEV/debs"
    fi
fi
# NVIDIA's ICD, wherever the driver put it.
if [ -z "${VK_DRIVER_FILES:-}${VK_ICD_FILENAMES:-}" ]; then
    for d in /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/nvidia/share/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
        icd=$(ls "$d"/nvidia_icd*.json 2>/dev/null | head -1)
        if [ -n "$icd" ]; then
            export VK_DRIVER_FILES=$icd VK_ICD_FILENAMES=$icd
            say "NVIDIA ICD: $icd"
            break
        fi
    done
fi
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}

say "== adapters"
"$BIN" bench --list-adapters --json "$out/adapters.json" 2>&1 | tee -a "$log"

golden=skipped
if [ $skip_golden = 0 ]; then
    say "== GPU golden tests"
    golden=pass
    for t in gpu_golden gpu_f16; do
        [ -x "$work/$t" ] || continue
        "$work/$t" --include-ignored --test-threads 1 --nocapture >"$out/$t.log" 2>&1
        status=$?
        grep -E '^(case-|\| |test |batch)' "$out/$t.log" | tee -a "$log"
        [ $status = 0 ] || golden=fail
    done
fi

say "== benchmarks (repeat $repeat)"
presets="paper challenge"
batches="1 8"
gemms="auto tiled direct"
warmup=2
[ $quick = 1 ] && batches=1 && presets=paper && gemms=auto && warmup=0
runs=()
for preset in $presets; do
    for batch in $batches; do
        for precision in f32 f16; do
            for gemm in $gemms; do
                f=$out/run-$preset-b$batch-$precision-$gemm.json
                say "-- $preset batch $batch $precision gemm $gemm"
                if "$BIN" bench --backend gpu --preset "$preset" --batch "$batch" --precision "$precision" --gemm "$gemm" \
                     --warmup $warmup --repeat "$repeat" --json "$f" 2>&1 | tee -a "$log"; then
                    runs+=("$f")
                else
                    say "   (failed)"
                fi
            done
        done
    done
done
# Paper batch 1 against the default: the subgroup kernels (layer norm, attention) replaced by
# their fallbacks, and the kernels compiled with wgpu's shader runtime checks.
if [ $quick = 0 ]; then
    for variant in no-subgroups shader-checks; do
        for precision in f32 f16; do
            f=$out/run-paper-b1-$precision-auto-$variant.json
            say "-- paper batch 1 $precision gemm auto, --$variant"
            if "$BIN" bench --backend gpu --preset paper --batch 1 --precision "$precision" "--$variant" \
                 --warmup $warmup --repeat "$repeat" --json "$f" 2>&1 | tee -a "$log"; then
                runs+=("$f")
            else
                say "   (failed)"
            fi
        done
    done
fi

python3 - "$out" "$golden" "${runs[@]}" <<'PY'
import json, sys, os
out, golden, files = sys.argv[1], sys.argv[2], sys.argv[3:]
runs = []
for f in files:
    try:
        runs += json.load(open(f))
    except Exception as e:
        print(f"skipping {f}: {e}")
adapters = json.load(open(os.path.join(out, "adapters.json"))) if os.path.exists(os.path.join(out, "adapters.json")) else []
json.dump({"adapters": adapters, "golden_tests": golden, "runs": runs}, open(os.path.join(out, "device-bench.json"), "w"), indent=2)
lines = ["| preset | batch | precision | gemm | subgroups | shader checks | median ms | min ms | dispatches | decoder stages of roofline bound | notes |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
for r in runs:
    dec = [s for s in r["stages"] if s["stage"].startswith("decoder") and s.get("fraction_of_bound")]
    frac = ", ".join(f'{s["stage"].split(".")[-1]} {100*s["fraction_of_bound"]:.0f}%' for s in dec) or "-"
    lat = r["latency_s"]
    sg, checks = ({True: "on", False: "off"}.get(r.get(k), "?") for k in ("subgroups", "shader_checks"))
    lines.append(f'| {r["preset"]} | {r["batch"]} | {r["precision"]} | {r["gemm"]} | {sg} | {checks} | {1e3*lat["median"]:.2f} | {1e3*lat["min"]:.2f} | '
                 f'{r["dispatches"]} | {frac} | {"; ".join(r["notes"])} |')
adapter = runs[0]["adapter"] if runs else (adapters[0]["adapter"] if adapters else "?")
text = f"device: {adapter}\ngolden tests: {golden}\n\n" + "\n".join(lines) + "\n"
open(os.path.join(out, "device-bench.md"), "w").write(text)
print(text)
PY
say "wrote $out/device-bench.json and $out/device-bench.md"
