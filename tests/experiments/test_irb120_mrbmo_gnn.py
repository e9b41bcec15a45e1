"""Seed 002 end to end (reduced sizes; the full run is `robocal reproduce irb120`)."""

import copy
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from robocal.errors import ParameterError, UnknownNameError
from robocal.experiments import irb120_mrbmo_gnn as exp
from robocal.experiments.base import ExperimentConfig
from robocal.experiments.irb120_mrbmo_gnn import PAPER, Config, Irb120Config, run

FULL = __import__("os").environ.get("ROBOCAL_FULL") == "1"


#: what the experiment passed to plot_point_errors, per figure file name (filled by the fixture)
POINT_FIGURES = {}


class _Recorder:
    """A Reporter that keeps every call."""

    def __init__(self):
        self.calls = []

    def log(self, message):
        self.calls.append(("log", message))

    def start(self, total, description):
        self.calls.append(("start", total))

    def advance(self, n=1):
        self.calls.append(("advance", n))

    def stop(self):
        self.calls.append(("stop",))


REPORTER = _Recorder()


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("irb120")
    cfg = Irb120Config() if FULL else Irb120Config.quick(0)
    import robocal.report.figures as figures  # where the experiment's figures are drawn (robocal.report)

    real = figures.plot_point_errors

    def spy(series, path, **kw):
        POINT_FIGURES[Path(path).name] = {"series": {k: np.asarray(v) for k, v in series.items()}, **kw}
        return real(series, path, **kw)

    with warnings.catch_warnings(), pytest.MonkeyPatch.context() as mp:
        warnings.simplefilter("ignore")
        mp.setattr(figures, "plot_point_errors", spy)
        res = run(cfg, out, reporter=REPORTER)
    return out, res


def test_config_contract_and_validation():
    assert Config is Irb120Config and issubclass(Config, ExperimentConfig)
    q = Config.quick(2)
    assert q.seed == 2 and q.n_folds == 2 and Config.from_dict(q.to_dict()) == q
    assert Config.from_dict(Config().to_dict()) == Config()
    assert exp.DEMO_CONFIG == Config(models=("gnn", "gp"), evaluations=("protocol", "random", "grouped", "new_session"))
    with pytest.raises(ParameterError, match="models"):
        Config(models=("gnn", "transformer"))
    with pytest.raises(ParameterError, match="evaluations"):
        Config(evaluations=("random", "loo"))
    with pytest.raises(ParameterError, match="full_geometric_bounds"):
        Config(full_geometric_bounds=(5.0, -2.0))
    with pytest.raises(UnknownNameError, match="protocol_geometric"):
        Config(protocol_geometric="sgd")
    with pytest.raises(ParameterError, match="n_folds"):
        Config(n_folds=1)
    assert Config(full_geometric_bounds=None).full_geometric_bounds is None
    with pytest.raises(ParameterError, match="Irb120Config"):
        run("/tmp/never_written")  # the old call style is refused with the fix


def _table_rmse(md: str, kind: str) -> dict:
    """stage -> rmse column of one evaluation's table in tables.md."""
    section = md.split(f"## {kind}:", 1)[1].split("\n## ", 1)[0]
    rows = [line.split("|")[1:-1] for line in section.splitlines() if line.startswith("| ") and "stage" not in line]
    return {r[0].strip(): r[1].strip() for r in rows}


@pytest.mark.slow
def test_point_error_figures_show_the_tables_numbers_and_say_what_they_show(quick_results):
    out, res = quick_results
    md = (out / "tables.md").read_text()
    for kind, ev in res["evaluations"].items():
        fig = POINT_FIGURES[f"point_errors_{kind}.png"]
        table = _table_rmse(md, kind)
        assert set(fig["legend_rmse"]) == set(fig["series"]) and set(fig["series"]) <= set(table)
        for stage, v in fig["legend_rmse"].items():
            assert v == pytest.approx(ev["stats"][stage]["rmse"]) and f"{v:.3f}" == table[stage], (kind, stage)
            # every split's held-out points are plotted, pooled
            assert len(fig["series"][stage]) == ev["stats"][stage]["pooled"]["n"]
        n = ev["n_splits"]
        if n > 1:
            assert f"all {n} " in fig["title"] and "pooled" in fig["title"] and f"mean of {n}" in fig["legend_label"]
        else:
            assert "one split" in fig["title"]
    assert res["evaluations"]["grouped"]["stats"]["before"]["pooled"]["n"] == 1042  # grouped folds cover the data


