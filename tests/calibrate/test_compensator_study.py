"""ErrorCompensator(tune="optuna", tune_storage=...) and `robocal compensate fit --tune optuna --storage`."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.calibrate import ErrorCompensator
from robocal.cli import app
from robocal.errors import ParameterError

runner = CliRunner()


@pytest.fixture(scope="module")
def residual_file(tmp_path_factory):
    rng = np.random.default_rng(0)
    q = rng.uniform(-90, 90, (120, 6))
    r = 0.05 * np.sin(np.deg2rad(q[:, :3])) + rng.normal(0, 0.005, (120, 3))
    df = pd.DataFrame(q, columns=[f"q{i + 1}" for i in range(6)])
    df[["residual_x", "residual_y", "residual_z"]] = r
    p = tmp_path_factory.mktemp("study") / "residuals.csv"
    df.to_csv(p, index=False)
    return p


def _trials(url: str, name: str) -> int:
    import optuna

    return len(optuna.load_study(study_name=name, storage=url).trials)


def test_cli_optuna_study_lives_in_the_output_folder_and_a_rerun_resumes_it(residual_file, tmp_path):
    out = tmp_path / "comp"
    args = ["compensate", "fit", str(residual_file), "--model", "dnn", "--epochs", "5", "--tune", "optuna",
            "--out", str(out)]
    r = runner.invoke(app, [*args, "--tune-budget", "3"])
    assert r.exit_code == 0, r.output
    url = f"sqlite:///{(out / 'study.db').resolve()}"
    assert _trials(url, "robocal-compensator") == 3
    r = runner.invoke(app, [*args, "--tune-budget", "5"])  # the study holds 5 finished trials: 2 more are trained
    assert r.exit_code == 0, r.output
    assert _trials(url, "robocal-compensator") == 5
    fit = json.loads((out / "fit.json").read_text())
    assert fit["config"]["tune"] == "optuna" and fit["config"]["tune_storage"] == url


def test_study_options_fail_clearly(residual_file, tmp_path):
    r = runner.invoke(app, ["compensate", "fit", str(residual_file), "--storage", "sqlite:///x.db",
                            "--out", str(tmp_path / "o")])
    assert r.exit_code != 0 and "--tune optuna" in r.output
    X = np.zeros((10, 6))
    Y = np.zeros((10, 3))
    with pytest.raises(ParameterError, match="tune='optuna'"):
        ErrorCompensator(model="dnn", tune="ampso", tune_storage="sqlite:///x.db", seed=0).fit(X, Y)
    with pytest.raises(ParameterError, match="integer seed"):
        ErrorCompensator(model="dnn", tune="optuna", tune_storage="sqlite:///x.db").fit(X, Y)
    with pytest.raises(ParameterError, match="storage URL"):
        ErrorCompensator(model="dnn", tune="optuna", tune_storage="study.db", seed=0).fit(X, Y)


def test_cli_split_search_records_its_tasks_and_fails_clearly(residual_file, tmp_path):
    out = tmp_path / "split"
    r = runner.invoke(app, ["compensate", "fit", str(residual_file), "--model", "mlp", "--epochs", "3", "--tune",
                            "ampso", "--tune-budget", "4", "--tune-tasks", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    fit = json.loads((out / "fit.json").read_text())
    assert fit["config"]["tune_tasks"] == 2 and "tune_executor" not in fit["config"]
    assert ErrorCompensator.load(out / "compensator.pt").tune_tasks == 2
    r = runner.invoke(app, ["compensate", "fit", str(residual_file), "--workers", "2", "--out", str(tmp_path / "a")])
    assert r.exit_code != 0 and "--tune ampso" in r.output
    r = runner.invoke(app, ["compensate", "fit", str(residual_file), "--tune", "ampso", "--workers", "2",
                            "--out", str(tmp_path / "b")])
    assert r.exit_code != 0 and "--tune-tasks" in r.output
    X, Y = np.zeros((10, 6)), np.zeros((10, 3))
    with pytest.raises(ParameterError, match="need tune='ampso' or tune='optuna'"):
        ErrorCompensator(model="mlp", tune_tasks=2).fit(X, Y)
    with pytest.raises(ParameterError, match="tune_tasks > 1"):
        ErrorCompensator(model="mlp", tune="ampso", tune_executor=type("E", (), {"map": print})()).fit(X, Y)
