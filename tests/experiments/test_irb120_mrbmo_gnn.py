"""Seed 002 end to end (reduced sizes; the full run is `robocal reproduce irb120`)."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from robocal.experiments import irb120_mrbmo_gnn as exp
from robocal.experiments.irb120_mrbmo_gnn import PAPER, Irb120Config, run

FULL = __import__("os").environ.get("ROBOCAL_FULL") == "1"


#: what the experiment passed to plot_point_errors, per figure file name (filled by the fixture)
POINT_FIGURES = {}


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("irb120")
    cfg = Irb120Config() if FULL else Irb120Config.quick()
    real = exp.plot_point_errors

    def spy(series, path, **kw):
        POINT_FIGURES[Path(path).name] = {"series": {k: np.asarray(v) for k, v in series.items()}, **kw}
        return real(series, path, **kw)

    with warnings.catch_warnings(), pytest.MonkeyPatch.context() as mp:
        warnings.simplefilter("ignore")
        mp.setattr(exp, "plot_point_errors", spy)
        res = run(out, seed=0, config=cfg)
    return out, res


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
def test_grouped_split_keeps_runs_apart_and_is_harder(quick_results):
    _, res = quick_results
    g, r = res["evaluations"]["grouped"]["stats"], res["evaluations"]["random"]["stats"]
    best = lambda st: min(st[m]["rmse"] for m in ("bp", "gnn", "ampso_gnn", "gp") if m in st)  # noqa: E731
    assert best(g) > 2 * best(r)
