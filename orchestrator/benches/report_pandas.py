"""`sweep report` written as a pandas + scipy + matplotlib user would write it.

The yardstick of `report_vs_pandas.sh`: it reads the same rows (every done
run's `metrics.parquet`, through pyarrow), computes the same numbers and
draws the same figures, vectorized (pyarrow filters, groupby/agg, numpy over
arrays; loops only over figures, cells and comparisons, never over rows).

    python report_pandas.py STORE --baseline r4 --out DIR
    python report_pandas.py --compare DIR/summary.json STORE/report/summary.json

Per run: the final return (mean true return of the last K episodes) and the
AUC (trapezoid rule, on the episode axis when every done run of the
environment has as many episodes, else on env steps), and TAC (the run's
`tac` metric, the τ-b its worker computed under its final reward model).
Per environment × method: counts by condition, n, mean, sample SD (ddof 1),
SE, median, 95% t-interval, IQM and a 95% percentile bootstrap interval.
The baseline against each other method, on both metrics: Welch's t, df, p,
the 95% interval of the difference, the Bonferroni-adjusted p with the
family size (the true-reward oracle outside the family), significance,
Hedges' g with its interval, the probability of improvement and the
minimum detectable effect at that n, α/m and 80% power. Figures, PNG and
SVG: learning curves per environment (each run's trailing moving average
on the same grid of at most 200 points, the mean over seeds with a ±1 SE
band), final return per run with the mean and t-interval, and learned
against true return (at most 3,000 points a method). Also `summary.json`,
`results.csv` and `report.html` with the figures inline.

`--compare` checks every number of the first summary against the second to
1e-9 (relative), every count, string and flag exactly, and exits 1 naming
each difference. Left out of the comparison, with the reason:

- `boot_low`, `boot_high`: sweep resamples with its own seeded SplitMix64
  generator; this script draws the same number of resamples with numpy's,
  so the work is the same and the interval ends are not.
- the failure texts of failed runs: sweep renders each from the last
  attempt's reason and message; the ids of failed runs are compared.
- two numbers that are both below the smallest normal double (2.2e-308)
  count as equal: there a double has lost its relative precision. The
  p-values of the largest differences underflow so, and the two libraries
  underflow differently (scipy: 0.0, statrs: 2e-319).
- `options`, `provenance`, `superseded`: what was asked and the manifests'
  record, not computed numbers. Ablations (sweeps of a variant's parameter)
  are not computed here: the comparison fails if sweep's summary has any.

Only sweep's defaults are implemented (Welch, Bonferroni, α = 0.05, the
oracle `env_reward` outside the family, the final-model TAC, no `--per`),
with `--baseline`, `--last`, `--smooth` and `--auc-axis` as in sweep. A
store a sweep is still writing is read as a finished one (its running runs
count as missing).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on a cluster node
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pyarrow.dataset as ds
from matplotlib.collections import LineCollection
from matplotlib.ticker import AutoMinorLocator, FuncFormatter, MaxNLocator
from scipy import optimize, stats

ORACLE = "env_reward"
ALPHA = 0.05
BOOTSTRAP = 10_000
FIGURE_INCHES, DPI = (9.6, 6.0), 100  # sweep's 960 × 600 pixels
CURVE_POINTS = 200
SCATTER_POINTS = 3_000
# sweep's palette: the paper's colours for its methods, tab10 after them.
PAPER_COLOURS = {"r4": "#1f77b4", "r4_online": "#1f77b4", "rbrl": "#e377c2",
                 "rbrl_online": "#e377c2", "env_reward": "#bcbd22"}
REST = ["#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#7f7f7f", "#17becf"]
SUMMARY_FIELDS = ["n", "mean", "sd", "se", "median", "iqm", "ci_low", "ci_high", "boot_low", "boot_high"]
NOT_COMPARED = {"boot_low", "boot_high"}


# ---------------------------------------------------------------- reading


def read_runs(store: Path) -> pd.DataFrame:
    """The plan's runs of the stage sweep reports by default, with their condition."""
    plan = json.loads((store / "plan.json").read_text())
    jobs = [j for j in plan["jobs"] if j.get("env") and j.get("method")]
    stages = list(dict.fromkeys(j["stage"] for j in jobs))
    stage = "train" if "train" in stages else stages[-1]
    rows = []
    for j in (j for j in jobs if j["stage"] == stage):
        run = store / "runs" / j["id"]
        try:
            status = json.loads((run / "status.json").read_text())
        except FileNotFoundError:
            status = None
        if (run / "job.json").is_file():
            json.loads((run / "job.json").read_text())  # sweep reads each run's spec too
        rows.append({"id": j["id"], "env": j["env"], "method": j["method"], "seed": j["seed"],
                     "condition": condition(run, status)})
    return pd.DataFrame(rows)


