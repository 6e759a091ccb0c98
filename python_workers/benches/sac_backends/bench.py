"""One SAC run, one thread: env steps/s after learning_starts (+ warm-up
updates, so JIT compilation is excluded), CPU time, per-part profile,
episode returns and a parameter hash. Prints one JSON line.

python bench.py --backend sb3|sbx|lean|lean_bf16|lean_nofuse|torch|torch_bf16 --env reacher --net 256,256 --timed 2000

`torch`/`torch_bf16` is the lean torch backend the workers now have
(`sac.backend: lean`, `sweep_workers/sac_lean.py`); `lean*` is the lean JAX
prototype (`leansac.py`), `sbx` stock SBX: both need JAX, which the
project's lock does not hold. `side_by_side.py` runs SB3 and the lean
backend as a pair.
"""

import pin  # noqa: F401  (first: thread pinning)

import argparse
import hashlib
import json
import os
import resource
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # python_workers/

ap = argparse.ArgumentParser()
ap.add_argument("--backend", required=True)
ap.add_argument("--env", default="reacher")
ap.add_argument("--net", default="256,256")
ap.add_argument("--batch", type=int, default=256)
ap.add_argument("--learning-starts", type=int, default=1000)
ap.add_argument("--warm", type=int, default=100, help="updates after learning_starts not timed (JIT)")
ap.add_argument("--timed", type=int, default=2000)
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--target-update-interval", type=int, default=1)
ap.add_argument("--tag", default="")
ap.add_argument("--out", default="")
args = ap.parse_args()

pin.torch_threads()
import numpy as np  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

from sweep_workers.envs import make_env  # noqa: E402
from sweep_workers.protocol import seed_everything  # noqa: E402
from sweep_workers.sac import SacParams, make_sac  # noqa: E402
from sweep_workers.sac_backend import parameters_sha256  # noqa: E402

net = [int(x) for x in args.net.split(",")]
total = args.learning_starts + args.warm + args.timed
params = SacParams(
    total_steps=total,
    learning_starts=args.learning_starts,
    batch_size=args.batch,
    net_arch=net,
    target_update_interval=args.target_update_interval,
)
seed_everything(args.seed)
env = Monitor(make_env(args.env))

b = args.backend
if b == "sb3":
    agent = make_sac(env, params, seed=args.seed, device="cpu")
    sha = lambda: parameters_sha256(agent)  # noqa: E731
elif b.startswith("sbx"):
    import jax
    from sbx import SAC as SBXSAC

    agent = SBXSAC(
        "MlpPolicy",
        env,
        learning_rate=params.learning_rate,
        buffer_size=params.buffer_size,
        learning_starts=params.learning_starts,
        batch_size=params.batch_size,
        tau=params.tau,
        gamma=params.gamma,
        train_freq=params.train_freq,
        gradient_steps=params.gradient_steps,
        policy_kwargs={"net_arch": net},
        ent_coef="auto",
        seed=args.seed,
        verbose=0,
    )

    def sha():
        h = hashlib.sha256()
        p = agent.policy
        for tree in (p.actor_state.params, p.qf_state.params, p.qf_state.target_params, agent.ent_coef_state.params):
            for leaf in jax.tree_util.tree_leaves(tree):
                h.update(np.asarray(leaf).tobytes())
        return h.hexdigest()
elif b.startswith("torch"):
    from dataclasses import replace

    lean = replace(params, backend="lean", precision="bf16" if "bf16" in b else "fp32")
    agent = make_sac(env, lean, seed=args.seed, device="cpu")
    sha = lambda: parameters_sha256(agent)  # noqa: E731
else:
    from leansac import LeanSAC

    agent = LeanSAC(
        env,
        learning_rate=params.learning_rate,
        buffer_size=params.buffer_size,
        learning_starts=params.learning_starts,
        batch_size=params.batch_size,
        tau=params.tau,
        gamma=params.gamma,
        train_freq=params.train_freq,
        gradient_steps=params.gradient_steps,
        net_arch=net,
        target_update_interval=params.target_update_interval,
        seed=args.seed,
        matmul_dtype="bfloat16" if "bf16" in b else "float32",
        fuse_act="nofuse" not in b,
    )
    sha = agent.parameters_sha256

# ---- profile: wrap the parts of one loop iteration
acc = {"train": 0.0, "act": 0.0, "env": 0.0, "store": 0.0}


def timed(name, fn):
    def w(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[name] += time.perf_counter() - t

    return w


agent.train = timed("train", agent.train)
agent._sample_action = timed("act", agent._sample_action)
agent._store_transition = timed("store", agent._store_transition)


class Clock(BaseCallback):
    def __init__(self):
        super().__init__()
        self.start = None
        self.returns = []
        self.trace = []

    def _on_training_start(self):
        venv = self.model.env
        venv.step = timed("env", venv.step)

    def _on_step(self):
        for info in self.locals.get("infos", []):
            if "episode" in info:
                self.returns.append(float(info["episode"]["r"]))
        if self.num_timesteps == args.learning_starts + args.warm:
            self.start = (time.perf_counter(), time.process_time(), dict(acc))
        if self.start is not None and self.num_timesteps % 25 == 0:
            self.trace.append((time.monotonic(), self.num_timesteps, time.process_time()))
        return True


clock = Clock()
t_all = time.perf_counter()
agent.learn(total_timesteps=total, callback=clock)
t1, c1 = time.perf_counter(), time.process_time()
t0, c0, acc0 = clock.start
n = total - (args.learning_starts + args.warm)
wall, cpu = t1 - t0, c1 - c0
prof = {k: round(1e3 * (acc[k] - acc0[k]) / n, 3) for k in acc}
prof["other"] = round(1e3 * wall / n - sum(prof.values()), 3)
out = {
    "backend": b,
    "env": args.env,
    "net": args.net,
    "seed": args.seed,
    "tag": args.tag,
    "timed_steps": n,
    "wall_s": round(wall, 3),
    "cpu_s": round(cpu, 3),
    "steps_per_s": round(n / wall, 2),
    "steps_per_cpu_s": round(n / cpu, 2),
    "cpu_per_wall": round(cpu / wall, 3),
    "ms_per_step": prof,
    "threads": pin.threads_now(),
    "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024,
    "episodes": len(clock.returns),
    "returns_sha": hashlib.sha256(repr(clock.returns).encode()).hexdigest()[:16],
    "last_returns": [round(r, 3) for r in clock.returns[-3:]],
    "mean_return_last20": round(float(np.mean(clock.returns[-20:])), 3) if clock.returns else None,
    "returns_all": [round(r, 3) for r in clock.returns] if args.tag.startswith("learn") else None,
    "params_sha": sha()[:16],
    "updates": int(agent._n_updates),
    "total_wall_s": round(time.perf_counter() - t_all, 2),
    "loadavg": os.getloadavg(),
}
clock.trace.append((time.monotonic(), total, time.process_time()))
print(json.dumps(out), flush=True)
if args.out:
    with open(args.out, "w") as f:
        json.dump({**out, "trace": clock.trace}, f)
