"""One run per output folder (robocal.report.outdir): refused or cleared, never mixed; the report reads only
the files the folder's run wrote."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from robocal.cli import app
from robocal.errors import OutputPathError
from robocal.report import MANIFEST_NAME, prepare_output_dir, read_manifest, run_files, written_by_run

runner = CliRunner()
ENV = {"COLUMNS": "200"}


# ---------------------------------------------------------------------- the module
def test_a_run_records_what_it_wrote_and_a_second_run_is_refused(tmp_path):
    out = tmp_path / "o"
    run = prepare_output_dir(out, "calibrate")
    assert read_manifest(out)["status"] == "running" and run_files(out) == set()
    (out / "results.json").write_text("{}")
    (out / "held_out.csv").write_text("a\n")
    (out / "tasks").mkdir()
    (out / "tasks" / "t1.json").write_text("{}")
    run.finish()
    m = read_manifest(out)
    assert m["status"] == "complete" and m["command"] == "calibrate"
    assert m["files"] == ["held_out.csv", "results.json", "tasks/"]
    assert written_by_run(out, "held_out.csv") and written_by_run(out, "tasks/t1.json")
    with pytest.raises(OutputPathError) as e:
        prepare_output_dir(out, "calibrate")
    msg = str(e.value)
    assert str(out) in msg and "--overwrite" in msg and "held_out.csv" in msg and "`robocal calibrate`" in msg
    assert (out / "held_out.csv").is_file()  # refused before anything was touched


def test_overwrite_removes_only_the_earlier_runs_files(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "mine").mkdir()
    (out / "mine" / "a.txt").write_text("mine")
    run = prepare_output_dir(out, "simulate")
    (out / "data.csv").write_text("q1\n1\n")
    (out / "sub").mkdir()
    (out / "mine" / "b.txt").write_text("written into a foreign folder")  # never makes the folder robocal's
    run.finish()
    assert run_files(out) == {"data.csv", "sub"}
    run2 = prepare_output_dir(out, "calibrate", overwrite=True)
    assert sorted(run2.removed) == ["data.csv", "sub/"]
    assert not (out / "data.csv").exists() and not (out / "sub").exists()
    assert (out / "notes.txt").read_text() == "mine" and (out / "mine" / "a.txt").is_file()
    assert written_by_run(out, "notes.txt") is False  # not this run's: a report never reads it


def test_folder_without_manifest_is_judged_by_robocals_output_names(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "my_data.csv").write_text("x\n")
    prepare_output_dir(out, "calibrate").abort()  # foreign files only: fine; nothing written: no manifest left
    assert not (out / MANIFEST_NAME).exists()
    (out / "held_out.csv").write_text("old\n")
    (out / "results.json").write_text("{}")
    with pytest.raises(OutputPathError, match="--overwrite"):
        prepare_output_dir(out, "calibrate")
    run = prepare_output_dir(out, "calibrate", overwrite=True)
    assert sorted(run.removed) == ["held_out.csv", "results.json"] and (out / "my_data.csv").is_file()


def test_an_input_inside_the_folder_is_kept_and_not_counted(tmp_path):
    out = tmp_path / "o"
    run = prepare_output_dir(out, "simulate")
    (out / "data.csv").write_text("q1\n1\n")
    run.finish()
    run = prepare_output_dir(out, "calibrate", keep=[out / "data.csv"])  # only its input: no other run's file
    (out / "results.json").write_text("{}")
    run.finish()
    assert run_files(out) == {"results.json"} and (out / "data.csv").is_file()
    prepare_output_dir(out, "calibrate", overwrite=True, keep=[out / "data.csv"])
    assert (out / "data.csv").is_file() and not (out / "results.json").exists()


def test_a_rerun_of_a_resuming_command_keeps_its_store(tmp_path):
    out = tmp_path / "o"
    run = prepare_output_dir(out, "reproduce delta", resume_keep=("*/",))
    (out / "tasks").mkdir()
    (out / "results.json").write_text("{}")
    run.abort()  # interrupted
    assert read_manifest(out)["status"] == "incomplete"
    run = prepare_output_dir(out, "reproduce delta", resume_keep=("*/",))
    assert run.resumed and run.removed == ["results.json"] and (out / "tasks").is_dir()
    run.finish()
    assert run_files(out) == {"tasks"}
    with pytest.raises(OutputPathError, match="reproduce delta"):  # another command is another run
        prepare_output_dir(out, "reproduce g3zi", resume_keep=("*/",))
    prepare_output_dir(out, "reproduce delta", overwrite=True, resume_keep=("*/",))  # --overwrite: a fresh start
    assert not (out / "tasks").exists()


def test_a_rerun_continues_only_with_the_same_resume_options(tmp_path):
    out = tmp_path / "o"
    kw = dict(resume_keep=("*.db",), resume_match=("tune",))
    run = prepare_output_dir(out, "compensate fit", options={"tune": "optuna", "tune_budget": 3}, **kw)
    (out / "study.db").write_text("")
    (out / "fit.json").write_text("{}")
    run.finish()
    run = prepare_output_dir(out, "compensate fit", options={"tune": "optuna", "tune_budget": 5}, **kw)
    assert run.resumed and run.removed == ["fit.json"] and (out / "study.db").is_file()
    run.finish()
    with pytest.raises(OutputPathError, match="study.db"):  # no search this time: another run
        prepare_output_dir(out, "compensate fit", options={"tune": None}, **kw)


def test_a_hand_edited_manifest_cannot_remove_anything_outside(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (tmp_path / "precious.txt").write_text("keep")
    (out / MANIFEST_NAME).write_text(json.dumps({"format": "robocal.run", "version": 1, "command": "x",
                                                 "status": "complete", "files": ["../precious.txt", "/etc", "."]}))
    prepare_output_dir(out, "calibrate", overwrite=True)
    assert (tmp_path / "precious.txt").read_text() == "keep"


def test_a_failed_start_leaves_no_manifest_behind(tmp_path):
    out = tmp_path / "o"
    run = prepare_output_dir(out, "calibrate")
    run.abort()
    assert list(out.iterdir()) == []


# ---------------------------------------------------------------------- the CLI: IRB 120, then UR10 --split none
@pytest.fixture(scope="module")
def twin_data(tmp_path_factory):
    """Small quick twins: IRB 120 positions and UR10 poses, 60 samples each (`robocal simulate`)."""
    d = tmp_path_factory.mktemp("outdir_data")
    for robot, meas in (("abb_irb120", "position"), ("ur10", "pose")):
        r = runner.invoke(app, ["simulate", "--robot", robot, "--measurement", meas, "--n", "60", "--out",
                                str(d / robot)], env=ENV)
        assert r.exit_code == 0, r.output
    return d


def _report_text(path: Path) -> str:
    """The report's words: figures, embedded JSON and tags left out."""
    t = path.read_text()
    t = re.sub(r'src="data:[^"]*"', "", t)
    t = re.sub(r"<script[^>]*>.*?</script>", "", t, flags=re.S)
    return re.sub(r"<[^>]+>", " ", t)


