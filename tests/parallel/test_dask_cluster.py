"""Serial and a 2-worker Dask local cluster give the same results.json; a killed worker loses nothing.

One local cluster (2 worker processes, one thread each) serves the whole module.
"""

import os
import signal
import time

import pytest

pytest.importorskip("distributed")

from _compare import results_text  # noqa: E402

from robocal.experiments import delta_psoga_bp, irb120_geometric  # noqa: E402
from robocal.experiments.base import get_experiment, run_seeds  # noqa: E402
from robocal.parallel import DaskExecutor, Task, TaskError, TaskStore, run_tasks, sweep_store  # noqa: E402

#: a small Delta configuration that still has several tasks of each kind (swarms, hidden widths, Rastrigin)
DELTA_SMALL = delta_psoga_bp.Config(n_points=10, n_network_points=100, max_iter=15, pop_size=10,
                                    hidden_candidates=(8, 9), max_epochs=50, rastrigin_dims=(2,), rastrigin_runs=2,
                                    rastrigin_iter=5, n_table_points=10, budget_sweep_iters=(3, 5))


#: irb120-geometric, quick size with 3 protocol methods and 2 grouped folds: 13 fits
GEO_SMALL = irb120_geometric.Config.quick(0).replace(methods=("pso", "mrbmo", "lm"), grouped_splits=2)
N_GEO_FITS = 2 * 3 + 2 + 1 + 2 * 2


@pytest.fixture(scope="module")
def cluster():
    ex = DaskExecutor(workers=2)
    assert ex.kind == "local" and ex.n_workers == 2
    yield ex
    ex.close()


@pytest.fixture(scope="module")
def geometric_serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("geo_serial")
    irb120_geometric.run(GEO_SMALL, out)
    return out


def _bad(x):
    raise ValueError(f"case {x} has no data")


def _ok(x):
    return x * 2


def test_irb120_geometric_serial_equals_two_workers(cluster, geometric_serial, tmp_path):
    get_experiment("irb120-geometric").run(GEO_SMALL, tmp_path, executor=cluster)
    assert results_text(tmp_path) == results_text(geometric_serial)


def test_delta_serial_equals_two_workers(cluster, tmp_path):
    delta_psoga_bp.run(DELTA_SMALL, tmp_path / "serial")
    get_experiment("delta").run(DELTA_SMALL, tmp_path / "dask", executor=cluster)
    assert results_text(tmp_path / "dask") == results_text(tmp_path / "serial")


def test_worker_exception_is_reported_with_its_task(cluster):
    tasks = [Task("case=1", _ok, (1,)), Task("case=2", _bad, (2,))]
    with pytest.raises(TaskError, match=r"task 'case=2' failed: ValueError: case 2 has no data") as e:
        run_tasks(tasks, executor=cluster)
    assert e.value.key == "case=2" and isinstance(e.value.original, ValueError)
    assert run_tasks([Task("x", _ok, (4,))], executor=cluster) == [8]  # the cluster is still usable


def test_killed_worker_mid_sweep_loses_and_duplicates_nothing(cluster, geometric_serial, tmp_path):
    cfg = GEO_SMALL
    before = cluster.worker_pids()
    victim = sorted(before.values())[0]
    lines = []

    def reporter(message):
        lines.append(message)
        if len(lines) == 3:  # mid-sweep: 3 of 13 fits back, the others queued or running
            os.kill(victim, signal.SIGKILL)

    get_experiment("irb120-geometric").run(cfg, tmp_path, executor=cluster, reporter=reporter, resume=True)
    assert results_text(tmp_path) == results_text(geometric_serial)
    store = sweep_store(tmp_path, "irb120-geometric", cfg.to_dict())
    keys = list(store.keys())
    assert len(keys) == len(set(keys)) == N_GEO_FITS  # every fit stored once
    assert len(lines) == len(set(lines)) == N_GEO_FITS  # and reported once
    deadline = time.time() + 60
    while time.time() < deadline and len(cluster.worker_pids()) < 2:
        time.sleep(0.5)
    after = cluster.worker_pids()
    assert victim not in after.values() and len(after) == 2  # Dask replaced the killed worker


def test_seed_sweep_serial_equals_two_workers(cluster, tmp_path):
    exp = get_experiment("delta")
    cfg = DELTA_SMALL.replace(n_points=5, n_network_points=60, hidden_candidates=(8,), max_epochs=20,
                              rastrigin_runs=1, budget_sweep_iters=(3,))
    a = run_seeds(exp, cfg, "0-1", tmp_path / "serial")
    b = run_seeds(exp, cfg, [0, 1], tmp_path / "dask", executor=cluster, resume=True)
    assert a["seeds"] == b["seeds"] == [0, 1]
    for sub in ("", "seed_000", "seed_001"):
        assert results_text(tmp_path / "dask" / sub) == results_text(tmp_path / "serial" / sub)
    assert a["per_seed"]["0"] != a["per_seed"]["1"]  # the seeds differ
    spread = a["spread"]["psoga_mean_reduction_pct"]
    assert spread["n"] == 2 and spread["min"] <= spread["mean"] <= spread["max"]
    st = TaskStore(next((tmp_path / "dask" / "tasks").iterdir()))
    assert sorted(st.keys()) == ["delta/seed=0", "delta/seed=1"]


