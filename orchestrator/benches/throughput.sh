#!/usr/bin/env bash
# SAC throughput through sweep: two Reacher `env_reward` jobs of STEPS
# steps (default 3000, 1000 of them random warm-up) run by `sweep run -j 2`;
# the same two worker processes started by hand with one thread each
# (OMP/MKL only, then OMP/MKL/OpenBLAS); and the same two with torch's
# default thread count (= cores), unpinned. Prints each
# job's env steps/s over the training loop and the pair's sum.
# Target: sweep >= 0.95 of the by-hand sum.
set -euo pipefail
cd "$(dirname "$0")/../.."
root="$PWD"
STEPS="${STEPS:-3000}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
cargo build --release --locked -q -p sweep
sweep="$CARGO_TARGET_DIR/release/sweep"
python="$("$sweep" setup)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

cat > "$tmp/throughput.yaml" <<YAML
name: throughput
seeds: [0, 1]
envs: [reacher]
methods: [env_reward]
params: {sac: {total_steps: $STEPS, learning_starts: 1000, buffer_size: 100000}}
YAML

# Steps/s of each job, from its done event, summed.
rate() { cat "$@" | "$python" -c '
import json, sys
rates = [json.loads(l)["summary"]["steps_per_second"] for l in sys.stdin if "\"done\"" in l]
print(" + ".join(f"{r:.1f}" for r in rates), f"= {sum(rates):.1f} steps/s")'; }

"$sweep" run "$tmp/throughput.yaml" --store "$tmp/store" --jobs 2 --progress none 2>/dev/null
through_sweep=$(rate "$tmp"/store/runs/*/events.jsonl)

# By hand: the job specs sweep wrote, run directly.
by_hand() { # $1 = threads, $2 = which variables pin them: omp (OMP+MKL) | all (+OPENBLAS) | none
  local out="$tmp/hand-$1-$2"
  for d in "$tmp"/store/runs/*/; do
    local run="$out/$(basename "$d")"
    mkdir -p "$run"
    "$python" - "$d/job.json" "$run/job.json" "$1" <<'PY'
import json, sys
job = json.load(open(sys.argv[1])); job["threads"] = int(sys.argv[3])
json.dump(job, open(sys.argv[2], "w"))
PY
  done
  local pids=()
  for run in "$out"/*/; do
    case "$2" in
      omp) (cd "$run" && OMP_NUM_THREADS=$1 MKL_NUM_THREADS=$1 PYTHONPATH="$root/python_workers" \
             "$python" -m sweep_workers run job.json >/dev/null 2>&1) & ;;
      all) (cd "$run" && OMP_NUM_THREADS=$1 MKL_NUM_THREADS=$1 OPENBLAS_NUM_THREADS=$1 PYTHONPATH="$root/python_workers" \
             "$python" -m sweep_workers run job.json >/dev/null 2>&1) & ;;
      *) (cd "$run" && env -u OMP_NUM_THREADS -u MKL_NUM_THREADS -u OPENBLAS_NUM_THREADS PYTHONPATH="$root/python_workers" \
             "$python" -m sweep_workers run job.json >/dev/null 2>&1) & ;;
    esac
    pids+=($!)
  done
  wait "${pids[@]}"
  rate "$out"/*/events.jsonl
}
hand=$(by_hand 1 omp)
hand_all=$(by_hand 1 all)
default_threads=$(by_hand "$(nproc)" none)

echo "two Reacher env_reward jobs, $STEPS steps each, on $(nproc) cores"
echo "through sweep run -j 2:        $through_sweep"
echo "by hand, OMP/MKL=1:            $hand"
echo "by hand, OMP/MKL/OPENBLAS=1:   $hand_all"
echo "by hand, default threads each: $default_threads"
"$python" - "$through_sweep" "$hand" "$hand_all" <<'PY'
import sys
s, h, a = (float(x.split("=")[-1].split()[0]) for x in sys.argv[1:4])
print(f"sweep / by hand (OMP/MKL=1): {s / h:.3f}; sweep / by hand (all three =1): {s / a:.3f} (target >= 0.95)")
PY
