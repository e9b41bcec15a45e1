"""Benchmark: batched serial FK and parameter Jacobian versus a loop and peers.

Workload: ABB IRB 120 (``robocal.robots.get("abb_irb120")``), P = 100
parameter sets (nominal DH plus seeded N(0, 0.1 deg / 0.1 mm) errors, alpha6 kept 0) times
M = 1000 joint configurations (seeded, uniform within the joint limits):
100 000 tool positions.

Contenders, all in this one run:

* robocal ``position(q, dh)``: one call for the whole (P, M) batch;
* robocal ``fk(q, dh)``: full 4x4 frames, one call;
* robocal ``param_jacobian(q, dh)``: (P, M, 3, 33) analytic Jacobian, one call;
* a per-sample Python loop over robocal's API (``position(q[m], dh[p])``),
  timed on a subset and extrapolated (said in the table);
* roboticstoolbox-python: ``ETS.fkine(q)`` batched over M, one robot per
  parameter set (Python loop over P), and ``DHRobot.fkine`` likewise;
* pybotics: ``Robot.fk(q)`` per pose (it has no batched call), timed on a
  subset and extrapolated.

Peers run in a separate virtual environment (default ``.venv-kin-peers``
beside this checkout, override with env ``ROBOCAL_PEERS_PYTHON``) through a
subprocess; a missing peer is skipped with a message. Each peer's positions
are compared with robocal's (max abs difference, mm) so all compute the same
batch. Timings are the best of several repeats (wall clock, one process).

Run: ``.venv/bin/python bench/kinematics.py [--quick]``; writes
``bench/out/kinematics.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from robocal import robots
from robocal.report import write_json_atomic

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out" / "kinematics.json"


def best_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


# code run by the peers' interpreter; reads an npz, writes a JSON
PEER_CODE = r"""
import json, sys, time
import numpy as np
inp, out, sub_p = sys.argv[1], sys.argv[2], int(sys.argv[3])
z = np.load(inp)
dh, q, mdh, tool = z["dh"], z["q"], z["mdh"], z["tool_mdh"]
P, M = dh.shape[0], q.shape[0]
res = {}

def best(fn, r):
    ts = []
    for _ in range(r):
        t0 = time.perf_counter(); v = fn(); ts.append(time.perf_counter() - t0)
    return min(ts), v

try:
    import roboticstoolbox as rtb
    t0 = time.perf_counter()
    bots = [rtb.DHRobot([rtb.RevoluteDH(d=r[1], a=r[2], alpha=r[3], offset=r[0]) for r in dh[p]]) for p in range(P)]
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    ets = [b.ets() for b in bots]
    t_ets = time.perf_counter() - t0
    def run_ets():  # timed: the fkine calls only (SE3 results kept, not converted)
        return [e.fkine(q) for e in ets]
    t, Ts = best(run_ets, 3)
    X = np.stack([np.asarray(T.t) for T in Ts])
    res["rtb_ets"] = {"time_s": t, "poses": P * M, "setup_s": t_build + t_ets, "pos": X.tolist(),
                      "version": rtb.__version__}
    sub = max(1, min(P, sub_p))
    def run_dh():
        return [bots[p].fkine(q) for p in range(sub)]
    t, Ts = best(run_dh, 2)
    X = np.stack([np.asarray(T.t) for T in Ts])
    res["rtb_dhrobot"] = {"time_s": t, "poses": sub * M, "pos": X.tolist(), "version": rtb.__version__}
except Exception as exc:
    res["rtb_error"] = f"{type(exc).__name__}: {exc}"

try:
    import pybotics
    from pybotics.robot import Robot
    from pybotics.tool import Tool
    sub = max(1, min(P, sub_p))
    pb = []
    for p in range(sub):
        r = Robot.from_parameters(mdh[p][:, [3, 2, 0, 1]].ravel())  # pybotics MDH rows: alpha, a, theta, d
        tl = Tool(); tl.position = tool[p]; r.tool = tl
        pb.append(r)
    def run_pb():
        return np.array([[pb[p].fk(q[m])[:3, 3] for m in range(M)] for p in range(sub)])
    t, X = best(run_pb, 2)
    res["pybotics"] = {"time_s": t, "poses": sub * M, "pos": X.tolist(),
                       "version": getattr(pybotics, "__version__", "?")}
except Exception as exc:
    res["pybotics_error"] = f"{type(exc).__name__}: {exc}"

