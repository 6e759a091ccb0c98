"""The lean SAC backend (`sac.backend: lean`): the same algorithm as SB3's
SAC, with hand-written backward passes, inside SB3's off-policy machinery.

Why: at sweep's sizes SB3's SAC spends most of an update in per-op
overhead — autograd's graph, optimizers looping over parameter tensors,
two critics evaluated one after the other — not in arithmetic. Here the
twin critics are one stack of batched matmuls, each network's parameters,
gradients and Adam moments are one flat tensor (Adam is five ops, Polyak
two), and there is no autograd. The study behind it is
`benches/sac_backends/FINDINGS.md` (1.6–1.7× SB3 per CPU-second in fp32,
1.8–1.9× with bf16 hidden layers, at 256 × 256).

What it keeps: `LeanSAC` is an SB3 `OffPolicyAlgorithm`, so the stepping
sweep's loop calls through `sac_backend.LeanBackend` (`_setup_learn`,
`_sample_action`, `_store_transition`; SB3's `learn` works too),
train_freq/gradient_steps/learning_starts, Monitor, the replay buffer
class (sweep's `OnlineReplayBuffer` with its relabelling, state-entropy
reward and hybrid sampling) and sweep's checkpoints (a pickle of the
agent) are SB3's and sweep's code, unchanged. It replaces only `predict`
(acting) and `train` (the update).

The update is SB3 2.9's `SAC.train` (stable_baselines3/sac/sac.py),
formula for formula and in its order, which follows Haarnoja et al.,
"Soft Actor-Critic Algorithms and Applications" (arXiv:1812.05905):

- temperature: SB3's loss on log α, −mean(log α · (log π(ã|s) + H̄)) with
  H̄ = −dim(A) (the paper's J(α), section "Automating Entropy Adjustment";
  SB3 learns log α, softlearning issue #37). Its gradient uses the log-prob
  of the actor *before* this update's actor step; α in the critic target
  and the actor loss is the value *before* this update's α step.
- critics: 0.5 · Σ_c mean_b (Q_c(s, a) − y)², y = r + (1 − d) γ (min_c
  Q̄_c(s', ã') − α log π(ã'|s')), ã' ~ π(·|s') (the paper's J_Q with the
  clipped double-Q target of Fujimoto et al. 2018, as SB3).
- actor: mean_b(α log π(ã|s) − min_c Q_c(s, ã)), ã = tanh(μ + σ ε)
  reparameterised, on the critics *after* their step (the paper's J_π).
- log π of the tanh-squashed Gaussian: Σ log N(u; μ, σ) − Σ log(1 −
  tanh(u)² + 1e-6) (the paper's appendix "Enforcing Action Bounds"; SB3's
  `SquashedDiagGaussianDistribution` with its ε = 1e-6), log σ clamped to
  [−20, 2] (SB3's LOG_STD_MIN/MAX).
- networks: SB3's `MlpPolicy` — actor MLP with ReLU and a linear head
  (μ and log σ; one matrix here), two critics MLP([s, a]) → 1, torch's
  default `nn.Linear` init, target critics a copy of the critics.
- optimizers: torch's `Adam` (β = 0.9, 0.999, ε = 1e-8, its single-tensor
  CPU formula), one per network, α's with `alpha_learning_rate`.
- target critics: Polyak with τ at the updates sweep's
  `target_update_counting` picks (`sac.py`).

Results equal SB3's in distribution, not bit for bit: the random draws
(network init, action noise) come from this agent's own torch Generator,
seeded with the agent's seed and kept in checkpoints. Same seed and thread
count give the same run (`tests/test_sac_lean.py`).

`precision: bf16` runs the hidden-to-hidden matmuls in bfloat16 (oneDNN;
fast on CPUs with AMX); the first and last layer of every network, the
losses, the fp32 master weights and the Adam state stay fp32. Gradients
are then 2–5% off fp32's (FINDINGS.md §3); results depend on the CPU.

`matmul: onednn` (fp32) multiplies the hidden-to-hidden layers with
oneDNN's fp32 kernels instead of torch's default (MKL on x86): the same
IEEE fp32 products and sums in another order, one network at a time.
MKL takes its AVX2 path on AMD CPUs; oneDNN uses AVX-512 where the CPU has
it — a 256³ multiply 128–160 against 76–77 GFLOP/s on the Zen 5 EPYC
(docs/benchmarks.md, SAC backends). The first and last layers, with a
side of a few to a few dozen units, stay on torch's default.

Threads: everything here is torch CPU ops (MKL / oneDNN on torch's own
OpenMP pool), which the worker pins with OMP_NUM_THREADS/MKL_NUM_THREADS
and `torch.set_num_threads` (`protocol.set_threads`); no other runtime or
thread pool is involved.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy

F32, BF16 = torch.float32, torch.bfloat16
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3 sac/policies.py
SQUASH_EPS = 1e-6  # SB3 SquashedDiagGaussianDistribution.epsilon
LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
ADAM_BETAS, ADAM_EPS = (0.9, 0.999), 1e-8  # torch.optim.Adam's defaults, as SB3 uses them

_relu_backward = torch.ops.aten.threshold_backward


def _linear(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor | None = None) -> torch.Tensor:
    """x @ w.T + b (2-D, fp32) through oneDNN. torch's x86 builds send fp32
    matmuls to MKL whatever the CPU; this op (what torch.compile emits for a CPU
    linear layer) reaches oneDNN's fp32 matmul, and takes strided views."""
    return torch.ops.mkldnn._linear_pointwise(x, w, b, "none", [], "")


