"""Measurement pose planning: greedy + exchange D / O1 selection, constraints, errors, the CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from robocal import robots
from robocal.calibrate import DeltaCalibrator, GeometricCalibrator, Instrument, plan_poses, write_plan
from robocal.errors import DataError, IdentifiabilityWarning, ParameterError
from robocal.simulate import sample_joints

IRB = robots.get("abb_irb120")
NC = 600  # candidates: small, the tests stay fast


@pytest.fixture(scope="module")
def irb_plans():
    return {c: plan_poses(IRB, 16, n_candidates=NC, criterion=c, seed=0) for c in ("D", "O1")}


@pytest.mark.parametrize("crit", ["D", "O1"])
def test_exchange_improves_greedy_and_beats_random(irb_plans, crit):
    pl = irb_plans[crit]
    key = pl.criterion
    assert pl.n == 16 and pl.q.shape == (16, 6) and len(set(pl.index.tolist())) == 16
    assert pl.values[key] >= pl.greedy_values[key] - 1e-9
    greedy = plan_poses(IRB, 16, n_candidates=NC, criterion=crit, seed=0, exchange=False)
    assert greedy.values[key] == pytest.approx(pl.greedy_values[key])
    assert greedy.n_swaps == 0
    # the plan beats every one of 30 random draws of 16 candidates, and the reported random mean
    rng = np.random.default_rng(1)
    rand = [pl.criteria(pl.candidates[rng.choice(NC, 16, replace=False)])[key] for _ in range(30)]
    assert pl.values[key] > max(rand)
    assert pl.values[key] > pl.random_values[key]
    # history: greedy value first, non-decreasing over the sweeps
    assert np.all(np.diff(pl.history) >= -1e-9)


def test_same_seed_same_plan_other_seed_other_candidates():
    a = plan_poses(IRB, 12, n_candidates=300, seed=3)
    b = plan_poses(IRB, 12, n_candidates=300, seed=3)
    c = plan_poses(IRB, 12, n_candidates=300, seed=4)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.values == b.values and a.random_values == b.random_values
    assert not np.allclose(a.candidates, c.candidates)


def test_d_value_is_a_direct_numpy_logdet_of_the_chosen_rows(irb_plans):
    pl = irb_plans["D"]
    # position measurement: the rows are the robot's parameter Jacobian (instrument frame = robot base here)
    J = IRB.param_jacobian(pl.q)  # (n, 3, n_params)
    cols = [IRB.param_names().index(nm) for nm in pl.parameters]
    Js = (J[:, :, cols] / pl.scale).reshape(-1, len(cols))
    sign, ld = np.linalg.slogdet(Js.T @ Js)
    assert sign > 0 and pl.values["D"] == pytest.approx(ld, rel=1e-10)
    s = np.linalg.svd(Js, compute_uv=False)
    assert pl.values["O1"] == pytest.approx(s[-1], rel=1e-8)
    assert pl.values["condition_number"] == pytest.approx(s[0] / s[-1], rel=1e-8)
    # the scale is the RMS per pose of each column over the candidates
    Jc = IRB.param_jacobian(pl.candidates)[:, :, cols]
    np.testing.assert_allclose(pl.scale, np.sqrt(np.mean(np.sum(Jc**2, axis=1), axis=0)), rtol=1e-12)
    # the identifiable set is the calibrator's: 24 of the DH + base + tool candidates, theta1/d1 fixed
    assert len(pl.parameters) == 24 and {"theta1", "d1"} <= set(pl.fixed)
    assert np.sum(pl.leverage) == pytest.approx(len(pl.parameters))


def test_rms_gain_is_sqrt_p_over_n_when_every_candidate_is_measured():
    q = sample_joints(IRB, 30, seed=5)
    pl = plan_poses(IRB, 30, candidates=q)
    assert sorted(pl.index.tolist()) == list(range(30))
    assert pl.values["rms_gain"] == pytest.approx(np.sqrt(len(pl.parameters) / 30), rel=1e-9)


def test_box_and_instrument_constraints_are_respected():
    box = [(-300.0, -400.0, 200.0), (400.0, 400.0, 800.0)]
    inst = Instrument(position=(1500.0, 0.0, 400.0), min_range_mm=1200.0, max_range_mm=2000.0,
                      direction=(-1.0, 0.0, 0.0), half_angle_deg=25.0)
    pl = plan_poses(IRB, 12, n_candidates=1500, box=box, instrument=inst, seed=0)
    P = IRB.position(pl.q)
    np.testing.assert_allclose(P, pl.positions)
    assert np.all((P >= np.array(box[0])) & (P <= np.array(box[1])))
    d = P - np.array(inst.position)
    r = np.linalg.norm(d, axis=1)
    assert np.all((r >= 1200.0) & (r <= 2000.0))
    ang = np.degrees(np.arccos(-d[:, 0] / r))
    assert np.all(ang <= 25.0 + 1e-9)
    assert 12 <= pl.feasible.sum() < len(pl.candidates)  # the constraints did remove candidates
    lim = IRB.limits
    assert np.all((pl.q >= lim[:, 0]) & (pl.q <= lim[:, 1]))


def test_delta_plan():
    cal = DeltaCalibrator()
    pl = plan_poses(cal, 8, n_candidates=800, seed=0)
    assert pl.q.shape == (8, 3) and pl.joint_columns == ["a1", "a2", "a3"]
    assert "dr1" in pl.fixed and len(pl.parameters) == 15  # r is not separable from R: the rank test's set
    assert np.isfinite(pl.values["D"]) and pl.values["D"] > pl.random_values["D"]
    J = cal.robot_.error_jacobian(pl.q)[:, :, [__import__("robocal.kinematics.delta", fromlist=["x"])
                                               .ERROR_PARAM_NAMES.index(nm) for nm in pl.parameters]]
    Js = (J / pl.scale).reshape(-1, len(pl.parameters))
    assert pl.values["D"] == pytest.approx(np.linalg.slogdet(Js.T @ Js)[1], rel=1e-10)
    assert cal.robot_.workspace.contains(pl.positions).all()


def test_general_chain_and_a_calibrator_with_its_settings():
    ur = robots.get("ur10", as_chain=True)
    pl = plan_poses(ur, 14, n_candidates=400, seed=0)
    assert pl.q.shape == (14, 6) and pl.values["D"] > pl.random_values["D"]
    # a calibrator's measurement decides the rows: distance gives one value per pose
    cal = GeometricCalibrator(IRB, measurement="distance")
    pd = Instrument(position=(300.0, -400.0, 0.0))
    pl = plan_poses(cal, 40, n_candidates=400, instrument=pd, seed=0)
    assert pl.n_values == 1 and {"pd_x", "pd_y", "pd_z"} <= set(pl.parameters)
    assert not any(nm.startswith("base") for nm in pl.parameters)
    # a fitted calibrator gives its fixed point, and the plan's parameters are the ones it identified
    from robocal.simulate import make_twin

    twin = make_twin(IRB, measurement="distance", seed=0)
    qf = sample_joints(twin.nominal, 120, seed=1, margin=0.05)  # joint 6 within 2 pi: no UnitsWarning
    with pytest.warns(IdentifiabilityWarning):
        # the planner's rows are those of the least-squares fit at the nominal geometry (priors=False); with
        # priors the fit judges identifiability at its estimate, which a plan made before measuring cannot know
        fitted = GeometricCalibrator(twin.nominal, measurement="distance", priors=False).fit(
            qf, twin.measure(qf, seed=2))
    pl = plan_poses(fitted, 40, n_candidates=400, seed=0)
    assert pl.parameters == fitted.identified_ and pl.values["D"] > pl.random_values["D"]


def test_fewer_candidates_than_n():
    q = sample_joints(IRB, 5, seed=0)
    with pytest.raises(DataError, match=r"only 5 candidates were given, fewer than the n=10"):
        plan_poses(IRB, 10, candidates=q)
    with pytest.raises(DataError, match="n_candidates=5 is fewer than the n=10"):
        plan_poses(IRB, 10, n_candidates=5)


def test_n_below_the_identifiable_minimum_says_the_minimum():
    """The minimum is what GeometricCalibrator.fit takes: one position value per tested parameter (33 for the
    IRB 120 with a tracker: 24 identifiable, 9 fixed by its test), so a plan of the minimum can be calibrated."""
    with pytest.raises(DataError, match=r"24 identifiable parameters .*33 candidate parameters.*plan at least 11 poses"):
        plan_poses(IRB, 10, n_candidates=300)
    pl = plan_poses(IRB, 11, n_candidates=300)  # the minimum itself works, and calibrates
    from robocal.simulate import make_twin

    tw = make_twin("abb_irb120", seed=0)
    with pytest.warns(IdentifiabilityWarning):
        GeometricCalibrator(tw.nominal, measurement="position").fit(pl.q, tw.measure(pl.q, seed=1))


def test_no_candidate_satisfies_the_constraints():
    with pytest.raises(DataError, match="no candidate satisfies the constraints.*0 in the box"):
        plan_poses(IRB, 10, n_candidates=300, box=[(5000, 5000, 5000), (6000, 6000, 6000)])
    with pytest.raises(DataError, match="no candidate satisfies.*instrument"):
        plan_poses(IRB, 10, n_candidates=300, instrument={"position": (0, 0, 0), "max_range_mm": 1.0})
    q = sample_joints(IRB, 40, seed=0)
    P = IRB.position(q)
    box = [P[:3].min(axis=0) - 1e-6, P[:3].max(axis=0) + 1e-6]
    inside = int(np.sum(np.all((P >= box[0]) & (P <= box[1]), axis=1)))
    assert 3 <= inside < 10
    with pytest.raises(DataError, match=f"only {inside} of 40 candidates satisfy the constraints.*fewer than the n=10"):
        plan_poses(IRB, 10, candidates=q, box=box)


def test_bad_arguments():
    with pytest.raises(ParameterError, match="criterion must be one of D, O1"):
        plan_poses(IRB, 10, criterion="E")
    with pytest.raises(ParameterError, match="n .* must be an integer >= 1"):
        plan_poses(IRB, 0)
    with pytest.raises(DataError, match="fixed point"):
        plan_poses(IRB, 40, measurement="distance", n_candidates=300)
    with pytest.raises(DataError, match="both direction"):
        Instrument(position=(0, 0, 0), half_angle_deg=10.0)


def test_cli_writes_a_file_the_data_readers_accept(tmp_path):
    from robocal.cli import app
    from robocal.data import read_table

    out = tmp_path / "poses.csv"
    r = CliRunner().invoke(app, ["plan", "--robot", "abb_irb120", "--n", "12", "--candidates", "400", "--out",
                                 str(out), "--box", "-400,-500,100,500,500,900"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "planned (D)" in r.output and "random" in r.output
    qcols = [f"q{i}" for i in range(1, 7)]
    df = read_table(out, required=qcols, angle_unit="deg",
                    angle_limits={c: tuple(IRB.limits[i]) for i, c in enumerate(qcols)})  # converts to rad
    expect = plan_poses(IRB, 12, n_candidates=400, box=[(-400, -500, 100), (500, 500, 900)], seed=0)
    np.testing.assert_allclose(df[qcols].to_numpy(), expect.q, atol=1e-12)
    np.testing.assert_allclose(IRB.position(df[qcols].to_numpy()), df[["x_nom", "y_nom", "z_nom"]].to_numpy(),
                               atol=1e-6)
    rec = json.loads((tmp_path / "poses_plan.json").read_text())
    assert rec["values"]["D"] == pytest.approx(expect.values["D"]) and rec["angle_unit"] == "deg"
    assert rec["min_poses"] == 8 and rec["n_parameters"] == 24
    # too few poses: one red line naming the minimum, exit code 2
    r = CliRunner().invoke(app, ["plan", "--n", "3", "--candidates", "200", "--out", str(tmp_path / "x.csv")])
    assert r.exit_code == 2 and "plan at least 11 poses" in r.output


def test_write_plan_delta_columns(tmp_path):
    pl = plan_poses("delta", 6, n_candidates=300, seed=0)
    csv, js = write_plan(pl, tmp_path / "d.csv")
    head = csv.read_text().splitlines()[0]
    assert head == "a1,a2,a3,x_nom,y_nom,z_nom,leverage"
    vals = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.deg2rad(vals[:, :3]), pl.q)
    assert json.loads(js.read_text())["parameters"] == pl.parameters


def test_i_optimal_plan_minimises_the_first_order_model_error():
    """criterion='I' minimises rms_gain (trace(M A^-1)): lower than D's plan and than every random draw, its
    exchange never raises it, and its Woodbury gains equal a direct numpy trace of each augmented matrix."""
    from robocal.calibrate.plan import _i_gains

    pl = plan_poses(IRB, 16, n_candidates=NC, criterion="I", seed=0)
    d = plan_poses(IRB, 16, n_candidates=NC, criterion="D", seed=0)
    assert pl.criterion == "I" and pl.values["rms_gain"] < d.values["rms_gain"]
    assert pl.values["rms_gain"] <= pl.greedy_values["rms_gain"] + 1e-12
    assert np.all(np.diff(pl.history) <= 1e-12)  # rms_gain after each sweep, non-increasing
    rng = np.random.default_rng(2)
    rand = [pl.criteria(pl.candidates[rng.choice(NC, 16, replace=False)])["rms_gain"] for _ in range(30)]
    assert pl.values["rms_gain"] < min(rand)
    # the gains against a direct computation, on the plan's own scaled rows
    G = pl.rows(pl.candidates[pl.feasible])
    M = pl.candidate_information
    A = np.einsum("ckp,ckq->pq", G[pl.index[:10]], G[pl.index[:10]])
    Ainv = np.linalg.inv(A)
    g = _i_gains(np.ascontiguousarray(G.transpose(1, 0, 2)), Ainv, M)
    for c in (0, 7, 123):
        direct = np.trace(M @ Ainv) - np.trace(M @ np.linalg.inv(A + G[c].T @ G[c]))
        assert g[c] == pytest.approx(direct, rel=1e-8)


# ---------------------------------------------------------------- physics: compliance under a payload
@pytest.fixture(scope="module")
def compliance_plans():
    cal = GeometricCalibrator(IRB, measurement="position", compliance=True)
    cand = sample_joints(IRB, 800, seed=3)
    kw = dict(candidates=cand, criterion="I", payload_kg=1.0, seed=0)
    return cal, plan_poses(cal, 40, target_payload_kg=3.0, **kw), plan_poses(cal, 40, **kw)


def test_plan_for_a_compliance_model_weighs_the_target_payload(compliance_plans):
    """With compliance=True the plan's rows carry the compliance columns under the measured payload; planned
    for a heavier target payload, M is the targets' information at that payload, and the plan's rms_gain
    there is lower than that of the poses planned for the measured payload (on the same M)."""
    _, heavy, same = compliance_plans
    assert any(p.startswith("compliance_") for p in heavy.parameters)
    assert heavy.parameters == same.parameters
    assert heavy.settings["payload_kg"] == 1.0 and heavy.settings["target_payload_kg"] == 3.0
    assert same.settings["target_payload_kg"] is None
    assert not np.allclose(heavy.candidate_information, same.candidate_information)
    assert heavy.values["rms_gain"] < heavy.criteria(same.q)["rms_gain"]
    assert same.values["rms_gain"] < same.criteria(heavy.q)["rms_gain"]  # and the other way round


def test_compliance_plan_rms_gain_is_the_fitted_models_propagated_error(compliance_plans):
    """rms_gain at the target payload equals the first-order RMS prediction error of the model fitted on the
    planned poses (its parameter covariance propagated to the candidates at 3 kg, per unit residual sigma)."""
    from robocal.simulate import make_twin

    cal, heavy, _ = compliance_plans
    twin = make_twin(IRB, measurement="position", compliance=2e-6, payload_kg=1.0,
                     link_mass_kg=IRB.inertials[:, 0], noise_mm=0.02, seed=5)
    with pytest.warns(IdentifiabilityWarning):  # the unidentifiable ones, as in the plan
        fit = GeometricCalibrator(IRB, measurement="position", compliance=True, priors=False).fit(  # first order
            heavy.q, twin.measure(heavy.q, payload_kg=1.0, seed=6), payload_kg=1.0)
    assert sorted(fit.identified_) == sorted(heavy.parameters)
    Q = heavy.candidates[heavy.feasible]
    C = fit.predict_covariance(Q, payload_kg=3.0) / fit.uncertainty_.residual_variance
    assert np.sqrt(np.trace(C, axis1=1, axis2=2).mean()) == pytest.approx(heavy.values["rms_gain"], rel=0.05)


def test_plan_targets_replace_the_candidates_in_m():
    """targets: M is the mean information of the given configurations (here a subset of the candidates)."""
    cand = sample_joints(IRB, NC, seed=0)
    pl = plan_poses(IRB, 16, candidates=cand, criterion="I", targets=cand[:50], seed=0)
    G = pl.rows(cand[:50])
    assert np.allclose(pl.candidate_information, np.einsum("ckp,ckq->pq", G, G) / 50)
    assert pl.settings["targets"] == 50


def test_plan_physics_conditions_bad_input():
    cal = GeometricCalibrator(IRB, measurement="position", compliance=True)
    with pytest.raises(DataError, match="payload_kg=<the payload the poses will be measured with"):
        plan_poses(cal, 40, n_candidates=NC)
    with pytest.raises(DataError, match="models no physics"):
        plan_poses(IRB, 16, n_candidates=NC, payload_kg=2.0)
    with pytest.raises(DataError, match="one finite number"):
        plan_poses(cal, 40, n_candidates=NC, payload_kg=1.0, target_payload_kg=float("nan"))
    with pytest.raises(DataError, match="targets"):
        plan_poses(IRB, 16, n_candidates=NC, targets=np.zeros((5, 4)))
    with pytest.raises(DataError, match="Delta calibrator models no physics"):
        plan_poses(robots.get("delta"), 10, n_candidates=300, payload_kg=1.0)


def test_cli_plans_for_a_compliance_model_and_a_target_payload(tmp_path):
    from robocal.cli import app

    out = tmp_path / "poses.csv"
    args = ["plan", "--robot", "abb_irb120", "--n", "40", "--candidates", "800", "--criterion", "I", "--compliance",
            "--payload-kg", "1", "--target-payload-kg", "3", "--out", str(out)]
    r = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    rec = json.loads((tmp_path / "poses_plan.json").read_text())
    cal = GeometricCalibrator(IRB, measurement="position", compliance=True)
    expect = plan_poses(cal, 40, n_candidates=800, criterion="I", payload_kg=1.0, target_payload_kg=3.0, seed=0)
    assert rec["values"]["rms_gain"] == pytest.approx(expect.values["rms_gain"])
    assert rec["settings"]["target_payload_kg"] == 3.0 and "compliance_j2" in rec["parameters"]
    for bad, msg in ((["--payload-kg", "1"], "add --compliance"), (["--compliance"], "payload_kg=")):
        r = CliRunner().invoke(app, ["plan", "--n", "40", "--candidates", "300", "--out", str(tmp_path / "x.csv"),
                                     *bad], env={"COLUMNS": "200"})
        assert r.exit_code == 2 and msg in r.output, r.output


def test_cli_plans_from_your_own_candidates_and_targets(tmp_path):
    """--candidates-file / --targets-file (degrees): the plan equals plan_poses on the same configurations, and
    a file without the joint columns is refused with their names."""
    import pandas as pd

    from robocal.cli import app

    rng = np.random.default_rng(4)
    cand = sample_joints(IRB, 300, seed=rng)
    tq = sample_joints(IRB, 40, seed=rng)
    cols = [f"q{i}" for i in range(1, 7)]
    pd.DataFrame(np.rad2deg(cand), columns=cols).to_csv(tmp_path / "cand.csv", index=False)
    pd.DataFrame(np.rad2deg(tq), columns=cols).to_csv(tmp_path / "tgt.csv", index=False)
    out = tmp_path / "poses.csv"
    r = CliRunner().invoke(app, ["plan", "--n", "16", "--criterion", "I", "--candidates-file", str(tmp_path / "cand.csv"),
                                 "--targets-file", str(tmp_path / "tgt.csv"), "--out", str(out)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    rec = json.loads((tmp_path / "poses_plan.json").read_text())
    expect = plan_poses(IRB, 16, candidates=np.deg2rad(np.rad2deg(cand)), targets=np.deg2rad(np.rad2deg(tq)),
                        criterion="I", seed=0)
    assert rec["values"]["rms_gain"] == pytest.approx(expect.values["rms_gain"], rel=1e-9)
    assert rec["settings"]["candidates"] == "given" and rec["settings"]["targets"] == 40
    pd.DataFrame(np.rad2deg(cand[:, :5]), columns=cols[:5]).to_csv(tmp_path / "bad.csv", index=False)
    r = CliRunner().invoke(app, ["plan", "--n", "16", "--candidates-file", str(tmp_path / "bad.csv"), "--out",
                                 str(tmp_path / "x.csv")], env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "q6" in r.output, r.output


def test_cli_delta_plan_reads_its_own_file_back_as_candidates(tmp_path):
    """A Delta plan's CSV (a1..a3, degrees) serves as --candidates-file: planning from all of its poses keeps
    every one of them."""
    from robocal.cli import app

    first = tmp_path / "delta.csv"
    r = CliRunner().invoke(app, ["plan", "--robot", "delta", "--n", "20", "--candidates", "400", "--out", str(first)],
                           env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    again = tmp_path / "again.csv"
    r = CliRunner().invoke(app, ["plan", "--robot", "delta", "--n", "20", "--candidates-file", str(first), "--out",
                                 str(again)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    import pandas as pd

    a = pd.read_csv(first)[["a1", "a2", "a3"]].to_numpy()
    b = pd.read_csv(again)[["a1", "a2", "a3"]].to_numpy()
    assert sorted(map(tuple, np.round(a, 9))) == sorted(map(tuple, np.round(b, 9)))
