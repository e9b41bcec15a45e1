"""Calibration files written by the previous robocal (before the identification-problem refactor) still load
and predict what they predicted then; the problem of a fitted calibrator serializes on its own."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robocal.calibrate import DeltaCalibrator, GeometricCalibrator
from robocal.calibrate.problem import DeltaProblem, SerialProblem, problem_from_dict
from robocal.errors import DataError, ModelFileError

HERE = Path(__file__).resolve().parents[1] / "data" / "saved_v1"
EXPECTED = json.loads((HERE / "expected.json").read_text())


def _load(name):
    path = HERE / f"{name}.json"
    return (DeltaCalibrator if name.startswith("delta") else GeometricCalibrator).load(path)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_file_of_the_previous_version_predicts_as_it_did(name):
    """Position, registered, distance with sessions, pose, physics (compliance, backlash, thermal), Delta."""
    cal = _load(name)
    e = EXPECTED[name]
    q = np.asarray(e["q"])
    pred, std = cal.predict(q, return_std=True, **e["conditions"])
    np.testing.assert_allclose(pred, np.asarray(e["prediction"]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(std, np.asarray(e["std"]), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_saving_again_round_trips(name, tmp_path):
    cal = _load(name)
    back = type(cal).load(cal.save(tmp_path / "c.json"))
    q = np.asarray(EXPECTED[name]["q"])
    kw = EXPECTED[name]["conditions"]
    np.testing.assert_array_equal(back.predict(q, **kw), cal.predict(q, **kw))


def test_a_newer_file_version_is_refused_with_the_version_named(tmp_path):
    d = json.loads((HERE / "pos_dh.json").read_text())
    d["version"] = 99
    d["robocal_version"] = "9.9"
    p = tmp_path / "new.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ModelFileError, match=r"version 99.*robocal 9\.9.*reads version 1"):
        GeometricCalibrator.load(p)


@pytest.mark.parametrize("name", ["pos_dh", "dist", "pose", "phys_lash"])
def test_the_problem_serializes_on_its_own(name):
    """problem_from_dict(problem.to_dict()) gives the same residuals, Jacobian and identifiability."""
    cal = _load(name)
    prob = cal.problem_
    assert isinstance(prob, SerialProblem)
    back = problem_from_dict(json.loads(json.dumps(prob.to_dict())))
    assert back.names == prob.names and back.candidates == prob.candidates
    q = np.asarray(EXPECTED[name]["q"])
    kw = EXPECTED[name]["conditions"]
    a, b = prob.at(len(q), **kw), back.at(len(q), **kw)
    groups = np.full(len(q), "a") if cal.measurement_.kind == "distance" and cal.measurement_.sessions else None
    y = cal.predict(q, groups, **kw)
    np.testing.assert_array_equal(a.residuals(cal.theta_, q, y.reshape(len(q), -1), groups),
                                  b.residuals(cal.theta_, q, y.reshape(len(q), -1), groups))
    Ja, Jb = a.jacobian(cal.theta_, q, groups), b.jacobian(cal.theta_, q, groups)
    np.testing.assert_array_equal(Ja, Jb)
    assert a.identifiability(Ja) == b.identifiability(Jb)


def test_the_delta_problem_serializes_on_its_own():
    cal = _load("delta_reg")
    prob = cal.problem_
    assert isinstance(prob, DeltaProblem)
    back = problem_from_dict(json.loads(json.dumps(prob.to_dict())))
    X = np.asarray(EXPECTED["delta_reg"]["q"])
    th = cal.errors_.vector()
    np.testing.assert_array_equal(back.jacobian(th, X), prob.jacobian(th, X))
    np.testing.assert_array_equal(back.predict(th, X), prob.predict(th, X))


def test_a_bad_problem_record_is_named():
    with pytest.raises(DataError, match="identification problem"):
        problem_from_dict({"type": "spaceship"})