def test_ampso_generations_on_two_workers_equal_serial(cluster, tmp_path):
    """ErrorCompensator(tune='ampso', tune_tasks=2): each generation's two tasks on the cluster give the search and
    the final model this process gives; the saved model does not keep the executor."""
    import numpy as np

    from robocal.calibrate import ErrorCompensator

    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, (150, 6))
    y = np.sin(q[:, :3]) + 0.1 * q[:, 3:] ** 2
    kw = dict(model="gnn", hidden=(8, 8, 8), epochs=8, tune="ampso", tune_budget=8, tune_tasks=2, seed=5)
    here = ErrorCompensator(**kw).fit(q, y)
    there = ErrorCompensator(**kw, tune_executor=cluster).fit(q, y)
    assert [t["rmse"] for t in there.tuning_["trials"]] == [t["rmse"] for t in here.tuning_["trials"]]
    assert there.hyperparameters_ == here.hyperparameters_
    assert np.array_equal(there.predict(q), here.predict(q))
    path = there.save(tmp_path / "c.pt")
    back = ErrorCompensator.load(path)
    assert back.tune_executor is None and back.tune_tasks == 2
    assert np.array_equal(back.predict(q), here.predict(q))


def test_heavy_load_serial_equals_two_workers(cluster, tmp_path):
    """Seed 004's repeated cases (base-load runs, target-load draws, strategies) as tasks: a 2-worker cluster gives
    the serial results.json; a rerun reads every task back."""
    from robocal.experiments.heavy_ooa_dnn import HeavyLoadConfig

    exp = get_experiment("heavy-load")
    assert exp.parallel
    cfg = HeavyLoadConfig.quick(0).replace(n_train=200, n_test=40, transfer_sizes=(20, 40), transfer_main=20,
                                           n_repeats=2, epochs=60, patience=None, ooa_pop=6, ooa_iter=2,
                                           elm_hidden=(40,), elm_alpha=(1.0,), fine_tune_epochs=30, unfreeze_epoch=10,
                                           strategy_n=20)
    exp.run(cfg, tmp_path / "serial")
    exp.run(cfg, tmp_path / "dask", executor=cluster, resume=True)
    assert results_text(tmp_path / "dask") == results_text(tmp_path / "serial")
    st = TaskStore(next((tmp_path / "dask" / "tasks").iterdir()))
    n_base = 4  # one repeat of each base-load model
    assert len(st) == n_base + 2 * 2 + 2
    stamps = {p: p.stat().st_mtime_ns for p in st.folder.iterdir()}
    exp.run(cfg, tmp_path / "dask", executor=cluster, resume=True)  # everything read back, nothing recomputed
    assert {p: p.stat().st_mtime_ns for p in st.folder.iterdir()} == stamps
    assert results_text(tmp_path / "dask") == results_text(tmp_path / "serial")


def test_irb120_ampso_generations_as_tasks_of_the_sweep(cluster, tmp_path):
    """irb120 with tune_tasks=2: inside the cluster each AMPSO-GNN task submits its generations' parts to the same
    cluster; results.json equals the serial run (the parts one after another in the task)."""
    from robocal.experiments.irb120_mrbmo_gnn import Irb120Config

    exp = get_experiment("irb120")
    cfg = Irb120Config.quick(0).replace(models=("ampso_gnn",), n_cases=1, evaluations=("protocol", "random"),
                                        tune_budget=6, tune_tasks=2)
    exp.run(cfg, tmp_path / "serial")
    exp.run(cfg, tmp_path / "dask", executor=cluster)
    assert results_text(tmp_path / "dask") == results_text(tmp_path / "serial")


def _nested(x):
    from robocal.parallel import inner_executor

    ex = inner_executor()
    return [ex.kind, ex.map(_ok, [(x,), (x + 1,)], keys=[f"inner/{x}/0", f"inner/{x}/1"])]


def test_inner_executor_submits_to_the_same_cluster(cluster):
    from robocal.parallel import inner_executor

    assert inner_executor() is None  # not inside a worker: the caller runs its parts here
    # two tasks, each waiting on two sub-tasks, on two single-thread workers: no deadlock
    res = run_tasks([Task(f"outer/{i}", _nested, (i,)) for i in (1, 5)], executor=cluster)
    assert res == [["worker", [2, 4]], ["worker", [10, 12]]]
