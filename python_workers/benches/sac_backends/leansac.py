"""SB3 glue for the lean JAX SAC in leancore.py (see its docstring)."""

from __future__ import annotations

import hashlib
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy

from leancore import _act, _act_det, _update, adam_init, init_actor, init_critics

# ---------------------------------------------------------------- SB3 glue


class _NoPolicy(BasePolicy):
    """SB3's loop needs a policy object for scale/unscale and training mode only."""

    def __init__(self, observation_space, action_space, lr_schedule=None, **kwargs):
        super().__init__(observation_space, action_space, squash_output=True)

    def _predict(self, observation, deterministic=False):  # pragma: no cover
        raise NotImplementedError("LeanSAC acts through its own jitted functions")


class LeanSAC(OffPolicyAlgorithm):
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
        matmul_dtype="float32",
        fuse_act=True,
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
        self.matmul_dtype = matmul_dtype
        self.fuse_act = fuse_act
        self._pending = None  # (obs, action) computed by the last update for self._last_obs
        self._setup_model()

    # -- construction
    def _setup_model(self) -> None:
        super()._setup_model()
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        self.target_entropy = float(-act_dim)
        key = jax.random.PRNGKey(0 if self.seed is None else self.seed)
        key, ka, kc = jax.random.split(key, 3)
        actor = init_actor(ka, obs_dim, act_dim, self.net_arch)
        critic = init_critics(kc, obs_dim, act_dim, self.net_arch)
        log_alpha = jnp.asarray(np.log(self.init_temperature), jnp.float32)
        self.state = {
            "actor": actor,
            "critic": critic,
            "critic_target": jax.tree_util.tree_map(jnp.array, critic),
            "log_alpha": log_alpha,
            "opt_actor": adam_init(actor),
            "opt_critic": adam_init(critic),
            "opt_alpha": adam_init(log_alpha),
            "key": key,
        }
        self._build_fns()

    def _build_fns(self):
        hp = dict(gamma=float(self.gamma), tau=float(self.tau), target_entropy=self.target_entropy, dt=self.matmul_dtype)
        self._jit_update = jax.jit(partial(_update, **hp), donate_argnums=(0,), static_argnames=())
        self._jit_act = jax.jit(partial(_act, dt=self.matmul_dtype))
        self._jit_act_det = jax.jit(partial(_act_det, dt=self.matmul_dtype))

    # -- acting
    def _policy_action(self, obs: np.ndarray) -> np.ndarray:
        p = self._pending
        if p is not None and p[0] is obs:
            a = p[1]
        else:
            a, self.state["key"] = self._jit_act(self.state["actor"], jnp.asarray(obs, jnp.float32), self.state["key"])
        self._pending = None
        return np.asarray(a)

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        if self.num_timesteps < learning_starts:
            unscaled = np.array([self.action_space.sample() for _ in range(n_envs)])
            scaled = self.policy.scale_action(unscaled)
        else:
            scaled = np.clip(self._policy_action(self._last_obs), -1, 1)
        return self.policy.unscale_action(scaled), scaled

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        obs = np.asarray(observation, np.float32).reshape(-1, *self.observation_space.shape)
        if deterministic:
            a = np.asarray(self._jit_act_det(self.state["actor"], obs))
        else:
            a, self.state["key"] = self._jit_act(self.state["actor"], jnp.asarray(obs), self.state["key"])
            a = np.asarray(a)
        a = self.policy.unscale_action(np.clip(a, -1, 1))
        return (a if np.ndim(observation) > 1 else a[0]), state

    # -- learning
    def train(self, gradient_steps: int, batch_size: int) -> None:
        lr = np.float32(self.lr_schedule(self._current_progress_remaining))
        alpha_lr = np.float32(self.alpha_learning_rate or lr)
        for g in range(gradient_steps):
            d = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            batch = (
                d.observations.numpy(),
                d.actions.numpy(),
                d.next_observations.numpy(),
                d.rewards.numpy().reshape(-1),
                d.dones.numpy().reshape(-1),
            )
            do_target = np.bool_(self._n_updates % self.target_update_interval == 0)
            last = g == gradient_steps - 1
            if last and self.fuse_act:
                obs = self._last_obs
                self.state, self._info, a = self._jit_update(self.state, batch, lr, alpha_lr, do_target, obs)
                self._pending = (obs, a)
            else:
                self.state, self._info = self._jit_update(self.state, batch, lr, alpha_lr, do_target, None)
            self._n_updates += 1

    # -- hooks
    def reset_critic(self) -> None:
        """Fresh critic, target = critic, fresh Adam state (PEBBLE's reset)."""
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        key, k = jax.random.split(self.state["key"])
        critic = init_critics(k, obs_dim, act_dim, self.net_arch)
        self.state.update(
            key=key, critic=critic, critic_target=jax.tree_util.tree_map(jnp.array, critic), opt_critic=adam_init(critic)
        )
        self._pending = None

    def parameters_sha256(self) -> str:
        h = hashlib.sha256()
        for name in ("actor", "critic", "critic_target", "log_alpha"):
            for path, leaf in jax.tree_util.tree_flatten_with_path(self.state[name])[0]:
                h.update((name + jax.tree_util.keystr(path)).encode() + b"\0" + np.asarray(leaf).tobytes())
        return h.hexdigest()

    # -- pickling (checkpoints): JAX arrays as NumPy, jitted functions rebuilt
    def __getstate__(self) -> dict:
        s = self.__dict__.copy()
        for k in ("_jit_update", "_jit_act", "_jit_act_det"):
            s.pop(k, None)
        s["state"] = jax.device_get(self.state)
        if self._pending is not None:
            s["_pending"] = (self._pending[0], np.asarray(self._pending[1]))
        s.pop("_info", None)
        return s

    def __setstate__(self, s: dict) -> None:
        self.__dict__.update(s)
        self.state = jax.tree_util.tree_map(jnp.asarray, self.state)
        if self._pending is not None:
            self._pending = (self._pending[0], jnp.asarray(self._pending[1]))
        self._build_fns()

    def _excluded_save_params(self):
        return [*super()._excluded_save_params(), "_jit_update", "_jit_act", "_jit_act_det"]

    def _get_torch_save_params(self):
        return [], []
