import numpy as np
import pytest

from robocal.errors import DataError, UnknownNameError
from robocal.nn import Candidate, TrainConfig, train_candidates, train_candidates_sequential

from _nn_data import smooth6

CANDS = [
    Candidate((6, 4, 5), lr=3e-3, activation="relu", init="normal", seed=1),
    Candidate((3, 7, 2), lr=1e-2, activation="leaky_relu", init="he", seed=2),
    Candidate((5, 5, 5), lr=5e-3, activation="tanh", init="xavier", seed=3),
    Candidate((8, 2, 6), lr=2e-3, activation="relu", init="xavier", seed=4),
    Candidate((4, 4), lr=1e-2, activation="sigmoid", init="he", seed=5),  # other depth, masked family
]


@pytest.mark.parametrize("kind", ["gnn", "mlp"])
@pytest.mark.parametrize("batch_size", [None, 32])
def test_batched_equals_one_after_another(kind, batch_size):
    """Padding, masks and the per-candidate Adam reproduce independent training."""
    q, y = smooth6(160, seed=0)
    cfg = TrainConfig(epochs=25, batch_size=batch_size, patience=4, dtype="float64")
    a = train_candidates(kind, CANDS, q, y, cfg, seed=3)
    b = train_candidates_sequential(kind, CANDS, q, y, cfg, seed=3)
    for ra, rb in zip(a, b):
        assert ra.history["n_epochs"] == rb.history["n_epochs"]
        assert ra.history["stop_reason"] == rb.history["stop_reason"]
        np.testing.assert_allclose(ra.history["train_loss"], rb.history["train_loss"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ra.predict(q), rb.predict(q), rtol=1e-8, atol=1e-10)
        assert ra.model.config["hidden"] == list(rb.model.config["hidden"])
    # the candidates really differ (not one network copied K times)
    preds = np.stack([r.predict(q)[:, 0] for r in a])
    assert np.mean(np.ptp(preds, axis=0)) > 1e-3


def test_batched_gnn_with_root_weights_and_multi_output():
    q, y = smooth6(80, seed=1, k=2)
    cfg = TrainConfig(epochs=5, batch_size=None, dtype="float64")
    cands = CANDS[:3]
    a = train_candidates("gnn", cands, q, y, cfg, seed=0, model_params={"root_weight": True})
    b = train_candidates_sequential("gnn", cands, q, y, cfg, seed=0, model_params={"root_weight": True})
    for ra, rb in zip(a, b):
        assert ra.predict(q).shape == (80, 2)
        np.testing.assert_allclose(ra.predict(q), rb.predict(q), rtol=1e-8, atol=1e-10)


def test_bad_candidates_are_clear():
    q, y = smooth6(30)
    with pytest.raises(UnknownNameError, match="batched training supports"):
        train_candidates("resmlp", CANDS, q, y)
    with pytest.raises(DataError, match="empty"):
        train_candidates("gnn", [], q, y)
    with pytest.raises(DataError, match="learning rate"):
        train_candidates("gnn", [Candidate((3,), lr=-1.0)], q, y)
