"""The self-contained HTML report: numbers equal results.json, nothing from the network, and it renders
in a real headless Chromium (skipped, with the reason, where no Chromium is installed)."""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
import shutil
import socket
import subprocess
import time
import urllib.error
import urllib.request
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from robocal.calibrate import calibration_report_inputs
from robocal.calibrate.geometric import GeometricCalibrator
from robocal.calibrate.runner import run_calibration
from robocal.cli import app
from robocal.errors import DataError
from robocal.report import (
    markdown_to_html,
    report_kind,
    write_calibration_report,
    write_experiment_report,
    write_report,
)
from robocal.report.figures import plot_curves
from robocal.report.html import _calibration_arrays
from robocal.simulate import simulate_dataset


# ---------------------------------------------------------------------- reading a page back
class _Page(HTMLParser):
    """Every element with data-key / data-source (attributes and text), every src/href, the JSON block."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.keyed, self.csv_cells, self.links, self.imgs, self.scripts, self.counts = [], [], [], [], [], []
        self.stack: list[dict] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        for k in ("src", "href"):
            if k in a:
                self.links.append((tag, k, a[k]))
        if tag == "img":
            self.imgs.append(a)
        rec = {"tag": tag, "attrs": a, "text": []}
        if tag == "script":
            self.scripts.append(rec)
        self.stack.append(rec)

    def handle_endtag(self, tag):
        while self.stack:
            rec = self.stack.pop()
            text = "".join(rec["text"])
            for outer in self.stack:
                outer["text"].append(text)
            if "data-key" in rec["attrs"]:
                self.keyed.append((rec["attrs"]["data-key"], rec["attrs"]["data-value"], text))
            if "data-count-of" in rec["attrs"]:
                self.counts.append((rec["attrs"]["data-count-of"], text))
            if rec["attrs"].get("data-source") == "parameters.csv":
                self.csv_cells.append((int(rec["attrs"]["data-row"]), rec["attrs"]["data-col"],
                                       rec["attrs"]["data-value"], text))
            if rec["tag"] == "script":
                rec["body"] = text
            if rec["tag"] == tag:
                break

    def handle_data(self, data):
        if self.stack:
            self.stack[-1]["text"].append(data)


def _parse(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def _resolve(obj, pointer: str):
    assert pointer.startswith("/"), pointer
    for raw in pointer[1:].split("/"):
        key = raw.replace("~1", "/").replace("~0", "~")
        obj = obj[int(key)] if isinstance(obj, list) else obj[key]
    return obj


def _check_shown_value(value, text: str, where: str) -> None:
    """The text a cell shows is the value for a reader: numbers rounded to 4 significant digits (at most 4
    decimals), None as an en dash, text in words (robocal.report.html._words)."""
    from robocal.report.html import _fmt_value, _words

    if value is None:
        assert text == "–", where
    elif isinstance(value, bool):
        assert text == ("yes" if value else "no"), where
    elif isinstance(value, (int, float)):
        assert math.isclose(float(text), value, rel_tol=5e-4, abs_tol=5e-5), (where, text, value)
        assert text == _fmt_value(value), where
    elif isinstance(value, str):
        assert text == _words(value), where
    else:
        assert text == _fmt_value(value), where


def _assert_numbers_equal_results(keyed, results: dict) -> int:
    """Every keyed element's raw value equals results.json at its pointer, and its text shows that value."""
    n_num = 0
    for key, raw, text in keyed:
        truth = _resolve(results, key)
        assert json.loads(raw) == truth, key
        _check_shown_value(truth, text.strip(), key)
        n_num += isinstance(truth, (int, float)) and not isinstance(truth, bool)
    return n_num


def _assert_self_contained(page: _Page, html_text: str) -> None:
    for tag, attr, url in page.links:
        assert not url.lower().startswith(("http://", "https://", "//", "file:")), (tag, attr, url[:80])
    assert "<link" not in html_text.lower()
    assert all(s["attrs"].get("type") == "application/json" and "src" not in s["attrs"] for s in page.scripts)
    assert "@import" not in html_text and "url(" not in html_text
    for img in page.imgs:
        assert img["src"].startswith("data:image/png;base64,")
        data = base64.b64decode(img["src"].split(",", 1)[1], validate=True)
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 2000
        assert img.get("alt")


