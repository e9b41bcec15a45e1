import numpy as np
import pytest
import torch

from robocal.errors import DataError, UnknownNameError
from robocal.nn import ChainGNN, build_model, chain_adjacency, model_names


def test_chain_adjacency_is_row_normalised_path_graph():
    a = chain_adjacency(6)
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
    assert a[0, 1] == 1.0 and a[5, 4] == 1.0  # end nodes have one neighbour
    np.testing.assert_allclose(a[2], [0, 0.5, 0, 0.5, 0, 0])  # no self loop (seed 002's A)
    np.testing.assert_allclose(np.diag(chain_adjacency(6, self_loops=True)), [1 / 2, 1 / 3, 1 / 3, 1 / 3, 1 / 3, 1 / 2])


@pytest.mark.parametrize("kind", ["mlp", "bp", "dnn", "resmlp", "resnn", "gnn"])
def test_shapes_and_seeded_init(kind):
    m1 = build_model(kind, 6, 2, hidden=(7, 5, 5), seed=3)
    m2 = build_model(kind, 6, 2, hidden=(7, 5, 5), seed=3)
    m3 = build_model(kind, 6, 2, hidden=(7, 5, 5), seed=4)
    x = torch.randn(11, 6)
    assert m1(x).shape == (11, 2)
    torch.testing.assert_close(m1(x), m2(x))
    assert not torch.allclose(m1(x), m3(x))
    rebuilt = build_model(**{**m1.config, "seed": 99})
    rebuilt.load_state_dict(m1.state_dict())
    torch.testing.assert_close(rebuilt(x), m1(x))


def test_gnn_matches_the_seed_equations():
    """H(h+1) = act(D^-1 A H W + B); y = sum over nodes, then the linear readout."""
    g = ChainGNN(6, 1, hidden=(4, 3), activation="tanh", seed=0).double()
    x = torch.randn(5, 6, dtype=torch.float64)
    a = torch.as_tensor(chain_adjacency(6))
    h = x.unsqueeze(-1)
    for w, b in zip(g.weights, g.biases):
        h = torch.tanh(torch.einsum("ij,njk->nik", a, h @ w) + b)
    y = g.out(h.sum(dim=1))
    torch.testing.assert_close(g(x), y)


def test_gnn_depends_on_every_joint():
    g = ChainGNN(6, 1, hidden=(8, 8, 8), seed=1).double()
    x = torch.randn(1, 6, dtype=torch.float64, requires_grad=True)
    g(x).sum().backward()
    assert torch.all(x.grad.abs() > 0)


@pytest.mark.parametrize("act", ["tanh", "tansig", "relu", "leaky_relu", "LeakyReLU", "sigmoid"])
def test_activations_accepted(act):
    m = build_model("mlp", 3, 1, hidden=(4,), activation=act, seed=0)
    assert torch.isfinite(m(torch.randn(2, 3))).all()


def test_bad_names_and_widths_are_clear():
    with pytest.raises(UnknownNameError, match="model 'cnn' is not known"):
        build_model("cnn", 6)
    with pytest.raises(UnknownNameError, match="activation 'swish'"):
        build_model("mlp", 6, activation="swish")
    with pytest.raises(UnknownNameError, match="init 'orthogonal'"):
        build_model("gnn", 6, init="orthogonal")
    with pytest.raises(DataError, match="hidden"):
        build_model("mlp", 6, hidden=(30, 0))
    assert {"gnn", "mlp", "resmlp", "dnn"} <= set(model_names())


@pytest.mark.parametrize("init,check", [("normal", lambda w: abs(float(w.std()) - 0.1) < 0.02),
                                        ("he", lambda w: abs(float(w.std()) - np.sqrt(2 / 200)) < 0.02),
                                        ("xavier", lambda w: float(w.abs().max()) <= np.sqrt(6 / 400) + 1e-6)])
def test_initialisations(init, check):
    m = build_model("mlp", 200, 1, hidden=(200,), init=init, seed=0)
    assert check(m.layers[0].weight.detach())
    assert torch.all(m.layers[0].bias == 0)
