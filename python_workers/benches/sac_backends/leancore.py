"""A lean JAX SAC that runs inside SB3's off-policy loop (callbacks, VecEnv,
Monitor, replay buffers unchanged) and replaces only the policy and the update.

One jitted call per environment step does the whole SAC update (critic,
actor, temperature, Polyak) *and* samples the next action from the updated
actor for the observation the loop will act on next, so the per-step Python
and dispatch overhead is one call. Math follows SB3's SAC.train exactly
(same loss forms, same order: alpha and actor use the pre-update alpha, the
alpha gradient uses the log-prob of the pre-update actor, the actor loss the
post-update critic), with torch's default Linear init and torch's Adam.

Settings: every SacParams field of sweep; target_update_interval is counted
over all updates (the k-th update, k = 0, 1, ..., Polyak-updates when
k % interval == 0), unlike SB3, whose count restarts at every train() call.
`matmul_dtype="bfloat16"` runs the dense layers' matmuls in bf16 with fp32
accumulation and fp32 master weights/optimizer state.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

# ---------------------------------------------------------------- networks


def _linear(key, fan_in, fan_out):
    kw, kb = jax.random.split(key)
    bound = 1.0 / np.sqrt(fan_in)  # torch.nn.Linear's default init
    return {
        "w": jax.random.uniform(kw, (fan_in, fan_out), jnp.float32, -bound, bound),
        "b": jax.random.uniform(kb, (fan_out,), jnp.float32, -bound, bound),
    }


def _mlp(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    return [_linear(k, a, b) for k, a, b in zip(keys, sizes[:-1], sizes[1:])]


def init_actor(key, obs_dim, act_dim, hidden):
    # SB3: latent MLP, then separate mu and log_std heads (fused here into one 2A-wide layer).
    k1, k2, k3 = jax.random.split(key, 3)
    body = _mlp(k1, [obs_dim, *hidden])
    mu, ls = _linear(k2, hidden[-1], act_dim), _linear(k3, hidden[-1], act_dim)
    head = {"w": jnp.concatenate([mu["w"], ls["w"]], 1), "b": jnp.concatenate([mu["b"], ls["b"]])}
    return {"body": body, "head": head}


def init_critics(key, obs_dim, act_dim, hidden, n=2):
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k: _mlp(k, [obs_dim + act_dim, *hidden, 1]))(keys)  # leaves stacked on axis 0


def _dot(x, w, dt):
    if dt == "float32":
        return x @ w
    # XLA:CPU has no BF16 x BF16 -> F32 dot: bf16 output, upcast after.
    return jnp.dot(x.astype(dt), w.astype(dt)).astype(jnp.float32)


def actor_apply(p, obs, dt):
    x = obs
    for layer in p["body"]:
        x = jax.nn.relu(_dot(x, layer["w"], dt) + layer["b"])
    out = _dot(x, p["head"]["w"], dt) + p["head"]["b"]
    mu, log_std = jnp.split(out, 2, axis=-1)
    return mu, jnp.clip(log_std, -20.0, 2.0)


def sample(mu, log_std, key):
    eps = jax.random.normal(key, mu.shape, mu.dtype)
    u = mu + jnp.exp(log_std) * eps
    a = jnp.tanh(u)
    logp = jnp.sum(-0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi), -1)
    logp = logp - jnp.sum(jnp.log(1.0 - a**2 + 1e-6), -1)  # SB3's squash correction
    return a, logp


def _bdot(x, w, dt):
    # x: (B, D) shared or (C, B, D) per critic; w: (C, D, H)
    eq = "bd,cdh->cbh" if x.ndim == 2 else "cbd,cdh->cbh"
    if dt == "float32":
        return jnp.einsum(eq, x, w)
    return jnp.einsum(eq, x.astype(dt), w.astype(dt)).astype(jnp.float32)


def critic_apply(p, obs, act, dt):
    x = jnp.concatenate([obs, act], -1)
    n = len(p)
    for i, layer in enumerate(p):
        x = _bdot(x, layer["w"], dt) + layer["b"][:, None, :]
        if i < n - 1:
            x = jax.nn.relu(x)
    return x[..., 0]  # (C, B)


# ---------------------------------------------------------------- Adam (torch semantics)


def adam_init(params):
    z = jax.tree_util.tree_map(jnp.zeros_like, params)
    return {"m": z, "v": jax.tree_util.tree_map(jnp.zeros_like, params), "t": jnp.zeros((), jnp.int32)}


def adam(params, grads, opt, lr, b1=0.9, b2=0.999, eps=1e-8):
    t = opt["t"] + 1
    tf = t.astype(jnp.float32)
    m = jax.tree_util.tree_map(lambda m, g: b1 * m + (1 - b1) * g, opt["m"], grads)
    v = jax.tree_util.tree_map(lambda v, g: b2 * v + (1 - b2) * g * g, opt["v"], grads)
    step = lr / (1 - b1**tf)
    bc2 = jnp.sqrt(1 - b2**tf)
    params = jax.tree_util.tree_map(lambda p, m, v: p - step * m / (jnp.sqrt(v) / bc2 + eps), params, m, v)
    return params, {"m": m, "v": v, "t": t}


# ---------------------------------------------------------------- update


def _update(state, batch, lr, alpha_lr, do_target, act_obs, *, gamma, tau, target_entropy, dt):
    obs, act, next_obs, rew, done = batch
    key, k_next, k_pi, k_act = jax.random.split(state["key"], 4)
    alpha = jnp.exp(state["log_alpha"])

    mu, ls = actor_apply(state["actor"], next_obs, dt)
    a_next, logp_next = sample(mu, ls, k_next)
    q_next = critic_apply(state["critic_target"], next_obs, a_next, dt).min(0) - alpha * logp_next
    y = jax.lax.stop_gradient(rew + (1.0 - done) * gamma * q_next)

    def critic_loss(cp):
        q = critic_apply(cp, obs, act, dt)
        return 0.5 * jnp.sum(jnp.mean((q - y[None]) ** 2, axis=1))

    c_loss, c_grad = jax.value_and_grad(critic_loss)(state["critic"])
    critic, opt_critic = adam(state["critic"], c_grad, state["opt_critic"], lr)
    frozen = jax.lax.stop_gradient(critic)

    def actor_loss(ap):
        mu, ls = actor_apply(ap, obs, dt)
        a, logp = sample(mu, ls, k_pi)
        q = critic_apply(frozen, obs, a, dt).min(0)
        return jnp.mean(alpha * logp - q), logp

    (a_loss, logp), a_grad = jax.value_and_grad(actor_loss, has_aux=True)(state["actor"])
    actor, opt_actor = adam(state["actor"], a_grad, state["opt_actor"], lr)

    # SB3: loss = -(log_alpha * (logp + target_entropy)).mean()
    g_alpha = -jnp.mean(logp + target_entropy)
    log_alpha, opt_alpha = adam(state["log_alpha"], g_alpha, state["opt_alpha"], alpha_lr)

    target = jax.tree_util.tree_map(
        lambda t, p: jnp.where(do_target, t * (1 - tau) + p * tau, t), state["critic_target"], critic
    )
    new = {
        "actor": actor,
        "critic": critic,
        "critic_target": target,
        "log_alpha": log_alpha,
        "opt_actor": opt_actor,
        "opt_critic": opt_critic,
        "opt_alpha": opt_alpha,
        "key": key,
    }
    info = {"critic_loss": c_loss, "actor_loss": a_loss, "ent_coef": alpha}
    if act_obs is None:
        return new, info
    mu, ls = actor_apply(actor, act_obs, dt)
    a, _ = sample(mu, ls, k_act)
    return new, info, a


def _act(actor, obs, key, dt):
    key, k = jax.random.split(key)
    mu, ls = actor_apply(actor, obs, dt)
    a, _ = sample(mu, ls, k)
    return a, key


def _act_det(actor, obs, dt):
    mu, _ = actor_apply(actor, obs, dt)
    return jnp.tanh(mu)


