"""Rater binning, balancing, noise rates, and the human-ratings format."""

import pickle

import numpy as np
import pytest

from sweep_workers.human import load_human, write_synthetic_annotators
from sweep_workers.raters import (
    PAPER_BINS,
    add_label_noise,
    balanced_sample,
    classify,
    equal_width_edges,
    stacks,
)


def test_paper_bins_are_half_open_with_the_top_edge_closed():
    edges = PAPER_BINS["reacher"]  # [-100, -40, -25, -10, 0]
    got = classify(np.array([-100, -40.1, -40, -39.9, -25, -10, -5, 0, 0.1, -100.1]), edges)
    assert got.tolist() == [0, 0, 1, 1, 2, 3, 3, 3, -1, -1]
    assert len(PAPER_BINS["half_cheetah"]) - 1 == 6


def test_equal_width_edges():
    assert equal_width_edges(0, 10, 5) == [0, 2, 4, 6, 8, 10]
    with pytest.raises(ValueError):
        equal_width_edges(1, 1, 3)


def test_balanced_sample_has_equal_classes_and_oversamples_short_ones():
    rng = np.random.default_rng(0)
    classes = np.array([0] * 50 + [1] * 3 + [2] * 20)
    rated = balanced_sample(classes, 3, total=30, rng=rng)
    counts = np.bincount(rated.classes, minlength=3)
    assert counts.tolist() == [10, 10, 10]
    # Class 1 had 3 trajectories: sampled with replacement.
    assert set(rated.by_class()[1]) <= {50, 51, 52}
    # Every index points at a trajectory of the class it is labelled as.
    assert np.all(classes[rated.indices] == rated.classes)


def test_imbalance_gives_the_first_class_its_fraction():
    rng = np.random.default_rng(1)
    classes = np.repeat(np.arange(4), 100)
    rated = balanced_sample(classes, 4, total=100, rng=rng, imbalance=0.7)
    assert np.bincount(rated.classes).tolist() == [70, 10, 10, 10]


@pytest.mark.parametrize("eta", [0.0, 0.1, 0.5, 0.8])
def test_label_noise_moves_exactly_eta_to_neighbours(eta):
    rng = np.random.default_rng(2)
    classes = np.repeat(np.arange(5), 200)
    rated = balanced_sample(classes, 5, total=1000, rng=rng)
    noisy = add_label_noise(rated, eta, rng)
    diff = noisy.classes - rated.classes
    assert np.count_nonzero(diff) == round(eta * 1000)
    assert set(np.unique(diff)) <= {-1, 0, 1}
    assert noisy.classes.min() >= 0 and noisy.classes.max() <= 4
    if eta >= 0.5:
        inner = (rated.classes > 0) & (rated.classes < 4) & (diff != 0)
        ups = np.mean(diff[inner] == 1)
        assert 0.4 < ups < 0.6, "±1 with probability ½ each"


def test_stacks_hold_one_trajectory_per_class():
    rng = np.random.default_rng(3)
    classes = np.repeat(np.arange(4), 10)
    rated = balanced_sample(classes, 4, total=40, rng=rng)
    s = stacks(rated, 64, rng)
    assert s.shape == (64, 4)
    assert np.all(classes[s] == np.arange(4))


def write_fixture(folder, participant, labels, returns, trajectories, reference_names=False):
    prefix = "trajectories_(0, 0, 1.0, 1.0)_" if reference_names else ""
    for kind, values in (("labels", labels), ("returns", returns), ("state_action_pairs", trajectories)):
        with open(folder / f"{prefix}p{participant}_{kind}.pkl", "wb") as f:
            pickle.dump(values, f)


def test_human_loader_on_hand_written_files(tmp_path):
    folder = tmp_path / "Reacher_Human"
    folder.mkdir()
    traj = [np.full((3, 12), i, dtype=np.float32) for i in range(5)]
    # Participant 1 rates on a scale from -2 to 3, skips one clip.
    write_fixture(folder, 1, [3, -2, None, 0, 3], [-3.0, -40.0, -20.0, -12.0, -4.0], traj)
    # Participant 2 uses the reference code's file names and a 1..2 scale.
    write_fixture(folder, 2, [1, 2, 2], [-30.0, -5.0, -6.0], traj[:3], reference_names=True)
    a, b = load_human(folder)
    assert a.participant == 1 and a.skipped == 1
    assert a.raw_labels == [3, -2, 0, 3]
    assert a.classes.tolist() == [2, 0, 1, 2]  # sorted order of {-2, 0, 3}
    assert a.returns.tolist() == [-3.0, -40.0, -12.0, -4.0]
    assert [t[0, 0] for t in a.trajectories] == [0, 1, 3, 4]
    assert b.classes.tolist() == [0, 1, 1] and b.n_classes == 2


