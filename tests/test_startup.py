"""Commands start quickly (issue 27): what the calibrate path and ``--help`` import, and the lazy re-exports.

Each check runs in a fresh interpreter (``sys.modules`` of this test process holds whatever other tests
loaded). No timings here: ``bench/startup.py`` measures them.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import robocal

SRC = Path(robocal.__file__).resolve().parent
PACKAGES = sorted(f"robocal.{m.name}" for m in pkgutil.iter_modules([str(SRC)]) if m.ispkg)
HEAVY = ("torch", "matplotlib", "dask", "distributed", "optuna", "sklearn")


def _run(code: str) -> dict:
    """Run ``code`` in a fresh interpreter; it leaves a JSON-able ``out``; returns it."""
    full = f"import json, sys\nout = {{}}\n{code}\nprint('@@' + json.dumps(out))"
    proc = subprocess.run([sys.executable, "-c", full], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("@@")][-1]
    return json.loads(line[2:])


def _loaded() -> str:
    return f"out['loaded'] = [m for m in {HEAVY!r} if m in sys.modules]"


def test_calibrate_path_imports_no_torch():
    out = _run("import robocal.calibrate\nfrom robocal.calibrate import GeometricCalibrator\n"
               "out['name'] = GeometricCalibrator.__name__\n" + _loaded())
    assert out["name"] == "GeometricCalibrator"
    assert "torch" not in out["loaded"], out


@pytest.mark.parametrize("argv", [["--help"], ["calibrate", "--help"], ["simulate", "--help"]])
def test_help_imports_no_heavy_library(argv):
    out = _run("from robocal.cli import main\n"
               f"sys.argv = ['robocal', *{argv!r}]\n"
               "try:\n    main()\nexcept SystemExit as exc:\n    out['code'] = exc.code\n" + _loaded())
    assert out.get("code") in (0, None)
    assert "torch" not in out["loaded"], out
    assert out["loaded"] == [], f"robocal {' '.join(argv)} imports {out['loaded']}"


def test_import_robocal_pins_kernels_before_numpy():
    out = _run("import robocal.calibrate\nfrom robocal.numerics import pin_state\n"
               "out['numpy'] = 'numpy' in sys.modules\nout['state'] = pin_state()")
    assert out["state"]["loaded_before"] == []
    assert out["numpy"] is False  # import robocal.calibrate alone loads nothing numerical


def test_every_public_name_resolves():
    """``from robocal.<package> import X`` works for every X in each package's ``__all__``, and ``dir()`` and
    ``import *`` see them; a lazy name is the object its submodule defines."""
    out = _run(f"""
import importlib
bad, seen = [], 0
for pkg in {PACKAGES!r}:
    mod = importlib.import_module(pkg)
    names = list(getattr(mod, '__all__', []))
    ns = {{}}
    exec(f'from {{pkg}} import *', ns)
    for n in names:
        seen += 1
        try:
            exec(f'from {{pkg}} import {{n}}', {{}})
        except Exception as exc:
            bad.append(f'{{pkg}}.{{n}}: {{type(exc).__name__}}: {{exc}}')
            continue
        if n not in ns:
            bad.append(f'{{pkg}}.{{n}}: not in import *')
        if n not in dir(mod):
            bad.append(f'{{pkg}}.{{n}}: not in dir()')
        value = getattr(mod, n)
        if type(value).__name__ == 'module' and value.__name__ != f'{{pkg}}.{{n}}':
            bad.append(f'{{pkg}}.{{n}}: is the module {{value.__name__}}')
out['bad'], out['seen'] = bad, seen
""")
    assert out["bad"] == []
    assert out["seen"] > 200


def test_name_shared_with_submodule_stays_the_function():
    """``robocal.report.iso9283`` is the function even after its submodule was imported directly."""
    out = _run("import robocal.report.iso9283, robocal.report\n"
               "out['iso'] = callable(robocal.report.iso9283) and type(robocal.report.iso9283).__name__")
    assert out["iso"] == "function"


def test_not_fitted_error_is_sklearns_and_one_class():
    out = _run("from robocal.errors import RobocalError\nout['sk_before'] = 'sklearn' in sys.modules\n"
               "from robocal.errors import NotFittedError as A\nimport robocal.errors as e\n"
               "from sklearn.exceptions import NotFittedError as S\nimport pickle\n"
               "out['same'] = A is e.NotFittedError and pickle.loads(pickle.dumps(A('x'))).__class__ is A\n"
               "out['sk'] = issubclass(A, S) and issubclass(A, RobocalError) and issubclass(A, ValueError)")
    assert out == {"sk_before": False, "same": True, "sk": True}