# ---------------------------------------------------------------------- fixtures
def _write_csv(path: Path, header, rows) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


@pytest.fixture(scope="module")
def cal_dir(tmp_path_factory) -> Path:
    """A real `robocal calibrate` folder (IRB 120 twin, position measurement) and its report."""
    root = tmp_path_factory.mktemp("htmlrep")
    data = simulate_dataset("abb_irb120", n=120, measurement="position", out_dir=root / "sim", seed=3)[0]
    out = root / "cal"
    run_calibration(data, robot="abb_irb120", measurement="position", out=out, seed=0)
    write_calibration_report(out, **calibration_report_inputs(out))  # as robocal calibrate writes it
    return out


@pytest.fixture(scope="module")
def cal_dir_extended(cal_dir, tmp_path_factory) -> Path:
    """The same folder with parameter intervals in parameters.csv and an ISO 9283 entry in results.json."""
    from robocal.report import iso9283, to_jsonable

    d = tmp_path_factory.mktemp("htmlrep_ext") / "cal"
    shutil.copytree(cal_dir, d)
    header, *rows = list(csv.reader(open(d / "parameters.csv")))
    if "std_error" not in header:
        ci = header.index("calibrated")
        header += ["std_error", "ci95_low", "ci95_high"]
        rows = [r + ["0.0123", repr(float(r[ci]) - 0.0241), repr(float(r[ci]) + 0.0241)] for r in rows]
        _write_csv(d / "parameters.csv", header, rows)
    rng = np.random.default_rng(0)
    c = np.repeat(rng.uniform(-400, 400, (5, 3)), 10, axis=0)
    a = c + 0.05 + rng.normal(0, 0.02, c.shape)
    ids = np.repeat(np.arange(1, 6), 10)
    res = json.loads((d / "results.json").read_text())
    res["iso9283"] = {"before": to_jsonable(iso9283(c, a, ids)), "after": to_jsonable(iso9283(c, a - 0.05, ids))}
    res["data"] = "<script>alert('x')</script> & data.csv"  # text must be escaped
    (d / "results.json").write_text(json.dumps(res, indent=1))
    write_calibration_report(d, **calibration_report_inputs(d))
    return d


@pytest.fixture(scope="module")
def exp_dir(tmp_path_factory) -> Path:
    """A reproduce/demo-like folder: results.json, tables.md and two PNG figures."""
    d = tmp_path_factory.mktemp("htmlrep_exp") / "demo"
    d.mkdir()
    res = {"experiment": "demo: two-stage calibration <test>", "robocal_version": "0.1.0", "seed": 0,
           "time_s": 12.3456789, "quick": False,
           "summary": {"nominal_rmse_mm": 2.5968563974371963, "full_rmse_mm": 0.8271009091166818,
                       "best_model": "gp", "learned_helps": True},
           "config": {"n_cases": 10, "models": ["gnn", "gp"], "lr": 0.001},
           "interpretation": "residual = measured minus geometric cable length"}
    (d / "results.json").write_text(json.dumps(res, indent=2))
    (d / "tables.md").write_text(
        "# Seed 002 on RobotCali (held-out RMSE, mm)\n\n"
        "## protocol: 10 cases of 200 samples\n"
        "| stage | rmse | std |\n|---|---|---|\n| before | 2.597 | 2.582 |\n| gp <b> | 0.827 | – |\n\n"
        "Some **bold** text and `code`, a [link](https://example.org).\n\n- one item\n- two & three\n")
    plot_curves({"a": np.linspace(3, 1, 20), "b": np.linspace(2, 0.5, 20)}, d / "loss_curves.png")
    plot_curves({"c": np.linspace(1, 2, 20) ** 2}, d / "boxplot_random.png", logy=True)
    write_experiment_report(d)
    return d


