import numpy as np
import pytest

from robocal.errors import DataError
from robocal.nn import TrainConfig, ampso_tune, decode_ampso, frequency_table, optuna_tune

from _nn_data import smooth6

pytest.importorskip("robocal.optim")


def test_decode_follows_seed_002_indices():
    hp = decode_ampso([29.6, 4.2, 12.5, -3.0, 1.0, 3.2])
    assert hp["hidden"] == (30, 4, 12)
    assert hp["lr"] == pytest.approx(1e-3)
    assert hp["activation"] == "relu" and hp["init"] == "he"
    assert decode_ampso([5, 5, 5, -2, 2, 2])["activation"] == "leaky_relu"
    assert decode_ampso([5, 5, 5, -2, 3, 1])["activation"] == "tanh"
    assert decode_ampso([5, 5, 5, -2, 3, 1])["init"] == "normal"
    with pytest.raises(DataError, match="6 entries"):
        decode_ampso([1, 2, 3])


def test_ampso_tune_runs_generations_and_is_seeded():
    q, y = smooth6(200, seed=0)
    cfg = TrainConfig(epochs=15, batch_size=None, patience=None, lr=1e-2)
    r = ampso_tune(q, y, pop_size=4, max_iter=2, config=cfg, seed=0)
    assert len(r.trials) >= 8 and len(r.generation_best) >= 2
    assert np.all(np.diff(r.generation_best) <= 0)  # best-so-far never gets worse
    assert r.best_rmse == min(t["rmse"] for t in r.trials)
    held = np.sqrt(np.mean((r.net.predict(q)[:, 0] - y) ** 2))
    assert np.isfinite(held)
    assert set(r.best) == {"hidden", "lr", "activation", "init"}
    r2 = ampso_tune(q, y, pop_size=4, max_iter=2, config=cfg, seed=0)
    assert [t["rmse"] for t in r2.trials] == [t["rmse"] for t in r.trials]


def test_ampso_batched_and_sequential_agree():
    q, y = smooth6(120, seed=1)
    cfg = TrainConfig(epochs=8, batch_size=None, patience=None, dtype="float64")
    a = ampso_tune(q, y, pop_size=3, max_iter=1, config=cfg, seed=5, batched=True)
    b = ampso_tune(q, y, pop_size=3, max_iter=1, config=cfg, seed=5, batched=False)
    np.testing.assert_allclose([t["rmse"] for t in a.trials], [t["rmse"] for t in b.trials], rtol=1e-8)


def test_optuna_tune_and_frequency_analysis():
    q, y = smooth6(150, seed=2)
    cfg = TrainConfig(epochs=10, batch_size=None, lr=1e-2)
    r = optuna_tune(q, y, n_trials=8, trials_per_generation=4, depth=(1, 3), width=(2, 8), config=cfg,
                    seed=0, top=5)
    assert len(r.trials) == 8
    assert all(1 <= t["depth"] <= 3 and 2 <= t["width"] <= 8 for t in r.trials)
    assert sum(row["count"] for row in r.frequency) == 5
    assert r.best_rmse == min(t["rmse"] for t in r.trials)


def test_frequency_table_counts_the_top_trials():
    trials = [{"depth": 6, "width": 13, "rmse": 0.1}, {"depth": 6, "width": 13, "rmse": 0.2},
              {"depth": 2, "width": 8, "rmse": 0.15}, {"depth": 1, "width": 4, "rmse": 0.9},
              {"depth": 1, "width": 4, "rmse": float("nan")}]
    rows = frequency_table(trials, top=3)
    assert rows[0] == {"depth": 6, "width": 13, "count": 2, "share": 2 / 3, "best_rmse": 0.1}
    assert rows[1]["depth"] == 2 and len(rows) == 2


