"""`protocol: paper | reference` and the choices it selects (paper text vs
reference code), each also settable on its own."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from sweep_workers import params as params_module
from sweep_workers import schema
from sweep_workers.losses import rbrl_boundaries
from sweep_workers.protocol_choices import CHOICES, KINDS, resolve
from sweep_workers.raters import RatedSet, add_label_noise, balanced_sample, classify, edge_members
from sweep_workers.segments import Episode, stratified
from sweep_workers.teachers import PreferenceTeacher, PreferenceTeacherParams

ROOT = Path(__file__).resolve().parents[2]


def params_class(kind: str) -> type:
    key = "collect" if kind == "collect" else "train/" + kind.split("/")[0]
    return schema.params_class(key)


def get(obj, path: str):
    for key in path.split("."):
        obj = getattr(obj, key)
    return obj


def nested(path: str, value) -> dict:
    out: dict = value
    for key in reversed(path.split(".")):
        out = {key: out}
    return out


ROWS = [(c, kind, path) for c in CHOICES for kind, path in c.paths.items()]
IDS = [f"{c.name}:{kind}" for c, kind, _ in ROWS]


def test_every_job_kind_accepts_protocol():
    # `--set params.protocol=…` reaches every job of a file, so every job
    # kind's schema (what `sweep plan` checks) must take it.
    for key, fields in schema.export().items():
        assert fields["protocol"]["choices"] == ["", "paper", "reference"], key
        assert fields["protocol"]["default"] == "", key


@pytest.mark.parametrize("choice,kind,path", ROWS, ids=IDS)
def test_each_choice_is_a_typed_parameter_of_its_job_kind(choice, kind, path):
    assert kind in KINDS
    cls = params_class(kind)
    for side in (choice.paper, choice.reference):
        # The table's values pass the field's own type check.
        parsed = params_module.parse(cls, nested(path, side))
        assert get(parsed, path) == side
    assert choice.paper != choice.reference


@pytest.mark.parametrize("choice,kind,path", ROWS, ids=IDS)
def test_protocol_paper_and_reference_resolve_each_choice_to_the_table(choice, kind, path):
    cls = params_class(kind)
    for protocol, want in (("paper", choice.paper), ("reference", choice.reference)):
        given = {"protocol": protocol}
        resolved = resolve(params_module.parse(cls, given), given, kind)
        assert get(resolved, path) == want, protocol


@pytest.mark.parametrize("choice,kind,path", ROWS, ids=IDS)
def test_an_individually_set_choice_beats_protocol(choice, kind, path):
    cls = params_class(kind)
    for protocol, own in (("paper", choice.reference), ("reference", choice.paper)):
        given = {"protocol": protocol, **nested(path, own)}
        resolved = resolve(params_module.parse(cls, given), given, kind)
        assert get(resolved, path) == own, protocol


@pytest.mark.parametrize("kind", KINDS)
def test_no_protocol_leaves_every_default_as_it_was(kind):
    cls = params_class(kind)
    assert resolve(params_module.parse(cls, {}), {}, kind) == cls()
    assert resolve(params_module.parse(cls, {"protocol": ""}), {"protocol": ""}, kind) == cls()


def test_a_choice_of_another_setting_is_left_alone():
    # Offline SAC's initial temperature is not the online one (both the
    # paper and B-Pref start online SAC at 0.1, set in the files).
    cls = params_class("env_reward/online")
    given = {"protocol": "paper"}
    assert resolve(params_module.parse(cls, given), given, "env_reward/online").sac.init_temperature == 0.0
    assert resolve(params_module.parse(cls, given), given, "env_reward/offline").sac.init_temperature == 0.1


def test_the_docs_table_lists_every_choice():
    methods = (ROOT / "docs" / "methods.md").read_text()
    table = methods.split("## Paper text vs reference code", 1)[1].split("\n#", 1)[0]
    for choice in CHOICES:
        for path in set(choice.paths.values()):
            assert f"`{path}`" in table, (choice.name, path)


@pytest.mark.parametrize("file", ["offline.yaml", "online.yaml", "human.yaml"])
def test_the_paper_files_state_their_protocol_and_set_no_choice_on_its_own(file):
    text = (ROOT / "experiments" / "paper" / file).read_text()
    assert re.search(r"^params:\n(?:  .*\n|#.*\n)*?  protocol: paper\b", text, re.M), "protocol: paper in the top-level params"
    # No choice is set on its own, so `--set params.protocol=reference`
    # switches every one of them. (Online SAC's initial temperature is no
    # choice: the paper and B-Pref agree on 0.1.)
    text = re.sub(r"#.*", "", text)
    leaves = {path.split(".")[-1] for c in CHOICES for path in c.paths.values()} - {"batch", "init_temperature"}
    for leaf in leaves:
        assert not re.search(rf"\b{leaf}:", text), (file, leaf)
    assert not re.search(r"train: \{[^}]*\bbatch:", text), file
    if file != "online.yaml":
        assert "init_temperature" not in text


# What each choice does.


def test_inclusive_edges_put_a_return_on_a_shared_edge_in_both_classes():
    returns = np.array([-50.0, -40.0, -30.0, -5.0])
    edges = [-100, -40, -25, -10, 0]
    assert classify(returns, edges).tolist() == [0, 1, 1, 3]
    index, classes = edge_members(returns, edges)
    assert sorted(zip(index.tolist(), classes.tolist())) == [(0, 0), (1, 0), (1, 1), (2, 1), (3, 3)]
    rated = balanced_sample(classes, 4, 400, np.random.default_rng(0), index=index)
    assert set(rated.indices[rated.classes == 0].tolist()) == {0, 1}
    assert set(rated.indices[rated.classes == 1].tolist()) == {1, 2}


def test_swap_noise_keeps_class_sizes_and_reassign_noise_moves_labels_by_one():
    rated = RatedSet(np.arange(300), np.repeat([0, 1, 2], 100), 3)
    swapped = add_label_noise(rated, 0.1, np.random.default_rng(0), "swap")
    assert np.bincount(swapped.classes).tolist() == [100, 100, 100]
    moved = swapped.classes != rated.classes
    assert 0 < moved.sum() <= 2 * 30  # ⌊0.1 · 300⌋ swaps, two labels each
    reassigned = add_label_noise(rated, 0.1, np.random.default_rng(0), "reassign")
    assert (reassigned.classes != rated.classes).sum() == 30


class _Sum(torch.nn.Module):
    """r̂(s, a) = the first feature."""

    def forward(self, x):
        return x[..., 0]


def test_the_stratum_is_the_top_or_the_bottom_by_predicted_return():
    pool = [Episode(np.full((20, 2), float(i), dtype=np.float32), np.zeros(20, dtype=np.float32)) for i in range(10)]
    for stratum, want in (("top", {7, 8, 9}), ("bottom", {0, 1, 2})):
        w = stratified(pool, [_Sum()], 3, 5, np.random.default_rng(0), top_fraction=0.3, top_share=1.0, stratum=stratum)
        assert set(w.episode.tolist()) == want, stratum


def test_the_reference_best_window_search_skips_start_zero():
    rewards = np.array([9, 0, 0, 0, 1, 1, 0, 0], dtype=np.float32)
    obs = np.stack([rewards, rewards], 1)
    pool = [Episode(obs, np.zeros(8, dtype=np.float32))]
    for search, start in (("all", 0), ("skip_first", 4)):
        w = stratified(pool, [_Sum()], 1, 2, np.random.default_rng(0), best_window=1.0, window_search=search)
        assert w.start.tolist() == [start], search


def test_bpref_thresholds_take_eps_twice_after_the_first_query():
    r1, r2 = np.full((1, 10), 1.0), np.full((1, 10), 1.5)  # sums 10 and 15
    for thresholds, second_equal in (("once", 0.5), ("twice", 0.0)):
        teacher = PreferenceTeacher(PreferenceTeacherParams(eps_equal=0.1, thresholds=thresholds))
        # margin = 100 · 10 / 10 = 100: threshold 10 (once) or 1 (twice).
        teacher.set_margin([100.0], 10, 10)
        assert teacher.label(r1, r2, np.random.default_rng(0))[1].tolist() == [0.5]
        teacher.set_margin([100.0], 10, 10)
        assert teacher.label(r1, r2, np.random.default_rng(0))[1].tolist() == [second_equal], thresholds


def test_rbrl_boundary_of_an_empty_leading_class():
    x = torch.tensor([0.0, 0.5, 1.0])
    labels = torch.tensor([1, 1, 2])
    assert rbrl_boundaries(x, labels, 3, "zero").tolist() == [0.0, 0.5, 1.0]
    assert rbrl_boundaries(x, labels, 3, "max").tolist() == [1.0, 0.5, 1.0]


def test_catalog_documents_the_choices_defaults():
    catalog = json.loads((ROOT / "python_workers" / "sweep_workers" / "catalog.json").read_text())["params"]
    assert catalog["train/r4"]["rater"]["fields"]["noise_kind"]["choices"] == ["reassign", "swap"]
    assert catalog["train/r4_online"]["selection"]["fields"]["stratum"]["default"] == "top"


def test_every_run_resolves_its_params_with_its_own_kind():
    import inspect

    for key in schema.PARAMS:
        module = "stages.collect" if key == "collect" else f"methods.{key.split('/')[1]}"
        source = inspect.getsource(__import__(f"sweep_workers.{module}", fromlist=["run"]).run)
        kind = key.split("/")[-1]
        assert "resolve(parse(" in source, module
        assert f'"{kind}"' in source or f'"{kind}/offline"' in source, module
