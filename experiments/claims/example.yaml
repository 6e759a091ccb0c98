# `sweep audit claims experiments/claims/example.yaml`: printed comparisons
# checked against their own summary statistics. Rows 1-2 are docs/results.md's
# offline-mini results as printed there (5 seeds per method); rows 3-4 are
# constructed to show what an inconsistent row looks like.
comparisons:
  - name: IDP final return (last 100 episodes), R4 vs RbRL
    a: {label: R4, mean: 1337, sd: 70, n: 5}
    b: {label: RbRL, mean: 1003, sd: 168, n: 5}
    p: 0.0081
    test: welch
    decimals: {mean: 0, sd: 0, p: 4}
  - name: IDP TAC, R4 vs RbRL
    a: {label: R4, mean: 0.938, sd: 0.008, n: 5}
    b: {label: RbRL, mean: 0.879, sd: 0.023, n: 5}
    t: 5.33
    df: 4.9
    p: 0.0034
    test: welch
    decimals: {mean: 3, sd: 3, t: 2, df: 1, p: 4}
  - name: "constructed: a p from 10 runs per group printed beside n = 5"
    a: {label: A, mean: 10.0, sd: 2.0, n: 5}
    b: {label: B, mean: 7.0, sd: 1.5, n: 5}
    t: 3.79
    p: 0.0015
    test: welch
    decimals: {mean: 1, sd: 1, t: 2, p: 4}
  - name: "constructed: success counts out of 7 episodes whose mean cannot be"
    a: {label: A, mean: 3.44, sd: 1.2, n: 7}
    b: {label: B, mean: 2.00, sd: 1.0, n: 7}
    p: "< 0.05"
    integer_data: true
    decimals: {mean: 2, sd: 1}