def test_human_loader_rejects_misaligned_lists(tmp_path):
    write_fixture(tmp_path, 1, [1, 2], [0.0], [np.zeros((2, 2))] * 2)
    with pytest.raises(ValueError, match="not index-aligned"):
        load_human(tmp_path)


def test_synthetic_annotators_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    returns = rng.normal(-15, 9, size=400)
    trajectories = [rng.normal(size=(5, 12)).astype(np.float32) for _ in returns]
    folder = tmp_path / "Reacher_Human"
    scales = write_synthetic_annotators(folder, returns, trajectories, 6, rng)
    annotators = load_human(folder)
    assert [a.participant for a in annotators] == [1, 2, 3, 4, 5, 6]
    for a, k in zip(annotators, scales):
        assert 4 <= k <= 12, "the generator's scales have 4-12 classes"
        # What the files hold, read without the loader.
        with open(folder / f"p{a.participant}_labels.pkl", "rb") as f:
            raw = pickle.load(f)
        with open(folder / f"p{a.participant}_returns.pkl", "rb") as f:
            raw_returns = pickle.load(f)
        given = [i for i, label in enumerate(raw) if label is not None]
        assert len(raw) == 100
        assert a.skipped == 100 - len(given) and len(a.classes) == len(given)
        # Classes are the sorted ranks of the annotator's distinct labels.
        distinct = sorted({raw[i] for i in given})
        assert a.n_classes == len(distinct) <= k
        assert [distinct[c] for c in a.classes] == [raw[i] for i in given]
        assert a.returns.tolist() == [raw_returns[i] for i in given]
        # Ordinal: higher classes have higher mean returns.
        means = [a.returns[a.classes == c].mean() for c in range(a.n_classes)]
        assert np.corrcoef(np.arange(len(means)), means)[0, 1] > 0.8
    assert sum(a.skipped for a in annotators) > 0, "5% of 600 clips skipped"
    assert any(a.n_classes == k for a, k in zip(annotators, scales))
    assert len({a.n_classes for a in annotators}) > 1, "annotators use scales of their own"


def test_human_ratings_become_a_rated_dataset(tmp_path):
    from sweep_workers.offline import RaterParams, human_ratings
    from sweep_workers.protocol import BadSpec, Job

    rng = np.random.default_rng(5)
    returns = rng.normal(-15, 9, size=50)
    trajectories = [rng.normal(size=(int(rng.integers(3, 8)), 12)).astype(np.float32) for _ in returns]
    write_synthetic_annotators(tmp_path / "human" / "Reacher_Human", returns, trajectories, 2, rng, clips_per_participant=30)
    run_dir = tmp_path / "store" / "runs" / "train.reacher.r4.s0-x"
    run_dir.mkdir(parents=True)
    job = Job(path=run_dir / "job.json", id="x", experiment="t", stage="train", env="reacher", method="r4", seed=0, params={}, threads=1, device="cpu", attempt=1)
    p = RaterParams(source="human", human_root="../../../human", participant=2, trajectories=100)
    data, rated = human_ratings(job, p, np.random.default_rng(0))
    annotator = load_human(tmp_path / "human" / "Reacher_Human")[1]
    assert data.n_episodes == len(annotator.classes)
    assert rated.n_classes == annotator.n_classes
    assert data.obs_act.shape == (sum(len(t) for t in annotator.trajectories), 12)
    # Balanced as the reference and the offline setting are: 100 // K of
    # every class, whatever the annotator's own imbalance.
    assert len(set(np.bincount(annotator.classes).tolist())) > 1, "the annotator's classes are imbalanced"
    assert np.bincount(rated.classes).tolist() == [100 // rated.n_classes] * rated.n_classes
    assert np.array_equal(annotator.classes[rated.indices], rated.classes)
    with pytest.raises(BadSpec, match="no participant p9"):
        human_ratings(job, RaterParams(source="human", human_root="../../../human", participant=9), np.random.default_rng(0))
