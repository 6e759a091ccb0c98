#!/usr/bin/env bash
# Scheduling overhead: N jobs (default 1000) of a shell one-liner worker that
# writes its `done` event and exits, on 2 slots, through `sweep run`; beside
# the same one-liner run N times through `xargs -P 2`. Prints wall times and
# milliseconds per job. Target: sweep within 1.5x of xargs.
set -euo pipefail
cd "$(dirname "$0")/../.."
N="${N:-1000}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
cargo build --release --locked -q -p sweep
sweep="$CARGO_TARGET_DIR/release/sweep"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

line='printf "{\"event\":\"done\",\"t\":0}\n" > events.jsonl'
cat > "$tmp/overhead.yaml" <<YAML
name: overhead
seeds: {count: $N}
envs: [x]
methods: [noop]
retry: {retries: 0}
worker:
  command: [sh, -c, '$line', sh]
YAML

now() { date +%s.%N; }
# xargs gets the same per-job directory, so both write one file per job.
mkdir "$tmp/xargs"
t0=$(now)
seq "$N" | xargs -P 2 -I{} sh -c "mkdir \"\$0/\$1\" && cd \"\$0/\$1\" && $line" "$tmp/xargs" {}
t1=$(now)
"$sweep" run "$tmp/overhead.yaml" --store "$tmp/store" --jobs 2 --progress none 2> "$tmp/sweep.err"
t2=$(now)
done=$(grep -l '"succeeded"' "$tmp"/store/runs/*/status.json | wc -l)
[ "$done" -eq "$N" ] || { echo "only $done of $N jobs succeeded"; cat "$tmp/sweep.err"; exit 1; }

awk -v n="$N" -v a="$t0" -v b="$t1" -v c="$t2" 'BEGIN {
  x = b - a; s = c - b;
  printf "jobs: %d, slots: 2\n", n;
  printf "xargs -P 2:  %.2f s total, %.2f ms/job\n", x, 1000 * x / n;
  printf "sweep run:   %.2f s total, %.2f ms/job (%.2f ms/job over xargs)\n", s, 1000 * s / n, 1000 * (s - x) / n;
  printf "ratio:       %.2fx xargs (target <= 1.5x)\n", s / x;
}'
