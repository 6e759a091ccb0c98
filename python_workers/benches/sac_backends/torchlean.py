"""A lean torch SAC with hand-written backward passes, inside SB3's
off-policy loop (callbacks, VecEnv, Monitor, replay buffers unchanged).

Why: SB3's SAC spends most of its update in per-op overhead (autograd,
optimizer loops over parameter tensors, separate twin critics). Here the
twin critics are one stack of batched matmuls, each network's parameters,
gradients and Adam moments are single flat tensors (Adam and Polyak are a
handful of ops), there is no autograd, and matmuls go to MKL/oneDNN (fp32)
or oneDNN with AMX (bf16: hidden-to-hidden layers only; the first and last
layer of every network, losses, optimizer state and master weights stay
fp32).

Math follows SB3's SAC.train: same losses and order (alpha and actor use the
pre-update alpha; alpha's gradient uses the log-prob of the pre-update actor;
the actor loss uses the post-update critic), torch's default Linear init,
torch's Adam formula. target_update_interval counts over all updates
(update k = 0, 1, ... Polyak-updates when k % interval == 0).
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
_threshold_backward = torch.ops.aten.threshold_backward


def _views(flat, shapes):
    out, i = [], 0
    for s in shapes:
        n = math.prod(s)
        out.append(flat[i : i + n].view(s))
        i += n
    return out


class StackedMLP:
    """C MLPs of the same shape (C=2: twin critics; C=1: actor), ReLU between
    layers; parameters, gradients and Adam moments in flat fp32 tensors."""

    def __init__(self, C, sizes, gen, bf16=False):
        self.C, self.sizes, self.L = C, list(sizes), len(sizes) - 1
        self.shapes = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            self.shapes += [(C, a, b), (C, b)]
        n = sum(math.prod(s) for s in self.shapes)
        self.flat = torch.empty(n)
        self.grad = torch.zeros(n)
        self.m, self.v, self.t = torch.zeros(n), torch.zeros(n), 0
        self.bf16 = [bf16 and 0 < i < self.L - 1 for i in range(self.L)]
        self._bind()
        for i, (a, _) in enumerate(zip(sizes[:-1], sizes[1:])):
            bound = 1.0 / math.sqrt(a)  # torch.nn.Linear's default init
            self.p[2 * i].uniform_(-bound, bound, generator=gen)
            self.p[2 * i + 1].uniform_(-bound, bound, generator=gen)
        self.refresh()

    def _bind(self):
        self.p = _views(self.flat, self.shapes)
        self.g = _views(self.grad, self.shapes)
        self.any16 = any(self.bf16)
        if self.any16:
            self.flat16 = torch.empty(self.flat.shape, dtype=BF16)
            self.p16 = _views(self.flat16, self.shapes)

    def refresh(self):
        """The bf16 copy of the weights, after they change."""
        if self.any16:
            self.flat16.copy_(self.flat)

    def weight(self, i):
        src = self.p16 if self.bf16[i] else self.p
        return src[2 * i], src[2 * i + 1]

    def forward(self, x, cache=None):
        """x: (B, D) shared by all C nets, or (C, B, D). Returns (C, B, out)."""
        h = x if x.dim() == 3 else x.unsqueeze(0).expand(self.C, *x.shape)
        for i in range(self.L):
            dt = BF16 if self.bf16[i] else F32
            if h.dtype != dt:
                h = h.to(dt)
            if cache is not None:
                cache.append(h)
            W, b = self.weight(i)
            h = torch.baddbmm(b.unsqueeze(1), h, W)
            if i < self.L - 1:
                h = torch.relu_(h)
        return h if h.dtype == F32 else h.float()

    def backward(self, d, cache, param_grads=True, input_grad=False):
        """d: dLoss/dOutput (C, B, out). Writes parameter gradients into
        self.grad; returns dLoss/dInput (C, B, D) if asked."""
        for i in reversed(range(self.L)):
            x = cache[i]
            if d.dtype != x.dtype:
                d = d.to(x.dtype)
            if param_grads:
                gW, gb = self.g[2 * i], self.g[2 * i + 1]
                if x.dtype == F32:
                    torch.bmm(x.transpose(1, 2), d, out=gW)
                    torch.sum(d, 1, out=gb)
                else:
                    gW.copy_(torch.bmm(x.transpose(1, 2), d))
                    torch.sum(d, 1, dtype=F32, out=gb)
            if i > 0 or input_grad:
                W, _ = self.weight(i)
                d = torch.bmm(d, W.transpose(1, 2))
                if i > 0:
                    d = _threshold_backward(d, x, 0)  # ReLU: x is the previous layer's output
        return d if input_grad else None

    def adam(self, lr, b1=0.9, b2=0.999, eps=1e-8):
        """torch.optim.Adam's step on the flat parameters."""
        self.t += 1
        self.m.mul_(b1).add_(self.grad, alpha=1 - b1)
        self.v.mul_(b2).addcmul_(self.grad, self.grad, value=1 - b2)
        denom = self.v.sqrt().div_(math.sqrt(1 - b2**self.t)).add_(eps)
        self.flat.addcdiv_(self.m, denom, value=-lr / (1 - b1**self.t))
        self.refresh()

    def reset_optimizer(self):
        self.m.zero_()
        self.v.zero_()
        self.t = 0

    def __getstate__(self):
        s = self.__dict__.copy()
        for k in ("p", "g", "p16", "flat16"):
            s.pop(k, None)
        return s

    def __setstate__(self, s):
        self.__dict__.update(s)
        self._bind()
        self.refresh()


