"""make_sac-compatible constructors for the candidate backends, and
monkeypatching of sweep's worker modules to use one (scratch only)."""
import hashlib

import numpy as np


def make_torchlean(bf16=False):
    """The lean torch backend, now `sac.backend: lean` in the workers."""

    def make(env, params, seed, device, replay_buffer_class=None):
        from dataclasses import replace

        from sweep_workers.sac import make_sac

        lean = replace(params, backend="lean", precision="bf16" if bf16 else "fp32")
        return make_sac(env, lean, seed, device, replay_buffer_class)

    return make


def make_sbx(env, params, seed, device, replay_buffer_class=None):
    import optax
    from flax.training.train_state import TrainState
    from sbx import SAC

    agent = SAC(
        "MlpPolicy", env, learning_rate=params.learning_rate, buffer_size=params.buffer_size,
        learning_starts=params.learning_starts, batch_size=params.batch_size, tau=params.tau, gamma=params.gamma,
        train_freq=params.train_freq, gradient_steps=params.gradient_steps,
        policy_kwargs={"net_arch": list(params.net_arch)},
        ent_coef=f"auto_{params.init_temperature}" if params.init_temperature > 0 else "auto",
        replay_buffer_class=replay_buffer_class, seed=seed, verbose=0,
    )
    if params.alpha_learning_rate:
        s = agent.ent_coef_state
        agent.ent_coef_state = TrainState.create(apply_fn=s.apply_fn, params=s.params, tx=optax.adam(params.alpha_learning_rate))
    return agent


def sha_any(agent):
    if hasattr(agent, "parameters_sha256"):
        return agent.parameters_sha256()
    if hasattr(agent, "ent_coef_state"):  # SBX
        import jax

        h = hashlib.sha256()
        p = agent.policy
        for tree in (p.actor_state.params, p.qf_state.params, p.qf_state.target_params, agent.ent_coef_state.params):
            for leaf in jax.tree_util.tree_leaves(tree):
                h.update(np.asarray(leaf).tobytes())
        return h.hexdigest()
    from sweep_workers.sac_backend import parameters_sha256

    return parameters_sha256(agent)


def reset_critic_any(agent):
    if hasattr(agent, "reset_critic"):
        return agent.reset_critic()
    from sweep_workers.sac_backend import wrap

    return wrap(agent).reset_critic()


def patch_sweep(make):
    """Every SAC the workers build comes from `make`; hash and critic
    reset dispatch on what it returns."""
    import sweep_workers.sac_backend as sb

    sha, reset = sb.Sb3Backend.parameters_sha256, sb.Sb3Backend.reset_critic
    sb.make_sac = make
    sb.Sb3Backend.parameters_sha256 = lambda self: self.agent.parameters_sha256() if hasattr(self.agent, "parameters_sha256") else (sha_any(self.agent) if hasattr(self.agent, "ent_coef_state") else sha(self))
    sb.Sb3Backend.reset_critic = lambda self: self.agent.reset_critic() if hasattr(self.agent, "reset_critic") else reset(self)


def make_jaxlean(env, params, seed, device, replay_buffer_class=None):
    from leansac import LeanSAC

    return LeanSAC(
        env, learning_rate=params.learning_rate, buffer_size=params.buffer_size,
        learning_starts=params.learning_starts, batch_size=params.batch_size, tau=params.tau,
        gamma=params.gamma, train_freq=params.train_freq, gradient_steps=params.gradient_steps,
        net_arch=params.net_arch, init_temperature=params.init_temperature,
        alpha_learning_rate=params.alpha_learning_rate, target_update_interval=params.target_update_interval,
        replay_buffer_class=replay_buffer_class, seed=seed,
    )
