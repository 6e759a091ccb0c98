#!/usr/bin/env bash
# The chaos suite's long form (issue 14): the same lines as
# orchestrator/tests/chaos.rs runs quickly in CI, with more trials
# (SWEEP_CHAOS=long: 24 SIGKILL trials, the fault matrix and the store
# faults several rounds each), then one table of counts per line. Run as
# root for the cgroup, tmpfs and chattr lines; elsewhere those trials are
# skipped and counted as such. Exit status: 0 only if no trial failed.
set -uo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
cargo build --release --locked -q -p sweep --tests || exit 1
# The commit is taken before the run: the tree may change while it runs.
commit="$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- orchestrator || echo ' (with local changes)')"
table="$(mktemp)"
log="$(mktemp)"
trap 'rm -f "$table" "$log"' EXIT

started=$(date +%s)
SWEEP_CHAOS=long SWEEP_CHAOS_TABLE="$table" \
  cargo test --release --locked -q -p sweep --test chaos -- --test-threads=1 >"$log" 2>&1
status=$?
took=$(( $(date +%s) - started ))

echo "chaos suite at $commit on $(hostname), $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) at the end; ${took}s"
echo
printf '| %-13s | %6s | %6s | %6s | %7s |\n' line trials passed failed skipped
printf '|%s|%s|%s|%s|%s|\n' ---------------  --------  --------  --------  ---------
grep -v '^#' "$table" | while IFS=$'\t' read -r line trials passed failed skipped; do
  printf '| %-13s | %6s | %6s | %6s | %7s |\n' "$line" "$trials" "$passed" "$failed" "$skipped"
done
if grep -q '^#' "$table"; then
  echo
  grep '^#' "$table" | cut -f2-
fi
if [ "$status" -ne 0 ]; then
  echo
  echo "cargo test failed (exit $status); its output:"
  tail -n 60 "$log"
fi
exit "$status"
