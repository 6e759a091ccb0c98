"""The offline pipeline shared by R4 and RbRL (paper, "Offline Feedback
Experiments"): rate the collected dataset, learn a reward model, then
train SAC on an unseen environment seed with the learned reward in place
of the true one, and score how well the learned reward ranks trajectories.

Each method supplies only how it samples a batch and its loss
(`methods/r4.py`, `methods/rbrl.py`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Annotated, Callable, Literal, Protocol

import numpy as np
import torch
from scipy.stats import kendalltau

from . import datasets
from .envs import make_env
from .params import Count, Fraction, NonNegative, Positive, Range, Steps
from .protocol import BadSpec, Events, Job
from .losses import l2_penalty
from .raters import PAPER_BINS, RatedSet, add_label_noise, balanced_sample, classify, edge_members, equal_width_edges
from .reward_models import Scaled, make_reward_model
from .checkpoint import run_sac
from .sac import SacParams, describe
from .sac_backend import EpisodeLog, make_backend, monitored
from .wrappers import LearnedReward


@dataclass
class RaterParams:
    """Where the ratings come from: a simulated rater on the collected
    dataset, or a human-ratings folder in the released format."""

    source: Literal["simulated", "human"] = "simulated"
    """`simulated` (rate the `collect` dataset) or `human` (read `human_root`)."""
    human_root: str = ""
    """Folder holding `<Env_name>_Human/` folders (e.g. `Reacher_Human/`)."""
    participant: int = 1
    """Which annotator's ratings to learn from (`pX_*.pkl`)."""

    bins: Literal["paper", "equal"] = "paper"
    """`paper`: the paper's return edges for the env; `equal`: `n_classes` equal-width classes."""
    n_classes: Annotated[int, Range(min=2)] = 4
    """Classes when `bins: equal`."""
    span: Literal["paper", "data"] = "paper"
    """Range the equal-width classes cover: `paper` (the paper's outer edges) or `data` (the dataset's returns)."""
    trajectories: Count = 1000
    """Rated trajectories, spread evenly over the classes (oversampled where short)."""
    noise: Fraction = 0.0
    """Fraction of labels moved to a neighbouring class."""
    noise_kind: Literal["reassign", "swap"] = "reassign"
    """How `noise` moves labels: `reassign` each chosen label to class ±1
    (the paper); `swap` members of adjacent classes (the reference code)."""
    edges: Literal["half_open", "inclusive"] = "half_open"
    """`half_open`: b[k] ≤ G < b[k+1] (the paper); `inclusive`: b[k] ≤ G ≤
    b[k+1], a return on a shared edge in both classes (the reference code)."""
    imbalance: Annotated[float, Range(min=0, max=1, max_open=True)] = 0.0
    """If > 0, the fraction of rated trajectories in the lowest class (below 1: the others keep some)."""


@dataclass
class RewardParams:
    """Reward-model training."""

    model: Literal["medium", "large", "bpref"] = "large"
    """`medium` (1 hidden layer of 10) or `large` (1 of 100)."""
    tanh_output: bool = False
    members: Count = 1
    """Ensemble size; each member draws its own batches, r̂ is their mean."""
    updates: Steps = 1000
    """Gradient updates of the reward model."""
    batch: Count = 64
    """B: stacks per update (R4); RbRL rates B·K trajectories per update, the same data."""
    learning_rate: Positive = 3e-4
    discounted: bool = True
    """Rank discounted predicted returns (the paper); the reference code sums undiscounted."""
    gamma: Fraction = 0.99
    l2: NonNegative = 0.0
    """β of the L2 term."""
    l2_form: Literal["returns", "params"] = "returns"
    """`returns`: β·mean(Ĝ²) (the paper); `params`: β·Σ‖θ‖ (the reference code)."""
    ood: NonNegative = 0.0
    """Weight w of the out-of-distribution term w·(mean r̂ on uniform random
    (s, a) − mean r̂ on the batch's steps): it lowers r̂ where the data is
    not, so a policy gains nothing by leaving it. The random points fill the
    box of the dataset's per-dimension ranges (the reference code, which
    uses it for LunarLander and HungryThirsty only, takes the env's bounds
    with w = 0.1; MuJoCo observations are unbounded). The term is linear in
    r̂, so without `tanh_output` nothing stops r̂ off the data from falling
    without bound (on Reacher it did, and ranking got worse)."""
    ood_samples: Count = 1024
    """Random (s, a) per update for the OOD term."""
    normalize: bool = True
    """SAC sees r̂ divided by its standard deviation over the dataset's steps.
    Ranking losses fix r̂ only up to scale, and a reward whose per-step spread
    is small against SAC's entropy bonus barely moves a short run's policy.
    A positive factor changes no ranking (TAC) and no optimal policy. Our
    choice: the paper is silent and the reference code uses the raw r̂,
    which its 5,000-episode SAC runs tolerate (`false` there)."""


