"""95% intervals the reports draw and tabulate: a mean's (Student's t, over seeds or episodes)
and a success rate's (Wilson's score interval, which stays inside [0, 1] and keeps its width at
0 of n and n of n, where the normal approximation's collapses to a point)."""

from __future__ import annotations

import math

import numpy as np

# Student's t, 97.5% quantile, by degrees of freedom (two-sided 95% interval of a mean)
_T975 = {1: 12.706205, 2: 4.302653, 3: 3.182446, 4: 2.776445, 5: 2.570582, 6: 2.446912, 7: 2.364624,
         8: 2.306004, 9: 2.262157, 10: 2.228139, 12: 2.178813, 15: 2.131450, 20: 2.085963, 30: 2.042272}


def t_quantile(df: int) -> float:
    """Student's t 97.5% quantile (df >= 1); between tabulated values the next smaller df's (wider)."""
    if df < 1:
        return math.nan
    keys = [k for k in sorted(_T975) if k <= df]
    return _T975[keys[-1]] if df <= 30 else 1.959964


def mean_ci(values) -> tuple[float, float, float]:
    """(mean, low, high): the mean (over seeds, episodes) with its two-sided 95% t interval (NaN bounds
    for one value)."""
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=np.float64)
    if len(v) == 0:
        return math.nan, math.nan, math.nan
    m = float(v.mean())
    if len(v) < 2:
        return m, math.nan, math.nan
    half = t_quantile(len(v) - 1) * float(v.std(ddof=1)) / math.sqrt(len(v))
    return m, m - half, m + half


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """(low, high): the 95% Wilson score interval of a success rate, `successes` of `n` (NaN for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def unit_mean_ci(values) -> tuple[float, float, float]:
    """`mean_ci` of values in [0, 1] (success rates, SPLs), its bounds kept within [0, 1] (NaN stays
    NaN: no interval)."""
    m, low, high = mean_ci(values)
    return m, float(np.clip(low, 0.0, 1.0)), float(np.clip(high, 0.0, 1.0))
