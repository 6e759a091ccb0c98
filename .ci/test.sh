#!/usr/bin/env bash
# The whole test suite, from a fresh clone: builds sweep, builds the workers'
# Python environment from the lock file (cached by its hash), installs
# Debian's Chromium if missing (the report.html test opens the page in it,
# headless; each test starts and closes its own browser) and Debian's fusepy
# (the EIO store-fault test), starts a private single-node Slurm
# (.ci/slurm.sh; stopped on exit), then runs the Rust tests (unit, mechanics
# with fixture workers, the real smoke experiment locally and through Slurm)
# and the Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."

# Build output and the Python environment live outside the clone, so CI
# reuses them between runs; cargo's fingerprints and the lock-file hash in
# the environment's path decide what is rebuilt.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sweep/target}"
export CARGO_TERM_COLOR=never

echo "== build (release; the first build compiles polars and takes a while)"
cargo build --release --locked --workspace --all-targets

echo "== format and lints"
cargo fmt --all -- --check
cargo clippy --release --locked --workspace --all-targets -- -D warnings

echo "== workers' Python environment"
python="$("$CARGO_TARGET_DIR/release/sweep" setup)"
echo "python: $python"

echo "== headless Chromium"
if [ ! -x /usr/bin/chromium ]; then
    echo "installing chromium (Debian package)"
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium >/dev/null
fi
/usr/bin/chromium --version 2>/dev/null
# The browser test fails, rather than skips, without it.
export SWEEP_BROWSER_TESTS=require

echo "== FUSE (the EIO store-fault test mounts a file system that fails on demand)"
if ! /usr/bin/python3 -c "import fusepy" 2>/dev/null; then
    echo "installing python3-fusepy (Debian package)"
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends python3-fusepy >/dev/null
fi
# The EIO test fails, rather than skips, without it.
export SWEEP_FUSE_TESTS=require

echo "== single-node Slurm"
slurm_dir="$(mktemp -d -t sweep-slurm.XXXXXX)"
trap 'bash .ci/slurm.sh stop "$slurm_dir"; rm -rf "$slurm_dir"' EXIT
SLURM_CONF="$(bash .ci/slurm.sh start "$slurm_dir")"
export SLURM_CONF
# The Slurm tests fail, rather than skip, if this Slurm is not reachable.
export SWEEP_SLURM_TESTS=require

echo "== Rust tests"
cargo test --release --locked --workspace

echo "== Python tests"
# -rs: a skip prints its reason (the golden runs skip on a CPU kind with
# no recorded values, and say which kind).
PYTHONPATH=python_workers "$python" -m pytest python_workers/tests -q -rs -p no:cacheprovider
