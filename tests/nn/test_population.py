import numpy as np
import pytest
import torch

from robocal.errors import ShapeError
from robocal.nn import (build_model, flatten_weights, init_weights_with_optimizer, load_weights, n_weights,
                        population_forward, population_mse, train, TrainConfig)

from _nn_data import smooth6


@pytest.mark.parametrize("kind", ["mlp", "dnn", "resmlp", "gnn"])
def test_population_forward_equals_loop(kind):
    models = [build_model(kind, 6, 2, hidden=(5, 4), seed=s).double() for s in range(4)]
    W = np.stack([flatten_weights(m) for m in models])
    assert W.shape == (4, n_weights(models[0]))
    x = torch.randn(9, 6, dtype=torch.float64)
    out = population_forward(models[0], W, x)
    assert out.shape == (4, 9, 2)
    for k, m in enumerate(models):
        torch.testing.assert_close(out[k], m(x).detach())


def test_flatten_load_roundtrip_and_shape_error():
    a = build_model("gnn", 6, 1, hidden=(3, 3), seed=0)
    b = build_model("gnn", 6, 1, hidden=(3, 3), seed=1)
    load_weights(b, flatten_weights(a))
    np.testing.assert_array_equal(flatten_weights(a), flatten_weights(b))
    with pytest.raises(ShapeError, match="n_weights"):
        load_weights(b, np.zeros(3))


def test_population_mse_matches_direct_and_maps_nan_to_inf():
    q, y = smooth6(50)
    m = build_model("mlp", 6, 1, hidden=(4,), seed=0).double()
    w = flatten_weights(m)
    W = np.stack([w, w * 0.5, np.full_like(w, np.nan)])
    mse = population_mse(m, W, q, y)
    with torch.no_grad():
        direct = float(torch.mean((m(torch.as_tensor(q)) - torch.as_tensor(y)[:, None]) ** 2))
    assert mse[0] == pytest.approx(direct, rel=1e-12)
    assert mse[1] != mse[0] and mse[2] == np.inf


def test_optimizer_chosen_initial_weights_beat_random_init():
    """PSO over the flat weights lowers the training MSE before gradient training (PSO-BP)."""
    pytest.importorskip("robocal.optim")
    q, y = smooth6(200, seed=1)
    y = (y - y.mean()) / y.std()
    m = build_model("mlp", 6, 1, hidden=(6,), seed=0).double()
    info = init_weights_with_optimizer(m, q / 2, y, method="pso", pop_size=20, max_iter=30, seed=0)
    assert info["mse_after"] < info["mse_before"]
    assert info["mse_after"] == pytest.approx(population_mse(m, flatten_weights(m)[None], q / 2, y)[0])
    again = build_model("mlp", 6, 1, hidden=(6,), seed=0).double()
    init_weights_with_optimizer(again, q / 2, y, method="pso", pop_size=20, max_iter=30, seed=0)
    np.testing.assert_array_equal(flatten_weights(again), flatten_weights(m))  # seeded


def _population_methods():
    from robocal import optim

    return [n for n in optim.names() if not optim.get(n).least_squares]


def test_every_population_method_is_an_initialiser():
    from robocal import optim

    assert {"ooa", "aswo", "ga", "pso"} <= set(_population_methods())
    assert set(_population_methods()) | {n for n in optim.names() if optim.get(n).least_squares} == set(optim.names())


@pytest.mark.parametrize("method", _population_methods())
def test_train_with_registry_initialisers(method):
    q, y = smooth6(120, seed=2)
    y = (y - y.mean()) / y.std()
    m = build_model("mlp", 6, 1, hidden=(5,), seed=0).double()
    info = init_weights_with_optimizer(m, q / 2, y, method=method, pop_size=10, max_iter=8, seed=0)
    # the search improves on its initial population, and the weights kept are never worse than the initial ones
    assert info["history_best"][-1] < info["history_best"][0], info["history_best"]
    assert info["mse_after"] <= info["mse_before"]
    assert info["mse_after"] == pytest.approx(population_mse(m, flatten_weights(m)[None], q / 2, y)[0])
    net = train(build_model("mlp", 6, 1, hidden=(5,), seed=0), q, y, TrainConfig(epochs=5), seed=0,
                init=method, init_params={"pop_size": 10, "max_iter": 5})
    assert np.isfinite(net.predict(q)).all()
