"""Writes golden.json: reference values for the stats crate, computed with
scipy and numpy (not with our code). Run from the repository root with the
workers' environment:

    python stats/tests/golden/make_golden.py

The inputs are fixed here, so the file only changes when scipy does.
"""

import json
from pathlib import Path

import numpy as np
from scipy import optimize, stats

rng = np.random.default_rng(20261213)


def group(n, loc, scale, decimals=None):
    x = rng.normal(loc, scale, n)
    return [float(v) for v in (np.round(x, decimals) if decimals is not None else x)]


pairs = [
    # typical: 5 seeds each, like the paper
    (group(5, -10.0, 3.0), group(5, -14.0, 6.0)),
    # unequal sizes and variances
    (group(3, 100.0, 1.0), group(9, 90.0, 30.0)),
    # nearly identical groups: p close to 1
    ([1.0, 2.0, 3.0, 4.0, 5.0], [1.1, 2.0, 2.9, 4.0, 5.0]),
    # a huge separation: a tiny p
    (group(10, 1000.0, 1.0), group(10, 0.0, 1.0)),
    # integer returns with ties
    ([9, 9, 10, 12, 12], [7, 8, 8, 8, 11]),
]

tests = []
for a, b in pairs:
    for equal_var in (False, True):
        r = stats.ttest_ind(a, b, equal_var=equal_var)
        ci = r.confidence_interval(0.95)
        tests.append(
            {
                "a": a,
                "b": b,
                "welch": not equal_var,
                "t": float(r.statistic),
                "df": float(r.df),
                "p": float(r.pvalue),
                "p_greater": float(stats.ttest_ind(a, b, equal_var=equal_var, alternative="greater").pvalue),
                "p_less": float(stats.ttest_ind(a, b, equal_var=equal_var, alternative="less").pvalue),
                "ci_low": float(ci.low),
                "ci_high": float(ci.high),
            }
        )

describe = []
for xs in [group(5, 3.0, 2.0), group(8, -40.0, 10.0), group(101, 0.0, 1.0), [4.0, 1.0, 3.0, 2.0]]:
    lo, hi = stats.t.interval(0.95, len(xs) - 1, loc=np.mean(xs), scale=stats.sem(xs))
    describe.append(
        {
            "x": xs,
            "mean": float(np.mean(xs)),
            "sd": float(np.std(xs, ddof=1)),
            "se": float(stats.sem(xs)),
            "median": float(np.median(xs)),
            "iqm": float(stats.trim_mean(xs, 0.25)),
            "ci_low": float(lo),
            "ci_high": float(hi),
        }
    )


def holm_reference(ps):
    """Holm's step-down as usually stated: compare p(i) with alpha/(m-i+1);
    the adjusted value is the running max of (m-i+1) p(i), capped at 1."""
    m = len(ps)
    order = sorted(range(m), key=lambda i: ps[i])
    adjusted = [0.0] * m
    best = 0.0
    for k, i in enumerate(order):
        best = max(best, min(1.0, (m - k) * ps[i]))
        adjusted[i] = best
    return adjusted


families = [[0.01, 0.04, 0.03, 0.005], [0.2, 0.0001, 0.049, 0.5, 0.012], [0.9], [0.02, 0.02, 0.02]]
corrections = [{"p": ps, "holm": holm_reference(ps), "bonferroni": [min(1.0, p * len(ps)) for p in ps]} for ps in families]

kendall = []
for n, levels in [(10, None), (50, 7), (1000, 30), (200, 3)]:
    x = rng.normal(size=n)
    y = x + rng.normal(size=n)
    if levels:  # ties on both sides
        x, y = np.round(x * levels / 4), np.round(y * levels / 4)
    kendall.append({"x": x.tolist(), "y": y.tolist(), "tau_b": float(stats.kendalltau(x, y).statistic)})

improvement = []
for a, b in pairs:
    u = stats.mannwhitneyu(a, b).statistic
    improvement.append({"a": a, "b": b, "p_improvement": float(u / (len(a) * len(b)))})


def hedges_reference(a, b):
    na, nb = len(a), len(b)
    sp = np.sqrt(((na - 1) * np.var(a, ddof=1) + (nb - 1) * np.var(b, ddof=1)) / (na + nb - 2))
    return float((1 - 3 / (4 * (na + nb) - 9)) * (np.mean(a) - np.mean(b)) / sp)


hedges = [{"a": a, "b": b, "g": hedges_reference(a, b)} for a, b in pairs]


def power(d, na, nb, alpha):
    df = na + nb - 2
    crit = stats.t.ppf(1 - alpha / 2, df)
    nc = d / np.sqrt(1 / na + 1 / nb)
    # The lower tail vanishes for large nc (scipy then returns NaN).
    return stats.nct.sf(crit, df, nc) + np.nan_to_num(stats.nct.cdf(-crit, df, nc))


mde = []
for na, nb, alpha in [(5, 5, 0.05), (5, 5, 0.0125), (10, 10, 0.05), (3, 7, 0.01), (30, 30, 0.05 / 4)]:
    d = optimize.brentq(lambda d: power(d, na, nb, alpha) - 0.8, 1e-6, 8, xtol=1e-12)
    mde.append({"na": na, "nb": nb, "alpha": alpha, "power": 0.8, "d": float(d)})

curves = []
for n in [2, 7, 150]:
    y = rng.normal(size=n).cumsum()
    x = np.sort(rng.uniform(0, 1000, size=n))
    curves.append(
        {
            "x": x.tolist(),
            "y": y.tolist(),
            "auc": float(np.trapezoid(y, x)),
            "auc_episodes": float(np.trapezoid(y, np.arange(1, n + 1))),
            "final_3": float(np.mean(y[-3:])),
        }
    )

# Equivalence: each one-sided test is scipy's t-test of a shifted sample
# (shifting a changes its mean, not its variance), the interval scipy's
# at 1 - 2 alpha.
tost = []
for (a, b), margins in zip(pairs, [(2.0, 8.0), (5.0, 40.0), (0.1, 1.0), (900.0, 1100.0), (1.0, 4.0)]):
    for margin in margins:
        for equal_var in (False, True):
            lower = stats.ttest_ind(np.add(a, margin), b, equal_var=equal_var, alternative="greater").pvalue
            upper = stats.ttest_ind(np.subtract(a, margin), b, equal_var=equal_var, alternative="less").pvalue
            ci = stats.ttest_ind(a, b, equal_var=equal_var).confidence_interval(0.90)
            tost.append(
                {
                    "a": a,
                    "b": b,
                    "margin": margin,
                    "welch": not equal_var,
                    "alpha": 0.05,
                    "p_lower": float(lower),
                    "p_upper": float(upper),
                    "ci_low": float(ci.low),
                    "ci_high": float(ci.high),
                }
            )

out = {
    "generated_by": "stats/tests/golden/make_golden.py",
    "scipy": __import__("scipy").__version__,
    "numpy": np.__version__,
    "t_tests": tests,
    "describe": describe,
    "corrections": corrections,
    "kendall": kendall,
    "improvement": improvement,
    "hedges": hedges,
    "mde": mde,
    "curves": curves,
    "tost": tost,
}
path = Path(__file__).with_name("golden.json")
path.write_text(json.dumps(out, indent=1) + "\n")
print(f"wrote {path}")
