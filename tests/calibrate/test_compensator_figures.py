"""A learned stage reports what it does on samples it has not seen (issue 26).

On pure-noise residuals an interpolating model (the GP) drives its training RMSE towards zero; its
cross-validated RMSE stays at the noise. `compensate fit` reports the cross-validated figure as its
headline and the training one labelled as in-sample; `compensate correct` calls its figure the
model-predicted landing error.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.calibrate import ErrorCompensator, cross_validate_compensator
from robocal.cli import app
from robocal.errors import DataError

runner = CliRunner()
SIGMA = 0.03  # mm per axis


@pytest.fixture(scope="module")
def noise_file(tmp_path_factory):
    rng = np.random.default_rng(0)
    n = 150
    df = pd.DataFrame(rng.uniform(-120, 120, (n, 6)), columns=[f"q{i}" for i in range(1, 7)])
    for c in ("x", "y", "z"):
        df[f"residual_{c}"] = rng.normal(0, SIGMA, n)  # pure noise: nothing to learn
    p = tmp_path_factory.mktemp("noise") / "residuals.csv"
    df.to_csv(p, index=False)
    return p


def test_gp_on_pure_noise_reports_a_cross_validated_figure_not_its_training_rmse(noise_file, tmp_path):
    m = tmp_path / "m"
    r = runner.invoke(app, ["compensate", "fit", str(noise_file), "--model", "gp", "--out", str(m)],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    info = json.loads((m / "fit.json").read_text())
    floor = SIGMA * np.sqrt(3)  # the RMSE of the noise vectors: the best any model can do on new samples
    cv = info["cv"]
    assert cv["n_folds"] == 5 and cv["n"] == 150 and "KFold" in cv["split"]
    assert info["cv_rmse"] == cv["rmse"] > 0.9 * floor, info["cv_rmse"]
    assert info["train_rmse"] < 0.9 * info["cv_rmse"]  # in-sample is optimistic
    assert "in-sample" in info["train_rmse_note"]
    out = " ".join(r.output.split())
    assert f"5-fold cross-validated RMSE {cv['rmse']:.4f} mm" in out
    assert f"training (in-sample) RMSE {info['train_rmse']:.4f} mm" in out
    assert "train RMSE" not in out
    page = (m / "report.html").read_text()
    assert "cross-validated RMSE (mm)" in page and "training (in-sample) RMSE (mm)" in page
    assert f'data-key="/cv_rmse" data-value="{json.dumps(info["cv_rmse"])}"' in page

    # the correction's figure is what the model expects, said in words
    targets = tmp_path / "targets.csv"
    pd.read_csv(noise_file)[[f"q{i}" for i in range(1, 7)]].head(5).to_csv(targets, index=False)
    r = runner.invoke(app, ["compensate", "correct", str(m), str(targets), "--out", str(tmp_path / "c.csv")],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    out = " ".join(r.output.split())
    assert "model-predicted landing error after correction" in out and "not a measurement" in out


def test_cross_validation_is_a_seeded_kfold_of_refits(noise_file):
    from sklearn.model_selection import KFold

    df = pd.read_csv(noise_file)
    X = np.deg2rad(df[[f"q{i}" for i in range(1, 7)]].to_numpy())
    Y = df[["residual_x", "residual_y", "residual_z"]].to_numpy()
    est = ErrorCompensator(model="elm", hidden=40, seed=0)
    cv = cross_validate_compensator(est, X, Y, n_splits=4, seed=3)
    per = []
    for tr, te in KFold(4, shuffle=True, random_state=3).split(X):
        e = Y[te] - ErrorCompensator(model="elm", hidden=40, seed=0).fit(X[tr], Y[tr]).predict(X[te])
        per.append(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    np.testing.assert_allclose(cv["per_fold_rmse"], per, rtol=1e-10)
    assert cv["rmse"] == pytest.approx(np.mean(per)) and cv["refit_settings"] == "as given"
    assert cross_validate_compensator(est, X, Y, n_splits=4, seed=3)["rmse"] == cv["rmse"]  # seeded
    with pytest.raises(DataError, match="folds"):
        cross_validate_compensator(est, X[:3], Y[:3], n_splits=5)
    with pytest.raises(DataError, match=">= 2"):
        cross_validate_compensator(est, X, Y, n_splits=1)
