"""Hyperparameter search: seed 002's AMPSO and seed 004's Bayesian optimisation.

:func:`ampso_tune` follows seed 002's Algorithm 2: each particle encodes
``(h1, h2, h3, log10 lr, activation, init)``; a particle's fitness is the
held-out RMSE of the network trained with those hyperparameters. The
candidates of one generation train together (:func:`robocal.nn.batched.train_candidates`).

:func:`optuna_tune` follows seed 004: optuna's TPE sampler searches the
number of hidden layers and their (common) width; the best ``top`` trials
are counted by (depth, width) combination (the seed's top-100 frequency
analysis). Trials are asked from optuna in generations that train batched.

Studies on optuna storage: ``optuna_tune(..., storage="sqlite:///study.db")``
(or any database URL optuna accepts, e.g. ``postgresql://user@host/db``) keeps
the study in that database under ``study_name``. Several processes or
machines pointing at one study add trials to it together (give each its own
``seed``), and a study interrupted half-way resumes: ``n_trials`` is then the
number of finished trials the *study* should hold, so a restart trains only
the missing ones. Each trial's training seed comes from the trial's number
(:func:`robocal.parallel.task_seed`), not from the process that ran it.

Readings (stated in every result's ``"reading"``): the learning rate is
encoded as log10 lr (the seed encodes lr itself; a log scale spreads the
particles over the decades that matter); indices are rounded to the nearest
integer; the fitness is RMSE on a held-out tuning split of the data passed
in (the seed uses its test set, which would leak into the reported score;
pass ``x_test``/``y_test`` to reproduce that literally). Seed 004 scores
trials by training-set MSE, which always favours the largest network; here
trials are scored by held-out RMSE.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError, ParameterError
from ..report.progress import progress_bar
from ..validation import check_2d, check_seed
from .batched import Candidate, train_candidates, train_candidates_sequential
from .train import TrainConfig, TrainedNet, as_2d_target

__all__ = ["TuningResult", "AMPSO_BOUNDS", "decode_ampso", "ampso_tune", "optuna_tune", "frequency_table",
           "generation_chunks", "train_generation_chunk",
           "study_storage"]

AMPSO_ACTIVATIONS = ("relu", "leaky_relu", "tanh")  # seed 002: 1 = ReLU, 2 = LeakyReLU, 3 = Tanh
AMPSO_INITS = ("normal", "xavier", "he")  # seed 002: 1 = Normal, 2 = Xavier, 3 = He
#: default search box: h1, h2, h3 (neurons), log10 lr, activation index, init index
AMPSO_BOUNDS = (np.array([4, 4, 4, -4.0, 0.5, 0.5]), np.array([40, 40, 40, -1.5, 3.499, 3.499]))


@dataclass
class TuningResult:
    """Outcome of a hyperparameter search.

    Attributes
    ----------
    best : dict
        Best hyperparameters (``hidden``, ``lr``, ``activation``, ``init``).
    best_rmse : float
        Its held-out RMSE (units of y, mm).
    net : TrainedNet
        The best candidate as trained during the search.
    trials : list of dict
        Every evaluated candidate: hyperparameters, ``rmse``, ``generation``.
    generation_best : list of float
        Best RMSE so far after each generation.
    time_s : float
    method : str
    reading : str
    frequency : list of dict
        (optuna only) top-trial frequency table.
    """

    best: dict
    best_rmse: float
    net: TrainedNet
    trials: list = field(default_factory=list)
    generation_best: list = field(default_factory=list)
    time_s: float = 0.0
    method: str = ""
    reading: str = ""
    frequency: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-able summary (without the network)."""
        return {"method": self.method, "best": self.best, "best_rmse": self.best_rmse, "trials": self.trials,
                "generation_best": self.generation_best, "time_s": self.time_s, "reading": self.reading,
                "frequency": self.frequency}


def decode_ampso(x) -> dict:
    """Decode one AMPSO particle (6,) into hyperparameters.

    Returns
    -------
    dict
        ``hidden`` (3 ints), ``lr`` (float), ``activation``, ``init``.
    """
    x = np.asarray(x, dtype=float)
    if x.shape != (6,):
        raise DataError(f"an AMPSO particle has 6 entries (h1, h2, h3, log10 lr, act, init), got shape {x.shape}.")
    hidden = tuple(int(max(1, round(v))) for v in x[:3])
    act = AMPSO_ACTIVATIONS[int(np.clip(round(x[4]), 1, 3)) - 1]
    init = AMPSO_INITS[int(np.clip(round(x[5]), 1, 3)) - 1]
    return {"hidden": hidden, "lr": float(10.0 ** x[3]), "activation": act, "init": init}