@pytest.mark.slow
def test_results_file_has_every_stage_split_and_the_paper(quick_results):
    out, res = quick_results
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["summary"] == pytest.approx(res["summary"])
    for key in ("full_random_rmse_mm", "full_grouped_rmse_mm", "full_protocol_rmse_mm",
                "geometric_protocol_rmse_mm", "ampso_gnn_protocol_rmse_mm"):
        assert np.isfinite(on_disk["summary"][key]), key
    assert on_disk["paper"]["table7"]["full"]["rmse"] == PAPER["table7"]["full"]["rmse"] == 0.220
    for kind in ("protocol", "random", "grouped"):
        ev = on_disk["evaluations"][kind]
        assert ev["split"] and ev["geometric_method"]
        fig = POINT_FIGURES[f"point_errors_{kind}.png"]  # the held-out errors the experiment plotted, pooled
        for stage in ("before", "geometric", *on_disk["config"]["models"]):
            s = ev["stats"][stage]
            # the reported statistics are those of the saved errors, recomputed here with numpy
            e = np.asarray(fig["series"][stage], float)
            pooled = s["pooled"]
            assert pooled["n"] == e.size
            assert pooled["rmse"] == pytest.approx(float(np.sqrt(np.mean(e**2))), rel=1e-12)
            assert pooled["std"] == pytest.approx(float(np.std(e)), rel=1e-12)
            assert pooled["max"] == pytest.approx(float(np.max(np.abs(e))), rel=1e-12)
            assert pooled["mean"] == pytest.approx(float(np.mean(np.abs(e))), rel=1e-12)
            # the table's rmse is the mean over the splits, one value per split
            assert len(s["rmse_per_case"]) == ev["n_splits"]
            assert s["rmse"] == pytest.approx(float(np.mean(s["rmse_per_case"])), rel=1e-12)
            if ev["n_splits"] == 1:
                for k in ("rmse", "std", "max", "mean"):
                    assert s[k] == pytest.approx(pooled[k], rel=1e-12), (kind, stage, k)
    assert (out / "tables.md").read_text().count("| before |") == 4  # three evaluations + the paper's table
    for name in ("point_errors_random.png", "boxplot_grouped.png"):
        assert (out / name).stat().st_size > 1000


@pytest.mark.slow
def test_geometric_and_learned_stages_reduce_random_split_error(quick_results):
    _, res = quick_results
    st = res["evaluations"]["random"]["stats"]
    # geometry explains part of the nominal error; the GP on q explains most of the rest,
    # because a random split shares measurement runs between train and test
    assert st["geometric"]["rmse"] < 0.8 * st["before"]["rmse"]
    assert st["gp"]["rmse"] < 0.5 * st["geometric"]["rmse"]
    # the tuned GNN records what AMPSO chose
    tuned = res["evaluations"]["random"]["tuned"][0]["ampso_gnn"]
    assert len(tuned["hidden"]) == 3 and tuned["lr"] > 0


@pytest.mark.slow
def test_progress_goes_to_the_reporter_one_step_per_split(quick_results):
    _, res = quick_results
    n = sum(ev["n_splits"] for ev in res["evaluations"].values())
    assert REPORTER.calls[0] == ("start", n) and REPORTER.calls[-1] == ("stop",)
    assert REPORTER.calls[1:-1] == [("advance", 1)] * n
    assert res["quick"] is (not FULL) and Config.from_dict(res["config"]) == (Config() if FULL else Config.quick(0))