def condition(run: Path, status: dict | None) -> str:
    """sweep's word for a run: done only if it succeeded and its outputs
    are the size its status recorded."""
    if status is None:
        return "pending"
    state = status["state"]
    if state == "succeeded":
        complete = all((run / name).is_file() and (run / name).stat().st_size == out["bytes"]
                       for name, out in status.get("outputs", {}).items())
        return "done" if complete else "incomplete"
    return {"failed": "failed", "pending": "pending"}.get(state, "interrupted")


def read_rows(store: Path, runs: pd.DataFrame) -> tuple[pd.DataFrame, pd.Series]:
    """Every done run's episodes (in episode order) and its `tac` metric."""
    done = runs[runs.condition == "done"]
    paths = [str(store / "runs" / i / "metrics.parquet") for i in done.id]
    # Read as dictionaries: the parquet files store them so (one job id per
    # file), pandas gets categoricals, and sweep's writer (polars) stores
    # plain strings as Arrow string views that pyarrow's kernels do not take.
    fmt = ds.ParquetFileFormat(
        read_options=ds.ParquetReadOptions(dictionary_columns=["job_id", "event", "name"]))
    df = ds.dataset(paths, format=fmt).to_table(
        columns=["job_id", "event", "name", "episode", "step", "env_return", "learned_return", "value"],
    ).to_pandas()
    df = df[(df.event == "episode") | ((df.event == "metric") & (df.name == "tac"))]
    tac = df[df.event == "metric"].groupby("job_id", observed=True)["value"].last()
    ep = df[(df.event == "episode") & df.env_return.notna()].drop(columns=["event", "name", "value"])
    ep["step"] = ep["step"].astype("float64")
    in_order = (ep.groupby("job_id", observed=True)["episode"].diff().dropna() >= 0).all()
    if not in_order:
        ep = ep.sort_values(["job_id", "episode"], kind="stable")
    ep = ep.reset_index(drop=True)
    ep["k"] = ep.groupby("job_id", observed=True).cumcount() + 1  # position in its run, from 1
    return ep, tac


# ---------------------------------------------------------------- numbers


def auc_axes(ep: pd.DataFrame, runs: pd.DataFrame, choice: str) -> tuple[dict, dict]:
    """The AUC axis of each environment, and the notes sweep prints about it."""
    done = runs[runs.condition == "done"].set_index("id")
    per_run = ep.groupby("job_id", observed=True).agg(n=("k", "size"), steps=("step", "count"))
    per_run = per_run.reindex(done.index, fill_value=0)
    per_run["env"] = done.env
    axes, notes = {}, {}
    for env, g in per_run.groupby("env", sort=False):
        same_length = g.n.nunique() <= 1
        have_steps = bool((g.steps == g.n).all())
        notes[env] = []
        if choice == "episode":
            axis = "episode"
        elif choice == "step":
            axis = "step" if have_steps else "episode"
            if not have_steps:
                notes[env].append("AUC on episodes: some runs logged no env steps")
        else:
            axis = "episode" if same_length or not have_steps else "step"
        if axis == "episode" and not same_length:
            notes[env].append(f"runs have {g.n.min()}–{g.n.max()} episodes: AUC on the episode "
                              "axis compares unequal lengths")
        axes[env] = axis
    return axes, notes