def _tuning_split(x, y, x_test, y_test, test_fraction, rng):
    x = check_2d(x, "X")
    y = as_2d_target(y)
    if len(x) != len(y):
        raise DataError(f"X has {len(x)} rows but y has {len(y)}; pass one target per sample.")
    if x_test is not None:
        return x, y, check_2d(x_test, "X_test", x.shape[1]), as_2d_target(y_test, "y_test")
    if not 0 < test_fraction < 1:
        raise DataError(f"test_fraction must be in (0, 1), got {test_fraction}.")
    n_test = max(1, int(round(len(x) * test_fraction)))
    if len(x) - n_test < 2:
        raise DataError(f"need at least {n_test + 2} samples to tune, got {len(x)}.")
    perm = rng.permutation(len(x))
    te, tr = np.sort(perm[:n_test]), np.sort(perm[n_test:])
    return x[tr], y[tr], x[te], y[te]


def _rmse(net: TrainedNet, x, y) -> float:
    p = net.predict(x)
    v = float(np.sqrt(np.mean((p - y) ** 2)))
    return v if np.isfinite(v) else float("inf")


def generation_chunks(hps: list[dict], n_tasks: int) -> list[list[int]]:
    """Split one generation's candidates into ``n_tasks`` tasks (fewer if there are fewer candidates).

    Candidates are ordered by (depth, widest layer) and cut into contiguous, nearly equal groups, so each
    task's batched stack pads little; within a task they keep their order in the generation. Depends on
    the candidates and ``n_tasks`` only (never on the executor), so a split search gives the same numbers
    in this process and on any cluster.
    """
    k = max(1, min(int(n_tasks), len(hps)))
    order = sorted(range(len(hps)), key=lambda i: (len(hps[i]["hidden"]), max(hps[i]["hidden"]), i))
    return [sorted(int(i) for i in part) for part in np.array_split(np.asarray(order, dtype=int), k)]


def train_generation_chunk(kind: str, cands: list, xtr, ytr, xte, yte, config: dict, batch_seed: int,
                           model_params: dict | None, batched: bool) -> dict:
    """One task of a split generation: train ``cands`` (dicts of ``hidden``, ``lr``, ``activation``,
    ``init``, ``seed``) together, score them on (xte, yte).

    Runs with one torch thread wherever it runs (in this process or on a worker), so the numbers do not
    depend on where. Returns plain data: ``rmse`` (k,), ``epochs_run`` (k,), ``best`` (index of the first
    lowest RMSE) and that network as :meth:`TrainedNet.to_payload`.
    """
    from .train import torch_threads

    with torch_threads(1):
        cs = [Candidate(tuple(int(v) for v in c["hidden"]), lr=float(c["lr"]), activation=c["activation"],
                        init=c["init"], seed=int(c["seed"])) for c in cands]
        fn = train_candidates if batched else train_candidates_sequential
        nets = fn(kind, cs, xtr, ytr, TrainConfig(**config), seed=int(batch_seed), model_params=model_params)
        scores = np.array([_rmse(n, xte, yte) for n in nets], dtype=float)
        best = int(np.argmin(scores))
        return {"rmse": scores, "epochs_run": [int(n.history["n_epochs"]) for n in nets], "best": best,
                "net": nets[best].to_payload()}


