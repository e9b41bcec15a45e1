"""Statistical tests between methods."""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

from ..validation import as_array, check_same_length

__all__ = ["wilcoxon", "signed_rank_sums"]


def signed_rank_sums(a, b) -> tuple[float, float]:
    """Wilcoxon rank sums of the paired differences ``d = a - b`` (zeros dropped).

    Parameters
    ----------
    a, b : array_like, shape (N,)

    Returns
    -------
    (r_plus, r_minus) : float
        Sum of the ranks of ``|d|`` where ``d > 0`` (``a`` larger) and where ``d < 0``.
    """
    a = as_array(a, "a", ndim=1)
    b = as_array(b, "b", ndim=1)
    check_same_length(a=a, b=b)
    d = a - b
    d = d[d != 0]
    if d.size == 0:
        return 0.0, 0.0
    rk = _st.rankdata(np.abs(d))
    return float(rk[d > 0].sum()), float(rk[d < 0].sum())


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
        ``{"statistic", "p_value", "n", "median_diff", "r_plus", "r_minus"}`` (rank
        sums of :func:`signed_rank_sums`); when all differences are zero the p-value is 1.
    """
    a = as_array(a, "a", ndim=1)
    b = as_array(b, "b", ndim=1)
    check_same_length(a=a, b=b)
    d = a - b
    rp, rm = signed_rank_sums(a, b)
    if np.all(d == 0):
        return {"statistic": 0.0, "p_value": 1.0, "n": int(a.size), "median_diff": 0.0, "r_plus": rp, "r_minus": rm}
    res = _st.wilcoxon(a, b, alternative=alternative)
    return {
        "statistic": float(res.statistic),
        "p_value": float(res.pvalue),
        "n": int(a.size),
        "median_diff": float(np.median(d)),
        "r_plus": rp,
        "r_minus": rm,
    }
