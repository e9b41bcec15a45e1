"""robocal.parallel without a cluster: exact result codec, task store, seeds, serial sweeps that resume."""

import json

import numpy as np
import pytest

from robocal.errors import DataError, DuplicateNameError
from robocal.parallel import (SerialExecutor, Task, TaskError, TaskStore, UnsupportedResultError, fingerprint,
                              make_executor, parse_seeds, run_tasks, sweep_store, task_seed)
from robocal.parallel import codec

CALLS = []


def _square(x, seed):
    CALLS.append(x)
    return {"x": x, "y": np.random.default_rng(seed).normal(size=3) * x, "t": (x, float(x) / 3)}


def _fails(x):
    raise ValueError(f"bad input {x}")


def test_codec_round_trip_is_exact_and_keeps_types():
    obj = {"a": (1, 2.5, np.float32(3.1), np.int64(7), np.bool_(True)), 3: np.arange(6.0).reshape(2, 3).T,
           "nan": float("nan"), "inf": -float("inf"), "s": np.array(["ok", "no valid"]), "e": np.zeros((0, 3)),
           "nested": [{"k": [None, "x"]}], "f32": np.linspace(0, 1, 7, dtype=np.float32), "third": 1 / 3}
    back = codec.loads(codec.dumps(obj))
    assert codec.dumps(back) == codec.dumps(obj)
    assert isinstance(back["a"], tuple) and type(back["a"][2]) is np.float32 and back["a"][2] == np.float32(3.1)
    assert 3 in back and back[3].dtype == np.float64 and np.array_equal(back[3], obj[3])
    assert back["third"] == 1 / 3 and np.isnan(back["nan"]) and back["inf"] == -np.inf
    assert back["s"].tolist() == ["ok", "no valid"] and back["e"].shape == (0, 3)
    assert back["f32"].tobytes() == obj["f32"].tobytes()


def test_codec_refuses_objects_and_names_where():
    with pytest.raises(UnsupportedResultError, match=r"result\['net'\] has type object"):
        codec.dumps({"net": object()})
    with pytest.raises(UnsupportedResultError, match="dtype object"):
        codec.dumps(np.array([{}, 1], dtype=object))


def test_task_seed_is_fixed_by_key_and_config_seed():
    assert task_seed(0, "case=1") == task_seed(0, "case=1")
    assert len({task_seed(0, f"case={i}") for i in range(50)}) == 50
    assert task_seed(0, "case=1") != task_seed(1, "case=1")
    assert task_seed(0, "a") == 361842186  # SHA-256: the same on every machine and Python
    assert 0 <= task_seed(5, "x") < 2**31 - 1


def test_parse_seeds():
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7] and parse_seeds("5") == [5] and parse_seeds([2, 1]) == [2, 1]
    for bad, msg in (("a-b", "not a seed"), ("5-2", "backwards"), ("1,1", "more than once"), ("", "no seed")):
        with pytest.raises(DataError, match=msg):
            parse_seeds(bad)


def test_store_is_keyed_atomic_and_skips_damaged_files(tmp_path):
    st = TaskStore(tmp_path / "t")
    assert st.get("k") is None and "k" not in st and len(st) == 0
    st.put("case=1/lm", codec.dumps({"v": np.arange(3)}))
    assert "case=1/lm" in st and list(st.keys()) == ["case=1/lm"]
    assert np.array_equal(st.get("case=1/lm")["v"], np.arange(3))
    assert not list(st.folder.glob(".*.tmp"))  # no temp file left behind
    doc = json.loads(st.path("case=1/lm").read_text())
    assert doc["key"] == "case=1/lm" and doc["format"] == 1
    st.path("case=1/lm").write_text("{ truncated")
    with pytest.warns(UserWarning, match="cannot be read"):
        assert st.get("case=1/lm") is None
    assert st.clear() == 1 and len(st) == 0


def test_sweep_store_depends_on_the_configuration(tmp_path):
    a = sweep_store(tmp_path, "exp", {"n": 1})
    b = sweep_store(tmp_path, "exp", {"n": 2})
    assert a.folder != b.folder and a.folder.parent == tmp_path / "tasks"
    assert sweep_store(tmp_path, "exp", {"n": 1}).folder == a.folder
    assert json.loads((a.folder / "sweep.json").read_text())["fingerprint"] == fingerprint({"name": "exp",
                                                                                           "config": {"n": 1}})


def test_run_tasks_resumes_only_missing_tasks(tmp_path):
    tasks = [Task(f"x={i}", _square, (i, task_seed(0, f"x={i}"))) for i in range(6)]
    CALLS.clear()
    ref = run_tasks(tasks)
    assert CALLS == list(range(6)) and ref[2]["t"] == (2, 2 / 3)
    st = TaskStore(tmp_path / "s")
    run_tasks(tasks[:4], store=st)  # an "interrupted" sweep: 4 of 6 done
    CALLS.clear()
    st2 = TaskStore(tmp_path / "s")
    seen = []
    got = run_tasks(tasks, store=st2, on_result=lambda t, r: seen.append(t.key))
    assert CALLS == [4, 5] and (st2.reused, st2.computed) == (4, 2)
    assert seen == [f"x={i}" for i in range(6)]
    assert [codec.dumps(r) for r in got] == [codec.dumps(r) for r in ref]


def test_task_errors_name_the_task_and_keep_finished_ones(tmp_path):
    st = TaskStore(tmp_path / "s")
    tasks = [Task("ok", _square, (1, 0)), Task("case=7", _fails, (7,)), Task("later", _square, (2, 0))]
    with pytest.raises(TaskError, match=r"task 'case=7' failed: ValueError: bad input 7") as e:
        run_tasks(tasks, store=st)
    assert isinstance(e.value.original, ValueError) and e.value.key == "case=7"
    assert list(st.keys()) == ["ok"]
    with pytest.raises(DuplicateNameError, match="share the key 'ok'"):
        run_tasks([Task("ok", _square, (1, 0))] * 2)
    with pytest.raises(TaskError, match="task 'k' failed: UnsupportedResultError: result has type object"):
        SerialExecutor().run([("k", object, (), {}, 1)], lambda i, p: None)


def test_make_executor_choices():
    assert make_executor().kind == "serial" and make_executor(0).kind == "serial"
    with pytest.raises(Exception, match="not both"):
        make_executor(2, "tcp://127.0.0.1:1")