def _views(flat: torch.Tensor, shapes: list[tuple[int, ...]]) -> list[torch.Tensor]:
    out, i = [], 0
    for shape in shapes:
        n = math.prod(shape)
        out.append(flat[i : i + n].view(shape))
        i += n
    return out


class Stack:
    """`count` MLPs of one shape (`sizes`: input, hidden..., output; ReLU
    between layers), evaluated together: layer i is one batched matmul
    with weights (count, in, out). Parameters, their gradients and their
    Adam moments are each one flat fp32 tensor; `p`, `g` are views of them
    per layer (weight, bias, weight, bias, ...)."""

    def __init__(self, count: int, sizes: list[int], gen: torch.Generator, bf16: bool = False, onednn: bool = False):
        self.count, self.sizes, self.layers = count, list(sizes), len(sizes) - 1
        self.shapes: list[tuple[int, ...]] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            self.shapes += [(count, a, b), (count, b)]
        n = sum(math.prod(s) for s in self.shapes)
        self.flat = torch.empty(n)
        self.grad = torch.zeros(n)
        self.m, self.v, self.t = torch.zeros(n), torch.zeros(n), 0
        # Only hidden-to-hidden layers in bf16: the input layer sees raw
        # observations and the output layer feeds the losses.
        self.bf16 = [bf16 and 0 < i < self.layers - 1 for i in range(self.layers)]
        # The same layers through oneDNN in fp32 (`matmul: onednn`).
        self.dnn = [onednn and not self.bf16[i] and 0 < i < self.layers - 1 for i in range(self.layers)]
        self._bind()
        for i, fan_in in enumerate(sizes[:-1]):
            # torch.nn.Linear.reset_parameters: kaiming_uniform(a=√5) on the
            # weight and U(±1/√fan_in) on the bias are both U(±1/√fan_in).
            bound = 1.0 / math.sqrt(fan_in)
            self.p[2 * i].uniform_(-bound, bound, generator=gen)
            self.p[2 * i + 1].uniform_(-bound, bound, generator=gen)
        self.refresh()

    def _bind(self) -> None:
        self.p = _views(self.flat, self.shapes)
        self.g = _views(self.grad, self.shapes)
        if any(self.bf16):
            self.flat16 = torch.empty(self.flat.shape, dtype=BF16)
            self.p16 = _views(self.flat16, self.shapes)

    def refresh(self) -> None:
        """Copies the weights into their bf16 shadow after they change."""
        if any(self.bf16):
            self.flat16.copy_(self.flat)

    def _weights(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        src = self.p16 if self.bf16[i] else self.p
        return src[2 * i], src[2 * i + 1]

    def forward(self, x: torch.Tensor, cache: list | None = None) -> torch.Tensor:
        """x: (B, D), shared by all `count` nets, or (count, B, D); returns
        (count, B, out) in fp32. `cache` collects each layer's input for
        `backward`."""
        h = x if x.dim() == 3 else x.unsqueeze(0).expand(self.count, *x.shape)
        for i in range(self.layers):
            dtype = BF16 if self.bf16[i] else F32
            if h.dtype != dtype:
                h = h.to(dtype)
            if cache is not None:
                cache.append(h)
            w, b = self._weights(i)
            if self.dnn[i]:
                h = torch.stack([_linear(h[c], w[c].t(), b[c]) for c in range(self.count)])
            else:
                h = torch.baddbmm(b.unsqueeze(1), h, w)
            if i < self.layers - 1:
                h = torch.relu_(h)
        return h if h.dtype == F32 else h.float()

    def backward(self, d: torch.Tensor, cache: list, param_grads: bool = True, input_grad: bool = False):
        """d = ∂loss/∂output (count, B, out). Writes ∂loss/∂parameters
        into `grad` (overwriting it) if `param_grads`; returns
        ∂loss/∂input (count, B, D) if `input_grad`."""
        for i in reversed(range(self.layers)):
            x = cache[i]
            # A one-output fp32 layer (the critics' head): MKL's batched
            # multiply with a dimension of 1 takes 5-10x as long as one
            # multiply per network (the same bits on the AVX2 EPYC measured:
            # test_updates_keep_their_recorded_bits) or, for the outer
            # product, broadcasting (one product per entry, so the same bits
            # anywhere); docs/benchmarks.md, SAC backends.
            single = self.sizes[i + 1] == 1 and self.count > 1 and x.dtype == F32
            if d.dtype != x.dtype:
                d = d.to(x.dtype)
            if param_grads:
                gw, gb = self.g[2 * i], self.g[2 * i + 1]
                if single:
                    for c in range(self.count):
                        torch.mm(x[c].t(), d[c], out=gw[c])
                    torch.sum(d, 1, out=gb)
                elif self.dnn[i]:
                    for c in range(self.count):
                        gw[c].copy_(_linear(x[c].t(), d[c].t()))
                    torch.sum(d, 1, out=gb)
                elif x.dtype == F32:
                    torch.bmm(x.transpose(1, 2), d, out=gw)
                    torch.sum(d, 1, out=gb)
                else:
                    gw.copy_(torch.bmm(x.transpose(1, 2), d))
                    torch.sum(d, 1, dtype=F32, out=gb)
            if i > 0 or input_grad:
                w, _ = self._weights(i)
                if single:
                    d = d * w.transpose(1, 2)
                elif self.dnn[i]:
                    d = torch.stack([_linear(d[c], w[c]) for c in range(self.count)])
                else:
                    d = torch.bmm(d, w.transpose(1, 2))
                if i > 0:
                    # ReLU's gradient: this layer's input is the previous
                    # layer's ReLU output, positive exactly where it passed.
                    d = _relu_backward(d, x, 0)
        return d if input_grad else None

    def adam(self, lr: float) -> None:
        """One step of torch.optim.Adam (single-tensor CPU path) on `grad`."""
        (b1, b2), self.t = ADAM_BETAS, self.t + 1
        self.m.lerp_(self.grad, 1 - b1)
        self.v.mul_(b2).addcmul_(self.grad, self.grad, value=1 - b2)
        denom = (self.v.sqrt() / math.sqrt(1 - b2**self.t)).add_(ADAM_EPS)
        self.flat.addcdiv_(self.m, denom, value=-lr / (1 - b1**self.t))
        self.refresh()

    def polyak(self, source: "Stack", tau: float) -> None:
        """θ ← (1 − τ) θ + τ θ_source (SB3's `polyak_update`)."""
        self.flat.mul_(1.0 - tau).add_(source.flat, alpha=tau)
        self.refresh()

    def copy_from(self, source: "Stack") -> None:
        self.flat.copy_(source.flat)
        self.refresh()

    def __getstate__(self) -> dict:
        # Views and the bf16 shadow are rebuilt on load: pickling them would
        # store each parameter twice.
        state = self.__dict__.copy()
        for k in ("p", "g", "p16", "flat16"):
            state.pop(k, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__dict__.setdefault("dnn", [False] * self.layers)  # checkpoints from before `matmul`
        self._bind()
        self.refresh()


class LeanNets:
    """Actor, twin critics, target critics and log α, with their Adam
    states and the Generator every random draw comes from."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: list[int], seed: int, target_entropy: float, init_alpha: float,
        bf16: bool = False, onednn: bool = False,
    ):
        self.obs_dim, self.act_dim, self.bf16, self.onednn = obs_dim, act_dim, bf16, onednn
        self.target_entropy = target_entropy
        self.gen = torch.Generator().manual_seed(seed)
        self.actor = Stack(1, [obs_dim, *hidden, 2 * act_dim], self.gen, bf16, onednn)
        self.critic = Stack(2, [obs_dim + act_dim, *hidden, 1], self.gen, bf16, onednn)
        self.target = Stack(2, [obs_dim + act_dim, *hidden, 1], self.gen, bf16, onednn)
        self.target.copy_from(self.critic)  # SB3 loads the critic's state into its target
        self.log_alpha = torch.log(torch.ones(1) * init_alpha)  # as SB3's _setup_model
        self.alpha_m, self.alpha_v, self.alpha_t = torch.zeros(1), torch.zeros(1), 0

    def policy(self, obs: torch.Tensor, cache: list | None = None):
        """ã = tanh(μ + σ ε) and log π(ã|s); also what `actor_gradients` needs."""
        out = self.actor.forward(obs, cache)[0]
        mu, log_std_raw = out[:, : self.act_dim], out[:, self.act_dim :]
        log_std = log_std_raw.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        eps = torch.randn(mu.shape, generator=self.gen)
        action = torch.tanh(mu + std * eps)
        squash = 1.0 - action * action
        # log N(μ + σε; μ, σ) = −ε²/2 − log σ − log √(2π), per dimension.
        logp = (-0.5 * eps * eps - log_std - LOG_SQRT_2PI).sum(1) - torch.log(squash + SQUASH_EPS).sum(1)
        return action, logp, (log_std_raw, std, eps, squash)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [−1, 1] for a batch of observations; deterministic: tanh(μ) (SB3)."""
        obs = torch.as_tensor(obs, dtype=F32).reshape(-1, self.obs_dim)
        if deterministic:
            return torch.tanh(self.actor.forward(obs)[0][:, : self.act_dim]).numpy()
        return self.policy(obs)[0].numpy()

    def critic_gradients(self, obs: torch.Tensor, act: torch.Tensor, y: torch.Tensor) -> None:
        """∂/∂θ_Q of 0.5 Σ_c mean_b (Q_c(s, a) − y)² into `critic.grad`."""
        cache: list = []
        q = self.critic.forward(torch.cat([obs, act], 1), cache)
        self.critic.backward((q - y).mul_(1.0 / obs.shape[0]), cache)

    def actor_gradients(self, obs: torch.Tensor, alpha: float) -> torch.Tensor:
        """∂/∂φ of mean_b(α log π(ã|s) − min_c Q_c(s, ã)) into
        `actor.grad` (the critics' parameters held fixed); returns log π(ã|s)."""
        batch = obs.shape[0]
        cache_actor: list = []
        action, logp, (log_std_raw, std, eps, squash) = self.policy(obs, cache_actor)
        cache_critic: list = []
        q = self.critic.forward(torch.cat([obs, action], 1), cache_critic)
        # −min_c Q_c: the gradient goes to the smaller critic; on a tie to
        # the first, as torch.min's index does.
        second = (q[1] < q[0]).to(F32)
        dq = torch.stack([second - 1.0, -second]).mul_(1.0 / batch)
        d_action = self.critic.backward(dq, cache_critic, param_grads=False, input_grad=True).sum(0)[:, self.obs_dim :]
        # α/B · ∂ log π/∂ã through −Σ log(1 − ã² + ε): 2ã / (1 − ã² + ε).
        d_action = d_action + (2.0 * alpha / batch) * action / (squash + SQUASH_EPS)
        d_u = d_action * squash  # ã = tanh(u), u = μ + σ ε
        # u's σ ε term and log π's −log σ term; clamp passes the gradient
        # inside [min, max] inclusive, as torch.clamp does.
        inside = (log_std_raw >= LOG_STD_MIN) & (log_std_raw <= LOG_STD_MAX)
        d_log_std = (d_u * std * eps - alpha / batch) * inside
        self.actor.backward(torch.cat([d_u, d_log_std], 1).unsqueeze(0), cache_actor)
        return logp

    @torch.no_grad()
    def update(self, obs, act, next_obs, rew, done, discount, lr: float, alpha_lr: float, tau: float, move_target: bool) -> None:
        """One gradient update, SB3's SAC.train step (see the module doc)."""
        alpha = float(self.log_alpha.exp())
        next_action, next_logp, _ = self.policy(next_obs)
        next_q = self.target.forward(torch.cat([next_obs, next_action], 1)).amin(0)
        y = rew + (1.0 - done) * discount * (next_q - alpha * next_logp.unsqueeze(1))
        self.critic_gradients(obs, act, y)
        self.critic.adam(lr)
        logp = self.actor_gradients(obs, alpha)
        self.actor.adam(lr)
        # α's Adam step on ∂/∂log α of −mean(log α · (log π + H̄)).
        g = -(logp.mean() + self.target_entropy)
        (b1, b2), self.alpha_t = ADAM_BETAS, self.alpha_t + 1
        self.alpha_m.lerp_(g.reshape(1), 1 - b1)
        self.alpha_v.mul_(b2).addcmul_(g.reshape(1), g.reshape(1), value=1 - b2)
        denom = (self.alpha_v.sqrt() / math.sqrt(1 - b2**self.alpha_t)).add_(ADAM_EPS)
        self.log_alpha.addcdiv_(self.alpha_m, denom, value=-alpha_lr / (1 - b1**self.alpha_t))
        if move_target:
            self.target.polyak(self.critic, tau)

    def reset_critic(self) -> None:
        """Fresh critic weights (drawn from this agent's Generator), target
        equal to them, fresh Adam state; actor and α untouched — what
        `online.reset_critic` does to SB3's agent."""
        self.critic = Stack(2, self.critic.sizes, self.gen, self.bf16, self.onednn)
        self.target.copy_from(self.critic)

    def sha256(self) -> str:
        h = hashlib.sha256()
        for name in ("actor", "critic", "target"):
            h.update(name.encode() + b"\0" + getattr(self, name).flat.numpy().tobytes())
        h.update(b"log_alpha\0" + self.log_alpha.numpy().tobytes())
        return h.hexdigest()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["gen"] = self.gen.get_state()  # a Generator does not pickle; its state does
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__dict__.setdefault("onednn", False)  # checkpoints from before `matmul`
        self.gen = torch.Generator()
        self.gen.set_state(state["gen"])


class _ScalingPolicy(BasePolicy):
    """What SB3's loop needs of `self.policy` here: `scale_action` and
    `unscale_action` (BasePolicy's, for the warm-up's random actions and
    the buffer's [−1, 1] actions) and `set_training_mode`. It has no
    networks; `LeanSAC.predict` acts."""

    def __init__(self, observation_space, action_space, lr_schedule=None, **kwargs):
        super().__init__(observation_space, action_space, squash_output=True)

    def _predict(self, observation, deterministic: bool = False):
        raise NotImplementedError("LeanSAC.predict acts")


class LeanSAC(OffPolicyAlgorithm):
    """SB3's off-policy loop with `LeanNets` as the learner. Settings have
    SB3 SAC's names and meanings; `target_every`/`target_by_run` are
    `sac.py`'s target-update counting."""

    def __init__(
        self,
        env,
        learning_rate: float = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int = 1,
        gradient_steps: int = 1,
        net_arch: list[int] = (256, 256),
        init_temperature: float = 1.0,
        alpha_learning_rate: float = 0.0,
        target_every: int = 1,
        target_by_run: bool = True,
        bf16: bool = False,
        onednn: bool = False,
        replay_buffer_class=None,
        seed: int | None = None,
    ):
        super().__init__(
            _ScalingPolicy,
            env,
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class,
            verbose=0,
            device="cpu",
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Box,),
        )
        self.net_arch = list(net_arch)
        self.init_temperature = init_temperature
        self.alpha_learning_rate = alpha_learning_rate
        self.target_every, self.target_by_run = target_every, target_by_run
        self.bf16, self.onednn = bf16, onednn
        self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()  # seeds, replay buffer, train_freq (SB3)
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        self.nets = LeanNets(
            obs_dim,
            act_dim,
            self.net_arch,
            seed=0 if self.seed is None else self.seed,
            target_entropy=float(-act_dim),  # SB3's "auto"
            init_alpha=self.init_temperature,
            bf16=self.bf16,
            onednn=self.onednn,
        )

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """Actions in the env's bounds, as SB3's `policy.predict`; SB3's
        `_sample_action` calls it (stochastic) after the warm-up."""
        scaled = self.nets.act(observation, deterministic)
        action = self.policy.unscale_action(scaled)
        return (action if np.ndim(observation) > 1 else action[0]), state

    def train(self, gradient_steps: int, batch_size: int) -> None:
        """`gradient_steps` updates, each on a fresh batch from the replay
        buffer (whose `sample` applies relabelling, the state-entropy
        reward and hybrid replay), as SB3's SAC.train."""
        self.policy.set_training_mode(True)
        lr = float(self.lr_schedule(self._current_progress_remaining))
        alpha_lr = self.alpha_learning_rate or lr
        for step in range(gradient_steps):
            d = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            count = self._n_updates + step if self.target_by_run else step
            # SB3 casts observations to float32 in its networks (preprocess_obs).
            obs, next_obs = d.observations.float(), d.next_observations.float()
            discount = d.discounts if d.discounts is not None else self.gamma  # n-step buffers, as SB3
            self.nets.update(
                obs, d.actions.float(), next_obs, d.rewards.float(), d.dones.float(), discount,
                lr, alpha_lr, self.tau, move_target=count % self.target_every == 0,
            )
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def reset_critic(self) -> None:
        self.nets.reset_critic()

    def parameters_sha256(self) -> str:
        """SHA-256 over actor, critics, target critics and log α."""
        return self.nets.sha256()

    def _get_torch_save_params(self):
        # SB3's save() is not how sweep stores agents (checkpoint.py pickles
        # them); nothing here is a torch module's state_dict.
        return [], []
