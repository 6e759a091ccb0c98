"""Soft Actor-Critic, shared by every method: its settings (`SacParams`)
and its construction (`make_sac`): Stable-Baselines3's, or the lean
backend of `sac_lean.py` (`backend: lean`), the same algorithm with
hand-written backward passes. Methods reach either through the interface
of `sac_backend.py`.

One construction for all methods keeps comparisons fair: a reward-learning
method differs from `env_reward` only in the reward it puts in the buffer.
"""

from __future__ import annotations

from typing import Annotated, Literal

from dataclasses import asdict, dataclass, field

import gymnasium as gym
import torch
from stable_baselines3 import SAC

from .params import Count, Fraction, NonNegative, Positive, Range, Steps
from .protocol import BadSpec
from .sac_lean import LeanSAC


@dataclass
class SacParams:
    """SB3 SAC settings; the defaults are SB3's, except where noted."""

    total_steps: Count = 100_000
    """Environment steps to train for."""
    learning_starts: Steps = 1_000
    """Steps of random actions before the first gradient update (SB3: 100)."""
    batch_size: Count = 256
    """Transitions per gradient update."""
    buffer_size: Count = 1_000_000
    """Replay buffer capacity, in transitions."""
    learning_rate: Positive = 3e-4
    """Adam learning rate of actor, critics and temperature."""
    gamma: Fraction = 0.99
    """Discount factor."""
    tau: Fraction = 0.005
    """Polyak averaging rate of the target critics."""
    train_freq: Count = 1
    """Environment steps between updates."""
    gradient_steps: Annotated[int, Range(min=-1)] = 1
    """Gradient updates per update round; -1: as many as the round's steps (SB3)."""
    net_arch: list[Count] = field(default_factory=lambda: [256, 256])
    """Hidden layer widths of actor and critics."""
    total_episodes: Steps = 0
    """If > 0, stop after this many episodes (the paper counts SAC episodes); `total_steps` still caps the run."""
    init_temperature: NonNegative = 0.0
    """Initial entropy coefficient α, learned from there; 0 keeps SB3's 1.0 (PEBBLE: 0.1)."""
    alpha_learning_rate: NonNegative = 0.0
    """Adam learning rate of α; 0 uses `learning_rate` (SB3; PEBBLE: 1e-4)."""
    target_update_interval: Count = 1
    """Gradient updates between Polyak updates of the target critics (PEBBLE:
    2, the paper's "Critic target update freq", r4-paper.tex:1463; B-Pref
    `agent/sac.py:273` tests the env step, one update per step)."""
    target_update_counting: Literal["run", "call"] = "run"
    """What `target_update_interval` counts. `run`: gradient updates over the
    whole run, so interval 2 moves the targets at every other update.
    `call`: SB3's own test, `gradient_step % interval` on the index within
    one `train()` call (stable_baselines3/sac/sac.py), which SB3's loop
    calls with one gradient step per env step, so the index is always 0 and
    every update moves the targets whatever the interval (sweep before
    this was fixed; kept to reproduce such runs)."""
    backend: Literal["sb3", "lean"] = "sb3"
    """`sb3`: Stable-Baselines3's SAC. `lean`: the same algorithm, losses
    and settings with hand-written backward passes (`sac_lean.py`; about
    1.6× SB3's steps per CPU-second at 256 × 256), CPU only; equal to SB3
    in distribution, not bit for bit, so don't mix backends in one
    comparison."""
    precision: Literal["fp32", "bf16"] = "fp32"
    """Lean backend only: `bf16` runs its hidden-to-hidden matmuls in
    bfloat16 (fast with AMX; gradients 2–5% off fp32's, results CPU
    dependent). `sb3` with `bf16` is a bad spec."""
    matmul: Literal["torch", "onednn"] = "torch"
    """Lean backend in fp32 only: the library that multiplies its
    hidden-to-hidden layers. `torch`: torch's own choice for fp32 (MKL on
    x86), as every lean run before this setting. `onednn`: oneDNN's fp32
    kernels, the same IEEE fp32 arithmetic summed in another order (within
    1e-5, relative, of `torch`'s after 30 updates). Why: MKL runs its AVX2
    path on AMD CPUs, oneDNN its AVX-512 one — about twice the multiply
    rate on the Zen 5 EPYC (docs/benchmarks.md, SAC backends)."""
    checkpoint_seconds: NonNegative = 600.0
    """Wall seconds between checkpoints (0: only when asked to stop); see `checkpoint.py`."""

    def gradient_updates(self) -> int:
        """How many gradient updates a run of `total_steps` makes, as SB3's
        `learn` counts them (stable_baselines3/common/off_policy_algorithm.py):
        rounds of `train_freq` steps, the last one finished past
        `total_steps`, and an update after each round that ends past
        `learning_starts`; `gradient_steps: -1` is a round's steps."""
        rounds = -(-self.total_steps // self.train_freq)  # ceiling
        updating = max(0, rounds - self.learning_starts // self.train_freq)
        return updating * (self.gradient_steps if self.gradient_steps > 0 else self.train_freq)


class _SAC(SAC):
    """SB3's SAC with α's own learning rate: SB3 sets one schedule on all
    three optimizers at every update, so α's is reset after it; and with
    target updates every `target_every` gradient updates of the run."""

    alpha_learning_rate: float = 0.0
    target_every: int = 1

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self.target_every <= 1:
            return super().train(gradient_steps, batch_size)
        # SB3 Polyak-averages after every update here (its interval is set
        # to 1); an update that must leave the targets as they are runs
        # with τ = 0, which makes SB3's average an exact no-op.
        tau = self.tau
        try:
            for _ in range(gradient_steps):
                self.tau = tau if self._n_updates % self.target_every == 0 else 0.0
                super().train(1, batch_size)
        finally:
            self.tau = tau

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)
        if self.alpha_learning_rate and self.ent_coef_optimizer is not None:
            for group in self.ent_coef_optimizer.param_groups:
                group["lr"] = self.alpha_learning_rate


def make_sac(env: gym.Env, params: SacParams, seed: int, device: str, replay_buffer_class=None) -> SAC | LeanSAC:
    if params.target_update_counting not in ("run", "call"):
        raise BadSpec(f"params.sac.target_update_counting: {params.target_update_counting!r}; use run or call")
    if params.target_update_interval < 1:
        raise BadSpec(f"params.sac.target_update_interval: {params.target_update_interval}; use at least 1")
    if params.backend not in ("sb3", "lean"):
        raise BadSpec(f"params.sac.backend: {params.backend!r}; use sb3 or lean")
    if params.precision not in ("fp32", "bf16"):
        raise BadSpec(f"params.sac.precision: {params.precision!r}; use fp32 or bf16")
    if params.matmul not in ("torch", "onednn"):
        raise BadSpec(f"params.sac.matmul: {params.matmul!r}; use torch or onednn")
    by_run = params.target_update_counting == "run"
    if params.backend == "lean":
        return _make_lean(env, params, seed, device, replay_buffer_class, by_run)
    if params.precision != "fp32":
        raise BadSpec(f"params.sac.precision: {params.precision!r} needs backend: lean (SB3's SAC runs in fp32)")
    if params.matmul != "torch":
        raise BadSpec(f"params.sac.matmul: {params.matmul!r} needs backend: lean (SB3's SAC multiplies through torch)")
    agent = _SAC(
        "MlpPolicy",
        env,
        **_loop_settings(params),
        policy_kwargs={"net_arch": list(params.net_arch)},
        ent_coef=f"auto_{params.init_temperature}" if params.init_temperature > 0 else "auto",
        target_update_interval=1 if by_run else params.target_update_interval,
        replay_buffer_class=replay_buffer_class,
        seed=seed,
        device=device,
        verbose=0,
    )
    agent.alpha_learning_rate = params.alpha_learning_rate
    agent.target_every = params.target_update_interval if by_run else 1
    return agent


def _loop_settings(params: SacParams) -> dict:
    """The settings both backends take under SB3's names."""
    return {
        "learning_rate": params.learning_rate,
        "buffer_size": params.buffer_size,
        "learning_starts": params.learning_starts,
        "batch_size": params.batch_size,
        "tau": params.tau,
        "gamma": params.gamma,
        "train_freq": params.train_freq,
        "gradient_steps": params.gradient_steps,
    }


def _make_lean(env: gym.Env, params: SacParams, seed: int, device: str, replay_buffer_class, by_run: bool) -> LeanSAC:
    if device != "cpu":
        raise BadSpec(f"params.sac.backend: lean runs on the CPU, the job asks for {device!r}; use backend: sb3")
    if params.matmul == "onednn":
        if params.precision != "fp32":
            # bf16 layers already multiply in oneDNN; one name per arithmetic.
            raise BadSpec(f"params.sac.matmul: onednn is for fp32; precision {params.precision} already multiplies through oneDNN")
        if not torch.backends.mkldnn.is_available():
            raise BadSpec("params.sac.matmul: onednn, but this torch is built without oneDNN; use matmul: torch")
    return LeanSAC(
        env,
        **_loop_settings(params),
        net_arch=list(params.net_arch),
        init_temperature=params.init_temperature if params.init_temperature > 0 else 1.0,  # SB3's "auto"
        alpha_learning_rate=params.alpha_learning_rate,
        target_every=params.target_update_interval,
        target_by_run=by_run,
        bf16=params.precision == "bf16",
        onednn=params.matmul == "onednn",
        replay_buffer_class=replay_buffer_class,
        seed=seed,
    )


def describe(params: SacParams) -> dict:
    return asdict(params)
