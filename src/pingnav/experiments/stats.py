"""Small statistics the experiments share."""

from __future__ import annotations

import math

import numpy as np


def t_half_width95(d: np.ndarray) -> float:
    """The half-width of the 95% t interval of the mean of ``d`` (two or more values):
    ``t_{0.975, n-1} * sd / sqrt(n)``."""
    from scipy import stats

    n = len(d)
    return float(stats.t.ppf(0.975, n - 1) * np.std(d, ddof=1) / math.sqrt(n))
