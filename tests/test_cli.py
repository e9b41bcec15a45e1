"""The command-line front end: thin commands over the API, clear errors."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from robocal.cli import app
from robocal.data import load_robotcali

runner = CliRunner()


def test_robots_and_optimizers_list_registries():
    r = runner.invoke(app, ["robots"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    for name in ("abb_irb120", "g3zi", "heavy6", "ur10", "delta"):
        assert name in r.output
    r = runner.invoke(app, ["optimizers"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    for name in ("pso", "ipso", "psoga", "mrbmo", "aswo", "ooa", "ampso", "lm"):
        assert f" {name} " in r.output


@pytest.fixture
def wire_file(tmp_path):
    d = load_robotcali()
    idx = np.arange(0, len(d), 3)
    df = pd.DataFrame(np.rad2deg(d.q[idx]), columns=[f"J{i}" for i in range(1, 7)])
    df["wire"] = d.L[idx]
    p = tmp_path / "wire.csv"
    df.to_csv(p, index=False)
    return p


def test_calibrate_user_file_with_column_mapping(wire_file, tmp_path):
    out = tmp_path / "cal"
    cols = [a for i in range(1, 7) for a in ("--col", f"q{i}=J{i}")] + ["--col", "L=wire"]
    r = runner.invoke(app, ["calibrate", str(wire_file), "--measurement", "distance", "--out", str(out), *cols],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    res = json.loads((out / "results.json").read_text())
    assert res["split"].startswith("random 80/20")
    assert res["held_out"]["calibrated"]["rmse"] < res["held_out"]["nominal"]["rmse"]
    assert (out / "dh_calibrated.csv").exists() and (out / "point_errors.png").exists()
    assert (out / "calibration.json").exists()


def test_calibrate_wrong_columns_is_a_clear_error(wire_file, tmp_path):
    r = runner.invoke(app, ["calibrate", str(wire_file), "--out", str(tmp_path / "x")], env={"COLUMNS": "200"})
    assert r.exit_code == 2
    assert "required column(s)" in r.output and "J1" in r.output
    cols = [a for i in range(1, 7) for a in ("--col", f"q{i}=J{i}")]
    r = runner.invoke(app, ["calibrate", str(wire_file), "--measurement", "position", "--out", str(tmp_path / "x"), *cols],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 2
    assert "needs column(s) ['x', 'y', 'z']" in r.output
    r = runner.invoke(app, ["calibrate", str(wire_file), "--split", "grouped", "--out", str(tmp_path / "x"), *cols,
                            "--col", "L=wire"], env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "'run' column" in r.output


@pytest.fixture
def residual_file(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, size=(150, 6))
    res = np.column_stack([0.3 * np.sin(q[:, 1]), 0.2 * np.cos(q[:, 2]), 0.1 * q[:, 0]])
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i}" for i in range(1, 7)])
    df[["ex", "ey", "ez"]] = res
    p = tmp_path / "res.csv"
    df.to_csv(p, index=False)
    return p, q, res


def test_compensate_fit_predict_correct(residual_file, tmp_path):
    path, q, res = residual_file
    model = tmp_path / "model"
    r = runner.invoke(app, ["compensate", "fit", str(path), "--targets", "ex,ey,ez", "--model", "gp", "--out", str(model)],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    info = json.loads((model / "fit.json").read_text())
    assert info["train_rmse"] < 0.05 and info["inputs"][0] == "q1"
    page = (model / "report.html").read_text()  # compensate fit writes its report by default
    assert f'data-key="/train_rmse" data-value="{json.dumps(info["train_rmse"])}"' in page
    from robocal.report.html import _fmt_num

    assert f">{_fmt_num(info['train_rmse'])}<" in page  # rounded for a reader (4 significant digits)
    assert "http://" not in page and "https://" not in page
    embedded = json.loads(page.split('<script type="application/json" id="results">')[1].split("</script>")[0])
    assert embedded == info
    pred_csv = tmp_path / "pred.csv"
    r = runner.invoke(app, ["compensate", "predict", str(model), str(path), "--out", str(pred_csv)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    df = pd.read_csv(pred_csv)
    assert list(df.columns) == [*(f"q{i}" for i in range(1, 7)), "ex_pred", "ey_pred", "ez_pred"]
    np.testing.assert_allclose(df[[f"q{i}" for i in range(1, 7)]].to_numpy(), np.rad2deg(q), atol=1e-6)
    pred = df[["ex_pred", "ey_pred", "ez_pred"]].to_numpy()
    assert np.sqrt(np.mean((pred - res) ** 2)) < 0.05
    out = tmp_path / "corr.csv"
    r = runner.invoke(app, ["compensate", "correct", str(model), str(path), "--out", str(out)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    corr = pd.read_csv(out)
    assert corr["predicted_error_mm"].max() < 1e-2
    # the corrected commands differ from the nominal ones (the correction did something)
    assert np.abs(np.deg2rad(corr[[f"q{i}" for i in range(1, 7)]].to_numpy()) - q).max() > 1e-5


def test_compensate_predict_with_missing_model_is_clear(tmp_path, residual_file):
    r = runner.invoke(app, ["compensate", "predict", str(tmp_path / "nope"), str(residual_file[0])], env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "fit.json" in r.output


def test_calibrate_relinearize_frees_parameters(wire_file, tmp_path):
    cols = [a for i in range(1, 7) for a in ("--col", f"q{i}=J{i}")] + ["--col", "L=wire"]
    identified = {}
    for relin in ("0", "2"):
        out = tmp_path / f"cal{relin}"
        r = runner.invoke(app, ["calibrate", str(wire_file), "--out", str(out), "--relinearize", relin, *cols],
                          env={"COLUMNS": "200"})
        assert r.exit_code == 0, r.output
        identified[relin] = json.loads((out / "calibration.json").read_text())["identified"]
    assert set(identified["0"]) < set(identified["2"])
    r = runner.invoke(app, ["calibrate", str(wire_file), "--relinearize", "-1", *cols], env={"COLUMNS": "200"})
    assert r.exit_code == 2 and "relinearize" in r.output


def test_reproduce_lists_every_seed_experiment_and_runs_one(tmp_path):
    r = runner.invoke(app, ["reproduce", "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    for name in ("delta", "irb120-geometric", "irb120", "g3zi", "heavy-load", "twin"):
        assert name in r.output
    # one of them end to end through the CLI (heavy-load --quick runs in the README tour test already)
    out = tmp_path / "geo"
    r = runner.invoke(app, ["reproduce", "irb120-geometric", "--quick", "--out", str(out)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    res = json.loads((out / "results.json").read_text())
    assert res["summary"]["lm_random_rmse_mm"] < res["summary"]["nominal_random_rmse_mm"]
    assert "lm_random_rmse_mm" in r.output


def test_reproduce_config_file_set_and_show_config(tmp_path):
    """One configuration type behind every `reproduce`: --show-config lists it, --config and --set change it
    (validated, named errors), and a results.json's config is accepted as a --config file."""
    r = runner.invoke(app, ["reproduce", "twin", "--quick", "--set", "n_train=120", "--set", "compliance=2e-5",
                            "--show-config"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "n_train" in r.output and "120" in r.output and "2e-05" in r.output
    (tmp_path / "c.yaml").write_text("n_test: 77\n")
    r = runner.invoke(app, ["reproduce", "twin", "--config", str(tmp_path / "c.yaml"), "--show-config"],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0 and "77" in r.output, r.output
    r = runner.invoke(app, ["reproduce", "twin", "--set", "n_train=-3", "--show-config"])
    assert r.exit_code == 2 and "n_train" in r.output, r.output
    r = runner.invoke(app, ["reproduce", "twin", "--set", "epochs=3", "--show-config"])
    assert r.exit_code == 2 and "valid ones are" in r.output, r.output
    r = runner.invoke(app, ["reproduce", "twin", "--set", "n_train", "--show-config"])
    assert r.exit_code == 2 and "NAME=VALUE" in r.output, r.output


def test_calibrate_with_repeated_poses_reports_iso9283_and_writes_the_html_report(tmp_path):
    """A 'pose' column of repeated commanded poses: calibrate adds ISO 9283 AP/RP before (nominal model) and after
    (calibrated model) to results.json, prints them, and writes report.html by default (--no-report skips it)."""
    import numpy as np
    import pandas as pd

    from robocal.report import iso9283
    from robocal.robots import get
    from robocal.simulate import make_twin, sample_joints

    tw = make_twin(get("abb_irb120"), noise_mm=0.02, seed=1)
    q = np.vstack([sample_joints(tw.nominal, 150, seed=2, margin=0.1),
                   np.repeat(sample_joints(tw.nominal, 4, seed=3, margin=0.1), 8, axis=0)])
    y = tw.measure(q, seed=4)
    df = pd.DataFrame(np.rad2deg(q), columns=[f"q{i}" for i in range(1, 7)])
    df[["x", "y", "z"]] = y
    df["pose"] = [""] * 150 + [f"P{i // 8 + 1}" for i in range(32)]
    df.to_csv(tmp_path / "d.csv", index=False)
    r = runner.invoke(app, ["calibrate", str(tmp_path / "d.csv"), "--measurement", "position",
                            "--out", str(tmp_path / "cal")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "ISO 9283" in r.output and (tmp_path / "cal" / "report.html").is_file()
    res = json.loads((tmp_path / "cal" / "results.json").read_text())
    b, a = res["iso9283"]["before"], res["iso9283"]["after"]
    assert [p["pose"] for p in a["poses"]] == ["P1", "P2", "P3", "P4"] and all(p["n"] == 8 for p in a["poses"])
    assert a["overall"]["AP_p_max_mm"] < 0.1 * b["overall"]["AP_p_max_mm"]
    assert a["overall"]["RP_l_max_mm"] == pytest.approx(b["overall"]["RP_l_max_mm"], rel=1e-12)  # the robot's own
    bary = np.repeat(y[150:].reshape(4, 8, 3).mean(axis=1), 8, axis=0)  # RP needs only the attained positions
    direct = iso9283(bary, y[150:], df["pose"][150:].to_numpy(), distance_pairs="none")
    assert direct["overall"]["RP_l_max_mm"] == pytest.approx(a["overall"]["RP_l_max_mm"], rel=1e-9)
    assert "ISO 9283" in (tmp_path / "cal" / "report.html").read_text()
    r = runner.invoke(app, ["calibrate", str(tmp_path / "d.csv"), "--measurement", "position", "--no-report",
                            "--out", str(tmp_path / "cal2")])
    assert r.exit_code == 0 and not (tmp_path / "cal2" / "report.html").exists()