def test_stale_folder_is_refused_or_cleared_never_mixed(twin_data, tmp_path):
    out = tmp_path / "o"
    r = runner.invoke(app, ["calibrate", str(twin_data / "abb_irb120" / "data.csv"), "--measurement", "position",
                            "--out", str(out)], env=ENV)
    assert r.exit_code == 0, r.output
    assert (out / "held_out.csv").is_file() and (out / "dh_calibrated.csv").is_file()
    first = (out / "results.json").read_text()
    (out / "my_notes.txt").write_text("the user's own file")
    ur10 = ["calibrate", str(twin_data / "ur10" / "data.csv"), "--robot", "ur10", "--measurement", "pose",
            "--split", "none", "--out", str(out)]
    r = runner.invoke(app, ur10, env=ENV)
    assert r.exit_code == 2, r.output
    assert str(out) in r.output and "--overwrite" in r.output and "Traceback" not in r.output
    assert (out / "results.json").read_text() == first  # refused before any work

    r = runner.invoke(app, [*ur10, "--overwrite"], env=ENV)
    assert r.exit_code == 0, r.output
    assert not (out / "held_out.csv").exists() and not (out / "dh_calibrated.csv").exists()
    assert (out / "my_notes.txt").read_text() == "the user's own file"  # a foreign file survives --overwrite
    res = json.loads((out / "results.json").read_text())
    assert res["split"].startswith("none") and res["config"]["robot"] == "ur10"
    m = read_manifest(out)
    assert m["command"] == "calibrate" and m["status"] == "complete" and m["options"]["overwrite"] is True
    on_disk = {p.name for p in out.iterdir() if p.name not in (MANIFEST_NAME, "my_notes.txt")}
    assert set(m["files"]) == on_disk == {"calibration.json", "parameters.csv", "residuals.csv", "point_errors.png",
                                         "results.json", "report.html", "stages.json"}
    text = _report_text(out / "report.html")
    assert "held_out.csv" not in text and "held-out points" not in text and "held-out error" not in text
    assert "my_notes.txt" not in text  # the folder's file list is the run's


def test_report_never_reads_a_file_the_run_did_not_write(twin_data, tmp_path):
    """A held_out.csv put into a split-none folder after its run (from another folder, say) is ignored by
    `robocal report`, as by the report written with the run."""
    src, out = tmp_path / "src", tmp_path / "o"
    base = ["calibrate", str(twin_data / "abb_irb120" / "data.csv"), "--measurement", "position"]
    assert runner.invoke(app, [*base, "--out", str(src)], env=ENV).exit_code == 0
    assert runner.invoke(app, [*base, "--split", "none", "--out", str(out)], env=ENV).exit_code == 0
    (out / "held_out.csv").write_bytes((src / "held_out.csv").read_bytes())
    r = runner.invoke(app, ["report", str(out)], env=ENV)
    assert r.exit_code == 0, r.output
    text = _report_text(out / "report.html")
    assert "held_out.csv" not in text and "held-out points" not in text
    assert "report.html" in run_files(out)


def test_report_of_a_library_run_ignores_files_its_results_do_not_name(twin_data, tmp_path):
    """No manifest (run_calibration from Python): results.json's "files" is the record."""
    from robocal.calibrate.runner import run_calibration
    from robocal.report import write_report

    out = tmp_path / "lib"
    data = twin_data / "abb_irb120" / "data.csv"
    run_calibration(data, measurement="position", out=out)  # writes held_out.csv
    run_calibration(data, measurement="position", split="none", out=out)  # the held_out.csv stays behind
    assert (out / "held_out.csv").is_file() and not (out / MANIFEST_NAME).exists()
    write_report(out)
    text = _report_text(out / "report.html")
    assert "held-out points" not in text and "held_out.csv" not in text