json.dump(res, open(out, "w"))
"""


def run_peers(python: Path, dh, q, mdh, tool_mdh, sub_p: int) -> dict:
    if not python.exists():
        return {"skipped": f"no peer interpreter at {python.name} (create it: python3 -m venv .venv-kin-peers && "
                           ".venv-kin-peers/bin/pip install roboticstoolbox-python pybotics)"}
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "in.npz", Path(tmp) / "out.json"
        np.savez(inp, dh=dh, q=q, mdh=mdh, tool_mdh=tool_mdh)
        proc = subprocess.run([str(python), "-c", PEER_CODE, str(inp), str(out), str(sub_p)],
                              capture_output=True, text=True, timeout=1800)
        if proc.returncode != 0 or not out.exists():
            return {"skipped": f"peer process failed: {proc.stderr.strip()[-400:]}"}
        return json.loads(out.read_text())


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--P", type=int, default=100)
    ap.add_argument("--M", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="P=10, M=200, fewer repeats")
    ap.add_argument("--no-peers", action="store_true")
    args = ap.parse_args(argv)
    P, M, reps = (10, 200, 3) if args.quick else (args.P, args.M, 7)

    robot = robots.get("abb_irb120")
    rng = np.random.default_rng(2024)
    sd = np.array([np.deg2rad(0.1), 0.1, 0.1, np.deg2rad(0.1)])
    dh = robot.dh + rng.normal(0.0, 1.0, (P, robot.n_joints, 4)) * sd
    dh[:, -1, 3] = 0.0  # alpha6 does not move the flange point; kept 0 so the MDH copy for pybotics is exact
    lim = np.clip(robot.limits, -np.pi, np.pi)
    q = rng.uniform(lim[:, 0], lim[:, 1], (M, robot.n_joints))
    n_poses = P * M
    rows = []

    X = robot.position(q, dh)  # warm-up and reference
    t_pos = best_time(lambda: robot.position(q, dh), reps)
    rows.append({"method": "robocal position (batched, one call)", "us_per_pose": t_pos / n_poses * 1e6,
                 "poses_timed": n_poses, "extrapolated": False, "max_diff_mm": 0.0})
    T = robot.fk(q, dh)
    t_fk = best_time(lambda: robot.fk(q, dh), reps)
    rows.append({"method": "robocal fk 4x4 frames (batched, one call)", "us_per_pose": t_fk / n_poses * 1e6,
                 "poses_timed": n_poses, "extrapolated": False, "max_diff_mm": float(np.abs(T[..., :3, 3] - X).max())})
    J = robot.param_jacobian(q, dh)
    t_jac = best_time(lambda: robot.param_jacobian(q, dh), max(2, reps // 2))
    rows.append({"method": f"robocal param_jacobian (P, M, 3, {J.shape[-1]}) batched", "us_per_pose": t_jac / n_poses * 1e6,
                 "poses_timed": n_poses, "extrapolated": False, "max_diff_mm": None})

    # per-sample Python loop over the same API, on a subset
    sub = min(n_poses, 2000 if not args.quick else 300)
    idx = [(k // M, k % M) for k in range(sub)]

    def loop():
        return np.array([robot.position(q[m], dh[p]) for p, m in idx])

    t_loop = best_time(loop, 2)
    Xl = loop()
    rows.append({"method": f"robocal per-sample Python loop ({sub} poses timed, extrapolated)",
                 "us_per_pose": t_loop / sub * 1e6, "poses_timed": sub, "extrapolated": True,
                 "max_diff_mm": float(np.abs(Xl - np.array([X[p, m] for p, m in idx])).max())})

    peers: dict = {}
    if not args.no_peers:
        python = Path(os.environ.get("ROBOCAL_PEERS_PYTHON", ROOT / ".venv-kin-peers" / "bin" / "python"))
        conv = [robot.replace(dh=d).to_mdh() for d in dh]  # pybotics is modified-DH only
        mdh = np.stack([c.dh for c in conv])
        tool_mdh = np.stack([c.tool for c in conv])
        peers = run_peers(python, dh, q, mdh, tool_mdh, sub_p=5 if not args.quick else 2)
        if "skipped" in peers:
            print(f"peers skipped: {peers['skipped']}")
        for key, label in (("rtb_ets", "roboticstoolbox ETS.fkine (batched over M, loop over P)"),
                           ("rtb_dhrobot", "roboticstoolbox DHRobot.fkine (batched over M)"),
                           ("pybotics", "pybotics Robot.fk (per pose)")):
            if key in peers:
                r = peers[key]
                pos = np.asarray(r["pos"])
                diff = float(np.abs(pos - X[: pos.shape[0]]).max())
                extra = r["poses"] < n_poses
                rows.append({"method": label + (f" ({r['poses']} poses timed, extrapolated)" if extra else ""),
                             "us_per_pose": r["time_s"] / r["poses"] * 1e6, "poses_timed": r["poses"],
                             "extrapolated": extra, "max_diff_mm": diff, "version": r.get("version"),
                             "setup_s": r.get("setup_s")})
            elif f"{key.split('_')[0]}_error" in peers:
                print(f"{key} skipped: {peers[key.split('_')[0] + '_error']}")

    base = rows[0]["us_per_pose"]
    for r in rows:
        r["ratio_vs_robocal_position"] = r["us_per_pose"] / base
    # print the table
    w = max(len(r["method"]) for r in rows)
    print(f"\nbatched FK, abb_irb120, P={P} parameter sets x M={M} configurations = {n_poses} poses\n")
    print(f"{'method':<{w}}  {'us/pose':>10}  {'x robocal':>10}  {'max diff mm':>12}")
    for r in rows:
        d = "" if r["max_diff_mm"] is None else f"{r['max_diff_mm']:.1e}"
        print(f"{r['method']:<{w}}  {r['us_per_pose']:>10.3f}  {r['ratio_vs_robocal_position']:>10.1f}  {d:>12}")
    result = {
        "benchmark": "kinematics",
        "robot": "abb_irb120",
        "P": P,
        "M": M,
        "poses": n_poses,
        "repeats": reps,
        "rows": rows,
        "peers_note": {k: v for k, v in peers.items() if not isinstance(v, dict)},
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
    }
    write_json_atomic(OUT, result)
    print(f"\nwrote {OUT.relative_to(ROOT)}")
    return result


if __name__ == "__main__":
    main()
