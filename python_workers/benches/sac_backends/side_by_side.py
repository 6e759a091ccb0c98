"""SB3 and the lean backend side by side: two 1-thread processes started
together (the 2 slots of a 2-core machine), each training SAC as the
workers do (`make_env` + Monitor, `make_sac` with `backend: sb3|lean`),
timed after learning_starts + `--warm` updates; rates are taken over the
overlap of the two timed windows only, so both saw the same load.

    cd python_workers && python benches/sac_backends/side_by_side.py \\
        --env reacher --net 256,256 --timed 1500 [--precision bf16 | --matmul onednn]

Prints env steps per second of wall time and per second of process CPU
time for each, the lean/SB3 ratios, the OS threads of each process and
the 1-minute load average before and after; `--out` keeps the JSON. On a
loaded machine the per-CPU-second ratio is the per-core comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

WORKERS = Path(__file__).resolve().parents[2]  # python_workers/
PINNED = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MUJOCO_GL": "disable"}


def child(args) -> None:
    """One run; prints one JSON line with its trace."""
    sys.path.insert(0, str(WORKERS))
    import torch  # noqa: F401  (before set_threads, as the worker does)
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    from sweep_workers.envs import make_env
    from sweep_workers.protocol import seed_everything, set_threads
    from sweep_workers.sac import SacParams, make_sac

    set_threads(1)
    seed_everything(args.seed)
    start = args.learning_starts + args.warm
    total = start + (args.timed if args.child == "sb3" else args.timed_lean)
    params = SacParams(
        total_steps=total,
        learning_starts=args.learning_starts,
        batch_size=args.batch,
        net_arch=[int(x) for x in args.net.split(",")],
        backend=args.child,
        precision=args.precision if args.child == "lean" else "fp32",
        matmul=args.matmul if args.child == "lean" else "torch",
    )
    agent = make_sac(Monitor(make_env(args.env)), params, seed=args.seed, device="cpu")

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.trace: list = []

        def _on_step(self) -> bool:
            if self.num_timesteps >= start and (self.num_timesteps - start) % 25 == 0:
                self.trace.append((time.monotonic(), int(self.num_timesteps), time.process_time()))
            return True

    clock = Clock()
    agent.learn(total_timesteps=total, callback=clock)
    with open("/proc/self/status") as f:
        threads = next(int(line.split()[1]) for line in f if line.startswith("Threads:"))
    print(json.dumps({"backend": args.child, "trace": clock.trace, "os_threads": threads, "torch_threads": torch.get_num_threads(), "updates": int(agent._n_updates)}))


def window(trace: list, t0: float, t1: float) -> tuple[float, float, int]:
    """(wall s, CPU s, steps) between the first and last trace points inside [t0, t1]."""
    inside = [p for p in trace if t0 <= p[0] <= t1]
    if len(inside) < 2:
        raise SystemExit("the timed windows barely overlap: raise --timed-lean")
    (ta, sa, ca), (tb, sb, cb) = inside[0], inside[-1]
    return tb - ta, cb - ca, sb - sa


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="reacher")
    ap.add_argument("--net", default="256,256")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--learning-starts", type=int, default=1000)
    ap.add_argument("--warm", type=int, default=100, help="updates after learning_starts left out of the timing")
    ap.add_argument("--timed", type=int, default=1500, help="timed steps of the SB3 run")
    ap.add_argument("--timed-lean", type=int, default=0, help="timed steps of the lean run (default 2 × --timed, so it outlasts SB3's window)")
    ap.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    ap.add_argument("--matmul", default="torch", choices=["torch", "onednn"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="")
    ap.add_argument("--child", choices=["sb3", "lean"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.timed_lean = args.timed_lean or 2 * args.timed
    if args.child:
        return child(args)

    env = {**os.environ, **PINNED}
    argv = [sys.executable, __file__, *sys.argv[1:]]
    load_before = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    procs = {b: subprocess.Popen([*argv, "--child", b], env=env, stdout=subprocess.PIPE, text=True) for b in ("sb3", "lean")}
    runs = {}
    for b, proc in procs.items():
        out, _ = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"the {b} run failed ({proc.returncode})")
        runs[b] = json.loads(out.strip().splitlines()[-1])
    load_after = os.getloadavg()
    t0 = max(r["trace"][0][0] for r in runs.values())
    t1 = min(r["trace"][-1][0] for r in runs.values())
    result = {"env": args.env, "net": args.net, "batch": args.batch, "precision": args.precision, "matmul": args.matmul, "started": started, "overlap_s": round(t1 - t0, 1)}
    for b, r in runs.items():
        wall, cpu, steps = window(r["trace"], t0, t1)
        result[b] = {
            "steps": steps,
            "steps_per_s": round(steps / wall, 1),
            "steps_per_cpu_s": round(steps / cpu, 1),
            "cpu_per_wall": round(cpu / wall, 2),
            "os_threads": r["os_threads"],
            "torch_threads": r["torch_threads"],
        }
    result["ratio_per_cpu_s"] = round(result["lean"]["steps_per_cpu_s"] / result["sb3"]["steps_per_cpu_s"], 2)
    result["ratio_wall"] = round(result["lean"]["steps_per_s"] / result["sb3"]["steps_per_s"], 2)
    result["load1_before_after"] = [round(load_before[0], 2), round(load_after[0], 2)]
    print(f"{args.env} {args.net} batch {args.batch}, lean {args.precision}, matmul {args.matmul}; started {started}; overlap {result['overlap_s']} s")
    for b in ("sb3", "lean"):
        r = result[b]
        print(f"  {b:5} {r['steps_per_cpu_s']:7.1f} steps/CPU-s  {r['steps_per_s']:7.1f} steps/s  cpu/wall {r['cpu_per_wall']}  ({r['steps']} steps; {r['os_threads']} OS threads, torch {r['torch_threads']})")
    print(f"  lean/sb3: {result['ratio_per_cpu_s']}x per CPU-second, {result['ratio_wall']}x wall; load1 {result['load1_before_after'][0]} -> {result['load1_before_after'][1]}")
    if args.out:
        Path(args.out).write_text(json.dumps({**result, "runs": runs}, indent=1) + "\n")


if __name__ == "__main__":
    main()