class _Evaluator:
    """Trains a generation of candidates (batched or one by one) and scores them; with ``n_tasks`` > 1 the
    generation is split (:func:`generation_chunks`) and the parts run as tasks on ``executor``."""

    def __init__(self, kind, xtr, ytr, xte, yte, config, rng, batched, model_params, n_tasks=1, executor=None):
        self.kind, self.xtr, self.ytr, self.xte, self.yte = kind, xtr, ytr, xte, yte
        self.config, self.rng, self.batched, self.model_params = config, rng, batched, model_params
        self.n_tasks, self.executor = int(n_tasks), executor
        self.trials: list[dict] = []
        self.best_rmse = float("inf")
        self.best: dict | None = None
        self.best_net: TrainedNet | None = None
        self.generation_best: list[float] = []
        self.bar = None  # a robocal.report.progress bar counting trained candidates, or None

    def _train_split(self, hps, seeds):
        """Scores, epochs run and {index: net} of the chunks' best candidates, the chunks run as tasks."""
        from dataclasses import asdict

        parts = generation_chunks(hps, self.n_tasks)
        cfg = asdict(self.config)
        args = [(self.kind, [{**{k: hps[i][k] for k in ("hidden", "lr", "activation", "init")},
                              "hidden": [int(v) for v in hps[i]["hidden"]], "seed": int(seeds[1 + i])} for i in part],
                 self.xtr, self.ytr, self.xte, self.yte, cfg, int(seeds[0]), self.model_params, self.batched)
                for part in parts]
        gen = len(self.generation_best)
        keys = [f"generation={gen}/part={j}" for j in range(len(parts))]
        if self.executor is None:
            outs = [train_generation_chunk(*a) for a in args]
        else:
            outs = self.executor.map(train_generation_chunk, args, keys=keys)
        scores = np.empty(len(hps))
        epochs = [0] * len(hps)
        nets = {}
        for part, out in zip(parts, outs):
            for j, i in enumerate(part):
                scores[i], epochs[i] = float(out["rmse"][j]), int(out["epochs_run"][j])
            nets[part[int(out["best"])]] = out["net"]
        return scores, epochs, nets

    def __call__(self, hps: list[dict], seeds=None, numbers=None) -> np.ndarray:
        """Train and score one generation; ``seeds`` (batch seed, then one per candidate) default to draws
        from the evaluator's generator; ``numbers`` are recorded as the trials' ``trial_number``."""
        if seeds is None:
            seeds = self.rng.integers(0, 2**31 - 1, size=len(hps) + 1)
        if self.n_tasks > 1:
            scores, epochs, payloads = self._train_split(hps, seeds)
            nets = None
        else:
            cands = [Candidate(tuple(h["hidden"]), lr=h["lr"], activation=h["activation"], init=h["init"],
                               seed=int(s)) for h, s in zip(hps, seeds[1:])]
            fn = train_candidates if self.batched else train_candidates_sequential
            nets = fn(self.kind, cands, self.xtr, self.ytr, self.config, seed=int(seeds[0]),
                      model_params=self.model_params)
            scores = np.array([_rmse(n, self.xte, self.yte) for n in nets])
            epochs = [n.history["n_epochs"] for n in nets]
        gen = len(self.generation_best)
        new_best = None
        for j, (h, s) in enumerate(zip(hps, scores)):
            self.trials.append({**{k: (list(v) if isinstance(v, tuple) else v) for k, v in h.items()},
                                "rmse": float(s), "generation": gen, "epochs_run": epochs[j],
                                **({} if numbers is None else {"trial_number": int(numbers[j])})})
            if s < self.best_rmse:
                self.best_rmse, self.best, new_best = float(s), dict(h), j
        if new_best is not None:
            # a split generation returns the net of each part's first best: the generation's first best is one
            self.best_net = nets[new_best] if nets is not None else TrainedNet.from_payload(payloads[new_best])
        self.generation_best.append(self.best_rmse)
        if self.bar is not None:
            self.bar.advance(len(hps))
        return scores


def _check_split(generation_tasks, executor) -> int:
    if isinstance(generation_tasks, bool) or not isinstance(generation_tasks, (int, np.integer)) \
            or int(generation_tasks) < 1:
        raise ParameterError(f"generation_tasks must be an int >= 1 (tasks per generation), got {generation_tasks!r}.")
    if executor is not None and not callable(getattr(executor, "map", None)):
        raise ParameterError(f"executor must be a robocal.parallel executor (with a map method), got "
                             f"{type(executor).__name__}; pass e.g. robocal.parallel.DaskExecutor(workers=2).")
    if executor is not None and int(generation_tasks) == 1:
        raise ParameterError("an executor was given but generation_tasks=1 leaves nothing to distribute; pass "
                             "generation_tasks > 1 (e.g. the number of workers: the results depend on "
                             "generation_tasks, never on the executor).")
    return int(generation_tasks)


