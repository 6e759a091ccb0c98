"""Same-seed golden runs of every method, pinned bit for bit.

Each method runs as sweep runs it (`python -m sweep_workers run job.json`,
one thread) with a tiny budget: the offline methods on a tiny Reacher
dataset that a `collect` job makes first, the online methods on
walker_stand for two 1000-step episodes with two feedback queries. Each
run's per-episode true and learned returns, feedback counts, queries,
reward updates and final parameter hash must equal the values recorded
in `golden_episodes.json`.

The same seed and thread count give the same run on one kind of CPU, not
across kinds: torch's matrix multiplies and vector kernels are chosen by
the CPU (AVX-512 or AVX2, Intel's or AMD's), and a last-bit difference in
one update grows into another run. So the values are kept per CPU kind
(`cpu_kind()`: vendor, torch's CPU capability and CPU family; kinds
recorded before the family was part of it are keyed without it), and a
machine of a kind with no values skips these tests, naming its kind. The values of the first
kind (the Xeon VM) were recorded at commit 43004e4 (before the baselines
fixes), SB3 backend, and carry the fixes' history below; a later kind's
were recorded once, at the commit its `recorded_at` names, with the fixes
undone as below, with

    cd python_workers && OMP_NUM_THREADS=1 PYTHONPATH=. python tests/test_golden_episodes.py --record

`collect`'s and `env_reward`'s SAC settings were recorded at the top of
their params; when every stage took them under `sac:` (issue 16), their
inputs here moved there and their values were kept, not recorded again:
the same settings must give the same runs.

A fix that changes a method's behaviour comes with a setting that undoes
it; `FIXES_OFF` applies those settings, so the golden runs show that the
only behaviour a fix changes is the one it names. Where undoing a fix
would need a setting nobody wants, the method's values were re-pinned in
the commit of that fix (`REPINNED` names them).
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
GOLDEN = HERE / "golden_episodes.json"

SAC_OFFLINE = {"total_steps": 400, "learning_starts": 200, "buffer_size": 2000, "net_arch": [32, 32], "batch_size": 32}
SAC_ONLINE = {
    "total_steps": 2000,
    "learning_starts": 200,
    "buffer_size": 3000,
    "net_arch": [32, 32],
    "batch_size": 32,
    "init_temperature": 0.1,
    "alpha_learning_rate": 1e-4,
    "target_update_interval": 2,
    "train_freq": 4,  # a quarter of the updates: the golden runs stay short
}
# Queries at steps 1000 and 1500, 6 items each.
ONLINE = {"sac": SAC_ONLINE, "segment": 20, "schedule": {"first": 1000, "interval": 500, "intervals": [1000, 500], "per_query": 6, "budget": 12}}
PREFERENCES = {"unsupervised_steps": 500, "reset_updates": 10, "train": {"epochs": 5}, "reward_net": {"hidden": [32, 32, 32]}}
RATER = {"bins": "equal", "span": "data", "n_classes": 3, "trajectories": 30}


def merged(*layers: dict) -> dict:
    out: dict = {}
    for layer in layers:
        for key, value in layer.items():
            if isinstance(value, dict) and isinstance(out.get(key), dict):
                out[key] = merged(out[key], value)
            else:
                out[key] = copy.deepcopy(value)
    return out


# name -> (stage, env, method, params, needs the collect job)
JOBS: dict[str, tuple[str, str, str | None, dict, bool]] = {
    "collect": ("collect", "reacher", None, {"sac": {**SAC_OFFLINE, "total_steps": 600, "learning_starts": 300}}, False),
    "env_reward_offline": ("train", "reacher", "env_reward", {"sac": SAC_OFFLINE}, True),
    "r4": ("train", "reacher", "r4", {"rater": RATER, "reward": {"model": "medium", "updates": 50}, "sac": SAC_OFFLINE}, True),
    "rbrl": ("train", "reacher", "rbrl", {"rater": RATER, "reward": {"model": "medium", "updates": 50}, "sac": SAC_OFFLINE}, True),
    "env_reward_online": ("train", "walker_stand", "env_reward", {"sac": SAC_ONLINE}, False),
    "pebble": ("train", "walker_stand", "pebble", merged(ONLINE, PREFERENCES), False),
    "surf": ("train", "walker_stand", "surf", merged(ONLINE, PREFERENCES, {"unlabelled_per_label": 5}), False),
    "qpa": ("train", "walker_stand", "qpa", merged(ONLINE, PREFERENCES), False),
    "r4_online": ("train", "walker_stand", "r4_online", merged(ONLINE, {"max_updates": 30, "normalize_reward": True}), False),
    "rbrl_online": ("train", "walker_stand", "rbrl_online", merged(ONLINE, {"train": {"epochs": 5}}), False),
}

# Settings that undo a fix, per golden run, each naming the fix it undoes
# (numbered as the defects of the issue this work answers).
FIXES_OFF: dict[str, dict] = {}


def fix_off(names: list[str], params: dict) -> None:
    for name in names:
        FIXES_OFF[name] = merged(FIXES_OFF.get(name, {}), params)


ONLINE_LEARNERS = ["pebble", "surf", "qpa", "r4_online", "rbrl_online"]
# Fix 1: target critics every `target_update_interval` updates of the run;
# SB3's in-call count made every update move them.
fix_off(["env_reward_online", *ONLINE_LEARNERS], {"sac": {"target_update_counting": "call"}})
# Fix 3: online RbRL pre-trains, resets its critic, asks its first query
# uniformly and uses RbRL's 3 × 256 nets; before, none of these.
fix_off(
    ["rbrl_online"],
    {"unsupervised_steps": 0, "reset_critic": False, "selection": {"first": ""}, "reward_net": {"architecture": "large"}},
)
# Fix 5: a tie is the first segment's (B-Pref's hard label), not ½.
fix_off(["pebble", "surf", "qpa"], {"teacher": {"tie": "half"}})
# Fix 6: offline, env_reward trains on seed + 1000 as R4 and RbRL do; on
# the collect job's own seed it replayed the dataset's SAC run.
fix_off(["env_reward_offline"], {"eval_seed_offset": 0})

# Runs whose values were recorded again after a fix changed them, and why.
REPINNED: dict[str, str] = {
    "surf": "fix 2: both crops of a pair have one length (each side drew its own)",
    "qpa": "fix 2: both crops of a pair have one length (each side drew its own); "
    "fix 5: 20 crops per pair, the cumulative-accuracy stop, hybrid replay only after pre-training",
}


def job_spec(name: str, run_dir: Path, collect_artifacts: Path | None, fixes_off: bool = True) -> dict:
    stage, env, method, params, needs_collect = JOBS[name]
    if fixes_off:
        params = merged(params, FIXES_OFF.get(name, {}))
    spec = {
        "protocol": 1,
        "id": f"{stage}.{env}.{method or 'none'}.s0-golden",
        "experiment": "golden",
        "stage": stage,
        "env": env,
        "method": method,
        "seed": 0,
        "params": params,
        "threads": 1,
        "device": "cpu",
        "attempt": 1,
    }
    if needs_collect:
        spec["needs"] = {"collect": [{"id": "collect.reacher.s0-golden", "artifacts": str(collect_artifacts)}]}
    return spec


def run_worker(spec: dict, run_dir: Path) -> list[dict]:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "artifacts").mkdir(exist_ok=True)
    (run_dir / "job.json").write_text(json.dumps(spec))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join([str(HERE.parent), env.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, "-m", "sweep_workers", "run", str(run_dir / "job.json")], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


SUMMARY_KEYS = ("gradient_updates", "policy_sha256", "tac", "tac_dataset", "feedback", "queries", "reward_updates", "reward_scale", "sha256", "episodes", "steps")


def observed(events: list[dict]) -> dict:
    """What a golden run pins: every episode, query and reward update, and the summary's outcome."""
    episodes = [
        [e["step"], e["env_return"], e.get("learned_return"), e.get("feedback"), e["length"]] for e in events if e["event"] == "episode"
    ]
    queries = [[e["step"], e["asked"], e["answered"]] for e in events if e["event"] == "query"]
    updates = [[e["step"], e.get("gradient_steps"), e.get("loss")] for e in events if e["event"] == "reward_update"]
    summary = events[-1]["summary"]
    return {
        "episodes": episodes,
        "queries": queries,
        "reward_updates": updates,
        "summary": {k: summary[k] for k in SUMMARY_KEYS if k in summary},
    }