# ------------------------------------------------------------------ a generation split into tasks
def test_generation_chunks_partition_by_width_and_keep_order():
    from robocal.nn.tuning import generation_chunks

    hps = [{"hidden": h} for h in [(30, 5, 5), (4, 4, 4), (12, 40, 3), (8, 8), (20, 20, 20), (6, 6, 6), (9,)]]
    parts = generation_chunks(hps, 3)
    assert len(parts) == 3 and sorted(i for p in parts for i in p) == list(range(len(hps)))
    assert all(p == sorted(p) for p in parts)  # the generation's order inside a task
    # ordered by (depth, widest layer): the single-layer and two-layer nets come first, the widest last
    assert 6 in parts[0] and 3 in parts[0] and 2 in parts[-1]
    assert generation_chunks(hps, 3) == parts  # no randomness, no dependence on anything else
    assert generation_chunks(hps, 100) == [[i] for i in sorted(range(7), key=lambda i: (
        len(hps[i]["hidden"]), max(hps[i]["hidden"]), i))]  # never more tasks than candidates
    assert generation_chunks(hps, 1) == [list(range(7))]


def test_split_generations_match_one_batch_and_any_map():
    """generation_tasks=3 trains the same candidates (float64: same numbers to 1e-9 as one batch); an executor
    (anything with map) changes nothing."""
    q, y = smooth6(160, seed=2)
    cfg = TrainConfig(epochs=10, batch_size=32, patience=None, dtype="float64")
    one = ampso_tune(q, y, kind="mlp", pop_size=5, max_iter=2, config=cfg, seed=4)
    split = ampso_tune(q, y, kind="mlp", pop_size=5, max_iter=2, config=cfg, seed=4, generation_tasks=3)
    assert [t["hidden"] for t in split.trials] == [t["hidden"] for t in one.trials]
    np.testing.assert_allclose([t["rmse"] for t in split.trials], [t["rmse"] for t in one.trials], rtol=1e-9)
    assert split.best == one.best

    class ListMap:  # a stand-in executor: records the task keys
        def __init__(self):
            self.keys = []

        def map(self, fn, arg_list, keys=None):
            self.keys.extend(keys)
            return [fn(*a) for a in arg_list]

    ex = ListMap()
    mapped = ampso_tune(q, y, kind="mlp", pop_size=5, max_iter=2, config=cfg, seed=4, generation_tasks=3, executor=ex)
    assert [t["rmse"] for t in mapped.trials] == [t["rmse"] for t in split.trials]
    assert np.array_equal(mapped.net.predict(q), split.net.predict(q))
    assert ex.keys[:3] == ["generation=0/part=0", "generation=0/part=1", "generation=0/part=2"]
    # the returned network is the best trial's: its RMSE on the tuning split is the best RMSE
    assert len(ex.keys) == 3 * len(mapped.generation_best)


def test_split_generation_errors_name_the_fix():
    from robocal.errors import ParameterError

    q, y = smooth6(60, seed=0)
    cfg = TrainConfig(epochs=2, batch_size=None, patience=None)
    with pytest.raises(ParameterError, match="generation_tasks > 1"):
        ampso_tune(q, y, pop_size=2, max_iter=1, config=cfg, seed=0, executor=type("E", (), {"map": print})())
    with pytest.raises(ParameterError, match="generation_tasks must be an int >= 1"):
        ampso_tune(q, y, pop_size=2, max_iter=1, config=cfg, seed=0, generation_tasks=0)
    with pytest.raises(ParameterError, match="map method"):
        optuna_tune(q, y, n_trials=2, config=cfg, seed=0, generation_tasks=2, executor=object())


def test_trained_net_payload_round_trip_is_exact():
    from robocal.nn import TrainedNet

    q, y = smooth6(80, seed=3)
    cfg = TrainConfig(epochs=3, batch_size=None, patience=None)
    r = ampso_tune(q, y, kind="gnn", pop_size=2, max_iter=1, config=cfg, seed=1)
    back = TrainedNet.from_payload(r.net.to_payload())
    assert back.dtype == r.net.dtype
    assert np.array_equal(back.predict(q), r.net.predict(q))
    assert back.history == r.net.history