# ---------------------------------------------------------------------- the report's content (no browser)
def test_calibration_report_numbers_equal_results_json(cal_dir):
    html_path = cal_dir / "report.html"
    res = json.loads((cal_dir / "results.json").read_text())
    page = _parse(html_path)
    n_num = _assert_numbers_equal_results(page.keyed, res)
    keys = {k for k, _, _ in page.keyed}
    for stage in ("nominal", "calibrated"):
        for m in ("rmse", "std", "max", "mean"):
            assert f"/held_out/{stage}/{m}" in keys
    for k in ("/condition_number", "/split", "/config/robot", "/config/measurement", "/n_samples", "/data", "/seed"):
        assert k in keys, k
    assert {f"/identified/{i}" for i in range(len(res["identified"]))} <= keys
    assert {f"/fixed/{i}" for i in range(len(res["fixed"]))} <= keys
    assert n_num >= 12
    assert sorted(page.counts) == [("/fixed", str(len(res["fixed"]))), ("/identified", str(len(res["identified"])))]
    # the embedded JSON block is results.json
    block = [s for s in page.scripts if s["attrs"].get("id") == "results"]
    assert len(block) == 1 and json.loads(block[0]["body"]) == res
    # the parameter table shows every number of parameters.csv
    header, *rows = list(csv.reader(open(cal_dir / "parameters.csv")))
    expect = {(i, c) for i, r in enumerate(rows) for c, v in zip(header, r)
              if c in ("nominal", "calibrated", "difference", "std_error", "ci95_low", "ci95_high") and v != ""}
    assert {(i, c) for i, c, _, _ in page.csv_cells} == expect
    for i, c, raw, text in page.csv_cells:
        assert raw == rows[i][header.index(c)]
        assert math.isclose(float(text), float(raw), rel_tol=5e-4, abs_tol=5e-5)
    if "iso9283" not in res:  # twin data without repeated poses: no ISO 9283 section
        assert "ISO 9283" not in html_path.read_text()


def test_calibration_report_is_self_contained_with_its_figures(cal_dir):
    html_path = cal_dir / "report.html"
    text = html_path.read_text()
    page = _parse(html_path)
    _assert_self_contained(page, text)
    alts = [i["alt"] for i in page.imgs]
    assert alts == ["held-out error per test point", "error histograms before and after calibration",
                    "per-axis residuals before and after", "error magnitude over the workspace"]
    # the point_errors.png of the folder is embedded byte for byte
    assert page.imgs[0]["src"].split(",", 1)[1] == base64.b64encode((cal_dir / "point_errors.png").read_bytes()).decode()
    for h in ("Robot and data", "Accuracy before and after (held out)", "Parameters", "Identifiability",
              "Spatial error map (held out)", "Error histograms, before and after (held out)",
              "Per-axis residuals (held out)"):
        assert f">{h}<" in text, h


def test_report_arrays_are_the_held_out_residuals_of_the_table(cal_dir):
    """The figures' before/after arrays are held out (held_out.csv): their RMSE is the held-out table's, and the
    tool points are the saved calibration's at those configurations."""
    cal = GeometricCalibrator.load(cal_dir / "calibration.json")
    res = json.loads((cal_dir / "results.json").read_text())
    inputs = calibration_report_inputs(cal_dir)
    assert inputs["nominal_residuals"] is None and not inputs["notes"]  # held_out.csv carries them
    arr = _calibration_arrays(cal_dir, **inputs)
    assert arr["held_out"] and arr["source"] == "held_out.csv" and arr["n_folds"] == 1
    assert arr["n"] == res["held_out"]["calibrated"]["n"] < res["n_samples"]
    assert arr["columns"] == ["residual_x", "residual_y", "residual_z"]
    for key, stage in (("after", "calibrated"), ("before", "nominal")):
        rmse = np.sqrt(np.mean(np.sum(arr[key] ** 2, axis=1)))
        assert rmse == pytest.approx(res["held_out"][stage]["rmse"], rel=1e-9), key
    raw = np.genfromtxt(cal_dir / "held_out.csv", delimiter=",", names=True)
    q = np.deg2rad(np.column_stack([raw[f"q{i}"] for i in range(1, 7)]))
    np.testing.assert_allclose(arr["positions"], cal.robot_.position(q), atol=1e-6)
    assert np.sqrt(np.mean(arr["before"] ** 2)) > 10 * np.sqrt(np.mean(arr["after"] ** 2))


