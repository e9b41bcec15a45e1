"""The bundled RobotCali dataset (ABB IRB 120, draw-wire cable lengths)."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import numpy as np

from .readers import read_table

__all__ = ["RobotCali", "load_robotcali", "runs_from_joints"]

_Q = [f"q{i}" for i in range(1, 7)]


@dataclass(frozen=True)
class RobotCali:
    """RobotCali samples.

    Attributes
    ----------
    q : ndarray, shape (N, 6)
        Joint angles, radians (the file holds degrees; converted once on load).
    L : ndarray, shape (N,)
        Measured draw-wire cable length, mm.
    xyz : ndarray, shape (N, 3)
        The controller's nominal tool position in the base frame, mm.
    run : ndarray of int, shape (N,)
        Measurement-run id: consecutive samples sharing q3..q6.
    source : str
        Attribution.
    """

    q: np.ndarray
    L: np.ndarray
    xyz: np.ndarray
    run: np.ndarray
    source: str

    def __len__(self) -> int:
        return self.q.shape[0]


def runs_from_joints(q: np.ndarray, cols=slice(2, 6), atol: float = float(np.deg2rad(0.15))) -> np.ndarray:
    """Label runs of consecutive samples that share the joint values in ``cols``.

    Parameters
    ----------
    q : ndarray, shape (N, n)
        Joint values.
    cols : slice or index array
        Columns that stay fixed within one run (RobotCali: q3..q6).
    atol : float
        Largest step (rad) still taken as "the same value". The default,
        0.15 deg, absorbs one count of the controller's 0.1 deg display
        jitter inside a run; with it RobotCali has 51 runs.

    Returns
    -------
    ndarray of int, shape (N,)
        Run id per sample, 0-based, increasing.
    """
    sub = np.asarray(q)[:, cols]
    change = np.any(np.abs(np.diff(sub, axis=0)) > atol, axis=1)
    return np.concatenate([[0], np.cumsum(change)]).astype(int)


def load_robotcali() -> RobotCali:
    """Load the bundled RobotCali dataset (1042 samples, 51 runs).

    Returns
    -------
    RobotCali
        Angles in radians (converted from the file's degrees), lengths in mm.

    Notes
    -----
    Source: Z. Li et al., public RobotCali benchmark (GitHub
    Lizhibing1490183152/RobotCali), the data of seed 002. See
    ``robocal/data/bundled/ROBOTCALI.md``.
    """
    ref = resources.files("robocal.data") / "bundled" / "robotcali.csv"
    with resources.as_file(ref) as path:
        df = read_table(path, required=["x", "y", "z", "L"], angle_columns=_Q, angle_unit="deg")
    q = df[_Q].to_numpy(dtype=float)
    return RobotCali(
        q=q,
        L=df["L"].to_numpy(dtype=float),
        xyz=df[["x", "y", "z"]].to_numpy(dtype=float),
        run=runs_from_joints(q),
        source="RobotCali (Z. Li et al.; seed 002), ABB IRB 120 draw-wire data, 1042 samples",
    )