LOG_2PI_HALF = 0.5 * math.log(2 * math.pi)


class SACCore:
    """Actor, twin critics, target critics and log alpha, with one-call update."""

    def __init__(self, obs_dim, act_dim, hidden, seed, gamma, tau, target_entropy, init_alpha, bf16=False):
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, list(hidden)
        self.gamma, self.tau, self.target_entropy, self.bf16 = gamma, tau, target_entropy, bf16
        self.gen = torch.Generator().manual_seed(seed)
        self.actor = StackedMLP(1, [obs_dim, *hidden, 2 * act_dim], self.gen, bf16)
        self.critic = StackedMLP(2, [obs_dim + act_dim, *hidden, 1], self.gen, bf16)
        self.target = StackedMLP(2, [obs_dim + act_dim, *hidden, 1], self.gen, bf16)
        self.target.flat.copy_(self.critic.flat)
        self.target.refresh()
        self.log_alpha = torch.tensor([math.log(init_alpha)])
        self.alpha_m, self.alpha_v, self.alpha_t = torch.zeros(1), torch.zeros(1), 0
        self.n_updates = 0

    def _policy(self, obs, cache=None):
        out = self.actor.forward(obs, cache)[0]
        mu, ls_raw = out[:, : self.act_dim], out[:, self.act_dim :]
        ls = ls_raw.clamp(-20.0, 2.0)
        std = ls.exp()
        eps = torch.randn(mu.shape, generator=self.gen)
        a = torch.tanh(mu + std * eps)
        one_minus_a2 = 1.0 - a * a
        logp = (-0.5 * eps * eps - ls - LOG_2PI_HALF).sum(1) - torch.log(one_minus_a2 + 1e-6).sum(1)
        return a, logp, (ls_raw, std, eps, one_minus_a2)

    @torch.no_grad()
    def act(self, obs, deterministic=False):
        obs = torch.as_tensor(obs, dtype=F32).reshape(-1, self.obs_dim)
        if deterministic:
            return torch.tanh(self.actor.forward(obs)[0][:, : self.act_dim]).numpy()
        return self._policy(obs)[0].numpy()

    @torch.no_grad()
    def update(self, obs, act, next_obs, rew, done, lr, alpha_lr):
        B = obs.shape[0]
        alpha = float(self.log_alpha.exp())
        # critic target (SB3: min of target critics, entropy term, (1 - done) * gamma)
        a2, logp2, _ = self._policy(next_obs)
        qn = self.target.forward(torch.cat([next_obs, a2], 1)).amin(0)
        y = rew + (1.0 - done) * self.gamma * (qn - alpha * logp2.unsqueeze(1))
        # critic: 0.5 * sum_c mean_b (q - y)^2
        cache = []
        q = self.critic.forward(torch.cat([obs, act], 1), cache)
        self.critic.backward((q - y).mul_(1.0 / B), cache)
        self.critic.adam(lr)
        # actor: mean(alpha * logp - min_c Q(s, a)), with the updated critic
        cache_a = []
        a, logp, (ls_raw, std, eps, om) = self._policy(obs, cache_a)
        cache_c = []
        qpi = self.critic.forward(torch.cat([obs, a], 1), cache_c)
        pick = (qpi[1] < qpi[0]).to(F32)  # which critic is the min (ties: the first, as torch.min)
        dq = torch.stack([pick - 1.0, -pick]).mul_(1.0 / B)  # d(-mean min Q)/dq
        dx = self.critic.backward(dq, cache_c, param_grads=False, input_grad=True).sum(0)
        da = dx[:, self.obs_dim :] + (2.0 * alpha / B) * a / (om + 1e-6)
        du = da * om
        dls = (du * std * eps - alpha / B) * ((ls_raw >= -20.0) & (ls_raw <= 2.0))
        self.actor.backward(torch.cat([du, dls], 1).unsqueeze(0), cache_a)
        self.actor.adam(lr)
        # alpha: SB3's loss -(log_alpha * (logp + target_entropy)).mean()
        g = -(logp.mean() + self.target_entropy)
        self.alpha_t += 1
        self.alpha_m.mul_(0.9).add_(g, alpha=0.1)
        self.alpha_v.mul_(0.999).add_(g * g, alpha=0.001)
        denom = self.alpha_v.sqrt().div_(math.sqrt(1 - 0.999**self.alpha_t)).add_(1e-8)
        self.log_alpha.addcdiv_(self.alpha_m, denom, value=-alpha_lr / (1 - 0.9**self.alpha_t))
        # target critics, every interval-th update over the whole run
        if self._target_due():
            self.target.flat.mul_(1.0 - self.tau).add_(self.critic.flat, alpha=self.tau)
            self.target.refresh()
        self.n_updates += 1

    target_update_interval = 1

    def __getstate__(self):
        s = self.__dict__.copy()
        s["gen"] = self.gen.get_state()
        return s

    def __setstate__(self, s):
        self.__dict__.update(s)
        self.gen = torch.Generator()
        self.gen.set_state(s["gen"])

    def _target_due(self):
        return self.n_updates % self.target_update_interval == 0

    def reset_critic(self):
        fresh = StackedMLP(2, self.critic.sizes, self.gen, self.bf16)
        self.critic = fresh
        self.target.flat.copy_(fresh.flat)
        self.target.refresh()

    def sha256(self):
        h = hashlib.sha256()
        for name in ("actor", "critic", "target"):
            h.update(name.encode() + b"\0" + getattr(self, name).flat.numpy().tobytes())
        h.update(self.log_alpha.numpy().tobytes())
        return h.hexdigest()