def per_run_numbers(ep, tac, runs, axes, last) -> pd.DataFrame:
    done = runs[runs.condition == "done"].set_index("id")
    g = ep.groupby("job_id", observed=True)["env_return"]
    out = pd.DataFrame({"episodes": g.size()})
    out["final_return"] = ep.groupby("job_id", observed=True).tail(last).groupby(
        "job_id", observed=True)["env_return"].mean()
    # Trapezoids on x = 1, 2, …: Σ (yᵢ + yᵢ₊₁)/2 = Σ y − (y_first + y_last)/2.
    out["auc_episode"] = g.sum() - (g.first() + g.last()) / 2
    out["auc_step"] = np.nan
    if "step" in axes.values():
        by = ep.groupby("job_id", observed=True)
        trapezoids = by["step"].diff() * (ep.env_return + by["env_return"].shift()) / 2
        out["auc_step"] = trapezoids.groupby(ep.job_id, observed=True).sum()
        out.loc[by["step"].count() < out.episodes, "auc_step"] = np.nan
    out.loc[out.episodes < 2, ["auc_episode", "auc_step"]] = np.nan
    out = out.reindex(done.index)
    out.index.name = "id"
    out = out.join(done[["env", "method", "seed"]])
    out["episodes"] = out.episodes.fillna(0).astype(int)
    out["auc"] = np.where(out.env.map(axes) == "step", out.auc_step, out.auc_episode)
    out["tac"] = tac.reindex(out.index).astype("float64")
    return out.drop(columns=["auc_episode", "auc_step"]).reset_index()


def fnv(text: str) -> int:
    """sweep's salt for each cell's bootstrap seed (FNV-1a)."""
    h = 0xCBF29CE484222325
    for b in text.encode():
        h = ((h ^ b) * 0x100000001B3) % (1 << 64)
    return h


def summaries(numbers: pd.DataFrame, column: str, seed: int, cells: pd.MultiIndex) -> pd.DataFrame:
    """Per env × method: n, mean, SD, SE, median, IQM, t- and bootstrap
    intervals; for final return and AUC every planned cell, in the plan's
    order (a cell with no done run has n = 0), for TAC the cells that have one."""
    frame = numbers[["env", "method", column]]
    if column == "tac":
        frame = frame.dropna()
    g = frame.groupby(["env", "method"], sort=False)[column]
    out = g.agg(n="size", mean="mean", sd="std", median="median")
    out["se"] = out.sd / np.sqrt(out.n)
    half = stats.t.ppf(0.975, out.n - 1) * out.se
    out["ci_low"] = np.where(out.se == 0, out["mean"], out["mean"] - half)
    out["ci_high"] = np.where(out.se == 0, out["mean"], out["mean"] + half)
    out.loc[out.n < 2, ["ci_low", "ci_high"]] = np.nan
    # IQM: the mean of what is left after cutting ⌊n/4⌋ from each end.
    rank = g.rank(method="first")
    n = g.transform("size")
    cut = n // 4
    middle = frame[(rank > cut) & (rank <= n - cut)]
    out["iqm"] = middle.groupby(["env", "method"], sort=False)[column].mean()
    lows, highs = [], []
    for (env, method), xs in g:
        means = np.random.default_rng([seed, fnv(f"{env}/{method}/{column_salt(column)}")]).choice(
            xs.to_numpy(), size=(BOOTSTRAP, len(xs))).mean(axis=1)
        lo, hi = np.quantile(means, [0.025, 0.975])
        lows.append(lo)
        highs.append(hi)
    out["boot_low"], out["boot_high"] = lows, highs
    if column == "tac":
        return out
    out = out.reindex(cells)
    out["n"] = out.n.fillna(0).astype(int)
    return out


def column_salt(column: str) -> str:
    return {"final_return": "final", "auc": "auc", "tac": "tac"}[column]