def test_held_out_file_of_a_grouped_split_gives_each_folds_rmse(tmp_path):
    """Grouped 5-fold by run on the bundled RobotCali data: held_out.csv holds every sample once, and each
    fold's rows give that fold's RMSE of the held-out table (per_fold_rmse)."""
    from importlib import resources

    out = tmp_path / "cal"
    res = run_calibration(str(resources.files("robocal.data") / "bundled" / "robotcali.csv"), robot="abb_irb120", measurement="distance", split="grouped",
                          run_from=["q3", "q4", "q5", "q6"], bounds="box", out=out, seed=0)
    raw = np.genfromtxt(out / "held_out.csv", delimiter=",", names=True)
    assert len(raw) == res["n_samples"] and res["files"]["held_out"] == str(out / "held_out.csv")
    for stage, col in (("calibrated", "residual"), ("nominal", "nominal_residual")):
        per = [float(np.sqrt(np.mean(raw[col][raw["fold"] == f] ** 2))) for f in range(5)]
        np.testing.assert_allclose(per, res["held_out"][stage]["per_fold_rmse"], rtol=1e-9)
    arr = _calibration_arrays(out)
    assert arr["held_out"] and arr["n_folds"] == 5 and arr["n"] == res["n_samples"]


def test_held_out_file_with_re_registration_holds_the_scored_samples(tmp_path):
    """--register-first 5: held_out.csv holds the scored samples only (each held-out run after its first 5), and
    each fold's rows give that fold's RMSE of the held-out table."""
    from importlib import resources

    out = tmp_path / "cal"
    res = run_calibration(str(resources.files("robocal.data") / "bundled" / "robotcali.csv"), robot="abb_irb120",
                          measurement="distance", split="grouped", run_from=["q3", "q4", "q5", "q6"], bounds="box",
                          session_offsets=True, register_first=5, out=out, seed=0)
    raw = np.genfromtxt(out / "held_out.csv", delimiter=",", names=True)
    assert len(raw) == res["held_out"]["calibrated"]["n"] < res["n_samples"]
    for stage, col in (("calibrated", "residual"), ("nominal", "nominal_residual")):
        per = [float(np.sqrt(np.mean(raw[col][raw["fold"] == f] ** 2))) for f in range(5)]
        np.testing.assert_allclose(per, res["held_out"][stage]["per_fold_rmse"], rtol=1e-9)


def test_report_arrays_fall_back_to_the_in_sample_residuals(cal_dir, tmp_path):
    """Without held_out.csv (a folder of an older robocal, or --split none) the figures use residuals.csv, the
    saved calibration's in-sample residuals recomputed from data.csv, and the page says in-sample."""
    d = tmp_path / "cal"
    shutil.copytree(cal_dir, d)
    (d / "held_out.csv").unlink()
    cal = GeometricCalibrator.load(d / "calibration.json")
    res = json.loads((d / "results.json").read_text())
    raw = np.genfromtxt(res["data"], delimiter=",", names=True)
    q = np.deg2rad(np.column_stack([raw[f"q{i}"] for i in range(1, 7)]))
    y = np.column_stack([raw[c] for c in "xyz"])
    arr = _calibration_arrays(d, **calibration_report_inputs(d))
    assert not arr["held_out"] and arr["n"] == len(q) == res["n_samples"]
    np.testing.assert_allclose(arr["after"], cal.residuals(q, y), atol=1e-6)
    np.testing.assert_allclose(arr["before"], y - cal.predict_nominal(q), atol=1e-6)
    np.testing.assert_allclose(arr["positions"], cal.robot_.position(q), atol=1e-6)
    write_calibration_report(d, **calibration_report_inputs(d))
    assert ">Error histograms, before and after (in-sample)<" in (d / "report.html").read_text()


