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

__all__ = ["PLAUSIBLE_LENGTH_MM", "PLAUSIBLE_ANGLE_DEG", "implausible_geometry", "warn_implausible_geometry",
           "warn_negative_compliance"]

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


def warn_implausible_geometry(cal, problem) -> list[str]:
    """Warn about implausible joint-geometry errors of a fitted :class:`GeometricCalibrator`; returns them."""
    big = implausible_geometry(problem, cal.errors_)
    if big:
        advice = []
        kind = problem.measurement.kind
        if kind == "distance" and not cal.session_offsets:
            advice.append("per-session sensor offsets (session_offsets=True with groups; --session-offsets)")
        if cal.bounds is None:
            advice.append("a search box around the nominal geometry (bounds='box'; --bounds box)")
        elif cal.method == "lm" and getattr(cal, "relinearize_", 0) > 0:
            advice.append("relinearize=0, which keeps redundant parameters at nominal")
        else:
            advice.append("tighter bounds (e.g. bounds=(2, 1); --bounds 2,1)")
        warnings.warn(
            f"the identified DH errors are physically implausible ({', '.join(big[:6])}"
            f"{', ...' if len(big) > 6 else ''}): the fit explains the data with a geometry no robot has, "
            "which usually means an effect the model lacks and poor extrapolation to new poses; try "
            + " or ".join(advice) + ".",
            IdentifiabilityWarning,
            stacklevel=4,
        )
    return big


def warn_negative_compliance(cal) -> None:
    """Warn about compliances identified negative beyond twice their standard error (no joint is springier
    than rigid): usually a torque too small over the data to separate from the geometry."""
    std = getattr(cal, "std_errors_", None) or {}
    bad = [f"{nm} {v:.3g} (std {std[nm]:.2g})" for nm, v in cal.physical_.items()
           if nm.startswith("compliance_") and nm in cal.identified_ and nm in std and v < -2.0 * std[nm]]
    if bad:
        warnings.warn(
            f"negative joint compliance identified (urad/(N m)): {', '.join(bad)}; the joint's gravity torque "
            "varies too little over these poses to separate its deflection from the geometry. Measure poses "
            "that load it more (other payloads, wider wrist angles), or leave it out (compliance=[...] "
            "listing the other joints; --compliance models all).",
            IdentifiabilityWarning, stacklevel=4)
