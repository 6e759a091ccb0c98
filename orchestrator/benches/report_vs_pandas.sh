#!/usr/bin/env bash
# `sweep report` against the same report in pandas + scipy + matplotlib
# (report_pandas.py), on one synthetic store of RUNS runs x EPISODES episodes
# (default 1,000 x 5,000 = 5M episode rows), ROUNDS rounds (default 3), the
# two alternating which goes first so that a drifting load on the machine
# falls on both alike. Prints each one's wall time, CPU time and maximum RSS
# (/usr/bin/time -v), the ratios pandas/sweep per round and their medians,
# and checks after every round that the pandas numbers equal sweep's
# summary.json to 1e-9 (relative). The target is on the wall-time ratio.
#
# Targets (issue 15): sweep >= 10x faster than pandas, sweep's peak RSS
# < 0.5 GiB. Exit 1 if the numbers differ, 3 if a target is missed.
#
# The pandas stack is not the workers' (python_workers/requirements.lock):
# it is pinned with hashes in report_pandas.lock and installed once into a
# venv under ~/.cache/sweep/ named after that file's hash, so a changed lock
# gets a fresh venv and the repository never holds one. PYTHON picks the base
# interpreter (default python3, CPython 3.11 or newer).
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS="${RUNS:-1000}"
EPISODES="${EPISODES:-5000}"
ROUNDS="${ROUNDS:-3}"
PYTHON="${PYTHON:-python3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
# What bin/sweep and the tests build, so this rebuilds nothing after them.
cargo build --release --locked -q --workspace --all-targets
sweep="$CARGO_TARGET_DIR/release/sweep"
[ -x /usr/bin/time ] || { echo "needs GNU time for the maximum RSS: apt-get install time" >&2; exit 2; }

lock=orchestrator/benches/report_pandas.lock
venv="$HOME/.cache/sweep/bench-pandas-$(sha256sum "$lock" | cut -c1-16)"
# A venv is used only once its install finished (the marker), so an
# interrupted install is redone rather than half-used.
if [ ! -e "$venv/.installed" ]; then
  rm -rf "$venv"
  echo "creating the pandas venv at $venv (once per lock file)" >&2
  "$PYTHON" -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    --require-hashes --no-deps -r "$lock"
  touch "$venv/.installed"
fi
py="$venv/bin/python"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$CARGO_TARGET_DIR/release/examples/synthetic_store" "$tmp/store" "$RUNS" "$EPISODES"

# One timed run: its wall seconds, CPU seconds (user + system) and maximum
# RSS (KiB).
timed() {
  local name="$1"; shift
  /usr/bin/time -v -o "$tmp/$name.time" "$@" > "$tmp/$name.out" 2>&1 || {
    echo "$name failed:" >&2; cat "$tmp/$name.out" "$tmp/$name.time" >&2; exit 1; }
  awk -F': ' '/Elapsed \(wall clock\)/ { n = split($2, p, ":"); s = 0;
                 for (i = 1; i <= n; i++) s = s * 60 + p[i]; wall = s }
               /User time|System time/ { cpu += $2 }
               /Maximum resident set size/ { rss = $2 }
               END { print wall, cpu, rss }' "$tmp/$name.time"
}
run_sweep() { timed "sweep-$1" "$sweep" report "$tmp/store" --quiet --baseline r4 --out "$tmp/sweep"; }
run_pandas() { timed "pandas-$1" "$py" orchestrator/benches/report_pandas.py "$tmp/store" --baseline r4 --out "$tmp/pandas"; }

echo "machine: $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) before the first round"
# CPU seconds beside the wall time: on a loaded machine the wall time also
# measures the neighbours, and sweep's parallel scan gains less there.
printf '%-5s  %-6s  %7s  %9s  %9s  %8s  %9s  %10s  %6s  %9s\n' round first "sweep s" "sweep CPU" "sweep MiB" \
  "pandas s" "pandas CPU" "pandas MiB" ratio "CPU ratio"
ratios=()
cpu_ratios=()
max_rss=0
for i in $(seq "$ROUNDS"); do
  if [ $((i % 2)) = 1 ]; then
    s=$(run_sweep "$i"); p=$(run_pandas "$i"); first=sweep
  else
    p=$(run_pandas "$i"); s=$(run_sweep "$i"); first=pandas
  fi
  read -r sw sc sr <<< "$s"
  read -r pw pc pr <<< "$p"
  ratio=$(awk -v a="$pw" -v b="$sw" 'BEGIN { printf "%.1f", a / b }')
  cpu_ratio=$(awk -v a="$pc" -v b="$sc" 'BEGIN { printf "%.1f", a / b }')
  ratios+=("$ratio")
  cpu_ratios+=("$cpu_ratio")
  [ "$sr" -gt "$max_rss" ] && max_rss="$sr"
  printf '%-5s  %-6s  %7.2f  %9.2f  %9.0f  %8.2f  %9.2f  %10.0f  %5sx  %8sx\n' "$i" "$first" "$sw" "$sc" \
    "$((sr / 1024))" "$pw" "$pc" "$((pr / 1024))" "$ratio" "$cpu_ratio"
  "$py" orchestrator/benches/report_pandas.py --compare "$tmp/pandas/summary.json" "$tmp/sweep/summary.json" \
    || { echo "round $i: the pandas numbers differ from sweep's summary.json" >&2; exit 1; }
done
median() { printf '%s\n' "$@" | sort -g | awk '{ v[NR] = $1 } END {
  print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
median=$(median "${ratios[@]}")
echo "median ratio pandas/sweep: ${median}x wall (target >= 10x), $(median "${cpu_ratios[@]}")x CPU;" \
  "sweep's peak RSS: $((max_rss / 1024)) MiB (target < 512 MiB)"
missed=0
awk -v m="$median" 'BEGIN { exit !(m >= 10) }' || { echo "target missed: sweep is less than 10x faster than pandas"; missed=1; }
[ "$max_rss" -lt $((512 * 1024)) ] || { echo "target missed: sweep's peak RSS is 0.5 GiB or more"; missed=1; }
[ "$missed" = 0 ] || exit 3