class PipelineParams(Protocol):
    """The fields of an offline method's parameters the pipeline reads;
    each method's dataclass (`methods/r4.py`, `rbrl.py`) declares them
    itself: `rater` (`RaterParams`), `reward` (`RewardParams`), `sac`
    (`SacParams`), and `eval_seed_offset`: SAC runs on env/agent seed
    `seed + eval_seed_offset`, unseen by the dataset."""

    rater: RaterParams
    reward: RewardParams
    sac: SacParams
    eval_seed_offset: int


def rate(job: Job, data: datasets.Dataset, p: RaterParams, rng: np.random.Generator) -> tuple[RatedSet, list[float]]:
    if p.bins == "paper":
        if job.env not in PAPER_BINS:
            raise BadSpec(f"no paper bins for {job.env!r}; use rater.bins: equal")
        edges = PAPER_BINS[job.env]
    elif p.bins == "equal":
        paper = PAPER_BINS.get(job.env)
        if p.span == "paper" and paper:
            lo, hi = paper[0], paper[-1]
        elif p.span in ("paper", "data"):
            lo, hi = float(data.returns.min()), float(data.returns.max())
        else:
            raise BadSpec(f"params.rater.span: {p.span!r}; use paper or data")
        edges = equal_width_edges(lo, hi, p.n_classes)
    else:
        raise BadSpec(f"params.rater.bins: {p.bins!r}; use paper or equal")
    if p.edges == "half_open":
        index, classes = None, classify(data.returns, edges)
    elif p.edges == "inclusive":
        index, classes = edge_members(data.returns, edges)
    else:
        raise BadSpec(f"params.rater.edges: {p.edges!r}; use half_open or inclusive")
    rated = balanced_sample(classes, len(edges) - 1, p.trajectories, rng, p.imbalance or None, index)
    if p.noise:
        rated = add_label_noise(rated, p.noise, rng, p.noise_kind)
    return rated, edges


Batch = Callable[[RatedSet, int, np.random.Generator], tuple[np.ndarray, torch.Tensor]]
Loss = Callable[[torch.Tensor, torch.Tensor, int], torch.Tensor]  # (predicted returns, labels, number of classes)


def learn_reward(
    events: Events, data: datasets.Dataset, rated: RatedSet, p: RewardParams, sample: Batch, loss_fn: Loss, rng
) -> torch.nn.Module:
    """`p.updates` Adam steps on `loss_fn(predicted returns, labels, classes)`.

    Ensemble members share one Adam but not their losses' terms, so each
    is trained as if alone, on batches of its own."""
    if p.l2_form not in ("returns", "params"):
        raise BadSpec(f"params.reward.l2_form: {p.l2_form!r}; use returns or params")
    if p.members < 1:
        raise BadSpec(f"params.reward.members: {p.members}; use at least 1")
    model = make_reward_model(data.obs_act.shape[1], p.model, members=p.members, tanh_output=p.tanh_output)
    members = list(model.members) if p.members > 1 else [model]
    opt = torch.optim.Adam(model.parameters(), lr=p.learning_rate)
    gamma = p.gamma if p.discounted else None
    low, high = data.obs_act.min(0).values, data.obs_act.max(0).values
    noise = torch.Generator().manual_seed(int(rng.integers(2**63)))
    for update in range(1, p.updates + 1):
        loss = torch.zeros(())
        for member in members:
            episodes, labels = sample(rated, p.batch, rng)
            pred = datasets.predicted_returns(member, data, episodes.reshape(-1), gamma).reshape(labels.shape)
            loss = loss + loss_fn(pred, labels, rated.n_classes)
            if p.ood:
                steps, _, _ = data.steps_of(episodes.reshape(-1))
                box = low + (high - low) * torch.rand(p.ood_samples, len(low), generator=noise)
                loss = loss + p.ood * (member(box).mean() - member(data.obs_act[steps]).mean())
            if p.l2:
                loss = loss + l2_penalty(member, pred, p.l2, p.l2_form)
        loss = loss / len(members)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if update % 50 == 0 or update == p.updates:
            events.metric("reward_loss", float(loss.detach()), step=update)
        events.progress(update, p.updates + 1)
    return model


def tac(true: np.ndarray, learned: np.ndarray) -> float | None:
    """Kendall's τ-b between true and learned returns (the R4 code's TAC)."""
    if len(true) < 2:
        return None
    value = kendalltau(true, learned).statistic
    return None if np.isnan(value) else float(value)


HUMAN_FOLDERS = {"reacher": "Reacher_Human", "hopper": "Hopper_Human"}