def ampso_tune(x, y, *, kind: str = "gnn", pop_size: int = 20, max_iter: int = 10, x_test=None, y_test=None,
               test_fraction: float = 0.2, bounds=None, config: TrainConfig | None = None, target: float = 1e-3,
               seed=None, batched: bool = True, model_params: dict | None = None, progress: bool = False,
               generation_tasks: int = 1, executor=None, **ampso_params) -> TuningResult:
    """Seed 002's AMPSO hyperparameter search (Algorithm 2).

    Parameters
    ----------
    x : array_like, shape (N, n_in)
        Inputs (joint angles, rad).
    y : array_like, shape (N,) or (N, k)
        Targets (residuals, mm).
    kind : str
        Network family trained per particle (``"gnn"`` as in the seed; ``"mlp"`` also batches).
    pop_size, max_iter : int
        Swarm size and AMPSO iterations (the seed stops at 100 iterations).
    x_test, y_test : array_like, optional
        Data the fitness is computed on; default: a ``test_fraction`` split of (x, y).
    bounds : (lb, ub), optional
        Search box over (h1, h2, h3, log10 lr, act, init); default :data:`AMPSO_BOUNDS`.
    config : TrainConfig, optional
        Training settings per candidate (the seed uses 500 epochs).
    target : float
        Stop once the best RMSE is at or below this (the seed's 0.001 mm).
    seed : int, numpy Generator or None
    batched : bool
        Train each generation batched (default) or one candidate after another.
    model_params : dict, optional
        Extra model options (e.g. ``{"root_weight": True}`` for the GNN).
    progress : bool
        Show the swarm's progress bar.
    generation_tasks : int
        Split each generation into this many tasks (:func:`generation_chunks`; each trains its candidates
        batched). The numbers depend on ``generation_tasks`` and never on what runs the tasks; 1 (default)
        trains a generation as one batch, as before.
    executor : robocal.parallel.Executor, optional
        Runs the tasks of a split generation (``DaskExecutor(workers=4)``, or one connected to a cluster);
        anything with ``map(fn, list_of_arg_tuples, keys=...) -> list`` works. None runs them here, one
        after another. Needs ``generation_tasks`` > 1.
    **ampso_params
        AMPSO parameters (``w_max``, ``w_min``, ``c1``, ``c2``, ``m_max``, ``m_min``, ``lam``).

    Returns
    -------
    TuningResult
    """
    from .. import optim

    n_tasks = _check_split(generation_tasks, executor)
    rng = check_seed(seed)
    t0 = time.perf_counter()
    config = (config or TrainConfig()).validate()
    xtr, ytr, xte, yte = _tuning_split(x, y, x_test, y_test, test_fraction, rng)
    lb, ub = (AMPSO_BOUNDS if bounds is None else (np.asarray(bounds[0], float), np.asarray(bounds[1], float)))
    ev = _Evaluator(kind, xtr, ytr, xte, yte, config, rng, batched, model_params, n_tasks, executor)

    def f(X):
        return ev([decode_ampso(row) for row in np.asarray(X)])

    problem = optim.Problem(f, lb, ub, name=f"ampso-{kind}-hyperparameters")
    optim.minimize(problem, "ampso", pop_size=int(pop_size), max_iter=int(max_iter), target=target, seed=rng,
                   progress=progress, **ampso_params)
    reading = ("particles (h1, h2, h3, log10 lr, act 1=ReLU 2=LeakyReLU 3=Tanh, init 1=Normal 2=Xavier 3=He), "
               "rounded; fitness = RMSE on " + ("the given test data" if x_test is not None else
                                                f"a held-out {test_fraction:.0%} tuning split"))
    return TuningResult(best={**ev.best, "hidden": list(ev.best["hidden"])}, best_rmse=ev.best_rmse,
                        net=ev.best_net, trials=ev.trials, generation_best=ev.generation_best,
                        time_s=time.perf_counter() - t0, method="ampso", reading=reading)