@functools.lru_cache(maxsize=None)
def min_detectable_effect(na: int, nb: int, alpha: float, power: float = 0.8) -> float:
    """The smallest standardized difference the two-sided Student t-test at
    `alpha` detects with probability `power` (exact noncentral t)."""
    if na == 0 or nb == 0 or na + nb < 3:
        return math.nan
    df = na + nb - 2
    crit = stats.t.ppf(1 - alpha / 2, df)
    scale = math.sqrt(1 / na + 1 / nb)

    def shortfall(d: float) -> float:
        delta = d / scale
        # The far tail underflows to NaN in scipy at a large δ: it is 0 there.
        far = np.nan_to_num(stats.nct.cdf(-crit, df, delta))
        return 1 - stats.nct.cdf(crit, df, delta) + far - power

    hi = 1.0
    while shortfall(hi) < 0:
        hi *= 2
        if hi > 1e6:
            return math.inf
    return optimize.brentq(shortfall, 0.0, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps)


def comparisons(numbers: pd.DataFrame, cells: dict[str, pd.DataFrame], baseline: str) -> pd.DataFrame:
    """The baseline against each other method of an environment, per metric."""
    rows = []
    for metric, column in [("final", "final_return"), ("auc", "auc")]:
        s = cells[column].reset_index()
        base = s[s.method == baseline].set_index("env")
        others = s[(s.method != baseline) & s.env.isin(base.index)].copy()
        a = base.reindex(others.env)
        na, nb = a.n.to_numpy(float), others.n.to_numpy(float)
        va, vb = a.sd.to_numpy() ** 2, others.sd.to_numpy() ** 2
        diff = a["mean"].to_numpy() - others["mean"].to_numpy()
        qa, qb = va / na, vb / nb
        se = np.sqrt(qa + qb)
        df = (qa + qb) ** 2 / (qa ** 2 / (na - 1) + qb ** 2 / (nb - 1))
        t = diff / se
        p = np.minimum(2 * stats.t.sf(np.abs(t), df), 1.0)
        half = stats.t.ppf(0.975, df) * se
        low, high = diff - half, diff + half
        # Both groups constant: the difference is exact, t infinite unless it is 0.
        exact = se == 0
        low, high = np.where(exact, diff, low), np.where(exact, diff, high)
        t = np.where(exact, np.where(diff == 0, np.nan, np.sign(diff) * np.inf), t)
        p = np.where(exact, np.where(diff == 0, np.nan, 0.0), p)
        df = np.where(exact, np.nan, df)
        small = (na < 2) | (nb < 2)
        t, df, p, low, high = (np.where(small, np.nan, v) for v in (t, df, p, low, high))
        r = pd.DataFrame({"metric": metric, "baseline": baseline, "env": others.env.to_numpy(),
                          "method": others.method.to_numpy(), "diff": diff, "t": t, "df": df, "p": p,
                          "ci_low": low, "ci_high": high})
        r["member"] = r.method != ORACLE
        r["family"] = np.where(r.member, r.groupby("env").member.transform("sum"), 0)
        r["p_adjusted"] = np.where(r.member, np.minimum(r.p * r.family, 1.0), np.nan)
        r.loc[r.member & r.p.isna(), "p_adjusted"] = np.nan
        r["significant"] = np.where(r.member, r.p_adjusted, r.p) < ALPHA
        pooled = np.sqrt(((na - 1) * va + (nb - 1) * vb) / (na + nb - 2))
        g = (1 - 3 / (4 * (na + nb) - 9)) * diff / pooled
        g_se = np.sqrt((na + nb) / (na * nb) + g ** 2 / (2 * (na + nb)))
        g[(pooled == 0) | small] = np.nan
        r["hedges_g"], r["g_low"], r["g_high"] = g, g - 1.96 * g_se, g + 1.96 * g_se
        values = {key: v.to_numpy() for key, v in numbers.groupby(["env", "method"], sort=False)[column]}
        wins = []
        for env, method in zip(r.env, r.method):
            x = values.get((env, baseline), np.array([]))
            y = np.sort(values.get((env, method), np.array([])))
            # Pairs won, and ties as half: U / (n_a n_b).
            below = np.searchsorted(y, x, "left") + np.searchsorted(y, x, "right")
            wins.append(below.sum() / 2 / (len(x) * len(y)) if len(x) and len(y) else np.nan)
        r["p_improvement"] = wins
        alpha_m = np.where(r.member & (r.family > 0), ALPHA / r.family.clip(lower=1), ALPHA)
        r["min_detectable_effect"] = [min_detectable_effect(int(x), int(y), float(al))
                                      for x, y, al in zip(na, nb, alpha_m)]
        rows.append(r)
    return pd.concat(rows, ignore_index=True)


