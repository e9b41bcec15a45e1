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

General chain section (first; ``--general-only`` runs only it, ``--no-general``
skips it): the general chain kernel ``robocal.kinematics.chain.Chain``
(``Chain.from_serial(robot)``, (P, 6n + 12) error vectors) against the DH
kernel (``SerialRobot``, (P, 4n + 9) parameter vectors) for UR10 and IRB 120,
P = 100 parameter sets x M = 1000 configurations, timings interleaved (best of
several repeats):

* positions: ``chain.position(q, e)`` vs ``robot.position_from_params(q, params)``;
* frames: ``chain.fk(q, e)`` vs ``robot.fk(q, dh, base=, tool=)``;
* position + parameter Jacobian: ``chain.forward(q, e)`` ->
  ``.position``, ``.param_jacobian_t(columns, rows="position")`` (all 6n + 12
  columns, and the minimal 4R + 3 ones) vs a loop over P of
  ``robot.chain_frames(q, params[p], check=False)`` -> ``.position``,
  ``.jacobian_t()`` (4n + 9 columns);
* and, for information, ``chain.forward(q, e).joint_jacobian()``.

Peers have no parameter axis, so they run one batch of P * M = 100 000
configurations of the nominal robot (the same number of FK evaluations),
compared with robocal's general chain on that same batch and on the P x M
workload: roboticstoolbox-python's ETS (``DHRobot(...).ets()``; ``eval`` and
``fkine``) and pytorch_kinematics (``build_serial_chain_from_urdf`` of a URDF
written from the same DH table, ``forward_kinematics`` on CPU in float64).
Peer-process rounds alternate with robocal timing rounds. FK equality: general
vs DH (nominal and DH-perturbed robots) to 1e-9 mm, and vs each peer's frames.
A missing peer prints SKIPPED.

Run: ``.venv/bin/python bench/kinematics.py [--quick] [--general-only]``; writes
``bench/out/kinematics.json`` (the general section under ``general_chain``).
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

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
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


# ---------------------------------------------------------------------------
# general chain kernel (robocal.kinematics.chain.Chain) vs the DH kernel and peers
# ---------------------------------------------------------------------------

GENERAL_ROBOTS = ("ur10", "abb_irb120")

# code run by the peers' interpreter for the general-chain section: one nominal robot,
# N = P * M configurations in one batch; reads an npz, writes a JSON and an npz of results
PEER_GENERAL_CODE = r"""
import json, os, sys, time
import numpy as np
inp, out, reps = sys.argv[1], sys.argv[2], int(sys.argv[3])
z = np.load(inp)
q, dh, base, tool, nchk = z["q"], z["dh"], z["base"], z["tool"], int(z["nchk"])
urdf, end_link = str(z["urdf"]), str(z["end_link"])
res, arr = {}, {}

def best(fn, r):
    ts = []
    for _ in range(r):
        t0 = time.perf_counter(); v = fn(); ts.append(time.perf_counter() - t0)
    return min(ts), ts, v

try:
    import roboticstoolbox as rtb
    from spatialmath import SE3
    bot = rtb.DHRobot([rtb.RevoluteDH(d=r[1], a=r[2], alpha=r[3], offset=r[0]) for r in dh],
                      base=SE3(base, check=False), tool=SE3(*tool))
    ets = bot.ets()
    ets.eval(q[:10]); ets.fkine(q[:10])  # warm-up
    t, ts, T = best(lambda: ets.eval(q), reps)  # C kernel, (N, 4, 4) ndarray
    res["rtb_ets_eval"] = {"time_s": t, "times_s": ts, "poses": len(q), "version": rtb.__version__}
    arr["rtb_ets_eval"] = np.asarray(T)[:nchk]
    t, ts, T = best(lambda: ets.fkine(q), max(1, reps // 2))  # documented API: SE3 with N values
    res["rtb_ets_fkine"] = {"time_s": t, "times_s": ts, "poses": len(q), "version": rtb.__version__}
    arr["rtb_ets_fkine"] = np.stack([T[k].A for k in range(nchk)])
except Exception as exc:
    res["rtb_error"] = f"{type(exc).__name__}: {exc}"

try:
    import torch
    import pytorch_kinematics as pk
    ch = pk.build_serial_chain_from_urdf(open(urdf).read(), end_link).to(dtype=torch.float64, device="cpu")
    th = torch.as_tensor(q, dtype=torch.float64)
    def fk_pk():
        with torch.no_grad():
            return ch.forward_kinematics(th).get_matrix()
    fk_pk()
    nthr = torch.get_num_threads()
    t, ts, T = best(fk_pk, reps)
    res["pk"] = {"time_s": t, "times_s": ts, "poses": len(q), "threads": nthr,
                 "version": getattr(pk, "__version__", "?"), "torch": torch.__version__}
    arr["pk"] = T[:nchk].numpy().copy()
    arr["pk"][:, :3, 3] *= 1000.0  # URDF in m -> mm
    if nthr > 1:
        torch.set_num_threads(1)
        t, ts, _ = best(fk_pk, reps)
        res["pk_1thread"] = {"time_s": t, "times_s": ts, "poses": len(q), "threads": 1,
                             "version": getattr(pk, "__version__", "?"), "torch": torch.__version__}
        torch.set_num_threads(nthr)
except Exception as exc:
    res["pk_error"] = f"{type(exc).__name__}: {exc}"

np.savez(out + ".npz", **arr)
json.dump(res, open(out, "w"))
"""


