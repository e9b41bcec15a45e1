import numpy as np
import pytest

from robocal.errors import UnknownNameError
from robocal.nn import TrainConfig, build_model, fine_tune, train, transferred_parameters

from _nn_data import smooth6


@pytest.fixture(scope="module")
def source():
    q, y = smooth6(400, seed=0)
    return train(build_model("mlp", 6, 1, hidden=(16, 16), seed=0), q, y,
                 TrainConfig(epochs=60, lr=3e-3), seed=0)


def _target(n, seed):
    q, y = smooth6(n, seed=seed)
    return q, 1.3 * y + 0.4 * np.sin(q[:, 5])  # related but different domain (another load)


def test_freeze_keeps_transferred_layers(source):
    q, y = _target(80, 1)
    net = fine_tune(source, q, y, "freeze", config=TrainConfig(epochs=20), seed=0)
    for name in transferred_parameters(net.model):
        np.testing.assert_array_equal(net.model.state_dict()[name].numpy(), source.model.state_dict()[name].numpy())
    assert not np.array_equal(net.model.out.weight.detach().numpy(), source.model.out.weight.detach().numpy())
    assert net.history["strategy"] == "freeze"


def test_freeze_then_unfreeze_moves_everything_after_k(source):
    q, y = _target(80, 2)
    net = fine_tune(source, q, y, "freeze_then_unfreeze", unfreeze_epoch=5,
                    config=TrainConfig(epochs=15, patience=2), seed=0)
    assert net.history["n_epochs"] >= 6  # early stopping waits for the unfreeze
    net = fine_tune(source, q, y, "freeze_then_unfreeze", unfreeze_epoch=5,
                    config=TrainConfig(epochs=15, val_fraction=0.0), seed=0)
    assert net.history["best_epoch"] > 5
    assert not np.array_equal(net.model.layers[0].weight.detach().numpy(),
                              source.model.layers[0].weight.detach().numpy())


def test_transfer_beats_training_from_scratch_on_little_data(source):
    q, y = _target(60, 3)
    qt, yt = _target(300, 4)
    cfg = TrainConfig(epochs=100, lr=3e-3, batch_size=None)
    rm = lambda n: float(np.sqrt(np.mean((n.predict(qt)[:, 0] - yt) ** 2)))  # noqa: E731
    scratch = train(build_model("mlp", 6, 1, hidden=(16, 16), seed=0), q, y, cfg, seed=0)
    tuned = fine_tune(source, q, y, "none", config=cfg, seed=0)
    assert rm(tuned) < rm(scratch)
    assert source.model.layers[0].weight.requires_grad  # source untouched


def test_unknown_strategy(source):
    q, y = _target(20, 5)
    with pytest.raises(UnknownNameError, match="strategy"):
        fine_tune(source, q, y, "thaw")