@pytest.mark.slow
def test_demo_prints_nothing_and_returns_its_table(quick_results, tmp_path, capsys, monkeypatch):
    """demo() runs DEMO_CONFIG through run() and returns the table the CLI shows (run() is replaced by the
    quick results here: the demo itself is the full size)."""
    _, res = quick_results
    calls = []

    def fake_run(cfg, out_dir, *, reporter=None):
        calls.append(cfg)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        return copy.deepcopy(res)

    monkeypatch.setattr(exp, "run", fake_run)
    got = exp.demo(None, tmp_path / "demo")
    assert calls == [exp.DEMO_CONFIG] and capsys.readouterr() == ("", "")
    rows = got["demo_rows"]
    assert [r["split"] for r in rows] == [*res["evaluations"], "paper"]
    for r in rows[:-1]:
        ev = res["evaluations"][r["split"]]
        st, best = ev["stats"], ev["stats"][ev["best_model"]]
        assert (r["before"], r["geometric"]) == (st["before"]["rmse"], st["geometric"]["rmse"])
        assert (r["full (+GNN)"], r["full (+GP)"]) == (st["gnn"]["rmse"], st["gp"]["rmse"])
        assert r["std/max best"] == f"{best['std']:.3f}/{best['max']:.3f}"
    assert rows[-1] == {"split": "paper", "before": 2.240, "geometric": 0.428, "full (+GNN)": "0.220 (AMPSO-GNN)",
                        "full (+GP)": None, "std/max best": "0.196/0.389"}
    notes = got["demo_notes"]
    assert len(notes) == len(res["evaluations"]) + 2 and "grouped" in notes[-1] and "mm)." in notes[-1]
    assert json.loads((tmp_path / "demo" / "results.json").read_text())["demo_rows"] == rows


@pytest.mark.slow
def test_grouped_split_keeps_runs_apart_and_is_harder(quick_results):
    _, res = quick_results
    g, r = res["evaluations"]["grouped"]["stats"], res["evaluations"]["random"]["stats"]
    best = lambda st: min(st[m]["rmse"] for m in ("bp", "gnn", "ampso_gnn", "gp") if m in st)  # noqa: E731
    assert best(g) > 2 * best(r)


def test_new_session_evaluation_reregisters_each_held_out_run(tmp_path):
    """The demo's "new session" row: grouped by run, each held-out run re-registered from its first k samples
    (robocal.calibrate.new_session_residuals), only the rest scored; far below the grouped figure without it."""
    from robocal.data import load_robotcali

    cfg = Config.quick(0).replace(evaluations=("grouped", "new_session"), models=("gp",), register_first=5)
    res = run(cfg, tmp_path)
    ns, gr = res["evaluations"]["new_session"], res["evaluations"]["grouped"]
    run_ids = load_robotcali().run
    sizes = np.unique(run_ids, return_counts=True)[1]
    assert ns["stats"]["geometric"]["n"] == int(np.sum(np.where(sizes > 5, sizes - 5, 0)))
    assert "first 5 samples" in ns["split"] and "sensor gain" in ns["geometric_method"]
    assert ns["stats"]["geometric"]["rmse"] < 0.4 * gr["stats"]["geometric"]["rmse"]
    assert ns["stats"]["geometric"]["rmse"] < 0.3 * ns["stats"]["before"]["rmse"]
    assert res["summary"]["geometric_new_session_rmse_mm"] == ns["stats"]["geometric"]["rmse"]


def test_new_session_sweep_over_first_samples_matches_the_library(tmp_path):
    """The new-session evaluation also reports geometry alone re-registered from the first 3, 5 and 10 samples;
    the entry for register_first equals the geometric row, and each equals new_session_residuals directly."""
    from robocal.calibrate import new_session_residuals
    from robocal.data import grouped_kfold, load_robotcali
    from robocal.experiments.irb120_mrbmo_gnn import _geometric

    cfg = Config.quick(0).replace(evaluations=("new_session",), models=(), register_first=5)
    ns = run(cfg, tmp_path)["evaluations"]["new_session"]
    assert list(ns["geometric_by_first"]) == ["3", "5", "10"]
    assert ns["geometric_by_first"]["5"] == pytest.approx(ns["stats"]["geometric"]["rmse"], rel=1e-12)
    d = load_robotcali()
    per = []
    for i, (tr, te) in enumerate(grouped_kfold(d.run, n_splits=cfg.n_folds, seed=cfg.seed)):
        geo = _geometric(cfg.full_geometric, cfg, cfg.seed + i, cfg.new_session_bounds).set_params(
            session_offsets=True, cable_gain=True).fit(d.q[tr], d.L[tr], groups=d.run[tr])
        r = new_session_residuals(geo, d.q[te], d.L[te], d.run[te], first=10)[0]
        per.append(float(np.sqrt(np.mean(r**2))))
    assert ns["geometric_by_first"]["10"] == pytest.approx(np.mean(per), rel=1e-9)
