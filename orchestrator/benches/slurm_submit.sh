#!/usr/bin/env bash
# Submission cost on Slurm: the wall time of submitting a 1,000-job sweep
# (`sweep run --executor slurm --detach`) and how many `sbatch` calls it
# made. Target: one call per array chunk, seconds in total.
#
#   bash orchestrator/benches/slurm_submit.sh          # with SLURM_CONF set, or
#                                                      # it starts .ci/slurm.sh's Slurm
#   MAX_ARRAY_SIZE=300 bash orchestrator/benches/slurm_submit.sh   # a site with small arrays
#
# The tasks are submitted held (`--sbatch=--hold`) and cancelled at the
# end, so nothing runs. Jobs use the test fixture worker (no Python
# environment needed); what is measured is sweep and sbatch.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
cargo build --release --locked -q -p sweep
sweep="$CARGO_TARGET_DIR/release/sweep"
max="${MAX_ARRAY_SIZE:-1001}"

work="$(mktemp -d)"
cleanup() {
  "$sweep" cancel "$work/store" >/dev/null 2>&1 || true
  [ -n "${started_slurm:-}" ] && bash .ci/slurm.sh stop "$work/slurm"
  rm -rf "$work"
}
trap cleanup EXIT
if ! sinfo >/dev/null 2>&1; then
  SLURM_CONF="$(bash .ci/slurm.sh start "$work/slurm")"
  export SLURM_CONF
  started_slurm=1
fi

# 2 envs x 5 methods x 100 seeds.
cat > "$work/exp.yaml" <<YAML
name: submit-bench
worker: {command: [python3, "$PWD/orchestrator/tests/fixtures/worker.py"]}
seeds: {count: 100}
envs: [a, b]
methods: [m1, m2, m3, m4, m5]
stages: [{name: train}]
resources: {threads: 1, memory: 100M, time_limit: 10m}
YAML

start="$(date +%s.%N)"
"$sweep" run "$work/exp.yaml" --store "$work/store" --executor slurm --detach \
  --sbatch=--hold --max-array-size "$max" 2>/dev/null
end="$(date +%s.%N)"
python3 - "$work/store" "$start" "$end" "$max" <<'PY'
import json, sys
store, start, end, max_size = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
arrays = json.load(open(f"{store}/slurm/submitted.json"))["arrays"]
jobs = sum(len(a["tasks"]) for a in arrays)
print(f"{jobs} jobs submitted in {end - start:.2f} s with {len(arrays)} sbatch call(s) (MaxArraySize {max_size})")
PY
