"""The lean SAC backend (`sac.backend: lean`, `sac_lean.py`).

Its hand-written gradients against torch autograd; each of its updates
against SB3's SAC.train formulas computed by autograd and torch's Adam
(`Reference`), one case per setting; each SAC setting through `make_sac`;
and the hooks the methods use (relabelling, state-entropy reward, hybrid
replay, critic reset, parameter hash, update counts, same-seed runs);
and 30 updates pinned to bits recorded before a change meant to keep them.
Checkpoint/resume with lean is in `test_checkpoint.py`, the target-update
counting in `test_sac.py`, a tiny run of every method in
`test_every_method_runs_on_the_lean_backend` below."""

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution

from sweep_workers.__main__ import main as worker_main
from sweep_workers.envs import make_env
from sweep_workers.protocol import BadSpec
from sweep_workers.replay import OnlineReplayBuffer, StateEntropy
from sweep_workers.sac import SacParams, make_sac
from sweep_workers.sac_backend import parameters_sha256, wrap
from sweep_workers.sac_lean import LeanNets, LeanSAC, Stack
from test_golden_episodes import JOBS as GOLDEN_JOBS, cpu_kind, golden_runs_for_shape, job_spec, observed, recorded_for, run_worker

TINY = {"learning_starts": 30, "batch_size": 8, "buffer_size": 200, "net_arch": [8, 8], "backend": "lean"}
ENV = "inverted_double_pendulum"  # 9-dim observations, 1-dim actions


def lean(replay_buffer_class=None, seed: int = 0, **settings) -> tuple[LeanSAC, SacParams]:
    p = SacParams(**{**TINY, "total_steps": 30, **settings})
    agent = make_sac(make_env(ENV), p, seed=seed, device="cpu", replay_buffer_class=replay_buffer_class)
    assert isinstance(agent, LeanSAC)
    return agent, p


def filled(**settings) -> tuple[LeanSAC, SacParams]:
    """An agent whose buffer holds `learning_starts` random steps, no update made."""
    agent, p = lean(**settings)
    agent.learn(p.learning_starts)
    assert agent._n_updates == 0
    return agent, p


