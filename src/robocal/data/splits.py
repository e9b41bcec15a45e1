"""Seeded train/test splitters: random, grouped by run, and seed 002's protocol.

Every function returns integer index arrays so the caller can slice any
number of aligned arrays.
"""

from __future__ import annotations

import numpy as np
from sklearn.model_selection import GroupKFold, KFold, train_test_split

from ..errors import DataError
from ..validation import check_seed

__all__ = ["random_split", "kfold", "grouped_kfold", "protocol_cases", "SPLITS"]

SPLITS = ("random", "grouped", "protocol")


def _seed_int(seed) -> int | None:
    rng = check_seed(seed)
    return int(rng.integers(2**31 - 1)) if seed is not None else None


def random_split(n: int, test_size: float = 0.2, seed=None) -> tuple[np.ndarray, np.ndarray]:
    """Random train/test split of ``n`` samples.

    Returns
    -------
    train_idx, test_idx : ndarray of int
    """
    if n < 2:
        raise DataError(f"need at least 2 samples to split, got {n}.")
    if not 0 < test_size < 1:
        raise DataError(f"test_size must lie in (0, 1), got {test_size}.")
    tr, te = train_test_split(np.arange(n), test_size=test_size, random_state=_seed_int(seed) if seed is not None else 0)
    return np.sort(tr), np.sort(te)


def kfold(n: int, n_splits: int = 5, seed=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Shuffled K-fold over ``n`` samples."""
    kf = KFold(n_splits=n_splits, shuffle=True, random_state=_seed_int(seed) if seed is not None else 0)
    return [(tr, te) for tr, te in kf.split(np.arange(n))]


def grouped_kfold(groups, n_splits: int = 5, seed=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """K-fold in which no group (measurement run) is on both sides.

    Parameters
    ----------
    groups : array_like, shape (N,)
        Group label per sample (e.g. ``RobotCali.run``).
    n_splits : int
        Number of folds; at most the number of groups.
    """
    groups = np.asarray(groups)
    n_groups = np.unique(groups).size
    if n_groups < n_splits:
        raise DataError(f"grouped split needs at least n_splits={n_splits} groups, the data have {n_groups}.")
    gkf = GroupKFold(n_splits=n_splits, shuffle=True, random_state=_seed_int(seed) if seed is not None else 0)
    return [(tr, te) for tr, te in gkf.split(np.arange(groups.size), groups=groups)]


def protocol_cases(
    n: int, n_cases: int = 10, size: int = 200, test_size: float = 0.2, seed=None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seed 002's protocol: ``n_cases`` subsets of ``size`` random samples, each split 80/20.

    Returns
    -------
    list of (train_idx, test_idx)
        Indices into the full dataset.
    """
    if size > n:
        raise DataError(f"protocol case size {size} exceeds the {n} samples available; lower size.")
    rng = check_seed(0 if seed is None else seed)
    cases = []
    for _ in range(n_cases):
        sub = rng.choice(n, size=size, replace=False)
        perm = rng.permutation(size)
        n_test = int(round(test_size * size))
        cases.append((np.sort(sub[perm[n_test:]]), np.sort(sub[perm[:n_test]])))
    return cases
