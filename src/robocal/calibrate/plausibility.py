"""Warnings about identified values no real robot has.

A fit can explain its data with a geometry or a physical parameter that is
physically implausible: DH errors of centimetres, a negative joint compliance.
The checks here take a fitted calibrator and its
:class:`~robocal.calibrate.problem.SerialProblem`, warn with an
:class:`~robocal.errors.IdentifiabilityWarning` that names the parameters, and
say what to try.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import IdentifiabilityWarning

__all__ = ["PLAUSIBLE_LENGTH_MM", "PLAUSIBLE_ANGLE_DEG", "NEGATIVE_COMPLIANCE_LIMIT", "THERMAL_RANGE_PPM_PER_K",
           "implausible_geometry", "warn_implausible_geometry", "warn_negative_compliance"]

#: joint-geometry errors beyond these are reported as physically implausible
PLAUSIBLE_LENGTH_MM = 20.0
PLAUSIBLE_ANGLE_DEG = 5.0


def implausible_geometry(problem, errors: dict, *, length_mm: float = PLAUSIBLE_LENGTH_MM,
                         angle_deg: float = PLAUSIBLE_ANGLE_DEG) -> list[str]:
    """Joint-geometry errors (name -> identified minus nominal, mm or rad) beyond the limits, as text."""
    lay = problem.layout
    geometry = {nm for nm, g in zip(lay.names, problem.param_groups) if g == "dh"}
    angles = {nm for nm, a in zip(lay.names, lay.is_angle) if a}
    big = []
    for nm, v in errors.items():
        if nm not in geometry:
            continue
        if nm in angles:
            if abs(np.rad2deg(v)) > angle_deg:
                big.append(f"{nm} {np.rad2deg(v):+.1f} deg")
        elif abs(v) > length_mm:
            big.append(f"{nm} {v:+.1f} mm")
    return big


def _geometry_words(problem) -> str:
    """What the robot's joint-geometry parameters are called: DH errors, or a general chain's joint-frame errors."""
    return "joint-frame errors (general chain)" if hasattr(problem.robot, "chain") else "DH errors"


def warn_implausible_geometry(cal, problem) -> list[str]:
    """Warn about implausible joint-geometry errors of a fitted :class:`GeometricCalibrator`; returns them.

    The warning names the parameters in the robot's own terms (DH parameters, or the joint-frame errors of a
    general chain) and says what to try.
    """
    big = implausible_geometry(problem, cal.errors_)
    if big:
        advice = []
        kind = problem.measurement.kind
        if kind == "distance" and not cal.session_offsets:
            advice.append("per-session sensor offsets (session_offsets=True with groups; --session-offsets)")
        if getattr(cal, "prior_sigma_", None) is None:
            advice.append("priors on the geometry about its nominal values (priors=True; --priors weak)")
        else:
            advice.append("tighter priors (priors=0.1: manufacturing tolerances of 1 mm and 0.25 deg; "
                          "--priors tolerance)")
        if cal.bounds is None:
            advice.append("a search box around the nominal geometry (bounds='box'; --bounds box)")
        elif cal.method == "lm" and getattr(cal, "relinearize_", 0) > 0:
            advice.append("relinearize=0, which keeps redundant parameters at nominal")
        warnings.warn(
            f"the identified {_geometry_words(problem)} are physically implausible ({', '.join(big[:6])}"
            f"{', ...' if len(big) > 6 else ''}; beyond {PLAUSIBLE_LENGTH_MM:g} mm or {PLAUSIBLE_ANGLE_DEG:g} deg "
            "from nominal): the fit explains the data with a geometry no robot has, which usually means an effect "
            "the model lacks and poor extrapolation to new poses; try " + " or ".join(advice) + ".",
            IdentifiabilityWarning,
            stacklevel=4,
        )
    return big


#: a compliance more negative than this (urad / (N m); um / N for a prismatic joint) is implausible whatever
#: its standard error says: no joint is that much springier than rigid in the wrong direction
NEGATIVE_COMPLIANCE_LIMIT = 10.0

#: the linear expansion a metal arm can have (ppm / K): steel about 12, aluminium about 23
THERMAL_RANGE_PPM_PER_K = (5.0, 30.0)

#: a thermal coefficient with a larger standard error (ppm / K) is not identified by the data
THERMAL_STD_LIMIT_PPM_PER_K = 5.0


def warn_negative_compliance(cal) -> None:
    """Warn about compliances identified negative beyond twice their standard error, or by more than
    :data:`NEGATIVE_COMPLIANCE_LIMIT` whatever the error (no joint is springier than rigid): usually a torque
    too small over the data to separate from the geometry. Also a thermal coefficient far from a metal's."""
    std = getattr(cal, "std_errors_", None) or {}
    phys = cal.physical_
    bad = [f"{nm} {v:.3g} (std {std[nm]:.2g})" if nm in std else f"{nm} {v:.3g}" for nm, v in phys.items()
           if nm.startswith("compliance_") and nm in cal.identified_
           and (v < -NEGATIVE_COMPLIANCE_LIMIT or (nm in std and v < -2.0 * std[nm]))]
    if bad:
        warnings.warn(
            f"negative joint compliance identified (urad/(N m)): {', '.join(bad)}; the joint's gravity torque "
            "varies too little over these poses to separate its deflection from the geometry. Measure poses "
            "that load it more (other payloads, wider wrist angles), or leave it out (compliance=[...] "
            "listing the other joints; --compliance models all).",
            IdentifiabilityWarning, stacklevel=4)
    lo, hi = THERMAL_RANGE_PPM_PER_K
    th = phys.get("thermal_ppm_per_k")
    sd = std.get("thermal_ppm_per_k")
    if th is not None and "thermal_ppm_per_k" in cal.identified_ and (
            not lo <= th <= hi or (sd is not None and sd > THERMAL_STD_LIMIT_PPM_PER_K)):
        what = (f"is far from a metal arm's {lo:g} to {hi:g} ppm/K (steel about 12, aluminium about 23)"
                if not lo <= th <= hi else
                f"is not determined by these data (a standard error over {THERMAL_STD_LIMIT_PPM_PER_K:g} ppm/K cannot "
                "tell steel from aluminium, or either from none)")
        warnings.warn(
            f"the identified thermal expansion coefficient thermal_ppm_per_k = {th:.3g} ppm/K"
            f"{f' (std {sd:.2g})' if sd is not None else ''} {what}: the temperatures of these data span too little, "
            "or drift with something else, to identify it. Measure over a wider temperature span (several K) or "
            "drop thermal=True (--thermal).", IdentifiabilityWarning, stacklevel=4)