def test_report_without_the_models_inputs_draws_the_files_and_says_what_is_left_out(cal_dir, tmp_path):
    """robocal.report evaluates no calibrator: without calibration_report_inputs an in-sample folder's figures
    have no nominal reference (the page says how to get it) and the spatial map uses the measured points;
    inputs of the wrong length are refused."""
    d = tmp_path / "cal"
    shutil.copytree(cal_dir, d)
    (d / "held_out.csv").unlink()
    arr = _calibration_arrays(d)
    assert arr["before"] is None and arr["positions_from"] == "measured positions (instrument frame)"
    assert any("calibration_report_inputs" in n for n in arr["notes"])
    raw = np.genfromtxt(d / "residuals.csv", delimiter=",", names=True)
    np.testing.assert_allclose(arr["positions"], np.column_stack([raw[c] for c in "xyz"]))
    write_calibration_report(d)
    assert "calibration_report_inputs" in (d / "report.html").read_text()
    inputs = calibration_report_inputs(d)
    with pytest.raises(DataError, match="one row per sample"):
        write_calibration_report(d, nominal_residuals=inputs["nominal_residuals"][:-1])


def test_intervals_iso9283_and_escaping(cal_dir_extended):
    d = cal_dir_extended
    html_path = d / "report.html"
    text = html_path.read_text()
    res = json.loads((d / "results.json").read_text())
    page = _parse(html_path)
    _assert_self_contained(page, text)
    _assert_numbers_equal_results(page.keyed, res)
    keys = {k for k, _, _ in page.keyed}
    for stage in ("before", "after"):
        for i in range(5):
            assert f"/iso9283/{stage}/poses/{i}/AP_p_mm" in keys and f"/iso9283/{stage}/poses/{i}/RP_l_mm" in keys
        assert f"/iso9283/{stage}/overall/AP_p_max_mm" in keys
    assert ">ISO 9283 pose accuracy and repeatability<" in text
    for label in ("std error", "95 % low", "95 % high"):
        assert f"<th>{label}</th>" in text
    cols = {c for _, c, _, _ in page.csv_cells}
    assert {"std_error", "ci95_low", "ci95_high"} <= cols
    assert "<script>alert" not in text and "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; data.csv" in text
    assert "</script> &" not in text.split('id="results">', 1)[1].split("</script>")[0]


def test_experiment_report(exp_dir):
    html_path = exp_dir / "report.html"
    text = html_path.read_text()
    res = json.loads((exp_dir / "results.json").read_text())
    page = _parse(html_path)
    _assert_self_contained(page, text)
    _assert_numbers_equal_results(page.keyed, res)
    keys = {k for k, _, _ in page.keyed}
    assert {"/summary/nominal_rmse_mm", "/summary/full_rmse_mm", "/summary/learned_helps", "/seed", "/time_s",
            "/config/lr", "/config/models/1"} <= keys
    assert [i["alt"] for i in page.imgs] == ["boxplot random", "loss curves"]  # file stems in words
    # the seed paper named in words (a clone has no seed files), method names as people write them
    assert "<h2>The RobotCali MRBMO + GNN paper on RobotCali (held-out RMSE, mm)</h2>" in text
    assert '<td class="num">0.827</td>' in text and "<td>GP &lt;b&gt;</td>" in text
    assert "Experiment report: demo: two-stage calibration &lt;test&gt;" in text


def test_delta_calibration_report(tmp_path):
    """A Delta folder (results.json with a "table", no parameters.csv or residuals.csv) still reports."""
    from robocal.calibrate import run_delta_calibration, simulate_delta_dataset

    info = simulate_delta_dataset(n=60, out_dir=tmp_path / "sim", seed=1)
    out = tmp_path / "cal"
    run_delta_calibration(info["data"], out=out, seed=0)
    html_path = write_report(out)
    res = json.loads((out / "results.json").read_text())
    page = _parse(html_path)
    _assert_self_contained(page, html_path.read_text())
    _assert_numbers_equal_results(page.keyed, res)
    keys = {k for k, _, _ in page.keyed}
    assert {f"/table/{i}/{m}" for i in range(2) for m in ("rmse", "std", "max", "mean")} <= keys
    assert {f"/free/{i}" for i in range(len(res["free"]))} <= keys
    assert [i["alt"] for i in page.imgs] == ["held-out error per test point"]
    assert "no residuals.csv" in html_path.read_text()