def run_all(root: Path, names: list[str], fixes_off: bool = True) -> dict:
    results = {}
    collect_dir = root / "collect"
    results["collect"] = observed(run_worker(job_spec("collect", collect_dir, None, fixes_off), collect_dir))
    for name in names:
        if name != "collect":
            results[name] = observed(run_worker(job_spec(name, root / name, collect_dir / "artifacts", fixes_off), root / name))
    return results


# The kind whose values carry the history of the fixes (FIXES_OFF, REPINNED).
FIRST_KIND = "GenuineIntel AVX512"


def cpuinfo(key: str) -> str:
    """The first `key` line of /proc/cpuinfo ("unknown" where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.split(":", 1)[0].strip() == key:
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def cpu_kind() -> str:
    """What decides this machine's float results: the CPU vendor, the
    vector instructions torch's kernels use here and the CPU family (AMD's
    Zen 4, family 25, and Zen 5, family 26, both AVX-512, give other bits:
    see `recorded_for`)."""
    import torch

    return f"{cpuinfo('vendor_id')} {torch.backends.cpu.get_cpu_capability()} family {cpuinfo('cpu family')}"


def recorded_for(table: dict):
    """This machine's entry of a table keyed by CPU kind: the one of its
    exact kind, else one keyed by vendor and instructions alone (recorded
    before the family was part of the kind, and taken for every family of
    that vendor and instructions, as then); None if neither."""
    kind = cpu_kind()
    return table.get(kind, table.get(kind.split(" family ")[0]))


def golden_runs_for_shape() -> dict:
    """The golden runs of this CPU's kind, else of the first: for what does
    not depend on the CPU (the episodes' steps and lengths, the queries)."""
    kinds = json.loads(GOLDEN.read_text())["cpus"]
    return (recorded_for(kinds) or kinds[FIRST_KIND])["runs"]


@pytest.fixture(scope="module")
def golden() -> dict:
    kinds = json.loads(GOLDEN.read_text())["cpus"]
    mine = recorded_for(kinds)
    if mine is None:
        pytest.skip(f"no golden runs recorded on a `{cpu_kind()}` CPU (recorded: {', '.join(kinds)}); record them with --record")
    return mine


@pytest.fixture(scope="module")
def collect_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("golden")
    run_dir = root / "collect"
    run_worker(job_spec("collect", run_dir, None), run_dir)
    return run_dir


def test_only_the_named_runs_were_pinned_again():
    kinds = json.loads(GOLDEN.read_text())["cpus"]
    first = kinds[FIRST_KIND]["runs"]
    again = {name for name, run in first.items() if run["recorded_at"] != "43004e4"}
    assert again == set(REPINNED)
    for kind, values in kinds.items():
        assert set(values["runs"]) == set(JOBS), kind
        if kind != FIRST_KIND:
            # Recorded in one go, after every fix: one commit for all.
            assert len({run["recorded_at"] for run in values["runs"].values()}) == 1, kind


@pytest.mark.parametrize("name", list(JOBS))
def test_a_method_reproduces_its_golden_run(name, golden, collect_dir, tmp_path):
    pinned = golden["runs"][name]
    stage, env, method, params, _ = JOBS[name]
    assert pinned["params"] == params, "the golden file was recorded with other parameters"
    if name == "collect":
        events = [json.loads(line) for line in (collect_dir / "events.jsonl").read_text().splitlines()]
    else:
        events = run_worker(job_spec(name, tmp_path, collect_dir / "artifacts"), tmp_path)
    got = observed(events)
    assert len(got["episodes"]) >= 2
    assert got == pinned["observed"]


def record(names: list[str]) -> None:
    """Runs the golden jobs (with `FIXES_OFF` applied) and writes their
    values into `golden_episodes.json`, keeping the other runs' values."""
    import subprocess as sp
    import tempfile

    commit = sp.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    changed = sp.run(["git", "status", "--porcelain", "--", "../sweep_workers"], capture_output=True, text=True, cwd=HERE).stdout
    if changed.strip():
        commit += " + uncommitted changes (the fix commit after it)"
    data = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {"cpus": {}}
    kind = cpu_kind()
    mine = data["cpus"].setdefault(kind, {"machine": cpuinfo("model name"), "runs": {}})
    with tempfile.TemporaryDirectory() as root:
        results = run_all(Path(root), names)
    for name, values in results.items():
        if name in names:
            mine["runs"][name] = {"recorded_at": commit, "params": JOBS[name][3], "observed": values}
    mine["runs"] = {k: mine["runs"][k] for k in JOBS if k in mine["runs"]}
    GOLDEN.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    # --record [name ...]: record every run, or only the named ones.
    if len(sys.argv) < 2 or sys.argv[1] != "--record":
        sys.exit("usage: test_golden_episodes.py --record [name ...]")
    record(sys.argv[2:] or list(JOBS))