def _dh_urdf(robot, end_link: str = "tool0") -> str:
    """URDF (metres) of a standard-DH, all-revolute robot: same tool frame as ``robot.fk``.

    Joint ``i`` origin = ``Tz(d_{i-1}) Tx(a_{i-1}) Rx(alpha_{i-1}) Rz(theta_i)`` (the base
    folded into joint 1), rotation about z; a fixed joint carries the last link and the tool.
    """
    from robocal.kinematics.frames import matrix_to_rpy, rotx, rotz

    def tr(x=0.0, z=0.0):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    def r4(R):
        T = np.eye(4)
        T[:3, :3] = R
        return T

    dh = robot.dh
    n = robot.n_joints
    origins, prev = [], np.asarray(robot.base, float)
    for i in range(n):
        origins.append(prev @ r4(rotz(dh[i, 0])))
        th, d, a, al = dh[i]
        prev = tr(z=d) @ tr(x=a) @ r4(rotx(al))
    tool = np.eye(4)
    tool[:3, 3] = robot.tool
    origins.append(prev @ tool)
    links = ["base_link"] + [f"link{i + 1}" for i in range(n)] + [end_link]
    xml = [f'<robot name="{robot.name}">'] + [f'  <link name="{ln}"/>' for ln in links]
    for i, T in enumerate(origins):
        xyz = " ".join(f"{v:.17g}" for v in T[:3, 3] / 1000.0)
        rpy = " ".join(f"{v:.17g}" for v in matrix_to_rpy(T[:3, :3]))
        kind = "revolute" if i < n else "fixed"
        xml.append(f'  <joint name="j{i + 1}" type="{kind}"><parent link="{links[i]}"/><child link="{links[i + 1]}"/>'
                   f'<origin xyz="{xyz}" rpy="{rpy}"/>'
                   + ('<axis xyz="0 0 1"/><limit lower="-6.3" upper="6.3" effort="1" velocity="1"/>' if i < n else "")
                   + "</joint>")
    xml.append("</robot>")
    return "\n".join(xml)


def run_peers_general(python: Path, robot, q_big, reps: int, nchk: int) -> dict:
    if not python.exists():
        return {"skipped": f"no peer interpreter at {python}"}
    with tempfile.TemporaryDirectory() as tmp:
        inp, out, urdf = Path(tmp) / "in.npz", Path(tmp) / "out.json", Path(tmp) / "robot.urdf"
        urdf.write_text(_dh_urdf(robot))
        np.savez(inp, q=q_big, dh=robot.dh, base=np.asarray(robot.base, float), tool=np.asarray(robot.tool, float),
                 nchk=nchk, urdf=str(urdf), end_link="tool0")
        proc = subprocess.run([str(python), "-c", PEER_GENERAL_CODE, str(inp), str(out), str(reps)],
                              capture_output=True, text=True, timeout=1800)
        if proc.returncode != 0 or not out.exists():
            return {"skipped": f"peer process failed: {proc.stderr.strip()[-400:]}"}
        res = json.loads(out.read_text())
        with np.load(str(out) + ".npz") as z:
            res["_frames"] = {k: z[k] for k in z.files}
        return res


def _interleaved(fns: dict, reps: int) -> dict:
    """Best wall time of each callable, repeats interleaved (a, b, c, a, b, c, ...)."""
    ts = {k: [] for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            ts[k].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in ts.items()}


