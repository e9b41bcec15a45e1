"""Every report kind is for a reader: no raw result keys, nothing outside the clone, rounded numbers, one answer.

Each kind is generated at a small size (calibration: a 120-sample IRB 120 twin; the demo at its quick size;
an experiment at its quick size; a compensator fitted by the CLI) and its visible text checked."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from robocal.calibrate import calibration_report_inputs
from robocal.calibrate.runner import run_calibration
from robocal.cli import app
from robocal.report import write_calibration_report, write_report
from robocal.report.html import _fmt_num, _label, _words
from robocal.simulate import simulate_dataset


class _Text(HTMLParser):
    """The visible text of a page (no script, style or attributes)."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.parts, self._skip = [], 0

    def handle_starttag(self, tag, attrs):
        self._skip += tag in ("script", "style")

    def handle_endtag(self, tag):
        self._skip -= tag in ("script", "style")

    def handle_data(self, data):
        if not self._skip:
            self.parts.append(data)


def _visible(path: Path) -> str:
    p = _Text()
    p.feed(path.read_text(encoding="utf-8"))
    return "\n".join(p.parts)


def _keys(obj, out=None) -> set:
    out = set() if out is None else out
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.add(str(k))
            _keys(v, out)
    elif isinstance(obj, list):
        for v in obj:
            _keys(v, out)
    return out


_OUTSIDE = ("ALGORITHMS.md", "ARCHITECTURE.md", "../shared", "seed 00", "Seed 00")


def _check_for_reader(html_path: Path, results: dict) -> str:
    text = _visible(html_path)
    # parameter names (base_rx, tool_z) are the calibration's own names, listed as such: not result keys
    names = {str(n) for k in ("identified", "fixed", "free") for n in (results.get(k) or []) if isinstance(n, str)}
    names |= set(_keys(results.get("parameters") or {})) | set(_keys(results.get("errors") or {}))
    snake = {k for k in _keys(results) if re.fullmatch(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)+", k)} - names
    shown = set(re.findall(r"(?<![\w./-])[a-z][a-z0-9]*(?:_[a-z0-9]+)+(?![\w.-])", text))
    assert not (shown & snake), f"raw result keys shown in {html_path}: {sorted(shown & snake)[:20]}"
    for ref in _OUTSIDE:
        assert ref not in text, f"{html_path} cites {ref!r}, which a clone does not have"
    long = re.findall(r"(?<![\w.])\d+\.\d{5,}", text)
    assert not long, f"{html_path} shows numbers with more than 4 decimals: {long[:10]}"
    return text


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("words")
    data = simulate_dataset("abb_irb120", n=120, measurement="position", out_dir=root / "sim", seed=3)[0]
    cal = root / "cal"
    run_calibration(data, robot="abb_irb120", measurement="position", out=cal, seed=0)
    write_calibration_report(cal, **calibration_report_inputs(cal))
    comp = root / "comp"
    r = CliRunner().invoke(app, ["compensate", "fit", str(cal / "residuals.csv"), "--model", "mlp", "--epochs", "30",
                                 "--cv-folds", "3", "--out", str(comp), "--quiet"])
    assert r.exit_code == 0, r.output
    return {"calibration": cal, "compensator": comp}


def test_labels_are_words():
    for k in ("nominal_protocol_rmse_mm", "full_grouped_best_model", "full_geometric_bounds", "learned_helps_new_session",
              "some_unknown_key_mm", "cv_se_mm", "time_s"):
        lab = _label(k)
        assert "_" not in lab, (k, lab)
    assert _label("nominal_protocol_rmse_mm").endswith("(mm)") and _label("time_s") == "time (s)"
    assert _label("some_unknown_key_mm") == "some unknown key (mm)"
    assert "seed 00" not in _words("paper: seed 002's protocol (see ALGORITHMS.md)")
    assert "ALGORITHMS" not in _words("as in ALGORITHMS.md § 3")
    assert _fmt_num(0.0318101) == "0.0318" and _fmt_num(2.5968563) == "2.597" and _fmt_num(12.0) == "12"


def test_calibration_report_is_in_words_with_the_selection_table(folders):
    d = folders["calibration"]
    res = json.loads((d / "results.json").read_text())
    text = _check_for_reader(d / "report.html", res)
    assert "Choice of the stages (cross-validated)" in text and "cross-validated RMSE (mm)" in text
    for row in res["selection"]["table"]:
        assert _words(row["candidate"]) in text


def test_compensator_report_has_held_out_figures(folders):
    d = folders["compensator"]
    info = json.loads((d / "fit.json").read_text())
    assert (d / "cv_predictions.csv").is_file() and info["cv"]["n_folds"] == 3
    html = (d / "report.html").read_text()
    text = _check_for_reader(d / "report.html", info)
    assert "Cross-validated (held-out) error" in text and _fmt_num(info["cv"]["rmse"]) in text
    assert html.count("<img") >= 2  # the held-out histogram, predicted against measured


def test_demo_report_says_what_the_console_says(tmp_path):
    from robocal.experiments.irb120_mrbmo_gnn import Config, demo

    d = tmp_path / "demo"
    res = demo(Config.quick(0), d)
    write_report(d)
    text = _check_for_reader(d / "report.html", res)
    s = res["summary"]
    for kind in ("random", "grouped", "new_session"):
        if f"learned_helps_{kind}" in s:
            gain = s[f"full_{kind}_rmse_mm"] < 0.99 * s[f"geometric_{kind}_rmse_mm"]
            assert ("a gain of more than 1 %" if gain else "no material gain (under 1 %)") in text
    console = " ".join(res["demo_notes"])
    if "no material gain (under 1 %)" in console:
        assert "no material gain (under 1 %)" in text


def test_experiment_report_is_in_words(tmp_path):
    from robocal.experiments.delta_psoga_bp import Config, run

    d = tmp_path / "delta"
    res = run(Config.quick(0), d)
    write_report(d)
    _check_for_reader(d / "report.html", json.loads((d / "results.json").read_text()))
