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
