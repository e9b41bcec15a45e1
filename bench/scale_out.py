"""Scale-out of `robocal reproduce irb120`: serial against a 2-worker Dask local cluster, and a projection to
100 workers from measured task times and scheduling overhead.

What it measures (every number from this machine, this run):

1. ``irb120`` at the chosen size, serial (tasks timed one by one) and on a
   ``--workers`` local cluster (cluster start timed apart); the ratio
   serial / cluster, and whether the two results.json agree apart from wall
   times (they must).
2. Scheduling overhead per task: ``--overhead-tasks`` no-op tasks through
   :func:`robocal.parallel.run_tasks` on the cluster (wall time per task at
   full pipeline), and the effective overhead of the experiment's own tasks
   (measured cluster time minus the makespan its task times allow, per task).
3. With ``--sample-full``: the task times of the *full-size* sweep, sampled on
   a full-size configuration with one protocol case and the random split
   (12 tasks, about 3 minutes of one core), since a grouped fold trains on as
   many samples as the random split.
4. A projection of the full-size sweep (10 protocol cases, 1 random split,
   5 grouped folds: 16 stage-1 tasks, then 80 (split, model) tasks) on 1, 2,
   16 and 100 workers: each phase scheduled longest-first on W workers, each
   task paying the measured overhead, plus the measured cluster start and the
   client's own time (aggregation, figures).

Sizes: ``--size quick`` (default; ``Irb120Config.quick(0)``: 2 protocol cases,
2 grouped folds, 20 epochs: tasks of 0.1-4 s, dominated by first-use costs),
``--size medium`` (the quick splits with 150 epochs and an AMPSO budget of 8:
tasks of seconds) or ``--size full`` (``Irb120Config()``, about 25-35 minutes
of one core serial: run it on an otherwise idle machine).

Usage: ``python bench/scale_out.py [--size quick|full] [--workers 2] [--sample-full | --sample-from JSON]
[--overhead-tasks 200]``.
Writes ``bench/out/scale_out.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import robocal  # noqa: F401 - first: pins the numerical kernels before NumPy and PyTorch load (robocal.numerics)
import numpy as np

from robocal.experiments import irb120_mrbmo_gnn as exp
from robocal.parallel import DaskExecutor, SerialExecutor, Task, execute, run_tasks, sweep_settings

HERE = Path(__file__).resolve().parent


class TimingExecutor(SerialExecutor):
    """Serial, recording each task's wall time (key -> seconds)."""

    def __init__(self):
        self.times: dict[str, float] = {}

    def run(self, calls, on_done) -> None:
        for i, (key, fn, args, kwargs, threads) in enumerate(calls):
            t = time.perf_counter()
            payload, _ = execute(fn, args, kwargs, threads)
            self.times[key] = time.perf_counter() - t
            on_done(i, payload)


def _timed_execute(fn, args, kwargs, threads, capture):
    t = time.perf_counter()
    payload, warned = execute(fn, args, kwargs, threads, capture)
    return payload, warned, time.perf_counter() - t


class TimedDask(DaskExecutor):
    """The Dask executor, recording each task's run time measured on its worker (key -> seconds)."""

    times: dict

    def run(self, calls, on_done) -> None:
        from distributed import as_completed

        self.times = getattr(self, "times", {})
        futs = {self.client.submit(_timed_execute, fn, args, kwargs, threads, True, pure=False): (i, key)
                for i, (key, fn, args, kwargs, threads) in enumerate(calls)}
        for f in as_completed(list(futs)):
            i, key = futs[f]
            payload, _, dt = f.result()
            self.times[key] = dt
            on_done(i, payload)


def _noop(i: int) -> int:
    return i


def _warm(i: int) -> int:
    """Import what the experiment's tasks import (torch, the calibrators, scikit-learn's GP), once per worker:
    part of the cluster start, not of the sweep."""
    import robocal.calibrate  # noqa: F401
    import robocal.experiments.irb120_mrbmo_gnn  # noqa: F401
    import sklearn.gaussian_process  # noqa: F401

    time.sleep(0.5)  # keep both workers busy so each gets one
    return i


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if not (k == "time_s" or k.endswith("_time_s"))}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _same(a: Path, b: Path) -> bool:
    return _strip(json.loads((a / "results.json").read_text())) == _strip(json.loads((b / "results.json").read_text()))


