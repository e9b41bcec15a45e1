"""LM on RobotCali, whole dataset, random 80/20 (split seed 0): is the solver or the model the limit?

An independent plain least-squares fit (its own standard-DH forward kinematics in numpy, scipy's
Levenberg-Marquardt on all 24 DH parameters and the fixed point Pd, finite-difference Jacobian, no
identifiability analysis) is the reference. If ``GeometricCalibrator`` reaches the same training cost,
the held-out RMSE it gets is what a geometric model of this data can give on this split.
"""

import os
import warnings

import numpy as np
import pytest
from scipy.optimize import least_squares

from robocal.calibrate import GeometricCalibrator
from robocal.data import load_robotcali
from robocal.data.splits import random_split
from robocal.errors import IdentifiabilityWarning
from robocal.robots import get

FULL = os.environ.get("ROBOCAL_FULL") == "1"

# nominal IRB 120, standard DH (mm, rad): a, d, alpha, theta offset (the dataset's SOURCE.md)
_P0 = np.concatenate([[0, 270, 70, 0, 0, 0.0], [290, 0, 0, 302, 0, 72.0],
                      np.deg2rad([-90, 0, -90, 90, -90, 0]), np.deg2rad([0, -90, 0, 0, 0, 0])])


def _tool(X, q):
    """Tool positions (P, M, 3) for P parameter rows X (P, >=24) at joints q (M, 6)."""
    P, M = X.shape[0], q.shape[0]
    T = np.broadcast_to(np.eye(4), (P, M, 4, 4)).copy()
    for i in range(6):
        a, d, al, th = (X[:, k * 6 + i, None] for k in range(4))
        t = q[None, :, i] + th
        ct, st = np.cos(t), np.sin(t)
        ca, sa = np.cos(al) + 0 * t, np.sin(al) + 0 * t
        A = np.zeros((P, M, 4, 4))
        A[..., 0, :] = np.stack([ct, -st * ca, st * sa, a * ct], -1)
        A[..., 1, :] = np.stack([st, ct * ca, -ct * sa, a * st], -1)
        A[..., 2, 1], A[..., 2, 2], A[..., 2, 3], A[..., 3, 3] = sa, ca, d + 0 * t, 1.0
        T = T @ A
    return T[..., :3, 3]


def _dist(X, q):
    """Cable lengths (P, M) for parameter rows X (P, 27): 24 DH + Pd."""
    return np.linalg.norm(_tool(X, q) - X[:, None, 24:27], axis=-1)


def _plain_fit(q, L, x0=None, max_nfev=None):
    """Independent reference fit from ``x0`` (default: nominal DH, sphere-fitted Pd); returns (27,)."""
    if x0 is None:
        p = _tool(_P0[None], q)[0]  # sphere fit of Pd to the nominal positions (linear in Pd, |Pd|^2)
        A = np.c_[2 * p, np.ones(len(p))]
        x0 = np.r_[_P0, np.linalg.lstsq(A, (p**2).sum(1) - L**2, rcond=None)[0][:3]]

    def jac(x):  # central differences, all 27 perturbed vectors in one batched pass
        h = 1e-6 * np.maximum(1.0, np.abs(x))
        return ((_dist(x + np.diag(h), q) - _dist(x - np.diag(h), q)) / (2 * h[:, None])).T

    res = least_squares(lambda x: _dist(x[None], q)[0] - L, x0, jac=jac, method="lm", x_scale="jac",
                        xtol=1e-10, ftol=1e-10, max_nfev=max_nfev)
    return res.x


def _as_reference(cal):
    """The calibrator's estimate in the reference layout (a, d, alpha, theta by joint, then Pd)."""
    v = dict(zip(cal.param_names_, cal.theta_))
    return np.array([v[f"{k}{i}"] for k in ("a", "d", "alpha", "theta") for i in range(1, 7)]
                    + [v["pd_x"], v["pd_y"], v["pd_z"]])


def _rmse(r):
    return float(np.sqrt(np.mean(np.asarray(r) ** 2)))


@pytest.fixture(scope="module")
def split_fits():
    d = load_robotcali()
    tr, te = random_split(len(d), 0.2, seed=0)
    out = {"data": (d.q[tr], d.L[tr], d.q[te], d.L[te])}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        for relin in (0, 2):
            # plain least squares (priors=False): these tests check LM against an independent least-squares fit
            cal = GeometricCalibrator(get("abb_irb120"), measurement="distance", relinearize=relin,
                                      priors=False).fit(d.q[tr], d.L[tr])
            out[relin] = {"train": cal.train_rmse_, "test": _rmse(cal.residuals(d.q[te], d.L[te])),
                          "nominal_test": _rmse(cal.predict_nominal(d.q[te]) - d.L[te]), "x": _as_reference(cal)}
    return out


def test_lm_estimate_is_a_least_squares_optimum(split_fits):
    """The independent model agrees with ours at our estimate, and its own LM cannot improve on it."""
    qtr, Ltr, qte, Lte = split_fits["data"]
    ours = split_fits[2]
    x = ours["x"]
    assert _rmse(_dist(x[None], qtr)[0] - Ltr) == pytest.approx(ours["train"], abs=1e-6)
    assert _rmse(_dist(x[None], qte)[0] - Lte) == pytest.approx(ours["test"], abs=1e-6)
    polished = _plain_fit(qtr, Ltr, x0=x, max_nfev=200)
    assert _rmse(_dist(polished[None], qtr)[0] - Ltr) > ours["train"] - 2e-3
    # the default (parameters redundant at the nominal geometry stay fixed) costs training fit
    assert split_fits[0]["train"] > ours["train"] + 0.1
    # both are a real improvement on the nominal robot with a fitted fixed point
    assert ours["test"] < 0.65 * ours["nominal_test"] and split_fits[0]["test"] < 0.75 * ours["nominal_test"]


@pytest.mark.slow
def test_independent_fit_from_nominal_finds_the_same_optimum(split_fits):
    """The reference fit started at the nominal geometry converges to our training RMSE (90 s: ROBOCAL_FULL=1)."""
    if not FULL:
        pytest.skip("the independent from-nominal fit takes about 90 s; run with ROBOCAL_FULL=1")
    qtr, Ltr, qte, Lte = split_fits["data"]
    x = _plain_fit(qtr, Ltr)
    assert _rmse(_dist(x[None], qtr)[0] - Ltr) == pytest.approx(split_fits[2]["train"], abs=2e-3)
    assert _rmse(_dist(x[None], qte)[0] - Lte) == pytest.approx(split_fits[2]["test"], abs=1e-2)


@pytest.mark.xfail(strict=True, reason=(
    "the 1.45 mm reference (held-out LM RMSE <= 1.45 mm on a random 80/20 of RobotCali) is not reached on split "
    "seed 0: the least-squares optimum of all 24 DH parameters + Pd gives 1.55 mm there (1.37-1.55 over split "
    "seeds 0-9, mean 1.43); the residual is per-run cable offsets, which no geometry explains"))
def test_reference_lm_random_at_most_1_45(split_fits):
    assert min(split_fits[0]["test"], split_fits[2]["test"]) <= 1.45