class _NoPolicy(BasePolicy):
    def __init__(self, observation_space, action_space, lr_schedule=None, **kwargs):
        super().__init__(observation_space, action_space, squash_output=True)

    def _predict(self, observation, deterministic=False):  # pragma: no cover
        raise NotImplementedError


class TorchLeanSAC(OffPolicyAlgorithm):
    def __init__(
        self,
        env,
        learning_rate=3e-4,
        buffer_size=1_000_000,
        learning_starts=100,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        net_arch=(256, 256),
        init_temperature=0.0,
        alpha_learning_rate=0.0,
        target_update_interval=1,
        replay_buffer_class=None,
        seed=None,
        bf16=False,
        verbose=0,
    ):
        super().__init__(
            _NoPolicy,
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
            verbose=verbose,
            device="cpu",
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Box,),
        )
        self.net_arch = list(net_arch)
        self.init_temperature = init_temperature or 1.0
        self.alpha_learning_rate = alpha_learning_rate
        self.target_update_interval = target_update_interval
        self.bf16 = bf16
        self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        self.core = SACCore(
            obs_dim, act_dim, self.net_arch, 0 if self.seed is None else self.seed,
            float(self.gamma), float(self.tau), float(-act_dim), self.init_temperature, self.bf16,
        )
        self.core.target_update_interval = self.target_update_interval

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        if self.num_timesteps < learning_starts:
            scaled = self.policy.scale_action(np.array([self.action_space.sample() for _ in range(n_envs)]))
        else:
            scaled = np.clip(self.core.act(self._last_obs), -1, 1)
        return self.policy.unscale_action(scaled), scaled

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        a = self.policy.unscale_action(np.clip(self.core.act(observation, deterministic), -1, 1))
        return (a if np.ndim(observation) > 1 else a[0]), state

    def train(self, gradient_steps: int, batch_size: int) -> None:
        lr = float(self.lr_schedule(self._current_progress_remaining))
        alpha_lr = float(self.alpha_learning_rate or lr)
        for _ in range(gradient_steps):
            d = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            self.core.update(d.observations, d.actions, d.next_observations, d.rewards, d.dones, lr, alpha_lr)
        self._n_updates += gradient_steps

    def reset_critic(self):
        self.core.reset_critic()

    def parameters_sha256(self):
        return self.core.sha256()

    def _get_torch_save_params(self):
        return [], []
