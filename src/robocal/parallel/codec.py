"""Exact, inspectable serialisation of task results (JSON with tagged numpy arrays).

A task's result crosses a process (or machine) boundary and lands in the task
store, so it is written in one format whatever the executor: JSON in which
numpy arrays and scalars keep their dtype and every bit (raw bytes, base64),
tuples stay tuples, dicts keep non-string keys and their order, and floats
round-trip exactly (``repr``; NaN and infinities included). Every result a
sweep returns has been through :func:`encode` and :func:`decode`, so a task
computed now, read back from the store after an interruption, or computed on
another machine gives the same object, bit for bit.

No pickle: a stored result never runs code when it is read.
"""

from __future__ import annotations

import base64
import json
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["encode", "decode", "dumps", "loads", "UnsupportedResultError"]

_TAG = "__robocal__"


class UnsupportedResultError(TypeError):
    """A task returned an object the task store cannot hold exactly."""


def _nd(a: np.ndarray) -> dict:
    if a.dtype.hasobject or a.dtype.fields is not None:
        raise UnsupportedResultError(f"a numpy array of dtype {a.dtype} cannot be stored; return numeric, bool or "
                                     "string arrays (or lists of plain values).")
    if not a.flags.c_contiguous:
        a = a.copy(order="C")
    return {_TAG: "nd", "dtype": a.dtype.str, "shape": list(a.shape),
            "data": base64.b64encode(a.tobytes()).decode("ascii")}


def encode(obj: Any, _path: str = "result") -> Any:
    """A JSON-ready form of ``obj`` that :func:`decode` turns back into an equal object of the same types.

    Parameters
    ----------
    obj : None, bool, int, float, str, list, tuple, dict, numpy array or scalar, or a path
        Nested as deep as needed; dict keys may be any of the scalar types.

    Raises
    ------
    UnsupportedResultError
        ``obj`` holds something else (a fitted estimator, a figure, ...); the message names where.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.generic):
        if isinstance(obj, (np.str_, np.bytes_)):
            return str(obj)
        return {_TAG: "np", **{k: v for k, v in _nd(np.asarray(obj)).items() if k != _TAG}}
    if isinstance(obj, (int, float)):
        return obj
    if isinstance(obj, np.ndarray):
        return _nd(obj)
    if isinstance(obj, list):
        return [encode(v, f"{_path}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, tuple):
        return {_TAG: "tuple", "items": [encode(v, f"{_path}[{i}]") for i, v in enumerate(obj)]}
    if isinstance(obj, dict):
        if all(isinstance(k, str) for k in obj) and _TAG not in obj:
            return {k: encode(v, f"{_path}[{k!r}]") for k, v in obj.items()}
        return {_TAG: "dict", "items": [[encode(k, f"{_path} key"), encode(v, f"{_path}[{k!r}]")]
                                        for k, v in obj.items()]}
    if isinstance(obj, PurePath):
        return {_TAG: "path", "value": str(obj)}
    raise UnsupportedResultError(f"{_path} has type {type(obj).__name__}; a task result may hold only numbers, strings, "
                                 "None, lists, tuples, dicts, paths and numpy arrays (return the numbers, not the "
                                 "fitted object).")


def decode(obj: Any) -> Any:
    """Invert :func:`encode`."""
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    if isinstance(obj, dict):
        tag = obj.get(_TAG)
        if tag is None:
            return {k: decode(v) for k, v in obj.items()}
        if tag in ("nd", "np"):
            a = np.frombuffer(base64.b64decode(obj["data"]), dtype=np.dtype(obj["dtype"])).reshape(obj["shape"]).copy()
            return a[()] if tag == "np" else a
        if tag == "tuple":
            return tuple(decode(v) for v in obj["items"])
        if tag == "dict":
            return {_hashable(decode(k)): decode(v) for k, v in obj["items"]}
        if tag == "path":
            from pathlib import Path

            return Path(obj["value"])
        raise UnsupportedResultError(f"unknown tag {tag!r} in a stored task result; it was written by a newer robocal.")
    return obj


def _hashable(k):
    return tuple(k) if isinstance(k, list) else k


def dumps(obj: Any) -> bytes:
    """:func:`encode` as compact UTF-8 JSON bytes (what crosses process boundaries)."""
    return json.dumps(encode(obj), separators=(",", ":"), allow_nan=True).encode("utf-8")


def loads(data: bytes | str) -> Any:
    """Invert :func:`dumps`."""
    return decode(json.loads(data))