def human_ratings(job: Job, p: RaterParams, rng: np.random.Generator) -> tuple[datasets.Dataset, RatedSet]:
    """One annotator's rated trajectories as a dataset, and the rated set
    both methods learn from: `trajectories // K` of each of the annotator's
    K classes, oversampled where a class is short, as the reference does
    (R4 `main.py:81-119`: `t_per_bin = num_trajectories // n_labels`); the
    paper's human study "followed the offline feedback setting"
    (r4-paper.tex:421), whose classes are balanced too. Without it RbRL
    would learn from the annotator's own class imbalance while R4's stacks
    are balanced by construction."""
    from .human import load_human

    if job.env not in HUMAN_FOLDERS:
        raise BadSpec(f"no human ratings for {job.env!r}; the released data has {', '.join(HUMAN_FOLDERS)}")
    if not p.human_root:
        raise BadSpec("params.rater.human_root: give the folder holding Reacher_Human/ and Hopper_Human/")
    folder = (job.run_dir / p.human_root / HUMAN_FOLDERS[job.env]).resolve()
    annotators = {a.participant: a for a in load_human(folder)}
    if p.participant not in annotators:
        raise BadSpec(f"{folder}: no participant p{p.participant}; found {sorted(annotators)}")
    a = annotators[p.participant]
    lengths = np.array([len(t) for t in a.trajectories])
    data = datasets.Dataset(
        obs_act=torch.from_numpy(np.concatenate(a.trajectories).astype(np.float32)),
        offsets=np.concatenate([[0], np.cumsum(lengths)]),
        returns=a.returns,
        discounted_returns=a.returns,
    )
    per_class = p.trajectories // a.n_classes if a.n_classes else 0
    if per_class < 1:
        raise BadSpec(f"params.rater.trajectories: {p.trajectories}; give at least one per class ({a.n_classes})")
    return data, balanced_sample(a.classes, a.n_classes, per_class * a.n_classes, rng)


def run(job: Job, events: Events, params: PipelineParams, sample: Batch, loss_fn: Loss) -> dict:
    """Rates, learns the reward, then trains SAC on it; a resumed run
    continues SAC from its checkpoint, which holds the reward model."""

    def build() -> dict:
        model, info = rate_and_learn_reward(job, events, params, sample, loss_fn)
        env = LearnedReward(monitored(make_env(job.env)), model)
        sac = make_backend(env, params.sac, seed=job.seed + params.eval_seed_offset, device=job.device)
        logger = EpisodeLog(events, params.sac.total_steps, params.sac.total_episodes)
        return {"sac": sac, "loop": logger, "reward_model": model, "info": info}

    state = run_sac(job, events, build, params.sac.total_steps, params.sac.checkpoint_seconds)
    sac, logger, model, info = state["sac"], state["loop"], state["reward_model"], state["info"]
    true, learned = np.array(logger.returns), np.array(logger.learned_returns)
    np.savez_compressed(job.artifacts / "tac_pairs.npz", env_return=true, learned_return=learned)
    torch.save(model.state_dict(), job.artifacts / "reward_model.pt")
    tac_policy = tac(true, learned)
    if tac_policy is not None:
        events.metric("tac", tac_policy)
    last = true[-10:]
    seconds = state["seconds"]
    return {
        "tac": tac_policy,
        **info,
        "episodes": int(len(true)),
        "mean_return_last_10": float(last.mean()) if len(last) else None,
        "steps_per_second": sac.steps / seconds if seconds > 0 else None,
        "gradient_updates": sac.gradient_updates,
        "policy_sha256": sac.parameters_sha256(),
        "params": {"rater": asdict(params.rater), "reward": asdict(params.reward), "sac": describe(params.sac)},
    }


def rate_and_learn_reward(
    job: Job, events: Events, params: PipelineParams, sample: Batch, loss_fn: Loss
) -> tuple[torch.nn.Module, dict]:
    """The learned reward SAC trains on, scaled if `reward.normalize`, and the summary's facts about it."""
    rng = np.random.default_rng(job.seed)
    if params.rater.source == "human":
        data, rated = human_ratings(job, params.rater, rng)
        edges: list[float] = []
    elif params.rater.source == "simulated":
        needed = job.needed_artifacts("collect")
        if len(needed) != 1:
            raise BadSpec(f"the train stage needs exactly one collect job of its env, got {len(needed)}")
        data = datasets.load(needed[0])
        rated, edges = rate(job, data, params.rater, rng)
    else:
        raise BadSpec(f"params.rater.source: {params.rater.source!r}; use simulated or human")
    reward_started = time.monotonic()
    model = learn_reward(events, data, rated, params.reward, sample, loss_fn, rng)
    reward_seconds = time.monotonic() - reward_started

    with torch.no_grad():
        on_dataset = datasets.predicted_returns(model, data, np.arange(data.n_episodes), None).numpy()
    tac_dataset = tac(data.returns, on_dataset)
    events.metric("tac_dataset", tac_dataset if tac_dataset is not None else 0.0)
    scale = 1.0
    if params.reward.normalize:
        with torch.no_grad():
            spread = float(model(data.obs_act).std())
        scale = 1.0 / spread if spread > 0 else 1.0
        model = Scaled(model, scale)
    return model, {
        "tac_dataset": tac_dataset,
        "bins": edges,
        "rated": int(len(rated.indices)),
        "classes": int(rated.n_classes),
        "reward_seconds": reward_seconds,
        "reward_scale": scale,
    }