def _phase(key: str) -> int:
    return 0 if key.endswith("/geometric") else 1


def makespan(durations, workers: int, overhead: float) -> float:
    """Longest-processing-time-first schedule of ``durations`` (s) on ``workers``, each task + ``overhead``."""
    loads = [0.0] * max(1, int(workers))
    heapq.heapify(loads)
    for d in sorted(durations, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + d + overhead)
    return max(loads)


def project(times: dict, workers: int, overhead: float, startup: float, client: float) -> float:
    """Projected wall time: phases in order (stage 1, then the models), plus cluster start and client time."""
    phases = [[t for k, t in times.items() if _phase(k) == p] for p in (0, 1)]
    return startup + client + sum(makespan(ph, workers, overhead) for ph in phases if ph)


def full_size_times(sample: dict, cfg) -> dict:
    """The full-size sweep's task times from a sample of one protocol case and the random split: every protocol
    case like the sampled one, every grouped fold like the random split (same training size)."""
    out = {}
    for key, t in sample.items():
        kind, _, rest = key.split("/", 2)
        if kind == "protocol":
            for i in range(cfg.n_cases):
                out[f"protocol/split={i}/{rest}"] = t
        elif kind == "random":
            out[f"random/split=0/{rest}"] = t
            for i in range(cfg.n_folds):
                out[f"grouped/split={i}/{rest}"] = t
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", choices=("quick", "medium", "full"), default="quick")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sample-full", action="store_true", help="time the full-size tasks on a 2-split sample")
    ap.add_argument("--sample-from", type=Path, default=None,
                    help="take the full-size task times from an earlier run's JSON (its 'full_sample')")
    ap.add_argument("--overhead-tasks", type=int, default=200)
    ap.add_argument("--out", type=Path, default=HERE / "out" / "scale_out.json")
    a = ap.parse_args()

    cfg = {"full": exp.Irb120Config(), "quick": exp.Irb120Config.quick(0),
           "medium": exp.Irb120Config.quick(0).replace(epochs=150, tune_budget=8, batch_size=128)}[a.size]
    tmp = Path(tempfile.mkdtemp(prefix="robocal_scale_out_"))
    rec = {"bench": "scale_out", "size": a.size, "config": cfg.to_dict(), "workers": a.workers,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}}
    print(f"irb120 at {a.size} size: serial ...", file=sys.stderr, flush=True)
    timer = TimingExecutor()
    t = time.perf_counter()
    with sweep_settings(timer):
        exp.run(cfg, tmp / "serial")
    t_serial = time.perf_counter() - t
    task_sum = sum(timer.times.values())
    rec["serial"] = {"wall_s": t_serial, "n_tasks": len(timer.times), "task_sum_s": task_sum,
                     "client_s": t_serial - task_sum, "task_s": timer.times}

    print(f"... {t_serial:.1f} s; {a.workers}-worker local cluster ...", file=sys.stderr, flush=True)
    t = time.perf_counter()
    cluster = TimedDask(workers=a.workers)
    try:
        run_tasks([Task(f"warm/{i}", _warm, (i,)) for i in range(a.workers * 2)], executor=cluster)
        startup = time.perf_counter() - t  # processes started and the libraries imported
        t = time.perf_counter()
        with sweep_settings(cluster):
            exp.run(cfg, tmp / "dask")
        t_dask = time.perf_counter() - t
        n = int(a.overhead_tasks)
        t = time.perf_counter()
        run_tasks([Task(f"noop/{i}", _noop, (i,)) for i in range(n)], executor=cluster)
        noop = (time.perf_counter() - t) / n
    finally:
        cluster.close()
    worker_times = {k: v for k, v in cluster.times.items() if k in timer.times}
    ideal = project(worker_times, a.workers, 0.0, 0.0, t_serial - task_sum)  # with the tasks' times on the workers
    eff = max(0.0, (t_dask - ideal) / (len(timer.times) / a.workers))
    rec["cluster"] = {"startup_s": startup, "wall_s": t_dask, "ratio_serial_over_cluster": t_serial / t_dask,
                      "ratio_including_startup": t_serial / (t_dask + startup),
                      "identical_results": _same(tmp / "serial", tmp / "dask"),
                      "noop_task_s": noop, "effective_overhead_per_task_s": eff,
                      "makespan_model_s": ideal, "worker_task_s": worker_times,
                      "worker_task_sum_s": sum(worker_times.values()),
                      "worker_over_serial_task_time": sum(worker_times.values()) / task_sum}
    overhead = max(noop, eff)

    if a.sample_from is not None:
        full = exp.Irb120Config()
        rec["full_sample"] = json.loads(a.sample_from.read_text())["full_sample"]
        rec["full_sample"]["from"] = str(a.sample_from.name)
        st_times = rec["full_sample"]["task_s"]
        times = full_size_times(st_times, full)
        client = rec["full_sample"]["wall_s"] - sum(st_times.values())
        basis = f"full size, from the 2-split sample in {a.sample_from.name}"
    elif a.sample_full:
        full = exp.Irb120Config()
        sample_cfg = full.replace(n_cases=1, evaluations=("protocol", "random"))
        print("... sampling full-size task times (1 protocol case + the random split) ...", file=sys.stderr, flush=True)
        st = TimingExecutor()
        t = time.perf_counter()
        with sweep_settings(st):
            exp.run(sample_cfg, tmp / "sample")
        rec["full_sample"] = {"config": sample_cfg.to_dict(), "wall_s": time.perf_counter() - t, "task_s": st.times}
        times, client = full_size_times(st.times, full), rec["full_sample"]["wall_s"] - sum(st.times.values())
        basis = "full size, from the 2-split sample"
    else:
        times, client = timer.times, t_serial - task_sum
        basis = f"{a.size} size, measured"
    proj = {}
    for w in (1, 2, 16, 100):
        proj[str(w)] = project(times, w, overhead if w > 1 else 0.0, startup if w > 1 else 0.0, client)
    longest = max(times.values())
    rec["projection"] = {"basis": basis, "n_tasks": len(times), "n_stage1": sum(1 for k in times if _phase(k) == 0),
                         "n_models": sum(1 for k in times if _phase(k) == 1), "task_sum_s": sum(times.values()),
                         "mean_task_s": float(np.mean(list(times.values()))), "longest_task_s": longest,
                         "longest_task": max(times, key=times.get), "overhead_per_task_s": overhead,
                         "startup_s": startup, "client_s": client, "wall_s_by_workers": proj,
                         "speedup_100_over_1": proj["1"] / proj["100"]}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(rec, indent=1) + "\n")

    c = rec["cluster"]
    print(f"\nirb120 ({a.size} size), {rec['serial']['n_tasks']} tasks, {os.cpu_count()} cores")
    print(f"{'':34s} {'wall (s)':>10s}")
    print(f"{'serial':34s} {t_serial:10.1f}")
    print(f"{f'{a.workers}-worker local cluster':34s} {t_dask:10.1f}   ratio serial/cluster {c['ratio_serial_over_cluster']:.2f}"
          f" ({c['ratio_including_startup']:.2f} with the {startup:.1f} s cluster start)")
    print(f"identical results.json (wall times aside): {c['identical_results']}")
    print(f"overhead per task: no-op {noop * 1e3:.1f} ms, effective {eff * 1e3:.1f} ms; task time on the workers "
          f"/ serial: {c['worker_over_serial_task_time']:.2f}")
    p = rec["projection"]
    print(f"\nprojection ({basis}): {p['n_stage1']} stage-1 + {p['n_models']} model tasks, "
          f"sum {p['task_sum_s']:.0f} s, mean {p['mean_task_s']:.1f} s, longest {longest:.1f} s ({p['longest_task']})")
    for w, v in proj.items():
        print(f"  {w:>3s} workers: {v:8.1f} s")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
