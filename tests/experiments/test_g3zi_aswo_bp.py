"""Seed 003 experiment: redundancy branch, branch IK, end-to-end quick run, determinism."""

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from robocal.calibrate.ik import branch_ik, branch_joints
from robocal.errors import DataError, ParameterError, UnknownNameError
from robocal.experiments.base import ExperimentConfig
from robocal.experiments.g3zi_aswo_bp import Config, G3ziConfig, g3zi_branch, run
from robocal.robots import get

FULL = os.environ.get("ROBOCAL_FULL") == "1"
ROB = get("g3zi")
CFG = G3ziConfig()
BR = g3zi_branch(ROB, theta6_0_deg=CFG.theta6_0_deg, k6=CFG.k6)


def test_branch_joints_within_limits_and_follow_the_rule():
    q = branch_joints(BR, 300, seed=0)
    lim = ROB.limits
    assert q.shape == (300, 7)
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    np.testing.assert_allclose(q[:, 4], -q[:, 0])
    np.testing.assert_allclose(q[:, 6] / 1600.0, q[:, 2] / 2200.0)
    # the free coordinates fill their ranges (Latin hypercube)
    span = (q[:, :3].max(0) - q[:, :3].min(0)) / (lim[:3, 1] - lim[:3, 0])
    assert np.all(span > 0.95)
    np.testing.assert_array_equal(q, branch_joints(BR, 300, seed=0))


def test_branch_ik_recovers_branch_configurations():
    q = branch_joints(BR, 200, seed=1)
    p = ROB.position(q)
    qi, ok = branch_ik(ROB, p, BR, q[:, :3].mean(0), max_iter=60)
    assert ok.all()
    np.testing.assert_allclose(ROB.position(qi), p, atol=1e-2)
    np.testing.assert_allclose(qi, q, atol=1e-3)  # one solution per position on the branch


def test_branch_rejects_other_robots_and_bad_targets():
    with pytest.raises(DataError, match="g3zi"):
        g3zi_branch(get("abb_irb120"))
    with pytest.raises(DataError, match="joints"):
        branch_ik(get("abb_irb120"), np.zeros((4, 3)), BR, [0, 0, 1000])  # a branch built for another arm
    with pytest.raises(DataError, match="targets"):
        branch_ik(ROB, np.zeros((4, 2)), BR, [0, 0, 1000])


def test_config_is_the_experiment_contract_and_validates():
    assert Config is G3ziConfig and issubclass(Config, ExperimentConfig)
    q = Config.quick(4)
    assert q.seed == 4 and q.n_samples < Config().n_samples and Config.from_dict(q.to_dict()) == q
    with pytest.raises(ParameterError, match="test_size"):
        G3ziConfig(test_size=0.9)
    with pytest.raises(ParameterError, match="link_mass_kg"):
        G3ziConfig(link_mass_kg=(1.0, 2.0))
    with pytest.raises(ParameterError, match="n_samples"):
        G3ziConfig(n_samples=50)
    with pytest.raises(ParameterError, match=r"n_samples \* test_size"):
        G3ziConfig(n_samples=100, test_size=0.05)  # 5 held-out targets
    with pytest.raises(UnknownNameError, match="network_input"):
        G3ziConfig(network_input="joints")
    with pytest.raises(ParameterError, match="init_methods"):
        G3ziConfig(init_methods=("ga",))
    # an unknown weight-search name fails at config time, naming the field, the name and the valid ones
    with pytest.raises(ParameterError, match=r"init_methods.*'oaa'.*'ooa'"):
        G3ziConfig(init_methods=("oaa", "swo", "aswo"))
    with pytest.raises(ParameterError, match="init_methods"):
        G3ziConfig(init_methods=("lm", "swo", "aswo"))  # needs residuals, not a population search
    with pytest.raises(ParameterError, match="init_methods"):
        G3ziConfig(init_methods=("swo", "aswo", "swo"))  # repeated
    with pytest.raises(ParameterError, match=r"hidden.*hidden=\(22, 18\)"):
        G3ziConfig(hidden=())
    with pytest.raises(ParameterError, match="hidden"):
        G3ziConfig(hidden=(22, 0))
    with pytest.raises(ParameterError, match="seed must be"):
        G3ziConfig(seed=-1)
    with pytest.raises(ParameterError, match="attitude_baseline_mm"):
        G3ziConfig(attitude_baseline_mm=0.0)
    with pytest.raises(ParameterError, match="init_pop"):
        G3ziConfig(init_pop=4)
    with pytest.raises(UnknownNameError, match="activation"):
        G3ziConfig(activation="swish")
    # the twin's structure: 7 centre-of-mass fractions in [0, 1], a 3-D drill centre, backlash >= 0
    with pytest.raises(ParameterError, match="com_fraction"):
        G3ziConfig(com_fraction=(0.5,) * 6)
    with pytest.raises(ParameterError, match=r"com_fraction.*\[0, 1\]"):
        G3ziConfig(com_fraction=(0.5,) * 6 + (1.2,))
    with pytest.raises(ParameterError, match="payload_com_mm"):
        G3ziConfig(payload_com_mm=(0.0, 0.0))
    with pytest.raises(ParameterError, match="payload_com_mm"):
        G3ziConfig(payload_com_mm=(0.0, float("nan"), 0.0))
    with pytest.raises(ParameterError, match="backlash_rad"):
        G3ziConfig(backlash_rad=-1e-4)
    # the defaults are a structure the model does not share
    assert set(CFG.com_fraction) != {0.5} and np.any(CFG.payload_com_mm) and CFG.backlash_rad > 0
    # the old call style (an output folder first) is refused with the fix
    with pytest.raises(ParameterError, match="G3ziConfig"):
        run("/tmp/never_written")