# ---------------------------------------------------------------- figures


def palette(methods) -> dict[str, str]:
    out, rest = {}, iter(REST * 10)
    for m in methods:
        if m not in out:
            out[m] = PAPER_COLOURS.get(m) or next(rest)
    return out


def plain_number(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    if abs(v - round(v)) <= 1e-9 * max(abs(v), 1.0):
        return str(int(round(v)) + 0)
    decimals = min(max(4 - math.floor(math.log10(abs(v))), 0), 12)
    return f"{v:.{decimals}f}".rstrip("0").rstrip(".")


def tick_label(v: float, steps: bool = False) -> str:
    if steps and abs(v) >= 1e6:
        return plain_number(v / 1e6) + "M"
    if steps and abs(v) >= 1e3:
        return plain_number(v / 1e3) + "k"
    return plain_number(v)


def bounds(values: np.ndarray) -> tuple[float, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return 0.0, 1.0
    lo, hi = v.min(), v.max()
    pad = (hi - lo) * 0.05 if hi > lo else max(abs(lo), 1.0) * 0.05
    return lo - pad, hi + pad


def axes_of(title: str, xlabel: str | None, ylabel: str, steps: bool = False, x_grid: bool = True):
    fig, ax = plt.subplots(figsize=FIGURE_INCHES, dpi=DPI)
    ax.set_title(title)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: tick_label(v)))
    ax.yaxis.set_minor_locator(AutoMinorLocator(5))
    if x_grid:
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: tick_label(v, steps)))
        ax.xaxis.set_minor_locator(AutoMinorLocator(5))
    grid_axis = "both" if x_grid else "y"
    ax.grid(True, which="major", axis=grid_axis, color="black", alpha=0.2)
    ax.grid(True, which="minor", axis=grid_axis, color="black", alpha=0.07)
    return fig, ax


def save(fig, stem: Path) -> list[Path]:
    files = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    for f in files:
        fig.savefig(f)
    plt.close(fig)
    return files


def smoothed_on_grid(ep: pd.DataFrame, axis: str, window: int) -> tuple[np.ndarray, pd.DataFrame]:
    """Each run's trailing moving average at the grid points: (grid, rows of job_id, x, y)."""
    # Trailing sums from cumulative ones: two grouped scans instead of a
    # grouped rolling window (four times slower here).
    sums = ep.groupby("job_id", observed=True)["env_return"].cumsum()
    before = sums.groupby(ep.job_id, observed=True).shift(window, fill_value=0.0)
    ep = ep.assign(ma=(sums - before) / np.minimum(ep.k, window))
    if axis == "episode":
        x_max = max(float(ep.k.max()), 1.0)
        stride = max(math.ceil(x_max / CURVE_POINTS), 1)
        grid = np.arange(stride, x_max + 1, stride, dtype=float)
        at = ep[ep.k % stride == 0]
        return grid, pd.DataFrame({"job_id": at.job_id, "x": at.k.astype(float), "y": at.ma})
    last = ep.groupby("job_id", observed=True)["step"].max()
    x_max = max(float(last.max()), 1.0)
    grid = x_max * np.arange(1, CURVE_POINTS + 1) / CURVE_POINTS
    points = pd.MultiIndex.from_product([last.index, grid], names=["job_id", "x"]).to_frame(index=False)
    points["job_id"] = points.job_id.astype(ep.job_id.dtype)
    # The last episode finished by x, while x is within the run.
    on = pd.merge_asof(points.sort_values("x"), ep[["job_id", "step", "ma"]].sort_values("step"),
                       left_on="x", right_on="step", by="job_id", direction="backward")
    on = on[on.step.notna() & (on.x <= on.job_id.map(last).astype(float))]
    return grid, on.rename(columns={"ma": "y"})[["job_id", "x", "y"]]


