"""Power of the equivalence test pre-registered for experiments/sac-backends.yaml
(docs/results.md, "sac-backends"), by simulation.

The test: Welch's two one-sided tests (TOST) of lean − SB3 at α = 0.05 each,
equivalent when the 90% Welch interval of the difference lies inside ±δ,
with the margin δ = k × the sample SD of SB3's runs. The margin comes from
the data, so the nominal size is only approximate; the last column
measures it (the rate of claiming equivalence when the true difference is
exactly k SD).

    python python_workers/benches/sac_backends/tost_power.py
    python python_workers/benches/sac_backends/tost_power.py --n 16 32 --k 1 --sd-ratio 1.5

`--sd-ratio` draws the lean runs with that many times SB3's SD (the
margin still comes from SB3's), for a design where one arm was seen to
spread more than the other.
"""

import argparse

import numpy as np
from scipy import stats

DRAWS = 40_000


def equivalent(lean, sb3, k, alpha=0.05):
    """Per row of (draws, n) arrays: does TOST claim equivalence?"""
    na, nb = lean.shape[1], sb3.shape[1]
    qa, qb = lean.var(1, ddof=1) / na, sb3.var(1, ddof=1) / nb
    se = np.sqrt(qa + qb)
    df = (qa + qb) ** 2 / (qa**2 / (na - 1) + qb**2 / (nb - 1))
    diff = lean.mean(1) - sb3.mean(1)
    delta = k * sb3.std(1, ddof=1)
    half = stats.t.ppf(1 - alpha, df) * se
    return (diff - half > -delta) & (diff + half < delta)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[5, 8, 10, 16, 24, 70])
    ap.add_argument("--k", type=float, nargs="+", default=[0.5, 1.0, 1.5])
    ap.add_argument("--sd-ratio", type=float, default=1.0)
    args = ap.parse_args()
    rng = np.random.default_rng(20261221)
    print("n per backend, margin k SD: P(equivalence claimed) at a true difference of")
    print(f"(lean SD = {args.sd_ratio:g} x SB3's; differences in SB3's SD)")
    print("   n    k     0 SD  0.25 SD  0.5 SD   k SD (size)")
    for n in args.n:
        for k in args.k:
            rates = []
            for true in (0.0, 0.25, 0.5, k):
                sb3 = rng.standard_normal((DRAWS, n))
                lean = rng.standard_normal((DRAWS, n)) * args.sd_ratio + true
                rates.append(equivalent(lean, sb3, k).mean())
            print(f"{n:4d}  {k:3.1f}  " + "  ".join(f"{r:6.3f}" for r in rates))


if __name__ == "__main__":
    main()