def test_markdown_to_html():
    out = markdown_to_html("# T <1>\n\n| a | b |\n|:---|---:|\n| 1.5 | x & y |\n\ntext *it* and **b**\n\n- i1\n- [l](http://x)\n")
    assert "<h2>T &lt;1&gt;</h2>" in out
    assert "<thead><tr><th>a</th><th>b</th></tr></thead>" in out
    assert '<td class="num">1.5</td><td>x &amp; y</td>' in out
    assert "<p>text <em>it</em> and <strong>b</strong></p>" in out
    assert "<ul><li>i1</li><li>l (http://x)</li></ul>" in out and "href" not in out


def test_report_kind_and_cli(cal_dir, exp_dir, tmp_path):
    assert report_kind(cal_dir) == "calibration" and report_kind(exp_dir) == "experiment"
    with pytest.raises(DataError, match="neither a calibration folder"):
        report_kind(tmp_path)
    with pytest.raises(DataError, match="not a folder"):
        write_report(tmp_path / "missing")
    runner = CliRunner()
    out = tmp_path / "sub" / "r.html"
    r = runner.invoke(app, ["report", str(cal_dir), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "calibration report" in r.output and out.is_file()
    assert _parse(out).keyed == _parse(cal_dir / "report.html").keyed
    r = runner.invoke(app, ["report", str(exp_dir)])
    assert r.exit_code == 0 and "experiment report" in r.output
    (tmp_path / "data.csv").write_text("q1\n1\n")
    r = runner.invoke(app, ["report", str(tmp_path)])
    assert r.exit_code == 2 and "neither a calibration folder" in r.output and "data.csv" in r.output


# ---------------------------------------------------------------------- in a real headless Chromium
_BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def _find_chromium() -> str | None:
    env = os.environ.get("ROBOCAL_CHROMIUM")
    if env:
        return env if Path(env).is_file() else shutil.which(env)
    return next((p for p in map(shutil.which, _BROWSERS) if p), None)


_MAX_SHOT = 8000  # px: the screenshot covers the page down to this height

_PROBE = """return (function () {
  const imgs = Array.from(document.images).map(i => ({alt: i.alt, complete: i.complete, w: i.naturalWidth, h: i.naturalHeight}));
  const keyed = Array.from(document.querySelectorAll('[data-key]')).map(e => [e.dataset.key, e.dataset.value, e.textContent]);
  return {imgs: imgs, keyed: keyed, results: document.getElementById('results').textContent,
          ready: document.readyState, height: document.documentElement.scrollHeight};
})();"""


class _WebDriver:
    """Minimal W3C WebDriver client over urllib (chromedriver), so no selenium is needed."""

    def __init__(self, chromedriver: str, chromium: str):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        self.port = s.getsockname()[1]
        s.close()
        self.proc = subprocess.Popen([chromedriver, f"--port={self.port}"], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        self.sid = None
        deadline = time.monotonic() + 20
        while True:
            try:
                if self._call("GET", "/status")["ready"]:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                self.close()
                raise RuntimeError("chromedriver did not start within 20 s")
            time.sleep(0.05)
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome", "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": {"binary": chromium, "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                                                                "--window-size=1200,3000", "--hide-scrollbars"]}}}}
        self.sid = self._call("POST", "/session", caps, timeout=90)["sessionId"]
        self.session("POST", "/timeouts", {"script": 60000, "pageLoad": 60000})

    def _call(self, method, path, body=None, timeout=90):
        req = urllib.request.Request(f"http://127.0.0.1:{self.port}{path}", method=method,
                                     data=None if body is None else json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=timeout) as r:
                return json.loads(r.read())["value"]
        except urllib.error.HTTPError as exc:  # the driver's error object says what went wrong
            raise RuntimeError(f"chromedriver {method} {path}: {exc.code} {exc.read()[:1500]!r}") from None

    def session(self, method, path, body=None):
        return self._call(method, f"/session/{self.sid}{path}", body)

    def close(self):
        try:
            if self.sid:
                self._call("DELETE", f"/session/{self.sid}")
        except OSError:
            pass
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _render_webdriver(chromium: str, html_path: Path):
    """(probe dict, console log entries, screenshot PNG bytes) via chromedriver."""
    driver = shutil.which("chromedriver")
    if driver is None:
        pytest.skip(f"chromium found at {chromium} but no chromedriver (Debian: apt-get install chromium-driver)")
    wd = _WebDriver(driver, chromium)
    try:
        url = html_path.resolve().as_uri()
        wd.session("POST", "/url", {"url": url})
        ready = ("return document.URL === arguments[0] && document.readyState === 'complete' "
                 "&& document.getElementById('results') !== null;")
        deadline = time.monotonic() + 60
        while not wd.session("POST", "/execute/sync", {"script": ready, "args": [url]}):
            assert time.monotonic() < deadline, f"{url} did not finish loading within 60 s"
            time.sleep(0.1)
        probe = wd.session("POST", "/execute/sync", {"script": _PROBE, "args": []})
        logs = wd.session("POST", "/se/log", {"type": "browser"})
        # the whole page in one screenshot: the window as tall as the document
        wd.session("POST", "/window/rect", {"width": 1200, "height": min(int(probe["height"]) + 200, _MAX_SHOT)})
        png = base64.b64decode(wd.session("GET", "/screenshot"))
    finally:
        wd.close()
    return probe, logs, png


