"""optuna_tune on optuna storage: two processes share one SQLite study; an interrupted study resumes."""

import json
import subprocess
import sys
import time

import numpy as np
import optuna
import pytest

from robocal.errors import DataError
from robocal.nn import TrainConfig, optuna_tune
from robocal.nn.tuning import study_storage

_WORKER = """
import json, pathlib, sys, time
import numpy as np
from robocal.nn import TrainConfig, optuna_tune
from robocal.nn.tuning import study_storage
# a barrier: both processes start their trials together (one that imports faster would otherwise finish the
# whole study before the other one joins)
folder = pathlib.Path(sys.argv[4])
(folder / f"ready_{sys.argv[2]}").touch()
t0 = time.time()
while not (folder / "go").exists() and time.time() - t0 < 120:
    time.sleep(0.01)
rng = np.random.default_rng(0)
q = rng.uniform(-1, 1, (120, 3)); y = np.sin(q[:, 0]) + 0.3 * q[:, 1]
r = optuna_tune(q, y, n_trials=int(sys.argv[3]), trials_per_generation=2, depth=(1, 2), width=(2, 6),
                config=TrainConfig(epochs=200, batch_size=None), seed=int(sys.argv[2]), storage=sys.argv[1],
                study_name="shared")
print(json.dumps([t["trial_number"] for t in r.trials if t["here"]]))
"""


def _data():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (120, 3))
    return q, np.sin(q[:, 0]) + 0.3 * q[:, 1]


def test_two_processes_share_one_sqlite_study(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    # the study exists before either process starts: neither loses time retrying a race to create the tables
    # (a process that did could find the study full when it joined; the race itself is retried, see _open_study)
    optuna.create_study(direction="minimize", storage=url, study_name="shared")
    procs = [subprocess.Popen([sys.executable, "-c", _WORKER, url, str(seed), "10", str(tmp_path)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for seed in (1, 2)]
    t0 = time.time()
    while not all((tmp_path / f"ready_{seed}").exists() for seed in (1, 2)) and time.time() - t0 < 240:
        if any(p.poll() is not None for p in procs):
            break
        time.sleep(0.05)
    (tmp_path / "go").touch()
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-2000:]
    mine = [json.loads(o.strip().splitlines()[-1]) for o, _ in outs]
    study = optuna.load_study(study_name="shared", storage=url)
    numbers = sorted(t.number for t in study.get_trials(states=(optuna.trial.TrialState.COMPLETE,)))
    assert sorted(mine[0] + mine[1]) == numbers  # every trial of both processes, each once
    assert len(numbers) >= 10 and mine[0] and mine[1]


def test_another_process_finishing_trials_mid_generation_is_no_error(tmp_path, monkeypatch):
    """The cause of the two-process test's "candidates is empty" under load: the study was counted twice per
    generation (to decide whether to go on, then how many trials to ask), and another process that finished a
    trial between the two reads left zero to ask. Here "another process" adds a finished trial right after the
    count that says one is missing: the generation asks that one, and the study ends with every trial."""
    q, y = _data()
    url = f"sqlite:///{tmp_path / 'study.db'}"
    original = optuna.study.Study.get_trials
    state = {"added": False}

    def get_trials(self, *args, **kwargs):
        found = original(self, *args, **kwargs)
        if not state["added"] and len(found) == 3:
            state["added"] = True
            other = optuna.load_study(study_name="s", storage=url)  # a second handle, as another process has
            dist = {"depth": optuna.distributions.IntDistribution(1, 2),
                    "width": optuna.distributions.IntDistribution(2, 6)}
            other.add_trial(optuna.trial.create_trial(params={"depth": 1, "width": 2}, distributions=dist,
                                                      value=1e6, user_attrs={"seed": 7, "epochs_run": 1}))
        return found

    monkeypatch.setattr(optuna.study.Study, "get_trials", get_trials)
    r = optuna_tune(q, y, n_trials=4, trials_per_generation=3, depth=(1, 2), width=(2, 6),
                    config=TrainConfig(epochs=4, batch_size=None), seed=0, storage=url, study_name="s")
    assert state["added"]
    assert len(r.trials) == 5 and sum(t["here"] for t in r.trials) == 4  # 3, then the 1 still missing
    assert r.best_rmse < 1e6


def test_interrupted_study_resumes_with_only_missing_trials(tmp_path):
    q, y = _data()
    url = study_storage(tmp_path / "out")  # the default: an SQLite file in the output folder
    assert url.startswith("sqlite:///") and url.endswith("study.db")
    kw = dict(trials_per_generation=2, depth=(1, 2), width=(2, 6), config=TrainConfig(epochs=4, batch_size=None),
              seed=0, storage=url, study_name="s")
    first = optuna_tune(q, y, n_trials=4, **kw)  # "interrupted" after 4 of 8 trials
    assert (tmp_path / "out" / "study.db").is_file()
    assert len(first.trials) == 4 and all(t["here"] for t in first.trials)
    again = optuna_tune(q, y, n_trials=8, **kw)
    assert len(again.trials) == 8 and sum(t["here"] for t in again.trials) == 4  # only the 4 missing trained
    assert [t["rmse"] for t in again.trials[:4]] == [t["rmse"] for t in first.trials]
    assert again.best_rmse == min(t["rmse"] for t in again.trials)
    # the best network is there even when an earlier run trained it; it scores what the study recorded
    assert np.isfinite(again.net.predict(q)).all()
    done = optuna_tune(q, y, n_trials=8, **kw)  # a finished study trains nothing more
    assert len(done.trials) == 8 and not any(t["here"] for t in done.trials)
    assert done.best == again.best and done.best_rmse == again.best_rmse


def test_storage_errors_are_clear(tmp_path):
    q, y = _data()
    with pytest.raises(DataError, match="integer seed"):
        optuna_tune(q, y, n_trials=2, storage=f"sqlite:///{tmp_path / 'x.db'}", seed=None)
    with pytest.raises(DataError, match="cannot be used"):
        optuna_tune(q, y, n_trials=2, storage="nosuchdb://nowhere", seed=0)
