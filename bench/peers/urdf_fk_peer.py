"""Peer forward kinematics of URDF files with pinocchio, for bench/kinematics_urdf_peers.py.

Runs in the kinematics peers environment (see setup_kin.sh); it does not
import robocal. Reads a JSON job from stdin, writes a JSON result to stdout.

job = {"action": "locate"}
   -> {"versions": {...}, "urdfs": {"ur10": path, "panda": path}}  (files example-robot-data ships)
job = {"action": "fk", "urdf": path, "tip_link": name, "joint_names": [...], "q": [[...], ...] (M, n) rad / m}
   -> {"versions": {...}, "frames": (M, 4, 4) nested lists, metres}
Joints of the model not in joint_names stay at their neutral value.
"""

import glob
import json
import os
import site
import sys
import sysconfig

import numpy as np

_WANTED = {
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


def _erd_roots():
    roots = []
    try:  # example-robot-data's own loader, where installed
        import example_robot_data as erd  # noqa: F401

        roots.append(os.path.join(os.path.dirname(erd.getModelPath("ur_description/urdf/ur10_robot.urdf")), ""))
    except Exception:
        pass
    dirs = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], *site.getsitepackages()}
    for d in dirs:
        roots += glob.glob(os.path.join(d, "cmeel.prefix", "share", "example-robot-data", "robots"))
    roots += glob.glob(os.path.join(sys.prefix, "share", "example-robot-data", "robots"))
    return roots


def locate():
    out = {}
    for root in _erd_roots():
        for key, rel in _WANTED.items():
            p = os.path.join(root, rel)
            if key not in out and os.path.isfile(p):
                out[key] = os.path.abspath(p)
    return out


def versions():
    import pinocchio as pin

    return {"pinocchio": pin.__version__, "numpy": np.__version__}


def fk(job):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(job["urdf"])
    data = model.createData()
    fid = model.getFrameId(job["tip_link"])
    if fid >= model.nframes:
        raise SystemExit(f"pinocchio model has no frame {job['tip_link']!r}")
    idx = []
    for jn in job["joint_names"]:
        jid = model.getJointId(jn)
        if jid >= model.njoints:
            raise SystemExit(f"pinocchio model has no joint {jn!r}")
        if model.joints[jid].nq != 1:
            raise SystemExit(f"joint {jn!r} has nq={model.joints[jid].nq}; only 1-dof joints are compared")
        idx.append(model.joints[jid].idx_q)
    Q = np.asarray(job["q"], float)
    q0 = pin.neutral(model)
    frames = np.empty((Q.shape[0], 4, 4))
    for m, row in enumerate(Q):
        q = q0.copy()
        q[idx] = row
        pin.framesForwardKinematics(model, data, q)
        frames[m] = data.oMf[fid].homogeneous
    return frames.tolist()


def main():
    job = json.load(sys.stdin)
    out = {"versions": versions()}
    if job.get("action") == "locate":
        out["urdfs"] = locate()
    else:
        out["frames"] = fk(job)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