def frequency_table(trials: list[dict], top: int = 100) -> list[dict]:
    """Seed 004's analysis: count (depth, width) among the ``top`` best trials.

    Parameters
    ----------
    trials : list of dict
        Each with ``depth``, ``width`` and ``rmse``.
    top : int

    Returns
    -------
    list of dict
        ``{"depth", "width", "count", "share", "best_rmse"}``, most frequent first.
    """
    ok = sorted((t for t in trials if np.isfinite(t["rmse"])), key=lambda t: t["rmse"])[: int(top)]
    counts: dict[tuple, list] = {}
    for t in ok:
        counts.setdefault((int(t["depth"]), int(t["width"])), []).append(float(t["rmse"]))
    rows = [{"depth": d, "width": w, "count": len(v), "share": len(v) / max(1, len(ok)), "best_rmse": min(v)}
            for (d, w), v in counts.items()]
    return sorted(rows, key=lambda r: (-r["count"], r["best_rmse"]))


def optuna_tune(x, y, *, kind: str = "dnn", n_trials: int = 100, trials_per_generation: int = 10,
                depth: tuple[int, int] = (1, 8), width: tuple[int, int] = (4, 64), lr: float = 1e-3,
                activation: str = "relu", init: str = "he", x_test=None, y_test=None, test_fraction: float = 0.2,
                config: TrainConfig | None = None, top: int = 100, seed=None, batched: bool = True,
                model_params: dict | None = None, storage: str | None = None,
                study_name: str = "robocal-optuna-tune", generation_tasks: int = 1, executor=None,
                progress: bool = False) -> TuningResult:
    """Seed 004's Bayesian optimisation (optuna TPE) of depth and width.

    Parameters
    ----------
    x, y : array_like
        Inputs (N, n_in) (poses or joint angles) and targets (N,) or (N, k) (errors, mm).
    kind : str
        ``"dnn"`` / ``"mlp"`` (batched) or any model name (sequential).
    n_trials : int
        Trials (the seed runs 1000). With ``storage``: the finished trials the study should hold; trials
        already in it (another process's, or an interrupted run's) count, so only the missing ones are trained.
    trials_per_generation : int
        Trials asked from optuna at once and trained together.
    depth, width : (int, int)
        Inclusive ranges of hidden layers and neurons per layer.
    lr, activation, init
        Fixed training settings for every trial.
    top : int
        Trials entering the frequency analysis (the seed's top 100).
    seed : int, numpy Generator or None
        Seeds optuna's sampler and the training. With ``storage`` it must be an int; processes sharing a
        study should each have their own.
    storage : str, optional
        An optuna storage URL: ``"sqlite:///study.db"`` (a file; the CLI's default is one in the output
        folder) or a database URL such as ``"postgresql://user:password@host/db"`` for several machines.
        None: an in-memory study (one process, as before).
    study_name : str
        The study's name in ``storage`` (created if missing, joined if it exists).
    generation_tasks, executor
        Split each generation of ``trials_per_generation`` trials into tasks run on ``executor``, as in
        :func:`ampso_tune`.
    progress : bool
        Show a progress bar of the trials on a terminal (:mod:`robocal.report.progress`).

    Returns
    -------
    TuningResult
        ``best`` is the single best trial; ``frequency`` holds
        :func:`frequency_table` of the trials, whose first row is the most
        frequent (depth, width) combination among the ``top`` best. With ``storage``, ``trials`` and
        ``frequency`` cover every finished trial of the study (each with its ``trial_number``), ``best`` is
        the study's best and ``net`` its network (retrained from the trial's seed when another process or an
        earlier run trained it).
    """
    import optuna

    n_tasks = _check_split(generation_tasks, executor)
    if storage is not None:
        return _optuna_tune_stored(x, y, kind=kind, n_trials=n_trials, trials_per_generation=trials_per_generation,
                                   depth=depth, width=width, lr=lr, activation=activation, init=init,
                                   x_test=x_test, y_test=y_test, test_fraction=test_fraction, config=config,
                                   top=top, seed=seed, batched=batched, model_params=model_params,
                                   storage=storage, study_name=study_name, n_tasks=n_tasks, executor=executor,
                                   progress=progress)
    rng = check_seed(seed)
    t0 = time.perf_counter()
    config = (config or TrainConfig()).validate()
    if int(n_trials) < 1 or int(trials_per_generation) < 1:
        raise DataError("n_trials and trials_per_generation must be >= 1.")
    xtr, ytr, xte, yte = _tuning_split(x, y, x_test, y_test, test_fraction, rng)
    batched_ok = batched and str(kind).lower() in ("gnn", "mlp", "bp", "dnn")
    ev = _Evaluator(kind, xtr, ytr, xte, yte, config, rng, batched_ok, model_params, n_tasks, executor)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=int(rng.integers(0, 2**31 - 1)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    done = 0
    with progress_bar(f"tuning {kind}: optuna trials", total=int(n_trials), enabled=progress) as ev.bar:
        while done < int(n_trials):
            k = min(int(trials_per_generation), int(n_trials) - done)
            trials = [study.ask() for _ in range(k)]
            hps = [_suggest(t, depth, width, lr, activation, init) for t in trials]
            scores = ev(hps)
            for t, s in zip(trials, scores):
                study.tell(t, float(s) if np.isfinite(s) else float("inf"))
            done += k
    for t in ev.trials:
        t["depth"], t["width"] = len(t["hidden"]), int(t["hidden"][0])
    freq = frequency_table(ev.trials, top)
    reading = (f"TPE over depth {depth} x width {width} (common width), lr={lr}, {activation}; "
               "score = held-out RMSE (the seed's training-set MSE always favours the largest net)")
    return TuningResult(best={**ev.best, "hidden": list(ev.best["hidden"])}, best_rmse=ev.best_rmse,
                        net=ev.best_net, trials=ev.trials, generation_best=ev.generation_best,
                        time_s=time.perf_counter() - t0, method="optuna-tpe", reading=reading, frequency=freq)


def _suggest(trial, depth, width, lr, activation, init) -> dict:
    """One trial's hyperparameters: seed 004's depth and width (a net of ``depth`` layers of ``width``)."""
    d = trial.suggest_int("depth", int(depth[0]), int(depth[1]))
    w = trial.suggest_int("width", int(width[0]), int(width[1]))
    return {"hidden": (w,) * d, "lr": float(lr), "activation": activation, "init": init}


def study_storage(out_dir, filename: str = "study.db") -> str:
    """The default optuna storage of a run writing to ``out_dir``: an SQLite file there, as a URL
    (``sqlite:////abs/path/out/study.db``) for :func:`optuna_tune`'s ``storage``; the folder is created."""
    from pathlib import Path

    p = Path(out_dir).resolve()
    p.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{p / filename}"


def _study_seed(study_name: str, what: str) -> int:
    """A seed in [0, 2**31 - 1) fixed by the study and ``what`` (SHA-256; the same in every process)."""
    import hashlib

    digest = hashlib.sha256(f"{study_name}|{what}".encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") % (2**31 - 1)


def _open_study(storage: str, study_name: str, seed: int, attempts: int = 8):
    """Create or join study ``study_name`` in ``storage``; processes starting together race to create the
    database's tables, so a failed attempt is retried (a short, growing pause) before it becomes an error."""
    import optuna

    last = None
    for i in range(int(attempts)):
        try:
            return optuna.create_study(direction="minimize", storage=storage, study_name=study_name,
                                       load_if_exists=True, sampler=optuna.samplers.TPESampler(seed=seed))
        except Exception as e:  # noqa: BLE001 - optuna's and SQLAlchemy's errors have no common base
            racing = type(e).__name__ in ("OperationalError", "IntegrityError", "DuplicatedStudyError")
            if not racing:
                if isinstance(e, (ValueError, ImportError, optuna.exceptions.OptunaError)) or \
                        type(e).__module__.startswith("sqlalchemy"):
                    raise _storage_error(storage, e) from None  # a malformed URL, a missing driver: no retry helps
                raise
            last = e
        time.sleep(0.2 * (i + 1))
    raise _storage_error(storage, last)


def _storage_error(storage, e) -> DataError:
    return DataError(f"optuna storage {storage!r} cannot be used: {e}. Pass an optuna storage URL such as "
                     "'sqlite:///study.db' (a file) or 'postgresql://user:password@host/db' (with its driver "
                     "installed).")


def _optuna_tune_stored(x, y, *, kind, n_trials, trials_per_generation, depth, width, lr, activation, init,
                        x_test, y_test, test_fraction, config, top, seed, batched, model_params, storage,
                        study_name, n_tasks=1, executor=None, progress=False) -> TuningResult:
    """:func:`optuna_tune` on a persistent, shareable study (see its ``storage``)."""
    import optuna

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DataError(f"optuna_tune with storage needs an integer seed >= 0 (it seeds this process's sampler), got "
                        f"{seed!r}; pass e.g. seed=0, and another seed in each process sharing the study.")
    seed = int(seed)
    t0 = time.perf_counter()
    config = (config or TrainConfig()).validate()
    if int(n_trials) < 1 or int(trials_per_generation) < 1:
        raise DataError("n_trials and trials_per_generation must be >= 1.")
    # every process sharing the study must score on the same split and train a trial the same way, so the split
    # and the training seeds come from the study (its name, the trial number), never from the process
    split_seed = _study_seed(study_name, "split")
    xtr, ytr, xte, yte = _tuning_split(x, y, x_test, y_test, test_fraction, np.random.default_rng(split_seed))
    batched_ok = batched and str(kind).lower() in ("gnn", "mlp", "bp", "dnn")
    ev = _Evaluator(kind, xtr, ytr, xte, yte, config, np.random.default_rng(seed), batched_ok, model_params,
                    n_tasks, executor)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _open_study(storage, study_name, seed)
    batch_seed = _study_seed(study_name, "train")
    complete = optuna.trial.TrialState.COMPLETE

    def n_done() -> int:
        return len(study.get_trials(deepcopy=False, states=(complete,)))

    with progress_bar(f"tuning {kind}: optuna trials in the study", total=int(n_trials), enabled=progress) as bar:
        while True:
            # one count per generation: another process may finish trials between two reads, and a second read
            # could then ask for zero (or fewer) trials while the first still said some were missing
            missing = int(n_trials) - n_done()
            bar.update(completed=max(0, int(n_trials) - missing))
            if missing <= 0:
                break
            k = min(int(trials_per_generation), missing)
            trials = [study.ask() for _ in range(k)]
            hps = [_suggest(t, depth, width, lr, activation, init) for t in trials]
            for t in trials:
                t.set_user_attr("seed", _study_seed(study_name, f"trial={t.number}"))
            seeds = [batch_seed] + [t.user_attrs["seed"] for t in trials]
            scores = ev(hps, seeds=seeds, numbers=[t.number for t in trials])
            for t, s, rec in zip(trials, scores, ev.trials[-k:]):
                t.set_user_attr("epochs_run", int(rec["epochs_run"]))
                study.tell(t, float(s) if np.isfinite(s) else float("inf"))
    finished = sorted(study.get_trials(deepcopy=False, states=(complete,)), key=lambda t: t.number)
    trials = [{"hidden": [int(t.params["width"])] * int(t.params["depth"]), "lr": float(lr), "activation": activation,
               "init": init, "rmse": float(t.value), "trial_number": int(t.number),
               "epochs_run": t.user_attrs.get("epochs_run"), "depth": int(t.params["depth"]),
               "width": int(t.params["width"]),
               "here": any(r.get("trial_number") == t.number for r in ev.trials)} for t in finished]
    best_t = min(finished, key=lambda t: (t.value, t.number))
    best = {"hidden": [int(best_t.params["width"])] * int(best_t.params["depth"]), "lr": float(lr),
            "activation": activation, "init": init}
    mine = [r for r in ev.trials if r.get("trial_number") == best_t.number]
    if mine and ev.best is not None and ev.best_rmse == float(best_t.value):
        net = ev.best_net
    else:  # trained by another process or an earlier run: the same candidate from the trial's seed
        fn = train_candidates if batched_ok else train_candidates_sequential
        net = fn(kind, [Candidate(tuple(best["hidden"]), lr=float(lr), activation=activation, init=init,
                                  seed=int(best_t.user_attrs["seed"]))], xtr, ytr, config, seed=batch_seed,
                 model_params=model_params)[0]
    reading = (f"TPE over depth {depth} x width {width} (common width), lr={lr}, {activation}; "
               "score = held-out RMSE (the seed's training-set MSE always favours the largest net); study "
               f"{study_name!r} on optuna storage ({len(finished)} finished trials, {len(ev.trials)} trained in "
               "this call)")
    return TuningResult(best=best, best_rmse=float(best_t.value), net=net, trials=trials,
                        generation_best=ev.generation_best, time_s=time.perf_counter() - t0, method="optuna-tpe",
                        reading=reading, frequency=frequency_table(trials, top))
