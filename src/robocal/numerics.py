"""Pinned numerical kernels: the same numbers from the same seed on any x86-64 machine.

BLAS libraries choose their kernels by processor at run time: MKL (inside the
PyTorch CPU wheel) runs other code on an AMD EPYC than on an Intel Xeon with
AVX-512, OpenBLAS (inside NumPy) a "Haswell" kernel on one and "SkylakeX" on
the other, and ATen (PyTorch's own kernels) its AVX-512 or AVX2 build. Each
sums in another order, so results differ in the last bits, and a long training
(500 epochs of AMPSO-GNN, seed 003's BP networks) carries the difference into
the third decimal of a published table. Measured on one AMD EPYC by forcing
the kernels (quick sizes of ``robocal reproduce``): MKL's branch moved seed
003's BP rows by up to 5 %, OpenBLAS's kernel the heavy-load and twin rows by
up to 7e-5 relative.

:func:`pin_kernels` (run when ``robocal`` is imported) therefore fixes them
where the processor allows, through the libraries' own switches:

* ``MKL_CBWR=COMPATIBLE``: MKL's conditional numerical reproducibility on its
  SSE2 branch, the one branch MKL honours on Intel and non-Intel processors
  alike (``AVX2`` falls back to automatic dispatch on non-Intel ones);
* ``ATEN_CPU_CAPABILITY=avx2``: ATen's AVX2 kernels (on processors with AVX2);
* ``OPENBLAS_CORETYPE=Haswell``: OpenBLAS's AVX2 kernels (x86-64 Linux with
  AVX2 and FMA).

A variable the user has set is left as it is; ``ROBOCAL_NATIVE_KERNELS=1``
leaves all three alone (the libraries' fastest kernels, numbers that may differ
between machines). OpenBLAS reads its switch when NumPy is first imported and
MKL and ATen theirs at their first operation: a process that used NumPy or
PyTorch before importing robocal keeps its kernels, and :func:`numerics` (in
every experiment's ``results.json``) says which ones ran. The cost, measured
on the 2-core AMD EPYC with both settings run one after the other: ``robocal
demo`` 98 s pinned against 83 s native (1.19x; the chain GNN and AMPSO's
trainings are GEMM-bound), the quick ``reproduce irb120`` 9.5 s against 8.9 s.
``ROBOCAL_NATIVE_KERNELS=1`` buys the speed back where bit-equal numbers across
machines do not matter.

No NumPy or PyTorch import at module level: this module runs before they load.
"""

from __future__ import annotations

import os
import platform
import sys

__all__ = ["PINS", "pin_kernels", "pin_state", "numerics"]

#: the switches :func:`pin_kernels` sets: variable -> (value, CPU flags it needs)
PINS = {
    "MKL_CBWR": ("COMPATIBLE", ()),
    "ATEN_CPU_CAPABILITY": ("avx2", ("avx2",)),
    "OPENBLAS_CORETYPE": ("Haswell", ("avx2", "fma")),
}

_STATE: dict = {}


def _cpu_info() -> tuple[set[str] | None, str | None]:
    """The processor's feature flags and model name (Linux ``/proc/cpuinfo``); None where unknown."""
    flags, model = None, None
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="ignore") as fh:
            for line in fh:
                if flags is None and line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                elif model is None and line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                if flags is not None and model is not None:
                    break
    except OSError:
        pass
    return flags, model


def pin_kernels() -> dict:
    """Pin the BLAS and ATen kernels (see the module text); returns what was set, variable -> value.

    Idempotent. Nothing is set off x86-64, with ``ROBOCAL_NATIVE_KERNELS=1``, or
    for a variable the environment already has; a kernel whose processor flags
    cannot be confirmed (no ``/proc/cpuinfo``) is left to its library.
    """
    if _STATE:
        return dict(_STATE["set"])
    done: dict = {}
    _STATE["loaded_before"] = sorted(m for m in ("numpy", "torch") if m in sys.modules)
    x86 = platform.machine().lower() in ("x86_64", "amd64")
    if x86 and os.environ.get("ROBOCAL_NATIVE_KERNELS", "").strip() not in ("1", "true", "yes"):
        flags = _cpu_info()[0]
        for var, (value, need) in PINS.items():
            if var in os.environ:
                continue
            if need and (flags is None or not all(f in flags for f in need)):
                continue
            os.environ[var] = value
            done[var] = value
    _STATE["set"] = done
    return dict(done)


def pin_state() -> dict:
    """What :func:`pin_kernels` did in this process: ``set`` (variable -> value) and ``loaded_before``
    (NumPy / PyTorch already imported then: OpenBLAS keeps the kernel it loaded with)."""
    return {"set": dict(_STATE.get("set", {})), "loaded_before": list(_STATE.get("loaded_before", []))}


def numerics() -> dict:
    """Which numerical kernels this process runs (JSON-able): the record that makes a difference explainable.

    Returns
    -------
    dict
        ``machine`` and ``cpu`` (the model name); the three switches as the environment
        has them (``MKL_CBWR``, ``ATEN_CPU_CAPABILITY``, ``OPENBLAS_CORETYPE``; the
        same in a Dask worker, which inherits them, as in the process that set
        them); ``openblas`` (the kernel NumPy's OpenBLAS runs, from
        threadpoolctl) and ``aten`` (PyTorch's CPU capability, when PyTorch is
        loaded); ``pinned``: True when every switch is known to be in effect
        (MKL cannot be asked: False when robocal set its switch after PyTorch had
        been imported, in case an operation ran before).
    """
    out = {"machine": platform.machine(), "cpu": _cpu_info()[1], **{v: os.environ.get(v) for v in PINS}}
    try:
        from threadpoolctl import threadpool_info

        arch = [i.get("architecture") for i in threadpool_info() if i.get("internal_api") == "openblas"]
        out["openblas"] = arch[0] if arch else None
    except Exception:  # noqa: BLE001 - a record, never a failure
        out["openblas"] = None
    torch = sys.modules.get("torch")
    out["aten"] = torch.backends.cpu.get_cpu_capability() if torch is not None else None
    # MKL cannot be asked which branch it runs: its switch counts unless robocal set it after PyTorch was loaded
    late_mkl = "torch" in _STATE.get("loaded_before", []) and "MKL_CBWR" in _STATE.get("set", {})
    checks = [out["MKL_CBWR"] == PINS["MKL_CBWR"][0] and not late_mkl]
    if out["ATEN_CPU_CAPABILITY"] is not None and out["aten"] is not None:
        checks.append(out["aten"].lower() == str(out["ATEN_CPU_CAPABILITY"]).lower())
    if out["OPENBLAS_CORETYPE"] is not None and out["openblas"] is not None:
        checks.append(out["openblas"].lower() == str(out["OPENBLAS_CORETYPE"]).lower())
    out["pinned"] = bool(all(checks))
    return out
