"""Uncertainty of identified parameters and of predicted positions.

The calibrators (:class:`~robocal.calibrate.GeometricCalibrator`,
:class:`~robocal.calibrate.DeltaCalibrator`) identify parameters by least
squares. At the solution, with the Jacobian ``J`` (m equations by p identified
parameters) of the residual vector ``r`` the fit minimised, the classical
(Gauss-Newton, linearised) estimate of the parameter covariance is

``Cov = s^2 (J^T J)^-1``,  ``s^2 = RSS / (m - p)``,  ``RSS = r . r``,

computed here from the SVD of the column-scaled Jacobian (columns scaled to
unit norm, so that mm and rad columns do not spoil the conditioning). Only the
identified (free) parameters have a covariance: parameters fixed by the
identifiability test, or merged into others, carry no uncertainty of their own
(their standard error is reported as None, "fixed").

The estimate assumes what ordinary least squares assumes: independent residuals
of equal variance (for pose data, the orientation residuals are already
weighted by ``rotation_weight`` in the residual vector, so equal variance means
``rotation_weight * sigma_rot = sigma_pos``), a model that explains the data
up to noise, and a fit that reached the minimum. Unmodelled errors inflate
``s^2`` but are correlated between neighbouring poses, which the formula does
not know; a bootstrap over measurement runs (:func:`bootstrap_indices` with
groups) is the honest check there.

Functions
---------
:func:`parameter_covariance`
    ``Cov``, standard errors, ``s^2`` and degrees of freedom from ``J`` and ``r``.
:func:`t_quantile`, :func:`ellipsoid_quantile`
    Two-sided Student-t quantile; the Hotelling-type quantile ``k F(k, dof)`` of
    a k-dimensional confidence ellipsoid.
:func:`propagate_covariance`
    Covariance of predictions ``J_pred Cov J_pred^T`` per sample.
:func:`interval_coverage`
    Fraction of errors inside their predicted intervals (per component or ellipsoid).
:func:`registration_covariance`
    Covariance after re-registering some parameters from new points with the others held.
:func:`bootstrap_indices`, :func:`bootstrap_summary`
    Seeded resampling of samples or of groups (runs), and the summary of the refits.

Units: whatever the Jacobian's columns carry (mm, rad); the calibrators convert
angles to degrees at the border.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import DataError, IdentifiabilityWarning, ShapeError
from ..validation import check_seed

__all__ = ["ParameterCovariance", "parameter_covariance", "t_quantile", "ellipsoid_quantile",
           "propagate_covariance", "interval_coverage", "registration_covariance", "bootstrap_indices",
           "bootstrap_summary", "covariance_to_json", "covariance_from_json", "LEVEL"]

#: default confidence level of the intervals
LEVEL = 0.95


@dataclass(frozen=True)
class ParameterCovariance:
    """Linearised covariance of least-squares parameters.

    Attributes
    ----------
    names : list of str
        Parameters (the identified ones), in the order of ``covariance``.
    covariance : ndarray, shape (p, p)
        ``s^2 (J^T J)^-1`` in the parameters' units (mm^2, rad^2, mm rad).
    std : ndarray, shape (p,)
        Standard errors, ``sqrt(diag(covariance))``.
    residual_variance : float
        ``s^2 = RSS / dof`` (mm^2; nan when dof is 0).
    dof : int
        Degrees of freedom ``m - p``.
    n_equations : int
        ``m``, the length of the residual vector.
    rank : int
        Numerical rank of the scaled Jacobian (``p`` when every parameter is
        identifiable; less means the variances of some directions are lower bounds).
    condition_number : float
        Condition number of the column-scaled Jacobian.
    """

    names: list
    covariance: np.ndarray
    std: np.ndarray
    residual_variance: float
    dof: int
    n_equations: int
    rank: int
    condition_number: float

    def quantile(self, level: float = LEVEL) -> float:
        """Two-sided Student-t quantile with ``dof`` degrees of freedom (:func:`t_quantile`)."""
        return t_quantile(level, self.dof)

    def intervals(self, values, level: float = LEVEL) -> np.ndarray:
        """Confidence intervals ``values +- t * std``, shape (p, 2)."""
        v = np.asarray(values, float)
        if v.shape != self.std.shape:
            raise ShapeError(f"values must have one entry per parameter, shape {self.std.shape}, got {v.shape}.")
        h = self.quantile(level) * self.std
        return np.column_stack([v - h, v + h])


def t_quantile(level: float = LEVEL, dof=None) -> float:
    """Two-sided quantile: ``P(|T| <= t) = level`` for Student's t with ``dof`` degrees of freedom.

    ``dof=None`` or infinite gives the normal quantile (1.96 at 95 %); ``dof < 1`` gives nan.
    """
    from scipy import stats

    level = _check_level(level)
    if dof is None or not np.isfinite(dof):
        return float(stats.norm.ppf(0.5 + level / 2))
    if dof < 1:
        return float("nan")
    return float(stats.t.ppf(0.5 + level / 2, dof))


def ellipsoid_quantile(k: int, level: float = LEVEL, dof=None) -> float:
    """Threshold of the squared Mahalanobis distance of a k-dimensional confidence ellipsoid.

    ``e^T C^-1 e <= c`` holds with probability ``level``: ``c = chi2_k(level)``
    for a known covariance (``dof=None``), ``c = k F(k, dof)(level)`` when ``C`` is
    scaled by an estimated residual variance with ``dof`` degrees of freedom.
    """
    from scipy import stats

    level = _check_level(level)
    if dof is None or not np.isfinite(dof):
        return float(stats.chi2.ppf(level, k))
    if dof < 1:
        return float("nan")
    return float(k * stats.f.ppf(level, k, dof))


def _check_level(level) -> float:
    try:
        lv = float(level)
    except (TypeError, ValueError):
        lv = float("nan")
    if not 0.0 < lv < 1.0:
        raise DataError(f"level must be a probability strictly between 0 and 1 (e.g. 0.95), got {level!r}.")
    return lv


def parameter_covariance(J, r, names=None, *, n_equations: int | None = None, rcond: float | None = None) \
        -> ParameterCovariance:
    """Covariance of least-squares parameters at the solution: ``s^2 (J^T J)^-1``.

    Parameters
    ----------
    J : array_like, shape (m, p)
        Jacobian of the residual vector with respect to the identified
        parameters, at the solution (weighted exactly as the residuals are).
    r : array_like, shape (m,)
        Residual vector at the solution (the one whose sum of squares the fit minimised).
    names : sequence of str, optional
        Parameter names (default ``p0, p1, ...``).
    n_equations : int, optional
        ``m`` when it differs from ``len(r)`` (not normally needed).
    rcond : float, optional
        Relative singular-value cut-off of the scaled Jacobian (default
        ``max(m, p) * eps``). Directions below it are left out of the inverse
        (pseudo-inverse) and an :class:`IdentifiabilityWarning` says so.

    Returns
    -------
    ParameterCovariance

    Raises
    ------
    ShapeError
        ``J`` and ``r`` do not match.
    DataError
        Non-finite values in ``J`` or ``r``.
    """
    J = np.asarray(J, float)
    r = np.asarray(r, float).reshape(-1)
    if J.ndim != 2 or J.shape[0] != r.size:
        raise ShapeError(f"J must have shape (m, p) with m = len(r) = {r.size} residuals, got {J.shape}.")
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
        raise DataError("the Jacobian or the residuals at the solution have non-finite values; the fit did not "
                        "converge to a valid point, so no covariance can be computed (refit, e.g. with method='lm').")
    m, p = J.shape
    m = int(n_equations) if n_equations is not None else m
    names = [f"p{i}" for i in range(p)] if names is None else list(names)
    if len(names) != p:
        raise ShapeError(f"names has {len(names)} entries for {p} Jacobian columns.")
    dof = int(m - p)
    rss = float(r @ r)
    s2 = rss / dof if dof > 0 else float("nan")
    if p == 0:
        return ParameterCovariance(names, np.zeros((0, 0)), np.zeros(0), s2, dof, m, 0, float("nan"))
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    U, s, Vt = np.linalg.svd(J / safe, full_matrices=False)
    tol = (max(J.shape) * np.finfo(float).eps if rcond is None else float(rcond)) * (s[0] if s.size else 0.0)
    keep = s > tol
    rank = int(keep.sum())
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    if rank < p or np.any(norms == 0):
        warnings.warn(f"the scaled Jacobian has rank {rank} of {p} at the solution: the covariance leaves the "
                      "unidentifiable directions out (their variances are lower bounds); identify fewer parameters.",
                      IdentifiabilityWarning, stacklevel=3)
    V = Vt[keep].T / s[keep]  # (p, rank): (Js^T Js)^+ = V V^T
    inv = (V @ V.T) / np.outer(safe, safe)
    cov = s2 * inv
    cov = 0.5 * (cov + cov.T)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return ParameterCovariance(names, cov, std, s2, dof, m, rank, cond)


def propagate_covariance(Jp, cov) -> np.ndarray:
    """Covariance of predictions from the parameter covariance: ``Jp Cov Jp^T`` per sample.

    Parameters
    ----------
    Jp : array_like, shape (M, k, p) or (M, p)
        Jacobian of each sample's k predicted values (or one value) with respect
        to the parameters of ``cov``.
    cov : array_like, shape (p, p)

    Returns
    -------
    ndarray, shape (M, k, k) (or (M,) variances for a (M, p) Jacobian)
    """
    Jp = np.asarray(Jp, float)
    C = np.asarray(cov, float)
    if Jp.shape[-1] != C.shape[0] or C.shape[0] != C.shape[-1]:
        raise ShapeError(f"Jacobian columns ({Jp.shape[-1]}) must match the covariance ({C.shape}).")
    if Jp.ndim == 2:
        return np.einsum("mp,pq,mq->m", Jp, C, Jp)
    return np.einsum("mip,pq,mjq->mij", Jp, C, Jp)


def interval_coverage(err, cov, *, level: float = LEVEL, dof=None, kind: str = "component"):
    """Which errors lie inside their predicted confidence regions.

    Parameters
    ----------
    err : array_like, shape (M, k) or (M,)
        Errors (e.g. true minus predicted positions, mm).
    cov : array_like, shape (M, k, k), or (M, k) / (M,) variances
        Their predicted covariance (:func:`propagate_covariance`) or variances.
    level : float
    dof : int, optional
        Degrees of freedom of the residual variance (Student t / F quantiles); None: normal / chi-square.
    kind : {"component", "ellipsoid"}
        ``"component"``: each coordinate inside ``+- t std`` (M * k checks);
        ``"ellipsoid"``: each sample inside its k-dimensional ellipsoid
        (``e^T C^-1 e <= ellipsoid_quantile``, M checks).

    Returns
    -------
    fraction : float
        Fraction of the checks inside.
    inside : ndarray of bool, shape (M, k) or (M,)
    """
    e = np.asarray(err, float)
    C = np.asarray(cov, float)
    if e.ndim == 1:
        e = e[:, None]
    M, k = e.shape
    if kind not in ("component", "ellipsoid"):
        raise DataError(f"kind must be 'component' or 'ellipsoid', got {kind!r}.")
    if C.shape == (M, k, k):
        var = np.diagonal(C, axis1=1, axis2=2)
    elif C.shape in ((M, k), (M,)):
        var = C.reshape(M, k)
        C = None
    else:
        raise ShapeError(f"cov must have shape ({M}, {k}, {k}) or ({M}, {k}) for errors of shape {e.shape}, got {C.shape}.")
    if kind == "component" or k == 1:
        inside = np.abs(e) <= t_quantile(level, dof) * np.sqrt(var)
        out = inside if np.ndim(err) > 1 else inside[:, 0]
        return float(inside.mean()), out
    if C is None:
        C = np.einsum("mi,ij->mij", var, np.eye(k))
    d2 = np.einsum("mi,mi->m", e, np.linalg.solve(C, e[..., None])[..., 0])
    inside = d2 <= ellipsoid_quantile(k, level, dof)
    return float(inside.mean()), inside


def registration_covariance(Jr, Jg, cov_g, residual_variance: float) -> np.ndarray:
    """Covariance of (kept parameters, re-registered parameters) after a re-registration.

    Some parameters (the kept ``g``, e.g. the robot's geometry) come from an
    earlier fit with covariance ``cov_g``; others (``x``, e.g. a new instrument
    frame) are re-identified by least squares from new points with ``g`` held.
    Linearised, ``dx = -A dg - (Jr^T Jr)^-1 Jr^T noise`` with
    ``A = (Jr^T Jr)^-1 Jr^T Jg``, so

    ``Cov(x) = A cov_g A^T + s^2 (Jr^T Jr)^-1``, ``Cov(x, g) = -A cov_g``.

    Parameters
    ----------
    Jr : array_like, shape (m, pr)
        Jacobian of the new points' residuals with respect to the re-registered parameters.
    Jg : array_like, shape (m, pg)
        ... with respect to the kept parameters.
    cov_g : array_like, shape (pg, pg)
    residual_variance : float
        Noise variance per equation (the earlier fit's ``s^2``: a few
        registration points give a poor estimate of their own).

    Returns
    -------
    ndarray, shape (pg + pr, pg + pr)
        Kept parameters first, then the re-registered ones.
    """
    Jr = np.asarray(Jr, float)
    Jg = np.asarray(Jg, float)
    Cg = np.asarray(cov_g, float)
    nr = np.linalg.norm(Jr, axis=0)
    nr = np.where(nr > 0, nr, 1.0)
    pinv = np.linalg.pinv(Jr / nr) / nr[:, None]  # (pr, m) = (Jr^T Jr)^-1 Jr^T
    A = pinv @ Jg
    Cx = A @ Cg @ A.T + float(residual_variance) * (pinv @ pinv.T)
    Cxg = -A @ Cg
    out = np.block([[Cg, Cxg.T], [Cxg, Cx]])
    return 0.5 * (out + out.T)


def bootstrap_indices(n: int, n_boot: int, *, seed=0, groups=None):
    """Seeded bootstrap resamples of ``n`` samples, or of their groups (runs).

    Parameters
    ----------
    n : int
        Number of samples.
    n_boot : int
        Number of resamples.
    seed : int or Generator
    groups : array_like, shape (n,), optional
        Group label per sample: whole groups are drawn with replacement (a
        cluster bootstrap, for measurements taken in runs that share errors).

    Yields
    ------
    ndarray of int
        Sample indices of one resample (length n, or the sizes of the drawn groups).
    """
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 2:
        raise DataError(f"the bootstrap needs at least 2 resamples; got n={n_boot!r}.")
    rng = check_seed(seed)
    if groups is None:
        for _ in range(int(n_boot)):
            yield rng.integers(0, n, size=n)
        return
    g = np.asarray(groups)
    if g.shape != (n,):
        raise ShapeError(f"groups must have one label per sample, shape ({n},), got {g.shape}.")
    labels = list(dict.fromkeys(g.tolist()))
    if len(labels) < 2:
        raise DataError(f"a bootstrap over groups needs at least 2 groups (runs); these data have {len(labels)}. "
                        "Bootstrap over samples instead (groups=None).")
    members = [np.flatnonzero(g == lab) for lab in labels]
    for _ in range(int(n_boot)):
        pick = rng.integers(0, len(labels), size=len(labels))
        yield np.concatenate([members[i] for i in pick])


def bootstrap_summary(samples, estimate, names, *, level: float = LEVEL, groups: bool = False) -> dict:
    """Standard errors and percentile intervals of bootstrap refits.

    Parameters
    ----------
    samples : array_like, shape (B, p)
        Refitted parameter values (nan where a refit did not identify the parameter).
    estimate : array_like, shape (p,)
        The fit on all data.
    names : sequence of str

    Returns
    -------
    dict
        ``{"n", "n_valid", "over", "names", "estimate", "std", "covariance", "interval",
        "samples"}``: ``std`` (p,) the bootstrap standard deviation (ddof 1),
        ``interval`` (p, 2) the percentile interval at ``level``, ``covariance``
        (p, p) over the refits where every parameter was identified.
    """
    S = np.asarray(samples, float)
    est = np.asarray(estimate, float)
    a = (1.0 - _check_level(level)) / 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        std = np.nanstd(S, axis=0, ddof=1)
        lo = np.nanquantile(S, a, axis=0)
        hi = np.nanquantile(S, 1.0 - a, axis=0)
    full = np.all(np.isfinite(S), axis=1)
    cov = np.cov(S[full], rowvar=False) if full.sum() > 1 else np.full((S.shape[1],) * 2, np.nan)
    return {"n": int(S.shape[0]), "n_valid": int(full.sum()), "over": "groups" if groups else "samples",
            "level": float(level), "names": list(names), "estimate": est, "std": std,
            "covariance": np.atleast_2d(cov), "interval": np.column_stack([lo, hi]), "samples": S}


def covariance_to_json(cov: ParameterCovariance | None):
    """JSON form of a :class:`ParameterCovariance` (floats kept exactly; non-finite scalars as "inf", "nan")."""
    if cov is None:
        return None

    def f(x):
        x = float(x)
        return x if np.isfinite(x) else str(x)

    return {"names": list(cov.names), "covariance": [[f(v) for v in row] for row in np.asarray(cov.covariance)],
            "std": [f(v) for v in cov.std], "residual_variance": f(cov.residual_variance), "dof": int(cov.dof),
            "n_equations": int(cov.n_equations), "rank": int(cov.rank), "condition_number": f(cov.condition_number)}


def covariance_from_json(d) -> ParameterCovariance | None:
    """Inverse of :func:`covariance_to_json`."""
    if d is None:
        return None

    def f(x):
        return float("nan") if x is None else float(x)

    names = list(d["names"])
    C = np.array([[f(v) for v in row] for row in d["covariance"]], float).reshape(len(names), len(names))
    std = np.array([f(v) for v in d["std"]], float)
    if std.shape != (len(names),):
        raise ValueError(f"std has shape {std.shape}, expected ({len(names)},)")
    return ParameterCovariance(names, C, std, f(d["residual_variance"]), int(d["dof"]), int(d["n_equations"]),
                               int(d["rank"]), f(d.get("condition_number")))


def set_estimator_uncertainty(est, cov, values, keep=None) -> None:
    """Set an estimator's ``uncertainty_``, ``covariance_``, ``std_errors_`` and ``intervals_``.

    Parameters
    ----------
    est : calibrator
    cov : ParameterCovariance or None
        None: no covariance known (``covariance_`` None, empty dicts).
    values : array_like, shape (p,)
        The estimates the intervals bracket, in the order of ``cov.names``.
    keep : container of str, optional
        Names that get an interval (default all); the others keep only their std error.
    """
    est.uncertainty_ = cov
    if cov is None:
        est.covariance_, est.std_errors_, est.intervals_ = None, {}, {}
        return
    est.covariance_ = cov.covariance
    est.std_errors_ = {nm: float(v) for nm, v in zip(cov.names, cov.std)}
    iv = cov.intervals(np.asarray(values, float), LEVEL) if cov.names else np.zeros((0, 2))
    est.intervals_ = {nm: (float(a), float(b)) for nm, (a, b) in zip(cov.names, iv) if keep is None or nm in keep}


def prediction_summary(pred, J, cov: ParameterCovariance, level: float = LEVEL) -> dict:
    """A prediction with its standard deviation, intervals and error ellipsoid (``predict_uncertainty``).

    Parameters
    ----------
    pred : ndarray, shape (M,) or (M, k)
        The prediction, mm.
    J : ndarray, shape (M, k, p)
        Its Jacobian with respect to ``cov.names``.
    cov : ParameterCovariance
    level : float

    Returns
    -------
    dict
        ``prediction``, ``std`` (the shape of ``pred``), ``lower``, ``upper``
        (Student t per component), ``covariance`` (M, k, k), ``quantile``,
        ``ellipsoid_quantile``, ``level`` and, for k >= 3, ``radius`` (M,): a
        conservative bound on the length of the position error at ``level``, mm.
    """
    C = propagate_covariance(J, cov.covariance)
    std = np.sqrt(np.clip(np.diagonal(C, axis1=1, axis2=2), 0.0, None))
    std = std[:, 0] if np.ndim(pred) == 1 else std
    t = t_quantile(level, cov.dof)
    k = C.shape[1]
    c = ellipsoid_quantile(min(k, 3), level, cov.dof)
    out = {"prediction": pred, "std": std, "lower": pred - t * std, "upper": pred + t * std, "covariance": C,
           "quantile": t, "ellipsoid_quantile": c, "level": float(level)}
    if k >= 3:
        lam = np.linalg.eigvalsh(C[:, :3, :3])[:, -1]
        out["radius"] = np.sqrt(c * np.clip(lam, 0.0, None))
    return out


def bootstrap_calibrator(cal, q, y, groups=None, *, n: int = 100, seed=0, runs=None, level: float = LEVEL) -> dict:
    """Bootstrap a fitted :class:`~robocal.calibrate.GeometricCalibrator`: refit on resampled data.

    Each resample refits a clone of ``cal`` (same hyperparameters, ``identify``
    restricted to the parameters identified by ``cal``; no re-linearisation without priors) on
    ``n_samples`` samples drawn with replacement, or on whole runs drawn with
    replacement (``runs``: a cluster bootstrap, for data measured in runs).

    Parameters
    ----------
    cal : GeometricCalibrator
        Fitted on ``q, y, groups``.
    q, y, groups
        The training data given to ``fit``.
    n : int
        Number of resamples (at least 2; 100 or more for intervals).
    seed : int or Generator
    runs : array_like, shape (M,), optional
        Run label per sample: resample runs instead of samples.
    level : float
        Level of the percentile intervals.

    Returns
    -------
    dict
        ``names`` (the identified parameters), ``estimate``, ``std`` (mm, rad),
        ``interval`` (p, 2) percentile intervals, ``covariance``, ``samples``
        (n, p; nan where a refit did not identify a parameter), ``n``,
        ``n_valid``, ``over`` ("samples" or "groups"), ``seed``.
    """
    from sklearn.base import clone

    cov = getattr(cal, "uncertainty_", None)
    if cov is None:
        raise DataError("this calibration has no parameter covariance (not fitted, or a file written by an older "
                        "robocal); fit it with this robocal before bootstrapping it.")
    q = np.asarray(q, float)
    M = q.shape[0]
    y = np.asarray(y, float)
    if len(y) != M:
        raise DataError(f"q has {M} rows but y has {len(y)}; pass the training data given to fit.")
    g = None if groups is None else np.asarray(groups)
    rb_names = set(cal.robot_nominal_.param_names())
    ident = [nm for nm in cal.identified_ if nm in rb_names] or cal.identify
    names = list(cov.names)
    est = np.array([cal.theta_[cal.param_names_.index(nm)] for nm in names], float)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise DataError(f"the bootstrap needs at least 2 resamples (100 or more for intervals); got n={n!r}.")
    S = np.full((int(n), len(names)), np.nan)
    for b, idx in enumerate(bootstrap_indices(M, n, seed=seed, groups=runs)):
        # the parameters identified here; with priors the refit re-judges them at its estimate as the fit did
        relin = getattr(cal, "relinearize_", 0) if getattr(cal, "prior_sigma_", None) is not None else 0
        est_b = clone(cal).set_params(identify=ident, relinearize=relin, progress=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                est_b.fit(q[idx], y[idx], None if g is None else g[idx])
            except (DataError, np.linalg.LinAlgError):
                continue
        pos = {nm: i for i, nm in enumerate(est_b.param_names_)}
        got = set(est_b.identified_)
        S[b] = [est_b.theta_[pos[nm]] if nm in got else np.nan for nm in names]
    out = bootstrap_summary(S, est, names, level=level, groups=runs is not None)
    out["seed"] = seed if isinstance(seed, (int, np.integer, type(None))) else None
    return out


def bootstrap_to_json(b):
    """A bootstrap summary without its samples (names, std, interval, covariance, counts), JSON-able."""
    if b is None:
        return None

    def f(x):
        x = float(x)
        return x if np.isfinite(x) else str(x)

    return {"names": list(b["names"]), "estimate": [f(v) for v in b["estimate"]], "std": [f(v) for v in b["std"]],
            "interval": [[f(v) for v in row] for row in np.asarray(b["interval"])],
            "covariance": [[f(v) for v in row] for row in np.atleast_2d(b["covariance"])],
            "n": int(b["n"]), "n_valid": int(b["n_valid"]), "over": b["over"], "level": float(b["level"]),
            "seed": b.get("seed")}


def bootstrap_from_json(d) -> dict:
    """Inverse of :func:`bootstrap_to_json` (arrays restored)."""
    out = dict(d)
    for k in ("estimate", "std", "interval", "covariance"):
        out[k] = np.array(d[k], dtype=float)
    return out
