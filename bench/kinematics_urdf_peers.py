"""URDF cross-check: robocal's load_urdf + Chain FK against pinocchio on real robot files.

The peer (pinocchio, with the UR10 and Franka Panda URDFs that the
``example-robot-data`` package ships) lives in a separate environment made by
``sh bench/peers/setup_kin.sh`` (default ``.venv-kin-peers``; or set
``ROBOCAL_KIN_PEERS_PYTHON`` to its python). This script, run with the
project's python, asks the peer where the URDFs are, loads them with
:func:`robocal.kinematics.urdf.load_urdf`, draws 1000 seeded random
configurations inside the joint limits, has the peer compute the same tool
frames in a subprocess and prints the largest differences:

* position: max |p_robocal - 1000 * p_pinocchio| over all axes and configurations (mm);
* rotation: max |R_robocal - R_pinocchio| over all entries (dimensionless).

Usage: ``.venv/bin/python bench/kinematics_urdf_peers.py [--n 1000] [--seed 0]``;
writes ``bench/out/kinematics_urdf_peers.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np

from robocal.kinematics.urdf import load_urdf

ROOT = Path(__file__).resolve().parents[1]
PEER = ROOT / "bench" / "peers" / "urdf_fk_peer.py"
#: robot key -> tip link compared (the URDF trees branch, so the tip is named)
TIPS = {"ur10": "tool0", "panda": "panda_hand_tcp"}


def peer_python() -> str | None:
    """The kinematics peers' python, or None when it is not set up."""
    env = os.environ.get("ROBOCAL_KIN_PEERS_PYTHON")
    cands = [env] if env else []
    cands.append(str(ROOT / ".venv-kin-peers" / "bin" / "python"))
    for c in cands:
        if c and Path(c).is_file():
            return c
    return None


def call_peer(py: str, job: dict, timeout: float = 300.0) -> dict:
    res = subprocess.run([py, str(PEER)], input=json.dumps(job), capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"peer failed ({res.returncode}): {res.stderr.strip()[-2000:]}")
    return json.loads(res.stdout)


def compare(py: str, key: str, urdf: str, n: int = 1000, seed: int = 0) -> dict:
    """Max FK differences robocal vs pinocchio for one URDF robot."""
    chain = load_urdf(urdf, tip_link=TIPS[key])
    rng = np.random.default_rng(seed)
    lim = chain.limits
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(n, chain.n_joints))
    t0 = time.perf_counter()
    T = chain.fk(q)
    t_ours = time.perf_counter() - t0
    q_si = np.where(chain.revolute, q, q / 1000.0)
    t0 = time.perf_counter()
    out = call_peer(py, {"action": "fk", "urdf": urdf, "tip_link": TIPS[key], "joint_names": list(chain.joint_names),
                         "q": q_si.tolist()})
    t_peer = time.perf_counter() - t0
    Tp = np.asarray(out["frames"], float)
    dp = float(np.abs(T[:, :3, 3] - 1000.0 * Tp[:, :3, 3]).max())
    dR = float(np.abs(T[:, :3, :3] - Tp[:, :3, :3]).max())
    return {"robot": key, "urdf": urdf, "tip_link": TIPS[key], "n_joints": chain.n_joints, "n_configs": n,
            "max_pos_diff_mm": dp, "max_rot_diff": dR, "reach_mm": float(np.linalg.norm(T[:, :3, 3], axis=1).max()),
            "time_robocal_s": t_ours, "time_peer_s_incl_subprocess": t_peer, "peer_versions": out["versions"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "kinematics_urdf_peers.json"))
    args = ap.parse_args(argv)
    py = peer_python()
    if py is None:
        print("SKIPPED: kinematics peers environment not found (pinocchio + example-robot-data); "
              "create it with: sh bench/peers/setup_kin.sh")
        return 0
    urdfs = call_peer(py, {"action": "locate"})["urdfs"]
    rows = []
    for key in TIPS:
        if key not in urdfs:
            print(f"{key}: URDF not shipped by the peer environment; skipped", file=sys.stderr)
            continue
        rows.append(compare(py, key, urdfs[key], args.n, args.seed))
    print(f"{'robot':8} {'joints':>6} {'configs':>7} {'max |dp| (mm)':>14} {'max |dR|':>10} {'reach (mm)':>10}")
    for r in rows:
        print(f"{r['robot']:8} {r['n_joints']:6d} {r['n_configs']:7d} {r['max_pos_diff_mm']:14.3e} "
              f"{r['max_rot_diff']:10.3e} {r['reach_mm']:10.1f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "seed": args.seed}, indent=2))
    ok = all(r["max_pos_diff_mm"] < 1e-9 for r in rows) and rows
    print("PASS: all < 1e-9 mm" if ok else "FAIL: a difference is >= 1e-9 mm (or nothing compared)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
