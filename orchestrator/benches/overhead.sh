#!/usr/bin/env bash
# Scheduling overhead: N jobs (default 1000) of a shell one-liner worker that
# writes its `done` event and exits, on 2 slots, through `sweep run`; beside
# the same one-liner run N times through `xargs -P 2`. ROUNDS rounds
# (default 3), alternating which goes first; prints wall and CPU times, ms
# per job, each round's ratio and the median. Target: sweep within 1.5x of
# xargs (exit 3 if the median misses it).
#
# Every round's output is kept until the end: on a journal-less ext4 (this
# VM's root) creating an inode skips every inode freed in the last minute
# or more, one inode-table read each, so a run made right after deleting
# thousands of files pays for that deletion. AFTER_DELETE=1 deletes each
# run's output before the next run, to measure that case (docs/benchmarks.md).
set -euo pipefail
cd "$(dirname "$0")/../.."
N="${N:-1000}"
ROUNDS="${ROUNDS:-3}"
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

# One timed run of $1 (xargs or sweep) into the directory $2; prints
# "wall user sys" in seconds, children included.
timed() {
    local TIMEFORMAT="%R %U %S"
    { time {
        if [ "$1" = xargs ]; then
            # xargs gets the same per-job directory, so both write one file per job.
            seq "$N" | xargs -P 2 -I{} sh -c "mkdir \"\$0/\$1\" && cd \"\$0/\$1\" && $line" "$2" {}
        else
            "$sweep" run "$tmp/overhead.yaml" --store "$2" --jobs 2 --progress none 2> "$tmp/sweep.err"
        fi
    }; } 2>&1
}

ratios=()
previous=""
echo "jobs: $N, slots: 2, rounds: $ROUNDS"
for round in $(seq "$ROUNDS"); do
    order=(xargs sweep)
    [ $((round % 2)) -eq 0 ] && order=(sweep xargs)
    for who in "${order[@]}"; do
        if [ -n "${AFTER_DELETE:-}" ] && [ -n "$previous" ]; then rm -rf "$previous"; fi
        dir="$tmp/$round-$who"
        [ "$who" = xargs ] && mkdir "$dir"
        previous="$dir"
        sync
        read -r wall user sys < <(timed "$who" "$dir")
        if [ "$who" = sweep ]; then
            done=$(grep -l '"succeeded"' "$dir"/runs/*/status.json | wc -l)
            [ "$done" -eq "$N" ] || { echo "only $done of $N jobs succeeded"; cat "$tmp/sweep.err"; exit 1; }
            s=$wall
        else
            x=$wall
        fi
        awk -v w="$who" -v n="$N" -v t="$wall" -v u="$user" -v s="$sys" 'BEGIN {
            printf "round %s %-6s %6.2f s (%.2f ms/job), CPU %.2f s user + %.2f s system\n", '"$round"', w, t, 1000 * t / n, u, s }'
    done
    ratios+=("$(awk -v s="$s" -v x="$x" 'BEGIN { printf "%.3f", s / x }')")
    echo "round $round ratio  ${ratios[-1]}x xargs"
done
median=$(printf '%s\n' "${ratios[@]}" | sort -g | awk '{ r[NR] = $1 } END { print (NR % 2) ? r[(NR + 1) / 2] : (r[NR / 2] + r[NR / 2 + 1]) / 2 }')
echo "median ratio: ${median}x xargs (target <= 1.5x)"
awk -v m="$median" 'BEGIN { exit !(m <= 1.5) }' || exit 3
