import numpy as np
import pytest

from robocal.errors import DataError
from robocal.nn import Standardizer, TrainConfig, build_model, train

from _nn_data import smooth6


def _rmse(net, x, y):
    p = net.predict(x)
    return float(np.sqrt(np.mean((p.reshape(y.shape) - y) ** 2)))


def test_mlp_learns_a_smooth_function():
    q, y = smooth6(500, seed=1)
    net = train(build_model("mlp", 6, 1, hidden=(30, 30), seed=0), q[:400], y[:400],
                TrainConfig(epochs=150, lr=3e-3, batch_size=64), seed=0)
    assert _rmse(net, q[400:], y[400:]) < 0.15 * y.std()  # learned, not the mean
    h = net.history
    assert len(h["train_loss"]) == h["n_epochs"] and len(h["val_loss"]) == h["n_epochs"]
    assert h["train_loss"][-1] < 0.2 * h["train_loss"][0]


def test_same_seed_same_weights_and_different_seed_differs():
    q, y = smooth6(120, seed=2)
    cfg = TrainConfig(epochs=10, batch_size=32)
    a = train(build_model("gnn", 6, 1, hidden=(5, 5), seed=0), q, y, cfg, seed=7).predict(q)
    b = train(build_model("gnn", 6, 1, hidden=(5, 5), seed=0), q, y, cfg, seed=7).predict(q)
    c = train(build_model("gnn", 6, 1, hidden=(5, 5), seed=0), q, y, cfg, seed=8).predict(q)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_output_standardisation_makes_units_irrelevant():
    q, y = smooth6(300, seed=3)
    cfg = TrainConfig(epochs=40, batch_size=None, lr=1e-2, dtype="float64")
    mm = train(build_model("mlp", 6, 1, hidden=(10,), seed=0), q, y, cfg, seed=0).predict(q)
    um = train(build_model("mlp", 6, 1, hidden=(10,), seed=0), q, 1000 * y + 5, cfg, seed=0).predict(q)
    np.testing.assert_allclose(um, 1000 * mm + 5, rtol=1e-6, atol=1e-6)


def test_early_stopping_restores_the_best_epoch():
    q, y = smooth6(200, noise=0.5, seed=4)
    net = train(build_model("mlp", 6, 1, hidden=(64, 64), seed=0), q, y,
                TrainConfig(epochs=400, lr=3e-2, batch_size=16, patience=5, val_fraction=0.3), seed=0)
    h = net.history
    assert h["stop_reason"] == "early stopping"
    assert h["n_epochs"] == h["best_epoch"] + 6
    assert min(h["val_loss"]) == h["val_loss"][h["best_epoch"]]


def test_lbfgs_polish_does_not_hurt():
    q, y = smooth6(200, seed=5)
    cfg = TrainConfig(epochs=30, batch_size=None, lr=1e-2, val_fraction=0.0, patience=None, dtype="float64")
    plain = train(build_model("mlp", 6, 1, hidden=(10,), seed=0), q, y, cfg, seed=0)
    from dataclasses import replace
    pol = train(build_model("mlp", 6, 1, hidden=(10,), seed=0), q, y, replace(cfg, lbfgs_iter=50), seed=0)
    assert _rmse(pol, q, y) < _rmse(plain, q, y)


def test_multi_output_and_given_validation():
    q, y = smooth6(200, seed=6, k=3)
    net = train(build_model("resmlp", 6, 3, hidden=(16, 16), seed=0), q[:150], y[:150],
                TrainConfig(epochs=20), x_val=q[150:], y_val=y[150:], seed=0)
    assert net.predict(q[150:]).shape == (50, 3)
    assert len(net.history["val_loss"]) == net.history["n_epochs"]


def test_frozen_parameters_do_not_move():
    q, y = smooth6(100, seed=7)
    m = build_model("mlp", 6, 1, hidden=(8, 8), seed=0)
    w0 = m.layers[0].weight.detach().clone()
    train(m, q, y, TrainConfig(epochs=5), frozen=["layers.0.weight"], seed=0)
    np.testing.assert_array_equal(m.layers[0].weight.detach().numpy(), w0.numpy())
    assert m.layers[0].weight.requires_grad  # released after training


def test_bad_input_is_named():
    m = build_model("mlp", 6, 1, hidden=(4,), seed=0)
    q, y = smooth6(20)
    q[3, 2] = np.nan
    with pytest.raises(DataError, match="X has 1 NaN"):
        train(m, q, y)
    q, y = smooth6(20)
    with pytest.raises(DataError, match="mismatched lengths"):
        train(m, q, y[:10])
    with pytest.raises(DataError, match="expects 6"):
        train(m, q[:, :5], y)
    with pytest.raises(DataError, match="epochs"):
        train(m, q, y, TrainConfig(epochs=0))
    with pytest.raises(DataError, match="frozen names"):
        train(m, q, y, TrainConfig(epochs=1), frozen=["nope"])


def test_standardizer_roundtrip_and_constant_column():
    x = np.c_[np.arange(5.0), np.full(5, 3.0)]
    s = Standardizer.fit(x)
    assert s.scale[1] == 1.0
    np.testing.assert_allclose(s.inverse(s.transform(x)), x)
    s2 = Standardizer.from_dict(s.to_dict())
    np.testing.assert_array_equal(s2.mean, s.mean)


def test_torch_threads_pins_and_restores():
    import torch

    from robocal.errors import DataError
    from robocal.nn import torch_threads

    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError):
        with torch_threads(1):
            raise RuntimeError("boom")
    assert torch.get_num_threads() == before
    with pytest.raises(DataError, match="n >= 1"):
        with torch_threads(0):
            pass

    @torch_threads(1)
    def pinned():
        return torch.get_num_threads()

    assert pinned() == 1 and pinned() == 1 and torch.get_num_threads() == before
