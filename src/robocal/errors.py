"""The one exceptions module of robocal.

Every error robocal raises derives from :class:`RobocalError` and, where it
has a natural builtin counterpart, from that builtin too, so that callers can
catch either ``RobocalError`` or e.g. ``ValueError``.

Messages name the input, what was wrong, and the fix.
"""

from __future__ import annotations

__all__ = [
    "RobocalError",
    "DataError",
    "ShapeError",
    "BoundsError",
    "UnknownNameError",
    "UnreachableError",
    "NotFittedError",
    "ModelFileError",
    "UnitsError",
    "OutputPathError",
    "ConvergenceWarning",
    "IdentifiabilityWarning",
    "UnitsWarning",
    "WorkspaceWarning",
    "ParameterError",
    "DuplicateNameError",
]

class RobocalError(Exception):
    """Root of every error robocal raises."""


class DataError(RobocalError, ValueError):
    """Input data are malformed: wrong columns, NaN, bad units, bad lengths."""


class ShapeError(DataError):
    """An array has the wrong shape (mismatched lengths, wrong column count)."""


class BoundsError(RobocalError, ValueError):
    """Optimisation bounds are invalid (lb > ub, non-finite, wrong length)."""


class UnknownNameError(RobocalError, KeyError):
    """A name (robot, optimizer, model, split) is not in its registry."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class UnreachableError(RobocalError, ValueError):
    """A target lies outside the robot's workspace."""


class ModelFileError(RobocalError, ValueError):
    """A saved model or calibration file is corrupt or of an unknown version."""


class UnitsError(DataError):
    """Values are impossible in their declared unit (degrees declared as radians or the reverse)."""


class OutputPathError(RobocalError, OSError):
    """An output path cannot be written (a file in the way, no permission, read-only disk)."""

    def __str__(self) -> str:  # OSError formats (errno, strerror); keep the message as given
        return str(self.args[0]) if self.args else ""


class ConvergenceWarning(UserWarning):
    """An optimisation or training run did not converge."""


class IdentifiabilityWarning(UserWarning):
    """Some parameters cannot be identified from the data and were fixed."""


class UnitsWarning(UserWarning):
    """Values look like they are in the wrong unit (degrees given as radians)."""


class WorkspaceWarning(UserWarning):
    """A target or correction lies at or beyond the workspace border."""


class ParameterError(DataError):
    """A hyperparameter (an estimator's or optimizer's setting) has a value outside its declared constraints."""


class DuplicateNameError(RobocalError, ValueError):
    """A name is already taken in a registry (optimizers, models); pass ``replace=True`` to override on purpose."""


# NotFittedError derives from scikit-learn's, so sklearn's checks recognise ours. Importing
# sklearn.exceptions runs all of sklearn/__init__ (scipy.stats and more: about 0.8 s, most of a
# command's start-up), so the class is made at its first use (PEP 562), once; ``robocal --help``
# and the other modules of this one never pay for it (issue 27).
def _make_not_fitted():
    try:
        from sklearn.exceptions import NotFittedError as _SkNotFitted
    except Exception:  # pragma: no cover - sklearn is a core dependency
        class _SkNotFitted(ValueError, AttributeError):
            pass

    class NotFittedError(RobocalError, _SkNotFitted):
        """An estimator was used before ``fit``."""

    NotFittedError.__module__, NotFittedError.__qualname__ = __name__, "NotFittedError"
    return NotFittedError


def __getattr__(name: str):
    if name == "NotFittedError":
        import threading

        with globals().setdefault("_NOT_FITTED_LOCK", threading.Lock()):  # one class, even from two threads
            if "NotFittedError" not in globals():
                globals()["NotFittedError"] = _make_not_fitted()
        return globals()["NotFittedError"]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | {"NotFittedError"})