def general_chain(name: str, P: int, M: int, reps: int, peers_python: Path | None, peer_rounds: int) -> dict:
    """General chain vs DH kernel (P x M) and vs peers (one batch of P * M configurations) for one robot."""
    from robocal.kinematics.chain import Chain

    robot = robots.get(name)
    chain = Chain.from_serial(robot)
    n = robot.n_joints
    rng = np.random.default_rng(7)
    lim = np.clip(robot.limits, -np.pi, np.pi)
    q = rng.uniform(lim[:, 0], lim[:, 1], (M, n))
    q_big = rng.uniform(lim[:, 0], lim[:, 1], (P * M, n))  # the peers' batch: P * M configurations
    # DH kernel: nominal 4n + 9 vector plus N(0, 0.1 mm / 0.1 deg) errors
    names = robot.param_names()
    sd_dh = np.array([np.deg2rad(0.1) if (nm.startswith(("theta", "alpha")) or nm[-2:] in ("rx", "ry", "rz")) else 0.1
                      for nm in names])
    pdh = robot.param_vector() + rng.normal(0.0, 1.0, (P, robot.n_params)) * sd_dh
    # general chain: (P, 6n + 12) error vectors, same spread
    sd_g = np.tile([0.1, 0.1, 0.1, np.deg2rad(0.1), np.deg2rad(0.1), np.deg2rad(0.1)], n + 2)
    eg = rng.normal(0.0, 1.0, (P, chain.n_params)) * sd_g
    minimal = chain.minimal_params("position")
    n_ev = P * M

    # --- FK equality (general vs DH, then vs the peers below) ---
    check = {}
    check["nominal_pos_mm"] = float(np.abs(chain.position(q) - robot.position(q)).max())
    check["nominal_frame_mm"] = float(np.abs(chain.fk(q) - robot.fk(q)).max())
    dmax_p = dmax_f = 0.0
    for p in range(min(P, 5)):  # the DH-perturbed robot as a general chain, same positions / frames
        dh_p, base_p, tool_p = robot.split_params(pdh[p])
        rp = robot.replace(dh=dh_p.reshape(n, 4), base=base_p.reshape(4, 4), tool=tool_p.reshape(3))
        cp = Chain.from_serial(rp)
        dmax_p = max(dmax_p, float(np.abs(cp.position(q) - robot.position_from_params(q, pdh[p])).max()))
        dmax_f = max(dmax_f, float(np.abs(cp.fk(q) - rp.fk(q)).max()))
    check["perturbed_pos_mm"], check["perturbed_frame_mm"] = dmax_p, dmax_f
    # errors given as params == errors folded into the nominal geometry
    check["params_vs_with_errors_mm"] = max(
        float(np.abs(chain.position(q, eg[p]) - chain.with_errors(eg[p]).position(q)).max()) for p in range(min(P, 5)))
    # batched position / frames / Jacobian positions agree with each other
    fw = chain.forward(q, eg)
    check["forward_vs_position_mm"] = float(np.abs(fw.position - chain.position(q, eg)).max())
    check["fk_vs_position_mm"] = float(np.abs(chain.fk(q, eg)[..., :3, 3] - chain.position(q, eg)).max())
    tol = 1e-9
    check["tol_mm"] = tol
    check["ok"] = all(v <= tol for k, v in check.items() if k.endswith("_mm") and k != "tol_mm")

    # --- timings, general vs DH, interleaved ---
    def dh_frames():
        dh_b, base_b, tool_b = robot.split_params(pdh)
        return robot.fk(q, dh_b, base=base_b, tool=tool_b)

    def dh_posjac():
        out = []
        for p in range(P):
            cf = robot.chain_frames(q, pdh[p], check=False)
            out.append((cf.position, cf.jacobian_t()))
        return out

    def g_posjac(cols):
        def f():
            fp = chain.forward(q, eg)
            return fp.position, fp.param_jacobian_t(cols, rows="position")
        return f

    fns = {
        "g_pos": lambda: chain.position(q, eg),
        "dh_pos": lambda: robot.position_from_params(q, pdh),
        "g_fk": lambda: chain.fk(q, eg),
        "dh_fk": dh_frames,
        "g_jac_all": g_posjac(None),
        "g_jac_min": g_posjac(minimal),
        "dh_jac": dh_posjac,
        "g_jjac": lambda: chain.forward(q, eg).joint_jacobian(rows="pose"),
        "g_big_pos": lambda: chain.position(q_big),
        "g_big_fk": lambda: chain.fk(q_big),
    }
    for fn in fns.values():  # warm-up
        fn()
    peers: dict = {}
    t_all: dict = {k: [] for k in fns}
    rounds = peer_rounds if peers_python is not None else 1
    for r in range(rounds):  # robocal block, then the peers' process, then robocal again ...
        for k, v in _interleaved(fns, reps).items():
            t_all[k].append(v)
        if peers_python is not None:
            res = run_peers_general(peers_python, robot, q_big, reps=max(3, reps // 2), nchk=2000)
            if "skipped" in res:
                peers = res
                break
            for k, v in res.items():
                if isinstance(v, dict) and "time_s" in v and k in peers:
                    peers[k]["time_s"] = min(peers[k]["time_s"], v["time_s"])
                    peers[k]["times_s"] = peers[k]["times_s"] + v["times_s"]
                else:
                    peers.setdefault(k, v)
    if rounds > 1 and "skipped" not in peers and peers_python is not None:
        for k, v in _interleaved(fns, reps).items():
            t_all[k].append(v)
    t = {k: min(v) for k, v in t_all.items()}

    # --- peer equality (first 2000 configurations of the shared batch) ---
    frames_peer = peers.pop("_frames", {}) if isinstance(peers, dict) else {}
    if frames_peer:
        Tg = chain.fk(q_big[:2000])
        for k, Tp in frames_peer.items():
            if k in peers:
                peers[k]["max_pos_diff_mm"] = float(np.abs(Tp[:, :3, 3] - Tg[:, :3, 3]).max())
                peers[k]["max_rot_diff"] = float(np.abs(Tp[:, :3, :3] - Tg[:, :3, :3]).max())

    us = lambda s, k=n_ev: s / k * 1e6  # noqa: E731
    rows = [
        {"what": "positions (P, M, 3)", "general_s": t["g_pos"], "dh_s": t["dh_pos"],
         "general": "chain.position(q, e)", "dh": "robot.position_from_params(q, params)"},
        {"what": "frames (P, M, 4, 4)", "general_s": t["g_fk"], "dh_s": t["dh_fk"],
         "general": "chain.fk(q, e)", "dh": "robot.fk(q, dh, base=, tool=)"},
        {"what": f"position + param Jacobian, all {chain.n_params} general / {robot.n_params} DH columns",
         "general_s": t["g_jac_all"], "dh_s": t["dh_jac"],
         "general": "chain.forward(q, e) -> .position, .param_jacobian_t(None, rows='position')",
         "dh": "loop over P: robot.chain_frames(q, params[p], check=False) -> .position, .jacobian_t()"},
        {"what": f"position + param Jacobian, minimal {len(minimal)} general / {robot.n_params} DH columns",
         "general_s": t["g_jac_min"], "dh_s": t["dh_jac"],
         "general": "chain.forward(q, e) -> .position, .param_jacobian_t(minimal, rows='position')",
         "dh": "as above"},
    ]
    for r in rows:
        r["ratio_general_over_dh"] = r["general_s"] / r["dh_s"]
        r["general_us_per_eval"], r["dh_us_per_eval"] = us(r["general_s"]), us(r["dh_s"])
    peer_rows = []
    labels = {"rtb_ets_eval": "roboticstoolbox ETS.eval(q) (C, ndarray (N,4,4))",
              "rtb_ets_fkine": "roboticstoolbox ETS.fkine(q) (SE3 result)",
              "pk": "pytorch_kinematics forward_kinematics (CPU float64, no_grad)",
              "pk_1thread": "pytorch_kinematics, torch 1 thread"}
    for k, label in labels.items():
        row = {"peer": k, "label": label}
        if isinstance(peers, dict) and k in peers:
            v = peers[k]
            row.update({kk: v[kk] for kk in v if kk != "times_s"})
            row["ratio_peer_over_general_fk"] = v["time_s"] / t["g_big_fk"]
            row["ratio_peer_over_general_fk_PxM"] = v["time_s"] / t["g_fk"]
            row["ratio_peer_over_general_position"] = v["time_s"] / t["g_big_pos"]
        else:
            why = (peers.get("skipped") if isinstance(peers, dict) and "skipped" in peers else
                   (peers.get(f"{k.split('_')[0]}_error") if isinstance(peers, dict) else None)) or "peers disabled"
            row["skipped"] = why
        peer_rows.append(row)
    return {"robot": name, "P": P, "M": M, "evaluations": n_ev, "K_general": chain.n_params, "K_dh": robot.n_params,
            "K_minimal_position": len(minimal), "equality": check, "rows": rows,
            "general_same_batch_s": {"fk": t["g_big_fk"], "position": t["g_big_pos"]},
            "general_joint_jacobian_s": t["g_jjac"], "peers": peer_rows, "timings_all_rounds_s": t_all}


def print_general(res: dict) -> None:
    P, M, N = res["P"], res["M"], res["evaluations"]
    eq = res["equality"]
    print(f"\n=== general chain kernel vs DH kernel: {res['robot']}, P={P} parameter sets x M={M} configurations"
          f" = {N} FK evaluations ===")
    print("FK equality (max abs, mm): " + ", ".join(f"{k[:-3]} {v:.1e}" for k, v in eq.items()
                                                    if k.endswith("_mm") and k != "tol_mm")
          + f"  -> {'OK' if eq['ok'] else 'FAIL'} (tol {eq['tol_mm']:g} mm)")
    w = max(len(r["what"]) for r in res["rows"])
    print(f"{'workload':<{w}}  {'general ms':>10}  {'DH ms':>8}  {'general/DH':>10}")
    for r in res["rows"]:
        print(f"{r['what']:<{w}}  {r['general_s'] * 1e3:>10.1f}  {r['dh_s'] * 1e3:>8.1f}  {r['ratio_general_over_dh']:>10.2f}")
    print(f"(general joint Jacobian (P, M, 6, n) incl. forward pass: {res['general_joint_jacobian_s'] * 1e3:.1f} ms)")
    g = res["general_same_batch_s"]
    print(f"\npeers have no parameter axis: they run ONE batch of P*M = {N} configurations (nominal robot), the same"
          f" number of FK evaluations;\nrobocal general on that same batch: fk {g['fk'] * 1e3:.1f} ms,"
          f" position {g['position'] * 1e3:.1f} ms")
    print("ratios = peer time / robocal general time (> 1: robocal ahead): 'gen fk' = chain.fk on the same"
          " (P*M, n) batch,\n'gen fk PxM' = chain.fk(q, e) on P x M with errors, 'gen pos' = chain.position on the"
          " same batch")
    w = max(len(r["label"]) for r in res["peers"])
    print(f"{'peer':<{w}}  {'peer ms':>8}  {'peer/gen fk':>11}  {'peer/gen fk PxM':>15}  {'peer/gen pos':>12}  "
          f"{'max diff mm':>11}  {'rot diff':>8}")
    for r in res["peers"]:
        if "skipped" in r:
            print(f"{r['label']:<{w}}  SKIPPED ({r['skipped'][:120]})")
            continue
        print(f"{r['label']:<{w}}  {r['time_s'] * 1e3:>8.1f}  {r['ratio_peer_over_general_fk']:>11.2f}  "
              f"{r['ratio_peer_over_general_fk_PxM']:>15.2f}  {r['ratio_peer_over_general_position']:>12.2f}  "
              + (f"{r['max_pos_diff_mm']:>11.1e}  {r['max_rot_diff']:>8.1e}" if "max_pos_diff_mm" in r else
                 f"{'(as above)':>11}"))
    print("FK equality vs peers on the first 2000 configurations of the shared batch (frames: position mm, rotation"
          " entries);\npytorch_kinematics keeps parsed URDF joint origins at float32 precision (~1e-7 relative),"
          " hence its ~1e-5 mm.")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--P", type=int, default=100)
    ap.add_argument("--M", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="P=10, M=200, fewer repeats")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--general-only", action="store_true",
                    help="only the general-chain section (Chain vs DH kernel vs rtb ETS / pytorch_kinematics)")
    ap.add_argument("--no-general", action="store_true", help="skip the general-chain section")
    ap.add_argument("--robots", default=",".join(GENERAL_ROBOTS), help="robots of the general-chain section")
    ap.add_argument("--peer-rounds", type=int, default=2,
                    help="general section: robocal / peer-process rounds, alternated (min over all)")
    args = ap.parse_args(argv)
    P, M, reps = (10, 200, 3) if args.quick else (args.P, args.M, 7)
    python = Path(os.environ.get("ROBOCAL_PEERS_PYTHON", ROOT / ".venv-kin-peers" / "bin" / "python"))
    general = []
    if not args.no_general:
        for name in [r for r in args.robots.split(",") if r]:
            res = general_chain(name, P, M, max(3, reps - 2), None if args.no_peers else python,
                                1 if args.quick else args.peer_rounds)
            print_general(res)
            general.append(res)
    if args.general_only:
        result = {"benchmark": "kinematics", "general_chain": general, "P": P, "M": M,
                  "python": sys.version.split()[0], "numpy": np.__version__, "machine": platform.machine(),
                  "cpu_count": os.cpu_count()}
        write_json_atomic(OUT, result)
        print(f"\nwrote {OUT.relative_to(ROOT)}")
        return result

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
        "general_chain": general,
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
