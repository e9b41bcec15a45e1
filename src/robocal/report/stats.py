"""Statistical tests between methods."""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

from ..validation import as_array, check_same_length

__all__ = ["wilcoxon"]


def wilcoxon(a, b, *, alternative: str = "two-sided") -> dict[str, float]:
    """Wilcoxon signed-rank test of paired samples (e.g. per-case RMSE of two methods).

    Parameters
    ----------
    a, b : array_like, shape (N,)
        Paired results.
    alternative : {"two-sided", "less", "greater"}

    Returns
    -------
    dict
        ``{"statistic", "p_value", "n", "median_diff"}``; when all differences
        are zero the p-value is 1.
    """
    a = as_array(a, "a", ndim=1)
    b = as_array(b, "b", ndim=1)
    check_same_length(a=a, b=b)
    d = a - b
    if np.all(d == 0):
        return {"statistic": 0.0, "p_value": 1.0, "n": int(a.size), "median_diff": 0.0}
    res = _st.wilcoxon(a, b, alternative=alternative)
    return {
        "statistic": float(res.statistic),
        "p_value": float(res.pvalue),
        "n": int(a.size),
        "median_diff": float(np.median(d)),
    }