def _render_cli(chromium: str, html_path: Path, tmp_path: Path):
    """The same through the chromium command line: --dump-dom of a copy with the probe appended
    (it writes its result into the DOM), console messages from --enable-logging, --screenshot."""
    body = _PROBE.replace("return (function", "(function").rstrip(";")
    probe_js = ("<script>window.addEventListener('load', function () { const r = " + body + ";"
                " const p = document.createElement('pre'); p.id = 'probe-out'; p.textContent = JSON.stringify(r);"
                " document.body.appendChild(p); });</script>")
    tmp_path.mkdir(parents=True, exist_ok=True)
    copy = tmp_path / "probe.html"
    copy.write_text(html_path.read_text(encoding="utf-8").replace("</body>", probe_js + "</body>"), encoding="utf-8")
    flags = ["--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,3000", "--hide-scrollbars",
             f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([chromium, *flags, "--virtual-time-budget=5000", "--enable-logging=stderr", "--v=0",
                          "--dump-dom", copy.as_uri()], capture_output=True, text=True, timeout=60)
    marker = '<pre id="probe-out">'
    assert marker in dom.stdout, dom.stderr[-2000:]
    import html as _html

    probe = json.loads(_html.unescape(dom.stdout.split(marker, 1)[1].split("</pre>", 1)[0]))
    logs = [{"level": "CONSOLE", "message": ln} for ln in dom.stderr.splitlines()
            if ":CONSOLE" in ln or "Uncaught" in ln]
    shot = tmp_path / "shot.png"
    full = [f if not f.startswith("--window-size") else f"--window-size=1200,{min(int(probe['height']) + 200, _MAX_SHOT)}"
            for f in flags]  # the whole page in one screenshot
    subprocess.run([chromium, *full, f"--screenshot={shot}", html_path.resolve().as_uri()], capture_output=True,
                   timeout=60)
    return probe, logs, shot.read_bytes()


def _assert_not_blank(png: bytes) -> None:
    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert im.shape[0] >= 1000 and im.shape[1] >= 1000
    packed = (im[..., 0].astype(np.int32) << 16) | (im[..., 1].astype(np.int32) << 8) | im[..., 2]
    colours = np.unique(packed[::3, ::3])
    inked = np.mean(np.any(im < 240, axis=-1))
    # matplotlib's first colour (tab:blue, every figure's first line, bars or boxes) is painted: figures show
    figure_blue = np.mean(np.all(np.abs(im.astype(int) - (31, 119, 180)) <= 12, axis=-1))
    if os.environ.get("ROBOCAL_REPORT_SHOTS"):  # keep the screenshots to look at
        Path(os.environ["ROBOCAL_REPORT_SHOTS"], f"shot_{time.monotonic_ns()}.png").write_bytes(png)
    assert len(colours) > 100, len(colours)
    assert inked > 0.01, inked
    assert figure_blue > 1e-4, figure_blue


@pytest.fixture(scope="module")
def chromium() -> str:
    """Path of a Chromium binary: $ROBOCAL_CHROMIUM, else the first of _BROWSERS on PATH; skips without one."""
    path = _find_chromium()
    if path is None:
        pytest.skip(f"no Chromium found (looked for {', '.join(_BROWSERS)} on PATH and $ROBOCAL_CHROMIUM); "
                    "Debian: apt-get install chromium chromium-driver")
    return path


@pytest.mark.parametrize("how", ["webdriver", "command-line"])
def test_reports_render_in_headless_chromium(chromium, how, cal_dir_extended, exp_dir, tmp_path):
    """Both reports open without console errors, every image loads, the screenshot is not blank, and the
    numbers the browser sees equal results.json."""
    for folder in (cal_dir_extended, exp_dir):
        html_path = folder / "report.html"
        if how == "webdriver":
            probe, logs, png = _render_webdriver(chromium, html_path)
        else:
            probe, logs, png = _render_cli(chromium, html_path, tmp_path / folder.parent.name)
        assert probe["ready"] == "complete"
        assert logs == [], logs  # no console errors (nor any console output at all)
        n_img = len(_parse(html_path).imgs)
        assert len(probe["imgs"]) == n_img >= 2
        for img in probe["imgs"]:
            assert img["complete"] and img["w"] > 100 and img["h"] > 100, img
        res = json.loads((folder / "results.json").read_text())
        assert json.loads(probe["results"]) == res
        assert len(probe["keyed"]) == len(_parse(html_path).keyed)
        _assert_numbers_equal_results([tuple(k) for k in probe["keyed"]], res)
        _assert_not_blank(png)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory) -> Path:
    """The demo's own output folder and report: `robocal demo` (experiments.irb120_mrbmo_gnn.demo + write_report),
    at the quick size; with ROBOCAL_DEMO_DIR set, a folder `make demo` wrote (full size) instead."""
    import os

    from robocal.experiments.irb120_mrbmo_gnn import Config as Irb120Config, demo
    from robocal.report import write_report

    given = os.environ.get("ROBOCAL_DEMO_DIR")
    if given:
        return Path(given)
    d = tmp_path_factory.mktemp("htmlrep_demo") / "demo"
    demo(Irb120Config.quick(0), d)
    write_report(d)
    return d


def test_demo_report_renders_in_headless_chromium(chromium, demo_dir, tmp_path):
    """The report of the demo's own run opens without console errors, its figures load, the page is not blank
    and the numbers the browser sees equal the demo's results.json."""
    html_path = demo_dir / "report.html"
    probe, logs, png = _render_webdriver(chromium, html_path)
    assert probe["ready"] == "complete"
    assert logs == [], logs
    n_img = len(_parse(html_path).imgs)
    assert len(probe["imgs"]) == n_img >= 2
    for img in probe["imgs"]:
        assert img["complete"] and img["w"] > 100 and img["h"] > 100, img
    res = json.loads((demo_dir / "results.json").read_text())
    assert json.loads(probe["results"]) == res and "demo_rows" in res
    assert len(probe["keyed"]) == len(_parse(html_path).keyed) > 0
    _assert_numbers_equal_results([tuple(k) for k in probe["keyed"]], res)
    _assert_not_blank(png)
