"""Paper text vs reference code: every choice where they differ, in one table.

Where the paper's text and the code that produced its printed numbers
disagree, each difference is a parameter of its own (`reward.discounted`,
`selection.stratum`, …), and `protocol` picks a side for all of them at
once:

- `paper`: the paper's text (r4-paper.tex), for a baseline its paper;
- `reference`: the code behind the printed numbers: IRLL/R4 for R4's
  pipeline, each baseline's own code for that baseline;
- `""` (the default): every choice at its own default, sweep's behaviour
  before `protocol` existed (the paper's text for all but the offline
  SAC's initial temperature, which stays SB3's).

A choice set on its own in the job's params (by any layer of the file or
by `--set`) beats `protocol`. `resolve` applies the table after a job's
params are parsed; `CHOICES` is the one place the mapping lives (the
table "Paper text vs reference code" in docs/methods.md is written from it, and a
test checks the two agree).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

T = TypeVar("T")

ProtocolName = Literal["", "paper", "reference"]

# Which job a choice applies to: the method, `collect`, or `env_reward`
# split by setting (its offline runs need a `collect` job).
KINDS = ("collect", "r4", "rbrl", "env_reward/offline", "env_reward/online", "r4_online", "rbrl_online", "pebble", "surf", "qpa")


@dataclass(frozen=True)
class Choice:
    name: str
    paper: Any
    reference: Any
    paths: dict[str, str]
    """Job kind -> the dotted parameter that holds the choice there."""
    paper_says: str
    code_does: str


CHOICES: tuple[Choice, ...] = (
    Choice(
        "offline predicted returns",
        True,
        False,
        {"r4": "reward.discounted", "rbrl": "reward.discounted"},
        "discounted, Σγᵗr̂ (r4-paper.tex:204-209)",
        "undiscounted sum (IRLL/R4 src/optimization.py:139)",
    ),
    Choice(
        "L2 term",
        "returns",
        "params",
        {"r4": "reward.l2_form", "rbrl": "reward.l2_form", "r4_online": "train.l2_form"},
        "β·E[Ĝ²] on predicted returns (r4-paper.tex:1391-1394)",
        "β·Σ‖θ‖ over parameters (IRLL/R4 src/optimization.py:151-155)",
    ),
    Choice(
        "label noise",
        "reassign",
        "swap",
        {"r4": "rater.noise_kind", "rbrl": "rater.noise_kind"},
        "η% of trajectories reassigned to class ±1 (r4-paper.tex:1288)",
        "⌊η·N⌋ swaps between adjacent bins (IRLL/R4 src/main.py:178-203)",
    ),
    Choice(
        "offline class edges",
        "half_open",
        "inclusive",
        {"r4": "rater.edges", "rbrl": "rater.edges"},
        "b[k] ≤ G < b[k+1] (r4-paper.tex:373)",
        "b[k] ≤ G ≤ b[k+1]: a return on a shared edge is in both bins (IRLL/R4 src/main.py:137)",
    ),
    Choice(
        "offline SAC initial temperature",
        0.1,
        0.0,
        {"r4": "sac.init_temperature", "rbrl": "sac.init_temperature", "env_reward/offline": "sac.init_temperature"},
        "0.1 (r4-paper.tex:1446; :1435 says SB3's defaults)",
        "SB3's `auto`, α₀ = 1.0 (IRLL/R4 src/algos/sac.py:16)",
    ),
    Choice(
        "stratified sampling stratum",
        "top",
        "bottom",
        {"r4_online": "selection.stratum"},
        "⅓ from the top 30% by predicted return (r4-paper.tex:1412)",
        "descending sort, then the last 30%: the bottom (IRLL/R4 src/train_online.py:323,333-334)",
    ),
    Choice(
        "best-window search",
        "all",
        "skip_first",
        {"r4_online": "selection.window_search"},
        "the highest-predicted window (r4-paper.tex:1413)",
        "never start 0 unless T = δ (IRLL/R4 src/train_online.py:207-216)",
    ),
    Choice(
        "online return outside the edges",
        True,
        False,
        {"r4_online": "teacher.extend"},
        "a new class is introduced (r4-paper.tex:237)",
        "not rated, dropped (IRLL/R4 src/train_online.py:196-201)",
    ),
    Choice(
        "online R4 batch",
        64,
        10,
        {"r4_online": "train.batch"},
        "B = 64 (r4-paper.tex:1485)",
        "batch = num_preferences = 10 (IRLL/R4 src/main_online.py:29,105)",
    ),
    Choice(
        "B-Pref teacher thresholds",
        "once",
        "twice",
        {"pebble": "teacher.thresholds", "surf": "teacher.thresholds", "qpa": "teacher.thresholds"},
        "ε × the typical segment return (B-Pref's teachers; r4-paper.tex:401: the baselines' defaults)",
        "ε² × it after the first query (BPref train_PEBBLE.py:274-276, SURF train_PEBBLE_semi_dataaug.py:280-282, QPA train_QPA.py:245-247)",
    ),
    Choice(
        "RbRL boundary of an empty leading class",
        "zero",
        "max",
        {"rbrl": "empty_class", "rbrl_online": "empty_class"},
        "B_i at the classes' cumulative share: an empty class has zero width (r4-paper.tex:225)",
        "x_sorted[n₀ − 1] = x_sorted[−1], the maximum (RbRL reward_model.py:781)",
    ),
)


def resolve(params: T, given: dict, kind: str) -> T:
    """`params` (parsed from `given`, the job's params) with every choice
    of `kind` that `given` does not set on its own taken from
    `params.protocol`."""
    if kind not in KINDS:
        raise ValueError(f"unknown job kind {kind!r}; known: {', '.join(KINDS)}")
    protocol = getattr(params, "protocol")
    if protocol == "":
        return params
    for choice in CHOICES:
        path = choice.paths.get(kind)
        if path is None or _given(given, path):
            continue
        params = _replace(params, path.split("."), choice.paper if protocol == "paper" else choice.reference)
    return params


def _given(params: dict, path: str) -> bool:
    node: Any = params
    for key in path.split("."):
        if not isinstance(node, dict) or key not in node:
            return False
        node = node[key]
    return True


def _replace(obj: Any, keys: list[str], value: Any) -> Any:
    head, rest = keys[0], keys[1:]
    new = value if not rest else _replace(getattr(obj, head), rest, value)
    return dataclasses.replace(obj, **{head: new})