def curves_figure(env, axis, rows, methods, counts, colours, window, out: Path) -> list[Path]:
    grid, points = smoothed_on_grid(rows, axis, window)
    points["method"] = points.job_id.map(rows.groupby("job_id", observed=True).method.first()).astype(str)
    steps = axis == "step"
    fig, ax = axes_of(f"{env}: true return, moving average of {window} episodes; thick: mean of seeds, "
                      "band ± 1 SE", "environment steps" if steps else "episode", "true return", steps)
    wide = points.pivot_table(index=["method", "job_id"], columns="x", values="y", observed=True)
    across = points.groupby(["method", "x"], sort=False).y.agg(["mean", "std", "count"])
    for method in methods:
        c = colours[method]
        if method not in wide.index.get_level_values(0):
            continue
        ys = wide.loc[method].to_numpy()
        xs = np.broadcast_to(wide.columns.to_numpy(float), ys.shape)
        ax.add_collection(LineCollection(np.stack([xs, ys], axis=-1), colors=c, alpha=0.25, linewidths=1))
        a = across.loc[method].sort_index()
        se = (a["std"] / np.sqrt(a["count"])).fillna(0).clip(lower=0)
        ax.fill_between(a.index, a["mean"] - se, a["mean"] + se, color=c, alpha=0.15, linewidth=0)
        ax.plot(a.index, a["mean"], color=c, linewidth=3, label=f"{method} (n = {counts[method]})")
    x_max = grid[-1] if axis == "step" else max(float(rows.k.max()), 1.0)
    ax.set_xlim(0, x_max)
    ax.set_ylim(*bounds(points.y.to_numpy()))
    ax.legend(loc="lower right", edgecolor="black")
    return save(fig, out / f"curves-{env}")


def finals_figure(env, numbers, cells, methods, colours, last, out: Path) -> list[Path]:
    mine = numbers[numbers.env == env]
    s = cells.loc[env]
    fig, ax = axes_of(f"{env}: final return per run (mean of last {last} episodes), mean and 95% "
                      "t-interval", None, "final return", x_grid=False)
    place = {m: i for i, m in enumerate(methods)}
    k = mine.groupby("method").method.transform("size")
    j = mine.groupby("method").cumcount()
    # Spread the points sideways so equal values stay visible.
    x = mine.method.map(place) + np.where(k > 1, -0.15 + 0.3 * j / (k - 1).clip(lower=1), 0.0)
    ax.scatter(x, mine.final_return, s=52, c=mine.method.map(colours), linewidths=0)
    two = s[s.n >= 2].reindex([m for m in methods if m in s.index and s.loc[m, "n"] >= 2])
    at = two.index.map(place).to_numpy(float)
    ax.vlines(at + 0.25, two.ci_low, two.ci_high, color="black", linewidth=2)
    ax.hlines(two["mean"], at + 0.2, at + 0.3, color="black", linewidth=3)
    ax.set_xlim(-0.5, len(methods) - 0.5)
    ax.set_xticks(range(len(methods)), methods)
    ax.set_ylim(*bounds(np.concatenate([mine.final_return.to_numpy(), s.ci_low.to_numpy(),
                                        s.ci_high.to_numpy()])))
    return save(fig, out / f"final-{env}")


