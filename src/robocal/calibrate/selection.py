"""The calibration stack chosen from the data: cross-validated stages, one calibration that predicts through them.

:func:`select_calibration` compares candidate models by K-fold
cross-validation on the training samples (grouped by run or session where
the data have them, so that near-identical configurations do not leak
between folds) and keeps, step by step, the simplest candidate whose
cross-validated RMSE is within one standard error of the best:

1. **geometry**: the joint geometry with priors of a manufacturing tolerance
   (1 mm, 0.25 deg), the default weak priors ten times wider
   (:data:`robocal.calibrate.problem.DEFAULT_PRIORS`), a hundred times wider,
   and no priors (plain least squares) -- in that order of complexity, so data
   that need more freedom get it only when it predicts better on held-out folds;
2. **physics**, on top of the chosen geometry: joint compliance under gravity
   (``compliance=True``; without link masses where the calibrator's lumped
   model allows it) and thermal growth, the latter only where the
   temperature span can identify it (a metal's 12 ppm/K over the span and the
   robot's reach moves the tool by more than twice the noise);
3. **a learned residual stage** on top: none, a joint-frame GP
   (:class:`~robocal.calibrate.ResidualModel`, position data) or an
   :class:`~robocal.calibrate.ErrorCompensator` GP on the joint angles. In the
   folds the GP learns its kernel's hyperparameters on 200 points (the final
   stage on 400), then is conditioned on all of the fold's training points.

The result is a :class:`StagedCalibration`: the geometric (and physical)
calibration fitted on all samples, plus the kept learned stage fitted on its
residuals; ``predict(q)`` goes through every kept stage. It saves to a folder
that :func:`load_calibration` reads back.

Units: mm and radians.
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, ModelFileError
from ..report.io import write_text_atomic

__all__ = ["Candidate", "StagedCalibration", "select_calibration", "load_calibration", "learned_stage",
           "STAGED_FORMAT", "PRIOR_SCALES"]

STAGED_FORMAT = "robocal.StagedCalibration"
STAGED_VERSION = 1

#: prior widths tried for the geometry, simplest first: a scale of the default priors
#: (:data:`robocal.calibrate.problem.DEFAULT_PRIORS`: 0.1 = manufacturing tolerances); False: no priors
PRIOR_SCALES = (0.1, 1.0, 10.0, False)

#: a metal's linear expansion (1 / K), to judge whether a temperature span can identify thermal growth
_METAL_EXPANSION = 12e-6


@dataclass
class Candidate:
    """One model compared by :func:`select_calibration`.

    Attributes
    ----------
    name : str
        Its label in the table (words, for a reader).
    stages : tuple of str
        ``"geometric"``, ``"compliance"``, ``"thermal"``, ``"residual"`` (joint-frame GP) or ``"compensator"``.
    calibrator : dict
        :class:`GeometricCalibrator` keywords of its geometric / physical part.
    learned : str or None
        ``None``, ``"residual"`` or ``"compensator"``.
    """

    name: str
    stages: tuple
    calibrator: dict = field(default_factory=dict)
    learned: str | None = None


def _rmse(e) -> float:
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(e**2 if e.ndim == 1 else np.sum(e**2, axis=1))))


def _folds(n: int, groups, cv: int, seed: int) -> tuple[list, str]:
    from sklearn.model_selection import GroupKFold, KFold

    if groups is not None:
        g = np.asarray(groups)
        k = min(cv, len(np.unique(g)))
        if k >= 2:
            return list(GroupKFold(n_splits=k).split(np.zeros(n), groups=g)), f"grouped {k}-fold (by run)"
    k = min(cv, n)
    if k < 2:
        raise DataError(f"cross-validation needs at least 2 samples, got {n}.")
    return list(KFold(n_splits=k, shuffle=True, random_state=seed).split(np.zeros(n))), f"random {k}-fold"


#: GP points that learn the kernel's hyperparameters: in the folds (speed) and in the final fit
_GP_SUBSAMPLE_CV, _GP_SUBSAMPLE = 200, 400


def learned_stage(kind: str, geo, seed: int, subsample: int = _GP_SUBSAMPLE):
    """The learned stage of a candidate: a joint-frame GP residual or a GP error compensator. The kernel's
    hyperparameters are learned on ``subsample`` points, the GP then conditioned on every training point."""
    from .compensate import ErrorCompensator
    from .residual import ResidualModel

    if kind == "residual":
        return ResidualModel(model="gp", frame="joint1", base_rotation=geo.robot_.base[:3, :3], seed=seed,
                             compensator_params={"gp_subsample": subsample})
    return ErrorCompensator(model="gp", seed=seed, gp_subsample=subsample)


class StagedCalibration:
    """A calibration through several stages: geometry (with physics), then a learned residual stage.

    Parameters
    ----------
    geometric : GeometricCalibrator
        Fitted.
    learned : ResidualModel or ErrorCompensator, optional
        Fitted on ``geometric``'s residuals (measured minus predicted).
    selection : dict, optional
        The cross-validation record of :func:`select_calibration`.

    Attributes
    ----------
    stages : list of str
        The kept stages, e.g. ``["geometric", "compliance", "residual"]``.
    """

    def __init__(self, geometric, learned=None, *, selection: dict | None = None, stages=None, learned_kind=None):
        self.geometric = geometric
        self.learned = learned
        self.learned_kind = learned_kind if learned is not None else None
        self.selection = dict(selection or {})
        self.stages = list(stages) if stages is not None else ["geometric"] + ([learned_kind] if learned else [])

    def __repr__(self) -> str:
        return f"StagedCalibration({' + '.join(self.stages)})"

    @property
    def measurement_(self):
        return self.geometric.measurement_

    def predict(self, q, groups=None, **conditions) -> np.ndarray:
        """Predicted measurement through every kept stage (the geometric prediction plus the learned error), mm."""
        q = np.asarray(q, float)
        p = self.geometric.predict(q, groups, **conditions)
        if self.learned is not None:
            p = p + np.asarray(self.learned.predict(q), float).reshape(p.shape)
        return p

    def residuals(self, q, y, groups=None, **conditions) -> np.ndarray:
        """Measured minus predicted values through every stage, mm."""
        r = self.geometric.residuals(q, y, groups, **conditions)
        if self.learned is not None:
            r = r - np.asarray(self.learned.predict(np.asarray(q, float)), float).reshape(r.shape)
        return r

    def score(self, q, y, groups=None, **conditions) -> float:
        """Negative RMSE in mm through every stage (higher is better)."""
        return -_rmse(self.residuals(q, y, groups, **conditions))

    # ------------------------------------------------------------ persistence
    def save(self, folder) -> Path:
        """Write the calibration to ``folder``: ``calibration.json`` (geometry), the learned stage's file and
        ``stages.json`` (the stages and the selection), each atomically."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.geometric.save(folder / "calibration.json")
        learned_file = None
        if self.learned is not None:
            learned_file = "learned_stage.pt"
            self.learned.save(folder / learned_file)
        rec = {"format": STAGED_FORMAT, "version": STAGED_VERSION, "stages": self.stages,
               "geometric_file": "calibration.json", "learned_file": learned_file, "learned_kind": self.learned_kind,
               "selection": self.selection}
        write_text_atomic(folder / "stages.json", json.dumps(rec, indent=2, default=_json_default))
        return folder

    @classmethod
    def load(cls, folder) -> "StagedCalibration":
        """Read a folder written by :meth:`save` (a folder with only ``calibration.json``: its geometry alone)."""
        from .compensate import ErrorCompensator
        from .geometric import GeometricCalibrator
        from .residual import ResidualModel

        folder = Path(folder)
        man = folder / "stages.json"
        if not man.is_file():
            if (folder / "calibration.json").is_file():
                return cls(GeometricCalibrator.load(folder / "calibration.json"))
            raise ModelFileError(f"{str(folder)!r} holds no robocal calibration (no stages.json or calibration.json); "
                                 "pass the output folder of `robocal calibrate`.")
        try:
            rec = json.loads(man.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ModelFileError(f"{str(man)!r} is not valid JSON ({exc}); calibrate again.") from None
        if rec.get("format") != STAGED_FORMAT or rec.get("version") != STAGED_VERSION:
            raise ModelFileError(f"{str(man)!r} is not a staged calibration this robocal reads (format "
                                 f"{rec.get('format')!r}, version {rec.get('version')!r}; it reads version "
                                 f"{STAGED_VERSION}); calibrate again.")
        geo = GeometricCalibrator.load(folder / rec.get("geometric_file", "calibration.json"))
        learned = None
        kind = rec.get("learned_kind")
        if rec.get("learned_file"):
            path = folder / rec["learned_file"]
            learned = (ResidualModel if kind == "residual" else ErrorCompensator).load(path)
        return cls(geo, learned, selection=rec.get("selection"), stages=rec.get("stages"), learned_kind=kind)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def load_calibration(path):
    """Read a calibration: a folder written by ``robocal calibrate`` / :meth:`StagedCalibration.save`
    (a :class:`StagedCalibration`, whose ``predict`` goes through every kept stage) or a
    ``calibration.json`` file (its :class:`GeometricCalibrator`)."""
    from .geometric import GeometricCalibrator

    path = Path(path)
    if path.is_dir():
        return StagedCalibration.load(path)
    return GeometricCalibrator.load(path)


# ---------------------------------------------------------------------------- selection
def _reach_mm(robot, q) -> float:
    try:
        return float(np.max(np.linalg.norm(robot.position(q[: min(len(q), 200)]) - robot.base[:3, 3], axis=1)))
    except Exception:  # noqa: BLE001 - a rough scale only
        return 1000.0


def select_calibration(robot, q, y, groups=None, *, measurement="position", payload_kg=None, temperature=None,
                       stages=None, cv: int = 5, seed: int = 0, learned: bool = True, progress=None,
                       **calibrator_kw) -> StagedCalibration:
    """Choose the calibration stages by cross-validation on the samples and fit the chosen one on all of them.

    Parameters
    ----------
    robot : SerialRobot, Chain or ChainRobot
    q : array_like, shape (M, n)
        Joint values, rad.
    y : array_like, shape (M,) or (M, k)
        Measurements, mm.
    groups : array_like, shape (M,), optional
        Run or session label per sample: the folds are grouped by it (and it is
        passed to ``fit`` as the calibrator's groups).
    measurement : str
        As for :class:`GeometricCalibrator`.
    payload_kg, temperature : float or array_like (M,), optional
        Conditions per sample (physics candidates).
    stages : sequence of str, optional
        Force a stack instead of choosing one, e.g. ``("geometric", "compliance", "residual")``.
        The geometry keeps the calibrator's priors (``priors=`` among ``calibrator_kw``, else the
        default weak priors).
    cv : int
        Folds.
    seed : int
        Seed of the random folds and of the learned stages.
    learned : bool
        Also try the learned residual stages (GP).
    progress : callable, optional
        Called with a short text before each candidate.
    calibrator_kw
        Further :class:`GeometricCalibrator` keywords for every candidate.

    Returns
    -------
    StagedCalibration
        Fitted on all samples; ``selection`` holds the table (candidate, stages,
        cross-validated RMSE mean and standard error per fold, the fold RMSEs,
        kept or not), the split, the rule and the chosen stages.
    """
    from threadpoolctl import threadpool_limits

    # small matrices throughout (fits of tens of parameters, GPs of a few hundred points): one BLAS thread
    with threadpool_limits(limits=1, user_api="blas"):
        return _select(robot, q, y, groups, measurement=measurement, payload_kg=payload_kg, temperature=temperature,
                       stages=stages, cv=cv, seed=seed, learned=learned, progress=progress, **calibrator_kw)


def _select(robot, q, y, groups, *, measurement, payload_kg, temperature, stages, cv, seed, learned, progress,
            **calibrator_kw) -> StagedCalibration:
    from .geometric import GeometricCalibrator

    t_start = time.perf_counter()
    q = np.asarray(q, float)
    y = np.asarray(y, float)
    M = len(q)
    if len(y) != M:
        raise DataError(f"q has {M} rows but y has {len(y)}; give one measurement per sample.")
    g_arr = None if groups is None else np.asarray(groups)
    folds, split = _folds(M, g_arr, cv, seed)
    pk = None if payload_kg is None else (np.broadcast_to(np.asarray(payload_kg, float), (M,)) if np.ndim(payload_kg)
                                          else float(payload_kg))
    if pk is not None and not np.ndim(pk):  # one payload: the calibrators' fixed payload (predict needs none)
        calibrator_kw = {**calibrator_kw, "payload_kg": pk}
        pk = None
    tk = None if temperature is None else (np.broadcast_to(np.asarray(temperature, float), (M,))
                                           if np.ndim(temperature) else float(temperature))

    def cond(idx, kw):
        out = {}
        if kw.get("compliance") and pk is not None:
            out["payload_kg"] = pk[idx] if np.ndim(pk) else pk
        if kw.get("thermal") and tk is not None:
            out["temperature"] = tk[idx] if np.ndim(tk) else tk
        return out

    def grp(idx):
        return None if g_arr is None else g_arr[idx]

    cache: dict = {}

    def fit_geo(kw, idx):
        key = (json.dumps(kw, sort_keys=True, default=str), idx.tobytes())
        if key not in cache:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cache[key] = GeometricCalibrator(robot, measurement=measurement, **{**calibrator_kw, **kw}).fit(
                    q[idx], y[idx], grp(idx), **cond(idx, kw))
        return cache[key]

    def evaluate(cand: Candidate) -> dict:
        if progress is not None:
            progress(cand.name)
        errs = []
        t0 = time.perf_counter()
        try:
            for tr, te in folds:
                geo = fit_geo(cand.calibrator, tr)
                r = geo.residuals(q[te], y[te], grp(te), **cond(te, cand.calibrator))
                if cand.learned is not None:
                    rt = geo.residuals(q[tr], y[tr], grp(tr), **cond(tr, cand.calibrator))
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        m = learned_stage(cand.learned, geo, seed, _GP_SUBSAMPLE_CV).fit(q[tr], rt)
                    r = r - np.asarray(m.predict(q[te]), float).reshape(r.shape)
                errs.append(_rmse(r))
        except (DataError, np.linalg.LinAlgError, ValueError) as exc:
            return {"candidate": cand.name, "stages": list(cand.stages), "applicable": False,
                    "reason": str(exc).split(";")[0][:200], "cv_rmse_mm": None, "cv_se_mm": None, "fold_rmse_mm": []}
        errs = np.asarray(errs)
        return {"candidate": cand.name, "stages": list(cand.stages), "applicable": True,
                "cv_rmse_mm": float(errs.mean()), "cv_se_mm": float(errs.std(ddof=1) / np.sqrt(len(errs)))
                if len(errs) > 1 else 0.0, "fold_rmse_mm": errs.tolist(), "time_s": time.perf_counter() - t0}

    def pick(rows: list[dict], order: list[int]) -> int:
        """The simplest (first in ``order``) applicable row within one standard error of the best."""
        ok = [i for i in order if rows[i]["applicable"] and np.isfinite(rows[i]["cv_rmse_mm"])]
        if not ok:
            raise DataError("no candidate calibration could be fitted on these data; check the measurement kind "
                            "and the number of samples.")
        best = min(ok, key=lambda i: rows[i]["cv_rmse_mm"])
        thr = rows[best]["cv_rmse_mm"] + rows[best]["cv_se_mm"]
        return next(i for i in ok if rows[i]["cv_rmse_mm"] <= thr)

    table: list[dict] = []

    def on_top(current: Candidate, cands: list, step: str) -> Candidate:
        """Evaluate ``cands`` (``current`` plus one stage each) into the table; keep the simplest within 1 SE."""
        base_row = next(r for r in table if r["candidate"] == current.name)
        new = [evaluate(c) for c in cands]
        for r in new:
            r["step"] = step
        table.extend(new)
        allr = [base_row] + new
        return ([current] + cands)[pick(allr, list(range(len(allr))))]

    kind = measurement if isinstance(measurement, str) else getattr(measurement, "kind", "")
    if kind == "pose" and calibrator_kw.get("rotation_weight", "auto") == "auto":
        # the rotation weight chosen once from all samples (an iteratively reweighted fit), then held for every
        # candidate and fold: the comparison is between models, not weights (and each fit is one fit, not three)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            w0 = GeometricCalibrator(robot, measurement=measurement, **calibrator_kw).fit(q, y, g_arr)
        calibrator_kw = {**calibrator_kw, "rotation_weight": float(w0.rotation_weight_)}
        weight_record = {"mm_per_rad": float(w0.rotation_weight_), "chosen": "from the data (w = sigma_pos / "
                         "sigma_rot, iteratively reweighted on all samples, then held for every candidate)",
                         "iterations": list(getattr(w0, "rotation_weight_history_", []))}
    else:
        weight_record = None
    if stages is not None:
        forced = _forced_candidate(stages, kind)
        if "compliance" in forced.stages and pk is None and "payload_kg" not in calibrator_kw:
            forced.calibrator["payload_kg"] = 0.0  # the links' own weight; no payload given
        row = evaluate(forced)
        row["step"] = "forced"
        table.append(row)
        chosen = forced
    else:
        # 1. the geometry's prior width
        scales = (calibrator_kw["priors"],) if "priors" in calibrator_kw else PRIOR_SCALES  # a given prior stays
        geo_cands = [Candidate(_prior_label(s), ("geometric",), {"priors": s}) for s in scales]
        rows = [evaluate(c) for c in geo_cands]
        for r in rows:
            r["step"] = "geometry"
        k = pick(rows, list(range(len(rows))))
        table += rows
        chosen = geo_cands[k]
        # 2. physics on top
        phys = []
        if kind in ("position", "pose", "markers", "base_position") and "compliance" not in calibrator_kw:
            phys.append(Candidate(chosen.name + " + joint compliance", chosen.stages + ("compliance",),
                                  {**chosen.calibrator, "compliance": True,
                                   **({} if pk is not None or "payload_kg" in calibrator_kw else {"payload_kg": 0.0})}))
        if tk is not None and np.ndim(tk) and "thermal" not in calibrator_kw:
            span = float(np.ptp(tk))
            geo_all = fit_geo(chosen.calibrator, np.arange(M))
            noise = float(np.sqrt(getattr(geo_all.uncertainty_, "residual_variance", np.nan) or np.nan))
            moved_mm = span * _METAL_EXPANSION * _reach_mm(geo_all.robot_, q)
            if moved_mm > 2.0 * noise:
                phys.append(Candidate(chosen.name + " + thermal growth", chosen.stages + ("thermal",),
                                      {**chosen.calibrator, "thermal": True}))
            else:
                table.append({"candidate": chosen.name + " + thermal growth", "stages": list(chosen.stages) +
                              ["thermal"], "applicable": False, "step": "physics", "cv_rmse_mm": None,
                              "cv_se_mm": None, "fold_rmse_mm": [],
                              "reason": f"a temperature span of {span:.2g} K cannot identify thermal growth (a metal "
                                        f"would move the tool by {moved_mm * 1000:.0f} um, "
                                        f"under twice the noise of {noise * 1000:.0f} um)"})
        if phys:
            chosen = on_top(chosen, phys, "physics")
        # 3. a learned residual stage on top
        if learned and kind in ("position", "distance"):
            lc = []
            if kind == "position":
                lc.append(Candidate(chosen.name + " + joint-frame GP residual", chosen.stages + ("residual",),
                                    dict(chosen.calibrator), "residual"))
            lc.append(Candidate(chosen.name + " + GP error compensator", chosen.stages + ("compensator",),
                                dict(chosen.calibrator), "compensator"))
            chosen = on_top(chosen, lc, "learned stage")
    for r in table:
        r["kept"] = r["candidate"] == chosen.name
    # ---- the chosen stack on all samples
    all_idx = np.arange(M)
    # the chosen stack on all samples, its warnings shown (the folds' are not: a candidate may be a poor model)
    geo = GeometricCalibrator(robot, measurement=measurement, **{**calibrator_kw, **chosen.calibrator}).fit(
        q, y, groups, **cond(all_idx, chosen.calibrator))
    model = None
    if chosen.learned is not None:
        r_all = geo.residuals(q, y, groups, **cond(all_idx, chosen.calibrator))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = learned_stage(chosen.learned, geo, seed).fit(q, r_all)
    selection = {"split": split, "rule": "the simplest candidate within one standard error of the best, step by "
                 "step: geometry prior width, then physics, then a learned stage",
                 "table": table, "chosen": chosen.name, "stages": list(chosen.stages),
                 "calibrator": {k: v for k, v in chosen.calibrator.items()}, "forced": stages is not None,
                 "rotation_weight": weight_record,
                 "time_s": time.perf_counter() - t_start}
    return StagedCalibration(geo, model, selection=selection, stages=list(chosen.stages), learned_kind=chosen.learned)


def _prior_label(s) -> str:
    from .problem import DEFAULT_PRIORS

    if s is False:
        return "geometry, no priors (least squares)"
    if s is None or s is True:
        s = 1.0
    if isinstance(s, dict):
        return "geometry, the given priors"
    word = {0.1: "tolerance", 1.0: "weak", 10.0: "very weak"}.get(s, f"{s:g} x default")
    return (f"geometry, {word} priors ({DEFAULT_PRIORS['length_mm'] * s:g} mm, "
            f"{DEFAULT_PRIORS['angle_deg'] * s:g} deg)")


def _forced_candidate(stages, kind) -> Candidate:
    valid = ("geometric", "compliance", "thermal", "residual", "compensator")
    st = [s.strip() for s in (stages.split(",") if isinstance(stages, str) else stages) if s.strip()]
    bad = [s for s in st if s not in valid]
    if bad or "geometric" not in st:
        raise DataError(f"stages {st!r}: each must be one of {', '.join(valid)} and 'geometric' must be among them "
                        "(e.g. --stages geometric,compliance).")
    learned = [s for s in st if s in ("residual", "compensator")]
    if len(learned) > 1:
        raise DataError("stages: choose one learned stage, 'residual' or 'compensator', not both.")
    if learned and learned[0] == "residual" and kind != "position":
        raise DataError(f"the joint-frame residual stage learns position errors; a {kind!r} calibration needs "
                        "'compensator' instead.")
    kw = {}
    if "compliance" in st:
        kw["compliance"] = True
    if "thermal" in st:
        kw["thermal"] = True
    return Candidate(" + ".join(st), tuple(st), kw, learned[0] if learned else None)