def relative_error(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


def flat(tensors) -> torch.Tensor:
    return torch.cat([t.detach().reshape(-1) for t in tensors])


class Spy:
    """Records what `LeanNets.update` is called with."""

    def __init__(self, agent: LeanSAC):
        self.calls: list[dict] = []
        original = agent.nets.update

        def update(obs, act, next_obs, rew, done, discount, lr, alpha_lr, tau, move_target):
            self.calls.append({"obs": obs, "rew": rew.clone(), "move_target": move_target, "lr": lr, "alpha_lr": alpha_lr})
            return original(obs, act, next_obs, rew, done, discount, lr, alpha_lr, tau, move_target)

        agent.nets.update = update


# --- the reference: SB3's SAC.train by autograd ------------------------------


def mlp(params: list[torch.Tensor], x: torch.Tensor, c: int) -> torch.Tensor:
    """Net `c` of a `Stack`'s parameters as SB3's nn.Sequential of nn.Linear + ReLU."""
    h = x
    layers = len(params) // 2
    for i in range(layers):
        h = F.linear(h, params[2 * i][c].T, params[2 * i + 1][c])
        if i < layers - 1:
            h = F.relu(h)
    return h


def sample(actor: list[torch.Tensor], obs: torch.Tensor, eps: torch.Tensor, act_dim: int):
    """SB3's Actor.action_log_prob with the noise given: μ and clamped log σ
    heads, SquashedDiagGaussianDistribution's log-prob."""
    out = mlp(actor, obs, 0)
    mu, log_std = out[:, :act_dim], torch.clamp(out[:, act_dim:], -20, 2)
    dist = SquashedDiagGaussianDistribution(act_dim).proba_distribution(mu, log_std)
    gaussian = mu + log_std.exp() * eps
    action = torch.tanh(gaussian)
    return action, dist.log_prob(action, gaussian)


class Reference:
    """SB3 2.9's SAC.train step (stable_baselines3/sac/sac.py), in its order,
    by autograd and torch.optim.Adam, on a copy of the lean agent's
    parameters; the noise is drawn from a copy of the agent's Generator in
    the lean order (next state first)."""

    def __init__(self, nets: LeanNets, lr: float, alpha_lr: float):
        self.nets = nets
        self.actor = [p.clone().requires_grad_() for p in nets.actor.p]
        self.critic = [p.clone().requires_grad_() for p in nets.critic.p]
        self.target = [p.clone() for p in nets.target.p]
        self.log_alpha = nets.log_alpha.clone().requires_grad_()
        self.actor_opt = torch.optim.Adam(self.actor, lr=lr)
        self.critic_opt = torch.optim.Adam(self.critic, lr=lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=alpha_lr)

    def step(self, batch, gen_state, gamma: float, tau: float, move_target: bool) -> None:
        obs, act, next_obs = batch.observations.float(), batch.actions.float(), batch.next_observations.float()
        rew, done = batch.rewards.float(), batch.dones.float()
        n, act_dim = obs.shape[0], self.nets.act_dim
        gen = torch.Generator()
        gen.set_state(gen_state)
        eps_next, eps = torch.randn((n, act_dim), generator=gen), torch.randn((n, act_dim), generator=gen)

        actions_pi, log_prob = sample(self.actor, obs, eps, act_dim)
        log_prob = log_prob.reshape(-1, 1)
        ent_coef = torch.exp(self.log_alpha.detach())
        ent_coef_loss = -(self.log_alpha * (log_prob + self.nets.target_entropy).detach()).mean()
        self.alpha_opt.zero_grad()
        ent_coef_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            next_actions, next_log_prob = sample(self.actor, next_obs, eps_next, act_dim)
            x = torch.cat([next_obs, next_actions], 1)
            next_q = torch.cat([mlp(self.target, x, c) for c in range(2)], dim=1)
            next_q, _ = torch.min(next_q, dim=1, keepdim=True)
            next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
            target_q = rew + (1 - done) * gamma * next_q
        current = [mlp(self.critic, torch.cat([obs, act], 1), c) for c in range(2)]
        critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        q_pi = torch.cat([mlp(self.critic, torch.cat([obs, actions_pi], 1), c) for c in range(2)], dim=1)
        min_q_pi, _ = torch.min(q_pi, dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - min_q_pi).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        if move_target:
            with torch.no_grad():  # SB3's polyak_update
                for t, c in zip(self.target, self.critic):
                    t.mul_(1 - tau).add_(c, alpha=tau)

    def first_moments(self, opt, params) -> torch.Tensor:
        return flat(opt.state[p]["exp_avg"] for p in params)


# A setting changed from its default per case; the reference reads the
# same SacParams, so a setting the lean backend ignored would fail its case.
SETTINGS = {
    "defaults": {},
    "learning_rate": {"learning_rate": 1e-2},
    "gamma": {"gamma": 0.5},
    "tau": {"tau": 0.3},
    "alpha_learning_rate": {"alpha_learning_rate": 5e-3},
    "init_temperature": {"init_temperature": 0.2},
    "target_update_interval": {"target_update_interval": 2, "tau": 0.3},
}


@pytest.mark.parametrize("case", list(SETTINGS))
def test_each_update_is_sb3s_sac_step(case):
    agent, p = filled(**SETTINGS[case])
    batches = []
    original = agent.replay_buffer.sample
    agent.replay_buffer.sample = lambda *a, **k: batches.append(original(*a, **k)) or batches[-1]
    nets = agent.nets
    ref = Reference(nets, p.learning_rate, p.alpha_learning_rate or p.learning_rate)
    for update in range(4):
        gen_state = nets.gen.get_state()
        agent.train(gradient_steps=1, batch_size=p.batch_size)
        ref.step(batches[-1], gen_state, p.gamma, p.tau, move_target=update % p.target_update_interval == 0)
        # Gradients, through Adam's first moments (a step's size hides them:
        # Adam's first step is ±lr whatever the gradient's scale).
        assert relative_error(nets.critic.m, ref.first_moments(ref.critic_opt, ref.critic)) < 1e-5
        assert relative_error(nets.actor.m, ref.first_moments(ref.actor_opt, ref.actor)) < 1e-5
        assert relative_error(nets.alpha_m, ref.alpha_opt.state[ref.log_alpha]["exp_avg"]) < 1e-5
        # Parameters: within a thousandth of a step.
        tolerance = 1e-3 * p.learning_rate
        assert (nets.critic.flat - flat(ref.critic)).abs().max() < tolerance
        assert (nets.actor.flat - flat(ref.actor)).abs().max() < tolerance
        assert (nets.target.flat - flat(ref.target)).abs().max() < tolerance
        assert abs(float(nets.log_alpha - ref.log_alpha.detach())) < 1e-3 * (p.alpha_learning_rate or p.learning_rate)
    assert agent._n_updates == 4


# --- hand-written gradients against autograd ---------------------------------


def tiny_nets(bf16: bool = False, hidden: tuple[int, ...] = (6, 5), onednn: bool = False) -> LeanNets:
    nets = LeanNets(obs_dim=3, act_dim=2, hidden=list(hidden), seed=3, target_entropy=-2.0, init_alpha=0.7, bf16=bf16, onednn=onednn)
    # The second action's log σ at 3, above its clamp (2) for every state
    # and well clear of it, so the clamp's zero gradient is exercised too.
    nets.actor.p[-2][0, :, 3] = 0.0
    nets.actor.p[-1][0, 3] = 3.0
    nets.actor.refresh()
    return nets


def batch(n: int = 7, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 3, generator=g)
    act = torch.rand(n, 2, generator=g) * 2 - 1
    y = torch.randn(n, 1, generator=g)
    return obs, act, y


# fp32 gradients agree with autograd's to 3e-8 (critic) and 3e-7 (actor)
# here (relative, in norm);
# the bound leaves room for summation order on other CPUs.
GRAD_TOLERANCE = 1e-5


@pytest.mark.parametrize("onednn", [False, True])
def test_critic_gradients_match_autograd(onednn):
    nets = tiny_nets(onednn=onednn)
    assert nets.critic.dnn == [False, onednn, False]  # only hidden to hidden
    obs, act, y = batch()
    nets.critic_gradients(obs, act, y)
    params = [p.clone().requires_grad_() for p in nets.critic.p]
    loss = 0.5 * sum(F.mse_loss(mlp(params, torch.cat([obs, act], 1), c), y) for c in range(2))
    loss.backward()
    assert relative_error(nets.critic.grad, flat(p.grad for p in params)) < GRAD_TOLERANCE


def test_a_one_unit_layer_between_wider_ones_has_autograds_gradients():
    """One-output layers take their own backward path (`Stack.backward`);
    a one-unit hidden layer takes it in fp32 and, being hidden to hidden,
    not in bf16."""
    obs, act, y = batch(64)
    grads = []
    for bf16 in (False, True):
        nets = tiny_nets(bf16, hidden=(6, 1, 5))
        nets.critic_gradients(obs, act, y)
        grads.append(nets.critic.grad.clone())
    params = [p.clone().requires_grad_() for p in nets.critic.p]
    loss = 0.5 * sum(F.mse_loss(mlp(params, torch.cat([obs, act], 1), c), y) for c in range(2))
    loss.backward()
    assert relative_error(grads[0], flat(p.grad for p in params)) < GRAD_TOLERANCE
    assert relative_error(grads[1], grads[0]) < 0.05


@pytest.mark.parametrize("onednn", [False, True])
def test_actor_gradients_match_autograd(onednn):
    nets = tiny_nets(onednn=onednn)
    assert nets.actor.dnn == [False, onednn, False]
    obs, _, _ = batch()
    state = nets.gen.get_state()
    logp = nets.actor_gradients(obs, alpha=0.7)
    gen = torch.Generator()
    gen.set_state(state)
    eps = torch.randn((7, 2), generator=gen)
    params = [p.clone().requires_grad_() for p in nets.actor.p]
    action, ref_logp = sample(params, obs, eps, 2)
    q = torch.cat([mlp(nets.critic.p, torch.cat([obs, action], 1), c) for c in range(2)], 1)
    loss = (0.7 * ref_logp.reshape(-1, 1) - q.min(1, keepdim=True).values).mean()
    loss.backward()
    grad = flat(p.grad for p in params)
    assert relative_error(logp, ref_logp.detach()) < GRAD_TOLERANCE
    assert relative_error(nets.actor.grad, grad) < GRAD_TOLERANCE
    # The clamped log σ (output 3) passes no gradient to its bias; the other does.
    assert nets.actor.g[-1][0, 3] == 0 and grad[-1] == 0 and nets.actor.g[-1][0, 2] != 0


def test_bf16_gradients_are_close_to_fp32s():
    obs, act, y = batch(64)
    grads = []
    for bf16 in (False, True):
        nets = tiny_nets(bf16)
        assert nets.critic.bf16 == [False, bf16, False]  # only hidden to hidden
        nets.critic_gradients(obs, act, y)
        grads.append(nets.critic.grad.clone())
    assert not torch.equal(grads[0], grads[1])
    assert relative_error(grads[1], grads[0]) < 0.05


def test_onednn_multiplies_in_fp32_in_another_order(monkeypatch):
    """`matmul: onednn` changes the order of fp32 sums, not their precision:
    30 updates at Reacher's sizes end within 1e-5 (relative) of torch's
    default path. Whether the bits differ depends on the CPU's kernels
    (they do at 256 on the Zen 5 EPYC, not at 128), so what is asserted
    is that the multiplies went through oneDNN, and only with the setting."""
    import sweep_workers.sac_lean as sac_lean

    calls = []
    linear = sac_lean._linear
    monkeypatch.setattr(sac_lean, "_linear", lambda *a: calls.append(1) or linear(*a))
    ends, counts = [], []
    for onednn in (False, True):
        nets = LeanNets(10, 2, [256, 256], seed=3, target_entropy=-2.0, init_alpha=1.0, onednn=onednn)
        gen = torch.Generator().manual_seed(4)
        for _ in range(30):
            obs, next_obs = torch.randn(256, 10, generator=gen), torch.randn(256, 10, generator=gen)
            act = torch.rand(256, 2, generator=gen) * 2 - 1
            rew, done = torch.randn(256, 1, generator=gen), torch.zeros(256, 1)
            nets.update(obs, act, next_obs, rew, done, 0.99, 3e-4, 3e-4, 0.005, move_target=True)
        ends.append(torch.cat([nets.actor.flat, nets.critic.flat, nets.target.flat]))
        counts.append(len(calls))
    assert counts[0] == 0 and counts[1] > 0
    assert relative_error(ends[1], ends[0]) < 1e-5


def test_adam_is_torchs_adam():
    gen = torch.Generator().manual_seed(0)
    stack = Stack(1, [4, 3], gen)
    params = [p.clone().requires_grad_() for p in stack.p]
    opt = torch.optim.Adam(params, lr=1e-2)
    for _ in range(3):
        grad = torch.randn(stack.grad.shape, generator=gen)
        stack.grad.copy_(grad)
        stack.adam(1e-2)
        for p, g in zip(params, grad.split([p.numel() for p in params])):
            p.grad = g.view_as(p).clone()
        opt.step()
        assert torch.equal(stack.flat, flat(params))


# --- each setting through make_sac -------------------------------------------


def test_net_arch_gives_the_layer_shapes():
    agent, _ = lean(net_arch=[7, 5, 3])
    assert agent.nets.actor.sizes == [9, 7, 5, 3, 2]  # μ and log σ of one action
    assert agent.nets.critic.sizes == agent.nets.target.sizes == [10, 7, 5, 3, 1]
    assert [tuple(p.shape) for p in agent.nets.critic.p[:2]] == [(2, 10, 7), (2, 7)]  # twin critics


@pytest.mark.parametrize("init_temperature, alpha", [(0.0, 1.0), (0.2, 0.2)])
def test_init_temperature_is_the_first_alpha(init_temperature, alpha):
    agent, _ = lean(init_temperature=init_temperature)
    assert float(agent.nets.log_alpha.exp()) == pytest.approx(alpha, rel=1e-6)


@pytest.mark.parametrize("alpha_learning_rate, step", [(0.0, 3e-4), (5e-3, 5e-3)])
def test_alpha_learning_rate_sizes_alphas_first_step(alpha_learning_rate, step):
    # Adam's first step is lr · g / (|g| + 1e-8): lr, for any gradient ≫ 1e-8.
    agent, _ = filled(alpha_learning_rate=alpha_learning_rate)
    before = float(agent.nets.log_alpha)
    agent.train(1, 8)
    assert abs(float(agent.nets.log_alpha) - before) == pytest.approx(step, rel=1e-3)


def test_learning_rate_sizes_the_networks_first_step():
    agent, _ = filled(learning_rate=1e-3)
    before = agent.nets.critic.flat.clone(), agent.nets.actor.flat.clone()
    agent.train(1, 8)
    assert (agent.nets.critic.flat - before[0]).abs().max() == pytest.approx(1e-3, rel=1e-3)
    assert (agent.nets.actor.flat - before[1]).abs().max() == pytest.approx(1e-3, rel=1e-3)


def test_tau_is_the_polyak_rate():
    agent, _ = filled(tau=0.25)
    target = agent.nets.target.flat.clone()
    agent.train(1, 8)  # update 0 moves the targets
    expected = target * 0.75 + agent.nets.critic.flat * 0.25
    assert torch.allclose(agent.nets.target.flat, expected, rtol=0, atol=1e-7)


def test_batch_and_buffer_size():
    agent, p = lean(total_steps=40, batch_size=5, buffer_size=33)
    sizes = []
    original = agent.replay_buffer.sample
    agent.replay_buffer.sample = lambda n, env=None: sizes.append(n) or original(n, env)
    agent.learn(p.total_steps)
    assert agent.replay_buffer.buffer_size == 33 and agent.replay_buffer.full  # 40 steps wrapped it
    assert sizes == [5] * 10


def test_learning_starts_then_train_freq_and_gradient_steps():
    agent, p = lean(total_steps=60, learning_starts=30, train_freq=4, gradient_steps=3)
    initial = agent.parameters_sha256()
    calls = []
    original = agent.train
    agent.train = lambda gradient_steps, batch_size: calls.append((int(agent.num_timesteps), gradient_steps)) or original(gradient_steps, batch_size)
    agent.learn(p.total_steps)
    # The first update round after the 30 random steps, then every 4 steps.
    assert calls == [(32, 3), (36, 3), (40, 3), (44, 3), (48, 3), (52, 3), (56, 3), (60, 3)]
    assert agent._n_updates == 24 and agent.parameters_sha256() != initial
    # Every gradient step stepped all three optimizers.
    assert agent.nets.critic.t == agent.nets.actor.t == agent.nets.alpha_t == 24


def test_nothing_learns_before_learning_starts():
    agent, p = lean(total_steps=30, learning_starts=30)
    initial = agent.parameters_sha256()
    agent.learn(p.total_steps)
    assert agent._n_updates == 0 and agent.parameters_sha256() == initial


def test_call_counting_counts_within_one_train_call():
    agent, _ = filled(target_update_interval=2, target_update_counting="call")
    spy = Spy(agent)
    agent.train(gradient_steps=3, batch_size=8)
    agent.train(gradient_steps=3, batch_size=8)
    assert [c["move_target"] for c in spy.calls] == [True, False, True] * 2


def test_run_counting_counts_across_train_calls():
    agent, _ = filled(target_update_interval=2)
    spy = Spy(agent)
    agent.train(gradient_steps=3, batch_size=8)
    agent.train(gradient_steps=3, batch_size=8)
    assert [c["move_target"] for c in spy.calls] == [True, False, True, False, True, False]


def test_every_sac_setting_is_wired_into_the_lean_backend():
    # A new SacParams field must reach `sac._make_lean` as well as SB3's
    # construction (and get a case in SETTINGS or a test here); then add it.
    from dataclasses import fields

    wired = {
        "learning_starts", "batch_size", "buffer_size", "learning_rate", "gamma", "tau", "train_freq",
        "gradient_steps", "net_arch", "init_temperature", "alpha_learning_rate", "target_update_interval",
        "target_update_counting", "backend", "precision", "matmul",
    }
    loop = {"total_steps", "total_episodes", "checkpoint_seconds"}  # read by the stages' loops, not by SAC
    assert {f.name for f in fields(SacParams)} == wired | loop


def test_bad_specs():
    env = make_env(ENV)
    with pytest.raises(BadSpec, match="precision.*needs backend: lean"):
        make_sac(env, SacParams(precision="bf16"), seed=0, device="cpu")
    with pytest.raises(BadSpec, match="runs on the CPU"):
        make_sac(env, SacParams(backend="lean"), seed=0, device="cuda")
    with pytest.raises(BadSpec, match="backend"):
        make_sac(env, SacParams(backend="jax"), seed=0, device="cpu")
    with pytest.raises(BadSpec, match="matmul.*needs backend: lean"):
        make_sac(env, SacParams(matmul="onednn"), seed=0, device="cpu")
    with pytest.raises(BadSpec, match="matmul: onednn is for fp32"):
        make_sac(env, SacParams(backend="lean", matmul="onednn", precision="bf16"), seed=0, device="cpu")
    with pytest.raises(BadSpec, match="use torch or onednn"):
        make_sac(env, SacParams(backend="lean", matmul="mkl"), seed=0, device="cpu")


def test_bf16_runs_the_hidden_layers_in_bf16():
    agent, _ = lean(net_arch=[8, 8], precision="bf16")
    assert agent.nets.actor.bf16 == agent.nets.critic.bf16 == [False, True, False]
    agent32, _ = lean(net_arch=[8, 8])
    assert agent32.nets.critic.bf16 == [False, False, False]


def test_onednn_runs_the_hidden_layers_through_onednn():
    agent, _ = lean(net_arch=[8, 8, 8], matmul="onednn")
    assert agent.nets.actor.dnn == agent.nets.critic.dnn == agent.nets.target.dnn == [False, True, True, False]
    wrap(agent).reset_critic()  # a fresh critic keeps the setting
    assert agent.nets.critic.dnn == [False, True, True, False]
    assert lean(net_arch=[8, 8])[0].nets.critic.dnn == [False, False, False]


def test_onednn_survives_a_checkpoint_and_older_checkpoints_load_without_it():
    """The resume tests run nets too narrow for oneDNN's bits to differ
    from MKL's on every CPU, so the setting's own round trip is tested
    here: a pickled agent keeps it; a state pickled before `matmul`
    existed loads with it off."""
    import pickle

    agent, _ = lean(net_arch=[8, 8], matmul="onednn")
    loaded = pickle.loads(pickle.dumps(agent.nets))
    assert loaded.onednn and loaded.critic.dnn == loaded.actor.dnn == [False, True, False]
    old = agent.nets.__getstate__()
    del old["onednn"]
    nets = LeanNets.__new__(LeanNets)
    nets.__setstate__(old)
    assert nets.onednn is False
    stack_state = agent.nets.critic.__getstate__()
    del stack_state["dnn"]
    stack = Stack.__new__(Stack)
    stack.__setstate__(stack_state)
    assert stack.dnn == [False, False, False]


# --- hooks --------------------------------------------------------------------


def test_relabelled_and_intrinsic_rewards_reach_the_update():
    agent, p = lean(replay_buffer_class=OnlineReplayBuffer)
    agent.learn(p.learning_starts)
    buffer: OnlineReplayBuffer = agent.replay_buffer
    spy = Spy(agent)
    buffer.relabel(lambda x: torch.full((len(x),), 7.0))
    agent.train(1, 8)
    assert spy.calls[-1]["rew"].flatten().tolist() == [7.0] * 8
    buffer.intrinsic = StateEntropy(3)
    agent.train(1, 8)
    entropy = spy.calls[-1]["rew"].flatten()
    assert (entropy > 0).all() and (entropy != 7.0).all() and len(set(entropy.tolist())) > 1


def test_hybrid_replay_reaches_the_update():
    agent, p = lean(replay_buffer_class=OnlineReplayBuffer)
    agent.learn(p.learning_starts)
    buffer: OnlineReplayBuffer = agent.replay_buffer
    buffer.recent_fraction, buffer.recent_size = 0.5, 2
    spy = Spy(agent)
    agent.train(1, 8)
    newest = torch.from_numpy(buffer.observations[buffer.pos - 2 : buffer.pos, 0]).float()
    from_newest = [bool((row == newest).all(1).any()) for row in spy.calls[-1]["obs"]]
    assert sum(from_newest) >= 4


def test_reset_critic_gives_a_fresh_critic_and_its_extra_updates_count():
    agent, p = filled()
    agent.train(5, 8)
    actor, log_alpha, critic = agent.nets.actor.flat.clone(), agent.nets.log_alpha.clone(), agent.nets.critic.flat.clone()
    wrap(agent).reset_critic()  # what the online loop calls
    nets = agent.nets
    assert not torch.equal(nets.critic.flat, critic)
    assert torch.equal(nets.target.flat, nets.critic.flat)
    assert nets.critic.t == 0 and not nets.critic.m.any() and not nets.critic.v.any()
    assert torch.equal(nets.actor.flat, actor) and torch.equal(nets.log_alpha, log_alpha) and nets.actor.t == 5
    agent.train(gradient_steps=10, batch_size=p.batch_size)  # the online loop's reset updates
    assert agent._n_updates == 15 and nets.critic.t == 10


def test_same_seed_same_parameters_other_seed_other_parameters():
    shas = []
    for seed in (0, 0, 1):
        agent, p = lean(seed=seed, total_steps=50)
        agent.learn(p.total_steps)
        shas.append(parameters_sha256(agent))
    assert shas[0] == shas[1] != shas[2]


# LeanNets' parameters after 30 updates on fixed random batches, per CPU
# kind (its float results depend on the kernels MKL picks there), recorded
# at 5e0869c, before the critics' one-output layer left MKL's batched
# multiply: that change (and any later one meant to keep the arithmetic)
# must give these bits. Kinds not listed skip.
PINNED_UPDATES = {
    "AuthenticAMD AVX2": {
        "reacher_256": "95ba25f5150dc771bf16982df22649820c6b7de3362e60fd3b2978554137bb12",
        "half_cheetah_256": "748838353449c6da2be6e227a848d172f4316c1fadb31300c1cd686231778e49",
        "walker_walk_128": "9192a97a398f9ab93c604bd9d03bccdb7743fe8e215409fb794e80cef82e2853",
    },
}
PINNED_SHAPES = {"reacher_256": (10, 2, [256, 256], 256), "half_cheetah_256": (17, 6, [256, 256], 256), "walker_walk_128": (24, 6, [128, 128], 128)}


@pytest.mark.parametrize("name", list(PINNED_SHAPES))
def test_updates_keep_their_recorded_bits(name):
    pinned = recorded_for(PINNED_UPDATES)
    if pinned is None:
        pytest.skip(f"no pinned lean updates for a `{cpu_kind()}` CPU (recorded: {', '.join(PINNED_UPDATES)})")
    obs_dim, act_dim, hidden, size = PINNED_SHAPES[name]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        nets = LeanNets(obs_dim, act_dim, hidden, seed=3, target_entropy=-float(act_dim), init_alpha=1.0)
        gen = torch.Generator().manual_seed(4)
        for _ in range(30):
            obs, next_obs = torch.randn(size, obs_dim, generator=gen), torch.randn(size, obs_dim, generator=gen)
            act = torch.rand(size, act_dim, generator=gen) * 2 - 1
            rew, done = torch.randn(size, 1, generator=gen), (torch.rand(size, 1, generator=gen) < 0.05).float()
            nets.update(obs, act, next_obs, rew, done, 0.99, 3e-4, 3e-4, 0.005, move_target=True)
    finally:
        torch.set_num_threads(threads)
    assert nets.sha256() == pinned[name]


def worker_run(tmp_path, seed: int, **params) -> list[dict]:
    tmp_path.mkdir(parents=True)
    job = {
        "protocol": 1,
        "id": f"train.{ENV}.env_reward.s{seed}-lean",
        "stage": "train",
        "env": ENV,
        "method": "env_reward",
        "seed": seed,
        "params": {"sac": {"total_steps": 400, "learning_starts": 200, "buffer_size": 5000, "net_arch": [32, 32], "batch_size": 32, "backend": "lean", **params}},
        "threads": 1,
        "device": "cpu",
        "attempt": 1,
    }
    (tmp_path / "job.json").write_text(json.dumps(job))
    assert worker_main(["run", str(tmp_path / "job.json")]) == 0
    return [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("setting", [{"precision": "fp32"}, {"precision": "bf16"}, {"matmul": "onednn"}], ids=["fp32", "bf16", "onednn"])
def test_same_seed_one_thread_gives_the_same_run(tmp_path, setting):
    runs = [worker_run(tmp_path / name, seed, **setting) for name, seed in (("a", 1), ("b", 1), ("c", 2))]
    episodes = [[(e["step"], e["env_return"]) for e in run if e["event"] == "episode"] for run in runs]
    shas = [run[-1]["summary"]["policy_sha256"] for run in runs]
    assert episodes[0] and episodes[0] == episodes[1] and shas[0] == shas[1]
    assert episodes[0] != episodes[2] and shas[0] != shas[2]
    assert runs[0][-1]["summary"]["gradient_updates"] == 200
    assert runs[0][-1]["summary"]["sac"]["backend"] == "lean"


# --- every method, tiny, on the lean backend ----------------------------------


def lean_spec(name: str, run_dir, collect_artifacts) -> dict:
    """The golden run's job (its fixes-off settings included, so its
    schedule is the pinned one) with `backend: lean` in its SAC settings."""
    spec = job_spec(name, run_dir, collect_artifacts)
    params = spec["params"]
    params["sac"]["backend"] = "lean"
    return spec


def shape(observed: dict) -> dict:
    """What does not depend on the backend: when episodes end and how
    long they are, when feedback is asked and how much, how many updates."""
    keys = ("steps", "episodes", "gradient_updates", "feedback", "queries", "reward_updates")
    return {
        "episodes": [(e[0], e[3], e[4]) for e in observed["episodes"]],
        "queries": [(q[0], q[1]) for q in observed["queries"]],
        "summary": {k: v for k, v in observed["summary"].items() if k in keys},
    }


@pytest.fixture(scope="module")
def lean_collect(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("lean") / "collect"
    return run_dir, run_worker(lean_spec("collect", run_dir, None), run_dir)


@pytest.mark.parametrize("name", list(GOLDEN_JOBS))
def test_every_method_runs_on_the_lean_backend(name, lean_collect, tmp_path):
    collect_dir, collect_events = lean_collect
    pinned = golden_runs_for_shape()[name]["observed"]
    if name == "collect":
        events = collect_events
    else:
        events = run_worker(lean_spec(name, tmp_path, collect_dir / "artifacts"), tmp_path)
    got = observed(events)
    # The SB3 golden run's schedule, episode for episode, with other returns.
    assert shape(got) == shape(pinned)
    assert got["episodes"] != pinned["episodes"]
    assert got["summary"]["gradient_updates"] > 0
