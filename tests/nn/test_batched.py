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


def _assert_same_nets(a, b, q):
    a, b = list(a), list(b)
    assert len(a) == len(b) > 0, f"{len(a)} batched vs {len(b)} sequential nets"
    for ra, rb in zip(a, b):
        assert ra.history["n_epochs"] == rb.history["n_epochs"]
        np.testing.assert_allclose(ra.history["train_loss"], rb.history["train_loss"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ra.history["val_loss"], rb.history["val_loss"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ra.predict(q), rb.predict(q), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("n_buckets", [1, 2, "auto"])
def test_mixed_activations_share_one_stack(n_buckets):
    """All activation families of one depth train in one stack (or the buckets asked for), same result."""
    q, y = smooth6(120, seed=2)
    cands = [c for c in CANDS if len(c.hidden) == 3]
    cfg = TrainConfig(epochs=12, batch_size=32, patience=None, dtype="float64")
    a = train_candidates("gnn", cands, q, y, cfg, seed=5, n_buckets=n_buckets)
    if n_buckets == 1:  # relu, leaky_relu and tanh candidates in one stack
        assert {r.history["n_groups"] for r in a} == {1}
        assert {r.history["batched_group_size"] for r in a} == {len(cands)}
    if n_buckets == 2:
        assert {r.history["n_groups"] for r in a} == {2}
    _assert_same_nets(a, train_candidates_sequential("gnn", cands, q, y, cfg, seed=5), q)


@pytest.mark.parametrize("model_params", [{"self_loops": True}, {"node_bias": False}])
def test_batched_gnn_graph_options(model_params):
    """Self loops (a diagonal in the tridiagonal adjacency) and a shared bias match the reference."""
    q, y = smooth6(90, seed=3)
    cfg = TrainConfig(epochs=8, batch_size=None, dtype="float64")
    a = train_candidates("gnn", CANDS, q, y, cfg, seed=1, model_params=model_params)
    _assert_same_nets(a, train_candidates_sequential("gnn", CANDS, q, y, cfg, seed=1, model_params=model_params), q)


@pytest.mark.parametrize("kind", ["gnn", "mlp"])
def test_chunked_full_batch_is_the_full_batch_step(kind, monkeypatch):
    """A full batch processed in row chunks (summed gradients) is the same Adam step."""
    from robocal.nn import batched

    q, y = smooth6(150, seed=4)
    cfg = TrainConfig(epochs=10, batch_size=None, patience=None, dtype="float64")
    ref = train_candidates_sequential(kind, CANDS, q, y, cfg, seed=2)
    monkeypatch.setattr(batched, "_CHUNK_ELEMENTS", 1)
    monkeypatch.setattr(batched, "_CHUNK_MIN_ROWS", 16)  # 135 training rows -> 9 chunks, the last one short
    _assert_same_nets(train_candidates(kind, CANDS, q, y, cfg, seed=2), ref, q)


def test_bad_bucket_count_is_clear():
    q, y = smooth6(30)
    with pytest.raises(DataError, match="n_buckets"):
        train_candidates("gnn", CANDS, q, y, n_buckets=0)
