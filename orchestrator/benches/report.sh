#!/usr/bin/env bash
# `sweep report` on a synthetic store of RUNS runs × EPISODES episodes
# (default 1,000 × 5,000 = 5M episode rows), all tables and figures
# included. Prints the wall time of the report (best of REPEAT, default 3).
# Target: under 10 s on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS="${RUNS:-1000}"
EPISODES="${EPISODES:-5000}"
REPEAT="${REPEAT:-3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
cargo build --release --locked -q -p sweep --example synthetic_store
sweep="$CARGO_TARGET_DIR/release/sweep"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

"$CARGO_TARGET_DIR/release/examples/synthetic_store" "$tmp/store" "$RUNS" "$EPISODES"
best=""
for i in $(seq "$REPEAT"); do
  start=$(date +%s.%N)
  "$sweep" report "$tmp/store" --quiet --baseline r4
  end=$(date +%s.%N)
  t=$(echo "$end - $start" | bc)
  echo "run $i: ${t} s"
  if [ -z "$best" ] || [ "$(echo "$t < $best" | bc)" = 1 ]; then best="$t"; fi
done
echo "sweep report, $RUNS runs x $EPISODES episodes: best of $REPEAT ${best} s (target < 10 s)"
ls "$tmp/store/report" "$tmp/store/report/figures" | head -30