def scatter_figure(env, rows, methods, tac_means, colours, out: Path) -> list[Path] | None:
    pairs = rows[rows.learned_return.notna()]
    if pairs.empty:
        return None
    # At most 3,000 points a method, evenly thinned: a denser cloud shows nothing more.
    size = pairs.groupby("method").method.transform("size")
    stride = np.maximum(-(-size // SCATTER_POINTS), 1)
    kept = pairs[pairs.groupby("method").cumcount() % stride == 0]
    fig, ax = axes_of(f"{env}: learned vs true return per episode", "true return", "learned return")
    for method in methods:
        p = kept[kept.method == method]
        if p.empty:
            continue
        tac = tac_means.get(method)
        label = method + (f", TAC {tac:.3f}" if tac is not None and math.isfinite(tac) else "")
        ax.scatter(p.env_return, p.learned_return, s=12, color=colours[method], alpha=0.5,
                   linewidths=0, label=label)
    ax.set_xlim(*bounds(kept.env_return.to_numpy()))
    ax.set_ylim(*bounds(kept.learned_return.to_numpy()))
    ax.legend(loc="upper left", edgecolor="black")
    return save(fig, out / f"learned-vs-true-{env}")


# ---------------------------------------------------------------- writing


def finite(v):
    """A JSON value as sweep writes it: NaN and ±∞ are null."""
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def summary_json(runs, numbers, cells, comps, axes, notes) -> dict:
    envs = []
    counted = runs.assign(condition=runs.condition.where(
        runs.condition.isin(["done", "failed", "running"]), "missing"))
    counts = pd.crosstab([counted.env, counted.method], counted.condition)
    for env in runs.env.unique():
        methods = []
        for method in runs[runs.env == env].method.unique():
            c = counts.loc[(env, method)]
            cell = {"method": method,
                    "counts": {"planned": int(c.sum()), **{k: int(c.get(k, 0))
                                                           for k in ["done", "failed", "running", "missing"]}}}
            for column in ["final_return", "auc", "tac"]:
                s = cells[column]
                cell[column] = ({f: finite(s.loc[(env, method), f]) for f in SUMMARY_FIELDS}
                                if (env, method) in s.index else None)
            mine = numbers[(numbers.env == env) & (numbers.method == method)]
            cell["runs"] = [{k: finite(v) for k, v in r.items()} for r in
                            mine[["id", "seed", "episodes", "final_return", "auc", "tac"]].to_dict("records")]
            methods.append(cell)
        c = comps[comps.env == env].drop(columns=["env", "member"])
        envs.append({"env": env, "auc_axis": axes.get(env, "episode"), "methods": methods,
                     "comparisons": [{k: finite(v) for k, v in r.items()} for r in c.to_dict("records")],
                     "notes": notes.get(env, [])})
    failed = runs[runs.condition == "failed"].id.tolist()
    return {"envs": envs, "ablations": [], "failed_ids": failed}


def write_text(out: Path, summary: dict, cells: dict, comps: pd.DataFrame, figures: list[Path]):
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    long = pd.concat([cells[c].reset_index().assign(kind="summary", metric=c) for c in cells]
                     + [comps.assign(kind="comparison")], ignore_index=True)
    long.to_csv(out / "results.csv", index=False)
    parts = ["<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>Report</title></head><body>"]
    for env in (e["env"] for e in summary["envs"]):
        parts.append(f"<h2>{env}</h2>")
        parts.append(pd.concat({c: cells[c].loc[env] for c in cells}, axis=1).to_html(float_format="%.4g"))
        parts.append(comps[comps.env == env].to_html(index=False, float_format="%.4g"))
        for svg in (f for f in figures if f.suffix == ".svg" and f.stem.endswith(env)):
            text = svg.read_text()
            parts.append(f"<figure>{text[text.find('<svg'):]}</figure>")
    parts.append("</body></html>\n")
    (out / "report.html").write_text("\n".join(parts))


def report(store: Path, out: Path, baseline: str, last: int, window: int, auc_axis: str, seed: int):
    clock = [("start", time.perf_counter())]
    runs = read_runs(store)
    ep, tac = read_rows(store, runs)
    clock.append(("read", time.perf_counter()))
    axes, notes = auc_axes(ep, runs, auc_axis)
    numbers = per_run_numbers(ep, tac, runs, axes, last)
    planned = pd.MultiIndex.from_frame(runs[["env", "method"]].drop_duplicates())
    cells = {c: summaries(numbers, c, seed, planned) for c in ["final_return", "auc", "tac"]}
    comps = comparisons(numbers, cells, baseline)
    summary = summary_json(runs, numbers, cells, comps, axes, notes)
    clock.append(("numbers", time.perf_counter()))
    # Each episode's env and method, mapped over the job ids' categories.
    by_id = runs.set_index("id")
    ep = ep.assign(env=ep.job_id.map(by_id.env), method=ep.job_id.map(by_id.method))
    figures_dir = out / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    colours = palette(m for e in summary["envs"] for m in (c["method"] for c in e["methods"]))
    figures = []
    for e in summary["envs"]:
        env = e["env"]
        methods = [c["method"] for c in e["methods"]]
        counts = {c["method"]: c["counts"]["done"] for c in e["methods"]}
        rows = ep[ep.env == env]
        if rows.empty:
            continue
        figures += curves_figure(env, axes[env], rows, methods, counts, colours, window, figures_dir)
        figures += finals_figure(env, numbers, cells["final_return"], methods, colours, last, figures_dir)
        tac_means = {c["method"]: c["tac"]["mean"] for c in e["methods"] if c["tac"]}
        figures += scatter_figure(env, rows, methods, tac_means, colours, figures_dir) or []
    clock.append(("figures", time.perf_counter()))
    write_text(out, summary, cells, comps, figures)
    clock.append(("write", time.perf_counter()))
    phases = ", ".join(f"{name} {b - a:.2f} s" for (_, a), (name, b) in zip(clock, clock[1:]))
    print(f"report_pandas: {len(ep):,} episode rows of {len(numbers)} runs; {phases}", file=sys.stderr)


# ---------------------------------------------------------------- comparing


def differences(ours, theirs, path="", rtol=1e-9):
    """Every place where two summaries disagree, as readable lines."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        keys = (set(ours) | set(theirs)) - NOT_COMPARED
        for k in sorted(keys):
            if k not in ours or k not in theirs:
                yield f"{path}.{k}: only in {'ours' if k in ours else 'sweep'}"
            else:
                yield from differences(ours[k], theirs[k], f"{path}.{k}", rtol)
    elif isinstance(ours, list) and isinstance(theirs, list):
        if len(ours) != len(theirs):
            yield f"{path}: {len(ours)} entries, sweep {len(theirs)}"
        for i, (a, b) in enumerate(zip(ours, theirs)):
            yield from differences(a, b, f"{path}[{i}]", rtol)
    elif isinstance(ours, bool) or isinstance(theirs, bool) or ours is None or theirs is None \
            or isinstance(ours, str) or isinstance(theirs, str):
        if ours != theirs:
            yield f"{path}: {ours!r}, sweep {theirs!r}"
    elif max(abs(ours), abs(theirs)) < sys.float_info.min:
        pass  # both underflowed (see the docstring)
    elif abs(ours - theirs) > rtol * max(abs(ours), abs(theirs)):
        yield f"{path}: {ours!r}, sweep {theirs!r} (relative difference {abs(ours - theirs) / max(abs(ours), abs(theirs)):.2e})"


def compare(ours_path: Path, sweep_path: Path) -> int:
    ours, sweep = json.loads(ours_path.read_text()), json.loads(sweep_path.read_text())
    theirs = {"envs": sweep["envs"], "ablations": sweep["ablations"],
              "failed_ids": [f[0] for f in sweep["failed"]]}
    found = list(differences(ours, theirs))
    numbers = sum(1 for _ in leaves(ours))
    if found:
        print(f"{len(found)} difference(s) between {ours_path} and sweep's {sweep_path}:", file=sys.stderr)
        for line in found[:50]:
            print("  " + line, file=sys.stderr)
        return 1
    print(f"numbers agree: {numbers} values equal to 1e-9 (relative), boot_low/boot_high left out")
    return 0


def leaves(v):
    if isinstance(v, dict):
        for k, x in v.items():
            if k not in NOT_COMPARED:
                yield from leaves(x)
    elif isinstance(v, list):
        for x in v:
            yield from leaves(x)
    else:
        yield v


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("store", nargs="?", type=Path)
    ap.add_argument("--baseline", default="r4")
    ap.add_argument("--last", type=int, default=100)
    ap.add_argument("--smooth", type=int, default=10)
    ap.add_argument("--auc-axis", choices=["auto", "episode", "step"], default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("OURS", "SWEEP"),
                    help="check our summary.json against sweep's and exit")
    args = ap.parse_args()
    if args.compare:
        return compare(*args.compare)
    if args.store is None:
        ap.error("STORE is needed unless --compare")
    out = args.out or args.store / "report-pandas"
    report(args.store, out, args.baseline, args.last, args.smooth, args.auc_axis, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