def test_branch_ik_converged_flag_follows_converged_mm():
    q = branch_joints(BR, 50, seed=2)
    p = ROB.position(q)
    far = p + np.array([0.0, 0.0, 5.0e4])  # 50 m above the arm: unreachable
    _, ok = branch_ik(ROB, np.vstack([p, far[:3]]), BR, q[:, :3].mean(0), max_iter=60)
    assert ok[:50].all() and not ok[50:].any()
    # a loose acceptance counts a 1 mm miss as reached; the default (10 x tol_mm) does not
    _, ok_strict = branch_ik(ROB, p, BR, q[:, :3].mean(0), max_iter=1, restarts=False)
    _, ok_loose = branch_ik(ROB, p, BR, q[:, :3].mean(0), max_iter=1, restarts=False, converged_mm=1e6)
    assert ok_loose.all() and not ok_strict.all()
    with pytest.raises(DataError, match="tol_mm"):
        branch_ik(ROB, p, BR, q[:, :3].mean(0), tol_mm=0.0)


TINY = dict(n_samples=300, adam_epochs=20, lbfgs_iter=30, patience=20, init_pop=8, init_iter=4, ik_max_iter=40)


def test_non_default_init_method_runs_and_writes_every_file(tmp_path, capsys):
    cfg = replace(G3ziConfig.quick(seed=3), init_methods=("ooa", "swo", "aswo"), **TINY)
    seen = []
    res = run(cfg, tmp_path, reporter=seen.append)
    # progress goes to the reporter, one line per stage (the experiment prints nothing)
    assert any(line.startswith("aswo_bp: mean |e|") for line in seen) and seen[-1].startswith("done")
    assert capsys.readouterr() == ("", "")
    for name in ("results.json", "tables.md", "fig9_init_and_training.png", "fig12_errors_per_target.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "OOA-BP" in (tmp_path / "tables.md").read_text()
    m = json.loads((tmp_path / "results.json").read_text())["methods"]["ooa_bp"]
    assert m["init"] == "ooa" and np.isfinite(m["mean"])
    assert res["quick"] is False and res["config"] == cfg.to_dict()
    # the one landing-statistics record (robocal.report.landing_stats): Euclidean landing error, mm
    for k in ("before", "calibrated_ik", "calibrated_compliance_ik", "bp", "ooa_bp", "aswo_bp"):
        st = res["methods"][k]
        assert st["rmse"] == pytest.approx(np.sqrt(st["mean"] ** 2 + st["std"] ** 2))
        assert 0 < st["std"] < st["max"] and st["n"] == res["data"]["n_test"]
        for ax in "xyz":
            a = st["axis"][ax]
            assert 0 < a["mean_abs"] <= a["max_abs"] == pytest.approx(max(-a["min"], a["max"]))
            b = res["methods"]["before"]["axis"][ax]["mean_abs"]
            assert st["reduction_pct"][ax] == pytest.approx(100.0 * (b - a["mean_abs"]) / b)
        assert st["reduction_pct"]["mean"] == pytest.approx(
            100.0 * (1.0 - st["mean"] / res["methods"]["before"]["mean"]))
    assert res["methods"]["before"]["points_made_worse"] == 0


def test_pose_options_are_12_input_833_weight_and_labelled(tmp_path):
    """"pose" is the full-pose-target case (an oracle for position-only targets); "pose_nominal" is what a user
    can compute. Both are the paper's 12-22-18-7 network and both are labelled as such in every output."""
    base = replace(G3ziConfig.quick(seed=1), **TINY)
    for mode, phrase in (("pose", "oracle upper bound"), ("pose_nominal", "nominal-model branch IK")):
        out = tmp_path / mode
        res = run(replace(base, network_input=mode), out)
        m = res["methods"]["aswo_bp"]
        assert (m["n_inputs"], m["n_weights"]) == (12, 833)
        assert phrase in res["network_input_note"] and phrase in (out / "tables.md").read_text()
        assert phrase in json.loads((out / "results.json").read_text())["interpretation"]["network_input"]
        assert np.isfinite(res["summary"]["aswo_bp_mean_error_mm"])


def test_measured_attitude_noise_matches_the_config():
    from scipy.spatial.transform import Rotation

    from robocal.experiments.g3zi_aswo_bp import _measured_attitude

    R = Rotation.random(4000, random_state=0).as_matrix()
    Rm = _measured_attitude(R, 1e-3, np.random.default_rng(0))
    w = Rotation.from_matrix(np.einsum("mji,mjk->mik", R, Rm)).as_rotvec()  # R^T Rm
    np.testing.assert_allclose(w.std(0), 1e-3, rtol=0.05)
    np.testing.assert_allclose(np.einsum("mji,mjk->mik", Rm, Rm), np.broadcast_to(np.eye(3), Rm.shape), atol=1e-12)
    np.testing.assert_array_equal(_measured_attitude(R, 0.0, np.random.default_rng(1)), R)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("g3zi")
    return out, run(Config.quick(0), out)


def test_quick_run_writes_files_and_summary(quick_run):
    out, res = quick_run
    for name in ("results.json", "tables.md", "fig9_init_and_training.png", "fig12_errors_per_target.png"):
        assert (out / name).stat().st_size > 0
    s = json.loads((out / "results.json").read_text())["summary"]
    for k in ("before_mean_error_mm", "aswo_bp_mean_error_mm", "bp_mean_error_mm", "swo_bp_mean_error_mm",
              "calibrated_ik_mean_error_mm", "calibrated_compliance_ik_mean_error_mm", "aswo_bp_reduction_x_pct",
              "aswo_bp_reduction_y_pct", "aswo_bp_reduction_z_pct"):
        assert isinstance(s[k], float) and np.isfinite(s[k]), k
    text = (out / "tables.md").read_text()
    assert "ASWO-BP" in text and "paper" in text and "calibrated-model IK with compliance" in text
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["quick"] is True and Config.from_dict(on_disk["config"]) == Config.quick(0)


def test_quick_run_is_physically_sane(quick_run):
    _, res = quick_run
    s, m = res["summary"], res["methods"]
    # the twin's errors are of the paper's order: tens to a few hundred mm on a 10 m arm
    assert 20.0 < s["before_mean_error_mm"] < 400.0
    assert s["gravity_deflection_mean_mm"] > 5.0
    # the nominal IK reaches most true target positions within the limits (some lie past the nominal reach)
    assert m["before"]["ik_converged"] >= 0.8 * res["data"]["n_test"]
    # the calibrated model removes most of the geometric error
    assert s["calibrated_ik_mean_error_mm"] < 0.5 * s["before_mean_error_mm"]
    # ASWO-BP beats the uncompensated arm by a real margin, on every axis
    assert s["aswo_bp_mean_error_mm"] < 0.5 * s["before_mean_error_mm"]
    for ax in "xyz":
        assert s[f"aswo_bp_reduction_{ax}_pct"] > 30.0
    # the weight search improved on its own starting population
    assert m["aswo_bp"]["init_mse_after"] <= m["aswo_bp"]["init_mse_before"]


def test_quick_twin_has_its_own_structure(quick_run):
    """The twin was built with the config's centres of mass, drill centre and backlash (not the model's)."""
    _, res = quick_run
    tw, c = res["twin"], res["config"]
    np.testing.assert_allclose(tw["com_fraction"], c["com_fraction"])
    np.testing.assert_allclose(tw["payload_com_mm"], c["payload_com_mm"])
    rev = np.array([t == "R" for t in ROB.joint_types])
    np.testing.assert_allclose(np.asarray(tw["backlash_rad"])[rev], c["backlash_rad"])
    np.testing.assert_allclose(np.asarray(tw["backlash_rad"])[~rev], 0.0)
    assert any(abs(f - 0.5) > 0.05 for f in tw["com_fraction"]) and np.linalg.norm(tw["payload_com_mm"]) > 100


def test_quick_compliance_model_beats_geometry_and_finds_the_boom_compliance(quick_run):
    _, res = quick_run
    s, m = res["summary"], res["methods"]
    geo, cc = m["calibrated_ik"], m["calibrated_compliance_ik"]
    # modelling the deflection removes most of what geometry alone leaves (quick: 3.2 -> 0.35 mm)
    assert s["calibrated_compliance_ik_mean_error_mm"] < 0.3 * s["calibrated_ik_mean_error_mm"]
    assert cc["max"] < geo["max"] and s["calibrated_compliance_ik_mean_error_mm"] < 2.0
    for ax in "xyz":
        assert cc["axis"][ax]["mean_abs"] < geo["axis"][ax]["mean_abs"]
    # the forward model: near the noise floor on measurements (1 mm per axis -> sqrt(3) mm), well under
    # the geometric model against the noise-free truth
    assert cc["forward_model_test_rmse_mm"] < 0.6 * geo["forward_model_test_rmse_mm"]
    assert cc["forward_model_test_rmse_true_mm"] < 0.25 * geo["forward_model_test_rmse_true_mm"]
    # the IK inverted the deflected model: at every reached target the model lands on the target
    assert cc["ik_converged"] >= 0.95 * res["data"]["n_test"]
    assert cc["ik_model_residual_max_mm"] < 0.01
    # one compliance per revolute joint; the vertical first axis carries no gravity torque and is fixed
    assert set(cc["compliance_urad_per_nm"]) == {"compliance_j1", "compliance_j2", "compliance_j4",
                                                "compliance_j5", "compliance_j6"}
    assert "compliance_j1" in cc["fixed"] and cc["compliance_urad_per_nm"]["compliance_j1"] == 0.0
    assert cc["n_identified"] == geo["n_identified"] + 4
    # the main boom joint (largest torque) is identified within 25 % of the twin's despite the wrong centres
    k2, t2 = cc["compliance_urad_per_nm"]["compliance_j2"], cc["twin_compliance_urad_per_nm"]["compliance_j2"]
    assert t2 == pytest.approx(0.06) and abs(k2 - t2) < 0.25 * t2
    assert all(v >= 0.0 for v in cc["compliance_urad_per_nm"].values())


def test_branch_ik_inverts_a_physics_robot():
    """branch_ik on a PhysicsRobot lands the deflected model on the target (not the undeflected geometry)."""
    from robocal.calibrate import PhysicsRobot, segment_inertials

    rb = PhysicsRobot(ROB, segment_inertials(ROB, CFG.link_mass_kg), compliance=[0, 1, 3, 4, 5], payload_kg=400.0,
                      payload_com=[120.0, 0.0, -800.0], params=[0.06] * 5)  # 0-based joints, urad / (N m)
    q = branch_joints(BR, 40, seed=5)
    p = rb.position(q)
    assert np.linalg.norm(p - ROB.position(q), axis=1).mean() > 10.0  # the deflection is tens of mm
    qi, ok = branch_ik(rb, p, BR, q[:, :3].mean(0), max_iter=60)
    assert ok.all()
    np.testing.assert_allclose(rb.position(qi), p, atol=1e-2)
    np.testing.assert_allclose(qi, q, atol=1e-3)


def test_same_seed_same_summary(quick_run, tmp_path):
    _, res = quick_run
    again = run(Config.quick(0), tmp_path)
    a = {k: v for k, v in res["summary"].items() if k != "time_s"}
    b = {k: v for k, v in again["summary"].items() if k != "time_s"}
    assert a == b


@pytest.mark.slow
def test_full_size_run(tmp_path):
    # CI: the quick trainer with every initialisation method and the theoretical-input row on 1000 samples
    # (18 s; the published trainer sizes take 85 s here and run with ROBOCAL_FULL=1)
    cfg = G3ziConfig() if FULL else G3ziConfig.quick(0).replace(n_samples=1000, init_methods=("ga", "pso", "swo", "aswo"),
                                                                theoretical_input=True)
    s = run(cfg, tmp_path)["summary"]
    assert s["aswo_bp_mean_error_mm"] < 0.5 * s["before_mean_error_mm"]
    # the target: calibrated-model IK with compliance lands within 2.0 mm on average
    assert s["calibrated_compliance_ik_mean_error_mm"] <= 2.0
    assert s["calibrated_compliance_ik_mean_error_mm"] < 0.5 * s["calibrated_ik_mean_error_mm"]
