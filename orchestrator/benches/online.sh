#!/usr/bin/env bash
# Online reward learning's cost on the mini settings: for each method, the
# wall time spent querying, learning the reward and relabelling the buffer
# as a share of the run, the run's time against `env_reward`'s (the same
# SAC on the true reward), and env steps per second per core.
# Target: reward learning + querying + relabelling <= 15% beyond plain SAC.
#
#   bash orchestrator/benches/online.sh                 # runs experiments/online-mini.yaml,
#                                                       # walker_stand seed 0 (6 jobs, ~15 min)
#   STORE=results/online-mini bash orchestrator/benches/online.sh   # summarize a store instead
#   INFERENCE=1 bash orchestrator/benches/online.sh     # the per-step reward inference's share
#
# Jobs run one at a time (-j 1), so no job's time includes another's
# contention; times come from each run's own `done` summary.
#
# INFERENCE=1: the share of an online step spent in the reward ensemble's
# per-step inference (target: <= 5%), for METHODS (default r4_online and
# pebble) on ENV (walker_walk), seed 0, at online-mini's settings cut to
# STEPS env steps (4000: 3000 after learning_starts, two queries), one job
# at a time in one pinned thread (python_workers/benches/reward_inference.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
cargo build --release --locked -q -p sweep
sweep="$CARGO_TARGET_DIR/release/sweep"
python="$("$sweep" setup)"

if [ -n "${INFERENCE:-}" ]; then
  scratch="$(mktemp -d)"
  trap 'rm -rf "$scratch"' EXIT
  "$sweep" plan experiments/online-mini.yaml --json --store "$scratch/store" \
    --only "method=${METHODS:-r4_online,pebble}" --only "env=${ENV:-walker_walk}" --only seed=0 \
    --set "params.sac.total_steps=${STEPS:-4000}" \
    | OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=python_workers "$python" python_workers/benches/reward_inference.py
  exit 0
fi

store="${STORE:-}"
if [ -z "$store" ]; then
  store="$(mktemp -d)/store"
  trap 'rm -rf "$(dirname "$store")"' EXIT
  "$sweep" run experiments/online-mini.yaml --store "$store" --only env=walker_stand --only seed=0 \
    --jobs 1 --progress none
fi

"$python" - "$store" <<'PY'
import json, sys
from collections import defaultdict
from pathlib import Path

rows = defaultdict(list)
for events in sorted(Path(sys.argv[1]).glob("runs/*/events.jsonl")):
    start = done = None
    for line in events.read_text().splitlines():
        e = json.loads(line)
        if e["event"] == "start":
            start = e
        elif e["event"] == "done":
            done = e
    if done is None:
        continue
    job = json.loads((events.parent / "job.json").read_text())
    s = done["summary"]
    parts = s.get("seconds_by_part") or {}
    rows[job["method"]].append(
        {
            "seconds": s.get("seconds") or done["t"] - start["t"],
            "feedback": sum(parts.values()),
            "steps_per_second": s["steps_per_second"],
        }
    )

if "env_reward" not in rows:
    sys.exit("no finished env_reward run to compare with")
mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
sac = mean([r["seconds"] for r in rows["env_reward"]])
print(f"{'method':<12} {'runs':>4} {'wall s':>8} {'vs SAC':>8} {'feedback s':>10} {'share':>6} {'steps/s/core':>12}")
for method in sorted(rows, key=lambda m: (m != "env_reward", m)):
    r = rows[method]
    wall, fb = mean([x["seconds"] for x in r]), mean([x["feedback"] for x in r])
    print(
        f"{method:<12} {len(r):>4} {wall:>8.1f} {100 * (wall / sac - 1):>+7.1f}% {fb:>10.1f} "
        f"{100 * fb / wall:>5.1f}% {mean([x['steps_per_second'] for x in r]):>12.1f}"
    )
print("share: query + reward learning + relabelling, of the run's wall time; vs SAC: against env_reward's mean")
PY
