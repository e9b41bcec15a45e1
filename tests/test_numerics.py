"""Pinned numerical kernels (robocal.numerics): set on import, before NumPy and PyTorch load, and recorded."""

import json
import os
import platform
import subprocess
import sys

import pytest

from robocal.numerics import PINS, numerics

X86 = platform.machine().lower() in ("x86_64", "amd64")

# a GEMM and a reduction whose last bits depend on the kernels, and the record
PROBE = r"""
import json, sys
if sys.argv[1] == "robocal-first":
    import robocal
import numpy as np, torch
from robocal.numerics import numerics, pin_state
torch.set_num_threads(1)
g = torch.Generator().manual_seed(0)
a = torch.randn(257, 311, generator=g); b = torch.randn(311, 263, generator=g)
c = a @ b
r = np.random.default_rng(0)
A = r.standard_normal((300, 300)); B = r.standard_normal((300, 300))
print(json.dumps({"torch": float(c.sum()), "tanh": float(torch.tanh(c).sum()), "numpy": float((A @ B).sum()),
                  "numerics": numerics(), "state": pin_state()}))
"""


def _probe(mode, **env):
    base = {k: v for k, v in os.environ.items() if k not in PINS and k != "ROBOCAL_NATIVE_KERNELS"}
    out = subprocess.run([sys.executable, "-c", PROBE, mode], env={**base, **env}, capture_output=True, text=True,
                         check=True, timeout=300)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not X86, reason="the kernels are pinned on x86-64 only")
def test_import_pins_the_kernels_like_the_shell_switches():
    """robocal imported first gives the bits of a process started with the three switches set, and says so."""
    pinned = _probe("robocal-first")
    rec, state = pinned["numerics"], pinned["state"]
    assert rec["MKL_CBWR"] == "COMPATIBLE" and "MKL_CBWR" in state["set"] and rec["pinned"]
    assert state["loaded_before"] == []
    shell = _probe("plain", **state["set"])
    assert {k: pinned[k] for k in ("torch", "tanh", "numpy")} == {k: shell[k] for k in ("torch", "tanh", "numpy")}
    assert shell["numerics"] == rec  # the record names kernels, not who set them (a Dask worker inherits them)
    if "ATEN_CPU_CAPABILITY" in state["set"]:
        assert rec["aten"] == "AVX2"
    if "OPENBLAS_CORETYPE" in state["set"] and rec["openblas"] is not None:
        assert rec["openblas"].lower() == "haswell"


def test_native_kernels_and_user_settings_are_left_alone():
    native = _probe("robocal-first", ROBOCAL_NATIVE_KERNELS="1")
    assert native["state"]["set"] == {} and native["numerics"]["MKL_CBWR"] is None
    assert not native["numerics"]["pinned"]
    own = _probe("robocal-first", MKL_CBWR="AUTO")
    assert own["numerics"]["MKL_CBWR"] == "AUTO" and "MKL_CBWR" not in own["state"]["set"]
    assert not own["numerics"]["pinned"]


def test_numerics_record_is_json_and_names_the_kernels():
    rec = numerics()
    json.dumps(rec)
    assert set(PINS) <= set(rec) and {"machine", "cpu", "openblas", "aten", "pinned"} <= set(rec)
