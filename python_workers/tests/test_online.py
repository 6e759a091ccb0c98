"""The online components one by one: state entropy, the replay buffer's
relabelling and hybrid sampling, query selectors on hand-made ensembles,
the teachers' label statistics, pseudo-labels, crops, dynamic classes and
the feedback schedule."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from sweep_workers.learners import Crops, PreferenceLearner, TrainParams, window_sums
from sweep_workers.methods.r4_online import RankingLearner
from sweep_workers.methods.surf import SemiSupervised, SurfLearner
from sweep_workers.online import Reservoir, Schedule, ScheduleParams
from sweep_workers.replay import OnlineReplayBuffer, StateEntropy
from sweep_workers.reward_models import RewardMLP
from sweep_workers.segments import Episode, Windows, gather, pair_scores, select_segments, stratified
from sweep_workers.teachers import PreferenceTeacher, PreferenceTeacherParams, RatingTeacher, RatingTeacherParams


class Feature(torch.nn.Module):
    """A hand-made reward member: r̂(x) = w · x[..., 0]."""

    def __init__(self, w: float):
        super().__init__()
        self.w = w
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, x):
        return self.w * x[..., 0] + 0 * self.dummy


def episode(values, dim=3) -> Episode:
    values = np.asarray(values, dtype=np.float32)
    obs_act = np.zeros((len(values), dim), dtype=np.float32)
    obs_act[:, 0] = values
    return Episode(obs_act, values.copy())


# --- state entropy -----------------------------------------------------------


def test_entropy_is_the_kth_neighbour_distance_on_a_line():
    points = torch.arange(6, dtype=torch.float32)[:, None]  # 0, 1, ..., 5
    assert StateEntropy(k=1).distances(points, points).tolist() == [1, 1, 1, 1, 1, 1]
    # k = 2: the second-nearest other point; the ends must reach two steps.
    assert StateEntropy(k=2).distances(points, points).tolist() == [2, 1, 1, 1, 1, 2]
    # Chunked distances agree with one block.
    assert StateEntropy(k=2, chunk=4).distances(points, points).tolist() == [2, 1, 1, 1, 1, 2]


def test_entropy_reward_is_scaled_by_the_running_std():
    entropy = StateEntropy(k=1)
    cloud = torch.tensor([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    d = entropy.distances(cloud, cloud)  # 1, 4.472..., 1
    reward = entropy.reward(cloud, cloud)
    assert torch.allclose(reward, d / d.std(unbiased=False))


# --- replay buffer -----------------------------------------------------------


def filled_buffer(n=1000, size=2000) -> OnlineReplayBuffer:
    obs_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    buffer = OnlineReplayBuffer(size, obs_space, act_space, device="cpu")
    for i in range(n):
        obs = np.array([[i, 2 * i]], dtype=np.float32)
        buffer.add(obs, obs + 1, np.array([[0.5]]), np.array([float(i)]), np.array([False]), [{}])
    return buffer


def test_relabel_rewrites_every_stored_reward():
    buffer = filled_buffer(1000)
    assert buffer.relabel(lambda x: x.sum(1), chunk=300) == 1000
    i = np.arange(1000)
    assert np.allclose(buffer.rewards[:1000, 0], 3 * i + 0.5)
    assert (buffer.rewards[1000:] == 0).all()


def test_rescaling_gives_the_stored_rewards_unit_sd_and_returns_the_factor():
    buffer = filled_buffer(1000)
    buffer.relabel(lambda x: x.sum(1))
    factor = buffer.rescale_to_unit_sd()
    # 3i + 0.5 for i < 1000 has SD 3 × sqrt((1000² − 1) / 12) (NumPy's ddof = 0).
    assert factor == pytest.approx(1 / (3 * math.sqrt((1000**2 - 1) / 12)))
    assert buffer.rewards[:1000, 0].std() == pytest.approx(1.0, rel=1e-5)
    assert np.allclose(buffer.rewards[:1000, 0], (3 * np.arange(1000) + 0.5) * factor)
    assert (buffer.rewards[1000:] == 0).all()


def test_rescaling_leaves_equal_rewards_as_they_are():
    buffer = filled_buffer(10)
    buffer.relabel(lambda x: torch.full((x.shape[0],), 2.0))
    assert buffer.rescale_to_unit_sd() == 1.0
    assert (buffer.rewards[:10, 0] == 2.0).all()


def test_hybrid_sampling_draws_its_share_from_the_newest():
    np.random.seed(0)
    buffer = filled_buffer(1000)
    buffer.recent_fraction, buffer.recent_size = 0.5, 100
    rewards = torch.cat([buffer.sample(200).rewards[:, 0] for _ in range(50)])
    newest = (rewards >= 900).float().mean().item()
    # Half by construction, plus the uniform half's 10% that falls there.
    assert newest == pytest.approx(0.55, abs=0.02)
    per_batch = buffer.sample(200).rewards[:, 0]
    assert (per_batch[100:] >= 900).all()


def test_intrinsic_reward_replaces_the_stored_one_in_samples():
    buffer = filled_buffer(50)
    buffer.intrinsic = StateEntropy(k=1)
    batch = buffer.sample(20)
    # Stored states are (i, 2i): every state's nearest other state is √5
    # away, so all samples get the same positive reward (0 would mean the
    # state's distance to itself was taken).
    assert torch.all(batch.rewards > 0)
    assert torch.allclose(batch.rewards, batch.rewards[0])


# --- query selectors ---------------------------------------------------------


def test_disagreement_picks_the_pairs_members_disagree_on_most():
    # Two members with opposite signs: they disagree most where |R1 - R2| is largest.
    r1 = torch.tensor([[0.0, 1.0, 5.0, 2.0], [0.0, -1.0, -5.0, -2.0]])
    r2 = torch.zeros(2, 4)
    assert torch.argsort(pair_scores("disagreement", r1, r2), descending=True)[:2].tolist() == [2, 3]


def test_entropy_picks_the_pairs_closest_to_a_coin_flip():
    r1 = torch.tensor([[0.1, 3.0, -2.0, 0.0], [0.3, 2.0, -1.0, 0.05]])
    r2 = torch.zeros(2, 4)
    assert torch.argsort(pair_scores("entropy", r1, r2), descending=True)[:2].tolist() == [3, 0]


def test_segment_disagreement_picks_the_highest_spread():
    pool = [episode(np.full(20, v)) for v in (0.0, 1.0, 3.0)]
    members = [Feature(1.0), Feature(-1.0)]
    w = select_segments("disagreement", pool, members, 2, 5, np.random.default_rng(0), candidates=10)
    # Spread grows with |x0|: the windows come from the episodes with 3 (and 1 if 3 was drawn once).
    assert 2 in w.episode.tolist() and 0 not in w.episode.tolist()


def test_stratified_takes_a_third_from_the_top_thirty_percent_without_repeats():
    pool = [episode(np.full(30, float(i))) for i in range(10)]
    w = stratified(pool, [Feature(1.0)], 9, 10, np.random.default_rng(1), best_window=0.0)
    top, rest = w.episode[:3], w.episode[3:]
    assert sorted(top.tolist()) == [7, 8, 9]
    assert len(set(rest.tolist())) == 6 and max(rest) < 7
    assert all(0 <= s <= 20 for s in w.start)


def test_stratified_best_window_is_the_highest_predicted_sum():
    values = np.zeros(40)
    values[25:30] = 1.0  # the bump; a 5-step window starting at 25 covers it
    pool = [episode(values)] * 3
    w = stratified(pool, [Feature(1.0)], 3, 5, np.random.default_rng(0), best_window=1.0)
    assert w.start.tolist() == [25, 25, 25]
    values = np.zeros(40)
    values[:5] = 1.0  # start 0, which the reference code's search never considers
    w = stratified([episode(values)] * 3, [Feature(1.0)], 3, 5, np.random.default_rng(0), best_window=1.0)
    assert w.start.tolist() == [0, 0, 0]


def test_gather_returns_the_windows_steps_and_rewards():
    pool = [episode(np.arange(10)), episode(np.arange(100, 110))]
    segments, rewards = gather(pool, Windows(np.array([1, 0]), np.array([2, 5])), 3)
    assert segments.shape == (2, 3, 3)
    assert rewards.tolist() == [[102, 103, 104], [5, 6, 7]]


# --- teachers ----------------------------------------------------------------


def pairs(n=20_000, h=10, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((n, h)), rng.random((n, h))


def test_oracle_prefers_the_higher_return():
    r1, r2 = pairs(1000)
    keep, labels = PreferenceTeacher(PreferenceTeacherParams()).label(r1, r2, np.random.default_rng(0))
    assert keep.all()
    assert (labels == (r1.sum(1) > r2.sum(1))).all()


def test_mistake_teacher_flips_about_its_rate():
    r1, r2 = pairs()
    teacher = PreferenceTeacher(PreferenceTeacherParams(eps_mistake=0.1))
    _, labels = teacher.label(r1, r2, np.random.default_rng(0))
    wrong = (labels != (r1.sum(1) > r2.sum(1))).mean()
    assert wrong == pytest.approx(0.1, abs=0.01)


def test_noisy_teacher_follows_the_boltzmann_probability():
    r1, r2 = pairs()
    _, labels = PreferenceTeacher(PreferenceTeacherParams(beta=1.0)).label(r1, r2, np.random.default_rng(0))
    p_first = 1 / (1 + np.exp(-(r1.sum(1) - r2.sum(1))))
    # Binned calibration: where P(first) ≈ q, the share labelled "first" ≈ q.
    for lo in (0.2, 0.4, 0.6):
        inside = (p_first >= lo) & (p_first < lo + 0.2)
        assert labels[inside].mean() == pytest.approx(p_first[inside].mean(), abs=0.03)


def test_skip_and_equal_use_the_margin_of_recent_returns():
    teacher = PreferenceTeacher(PreferenceTeacherParams(eps_skip=0.5, eps_equal=0.2))
    teacher.set_margin([100.0, 300.0], episode_length=1000, segment_length=10)  # margin 2.0
    r1 = np.array([[0.05] * 10, [0.3] * 10, [0.3] * 10])  # sums 0.5, 3.0, 3.0
    r2 = np.array([[0.04] * 10, [0.29] * 10, [0.1] * 10])  # sums 0.4, 2.9, 1.0
    keep, labels = teacher.label(r1, r2, np.random.default_rng(0))
    assert keep.tolist() == [False, True, True]  # max sum 0.5 <= 0.5 × 2.0
    assert labels[1:].tolist() == [0.5, 1.0]  # |3.0 - 2.9| < 0.2 × 2.0


def test_myopic_teacher_weighs_recent_steps_more():
    early = np.array([[1.0, 1.0, 0.0, 0.0]])  # sum 2, early
    late = np.array([[0.0, 0.0, 0.9, 0.9]])  # sum 1.8, late
    rational = PreferenceTeacher(PreferenceTeacherParams()).label(early, late, np.random.default_rng(0))[1]
    myopic = PreferenceTeacher(PreferenceTeacherParams(gamma=0.5)).label(early, late, np.random.default_rng(0))[1]
    assert rational.tolist() == [1.0] and myopic.tolist() == [0.0]


WALKER = RatingTeacherParams(
    start_edges=[0, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000],
    end_edges=[0, 30, 60, 100, 200, 300, 400, 500, 600, 800, 1000],
)


def segment_with_return(scaled: float, h: int = 50) -> np.ndarray:
    """A (1, h) reward row whose sum × 1000 / h is `scaled`."""
    return np.full((1, h), scaled * h / 1000 / h)


def test_rating_classes_merge_after_forty_ratings():
    teacher = RatingTeacher(WALKER)
    rows = np.concatenate([segment_with_return(v) for v in [5, 25, 55, 70, 90, 120, 999] * 6][:40])
    classes, remap = teacher.rate(rows, 1000)
    assert remap is None and teacher.n_classes == 16
    assert classes[:7].tolist() == [0, 2, 5, 6, 7, 8, 15]
    classes, remap = teacher.rate(segment_with_return(25), 1000)
    assert teacher.n_classes == 10 and classes.tolist() == [0]
    # Fine [0,10), [10,20), [20,30) -> coarse [0,30); [50,60) -> [30,60); [60,80), [80,100) -> [60,100).
    assert remap[[0, 1, 2, 5, 6, 7, 8, 15]].tolist() == [0, 0, 0, 1, 2, 2, 3, 9]


def test_a_return_above_the_edges_opens_a_class():
    teacher = RatingTeacher(RatingTeacherParams(start_edges=[0, 100, 200]))
    classes, remap = teacher.rate(np.concatenate([segment_with_return(50), segment_with_return(450)]), 1000)
    assert teacher.edges == [0, 100, 200, 300, 400, 500]
    assert classes.tolist() == [0, 4] and remap.tolist() == [0, 1]
    classes, remap = teacher.rate(segment_with_return(-50), 1000)
    assert teacher.edges[0] == -100 and classes.tolist() == [0]
    assert remap.tolist() == [1, 2, 3, 4, 5]  # every old class moves up one


def test_without_extension_out_of_range_segments_are_not_rated():
    teacher = RatingTeacher(RatingTeacherParams(start_edges=[0, 100, 200], extend=False))
    classes, _ = teacher.rate(np.concatenate([segment_with_return(50), segment_with_return(450)]), 1000)
    assert classes.tolist() == [0, -1] and teacher.rated == 1


def test_end_edges_must_merge_start_classes():
    with pytest.raises(ValueError, match="every end edge"):
        RatingTeacher(RatingTeacherParams(start_edges=[0, 10, 20], end_edges=[0, 15, 20]))


# --- learners: pseudo-labels, crops, stacks -----------------------------------


def test_pseudo_labels_only_where_confident():
    learner = SurfLearner([Feature(1.0)], TrainParams(), length=4, semi=SemiSupervised(threshold=0.9))
    # Central windows of length 4 with x0 summing to d1 vs 0.
    d = torch.tensor([0.5, 2.0, 3.0, -3.0])
    first = torch.zeros(4, 4, 3)
    first[:, :, 0] = d[:, None] / 4
    second = torch.zeros(4, 4, 3)
    confident, pseudo = learner.pseudo_labels(learner.members[0], first, second)
    # σ(0.5) = 0.62, σ(2) = 0.88 < 0.9, σ(3) = 0.95.
    assert confident.tolist() == [False, False, True, True]
    assert pseudo[2:].tolist() == [1.0, 0.0]


def test_crops_stay_inside_the_stored_segment():
    crops = Crops(45, 55)
    start, _, length = crops.draw(5000, 60, torch.Generator().manual_seed(0))
    assert length.min() == 45 and length.max() == 55
    assert (start >= 0).all() and (start + length <= 60).all()
    # Each start is uniform over what fits: the last possible start occurs.
    assert int((start + length == 60).sum()) > 0


def test_window_sums_sum_exactly_the_window():
    segments = torch.zeros(2, 6, 3)
    segments[:, :, 0] = torch.arange(6.0)
    sums = window_sums(Feature(1.0), segments, torch.tensor([1, 3]), torch.tensor([2, 3]))
    assert sums.tolist() == [1 + 2, 3 + 4 + 5]


def test_preference_training_learns_a_separable_preference():
    torch.manual_seed(0)
    member = RewardMLP(3, [16])
    learner = PreferenceLearner([member], TrainParams(learning_rate=3e-3, epochs=200, batch=32, stop_accuracy=0.97), length=5)
    rng = np.random.default_rng(0)
    first = torch.from_numpy(rng.normal(size=(64, 5, 3)).astype(np.float32))
    second = torch.from_numpy(rng.normal(size=(64, 5, 3)).astype(np.float32))
    labels = (first[:, :, 0].sum(1) > second[:, :, 0].sum(1)).float().numpy()
    learner.add(first, second, labels)
    out = learner.train()
    assert out["gradient_steps"] < 200 * 2  # stopped early, above 97% accuracy
    with torch.no_grad():
        agree = ((member(first).sum(1) > member(second).sum(1)).float().numpy() == labels).mean()
    assert agree > 0.95


def test_r4_stacks_hold_one_segment_per_present_class():
    learner = RankingLearner([Feature(1.0)], TrainParams(batch=16), max_steps=100, budget=40)
    learner.add(torch.zeros(6, 4, 3), np.array([0, 0, 2, 2, 2, 5]))
    idx, classes = learner.stacks(16)
    assert idx.shape == (16, 3) and classes[0].tolist() == [0.0, 2.0, 5.0]
    assert set(learner.classes[idx[:, 1]].tolist()) == {2}


def optimizer_steps(learner) -> int:
    """Trains once; how many Adam steps the update took."""
    count = 0
    original = learner._step

    def counted(loss):
        nonlocal count
        count += 1
        original(loss)

    learner._step = counted
    reported = learner.train()["gradient_steps"]
    assert reported == count
    return count


def test_r4_updates_grow_with_the_feedback_held():
    # 1000 steps once the whole budget of 40 ratings is held: 6 ratings
    # give 150 steps, 20 give 500, 40 give 1000.
    learner = RankingLearner([RewardMLP(3, [4])], TrainParams(batch=4), max_steps=1000, budget=40)
    learner.add(torch.randn(1, 4, 3), np.array([0]))
    assert optimizer_steps(learner) == 0  # one class: nothing to rank
    learner.add(torch.randn(5, 4, 3), np.array([1, 0, 1, 2, 2]))
    assert optimizer_steps(learner) == 150
    learner.add(torch.randn(14, 4, 3), np.arange(14) % 3)
    assert optimizer_steps(learner) == 500
    learner.add(torch.randn(20, 4, 3), np.arange(20) % 3)
    assert optimizer_steps(learner) == 1000


def test_preference_updates_count_passes_or_samples():
    # 10 pairs in batches of 4, 3 epochs: 3 passes of 3 steps (B-Pref), or
    # 30 pairs drawn in 8 steps (SURF, QPA).
    for counting, steps in (("passes", 9), ("samples", 8)):
        learner = PreferenceLearner([RewardMLP(3, [4])], TrainParams(epochs=3, batch=4, counting=counting, stop_accuracy=2.0), length=5)
        learner.add(torch.randn(10, 5, 3), torch.randn(10, 5, 3), np.ones(10))
        assert optimizer_steps(learner) == steps


def test_remap_relabels_held_ratings():
    learner = RankingLearner([Feature(1.0)], TrainParams(), max_steps=10, budget=10)
    learner.add(torch.zeros(3, 4, 3), np.array([0, 3, 5]))
    learner.remap(np.array([0, 0, 1, 1, 2, 2]))
    assert learner.classes.tolist() == [0, 1, 2]


# --- schedule and budget -----------------------------------------------------


def run_schedule(p: ScheduleParams, start: int, steps: int, episode: int = 1000) -> list[tuple[int, int]]:
    schedule, used, asked = Schedule(p, start), 0, []
    for step in range(episode, steps + 1, episode):
        if schedule.due(step, used):
            n = schedule.size(used)
            used += n
            schedule.advance(step)
            asked.append((step, n))
    return asked


def test_dynamic_schedule_matches_the_reference_query_steps():
    asked = run_schedule(ScheduleParams(kind="dynamic", per_query=10, budget=100), 0, 1_000_000)
    assert [s for s, _ in asked] == [10_000, 20_000, 40_000, 70_000, 100_000, 130_000, 170_000, 210_000, 250_000, 300_000]
    assert sum(n for _, n in asked) == 100


def test_uniform_schedule_clips_the_last_query_to_the_budget():
    p = ScheduleParams(kind="uniform", interval=20_000, per_query=30, budget=100)
    asked = run_schedule(p, 10_000, 1_000_000)
    assert asked == [(10_000, 30), (30_000, 30), (50_000, 30), (70_000, 10)]


def test_reservoir_keeps_a_uniform_sample():
    counts = np.zeros(100)
    for seed in range(300):
        r = Reservoir(10, np.random.default_rng(seed))
        for i in range(100):
            r.offer(i)
        for i in r.items:
            counts[i] += 1
    # Each of 100 items is kept with probability 0.1: 30 times in 300.
    assert counts.min() > 12 and counts.max() < 52
    assert math.isclose(counts.sum(), 3000)
