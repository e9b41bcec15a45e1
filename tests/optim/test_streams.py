"""The lockstep random streams behind minimize_many's vectorised path: NumPy's own draws, bit for bit."""

import numpy as np
import pytest

from robocal.optim import Problem, minimize, minimize_many
from robocal.optim import _streams as S


def gens(n, seed=0, bit=np.random.PCG64):
    return [np.random.Generator(bit(seed + i)) for i in range(n)]


def same_states(a, b):
    def flat(st):
        return {k: (flat(v) if isinstance(v, dict) else np.asarray(v).tolist()) for k, v in st.items()}
    return all(flat(x.bit_generator.state) == flat(y.bit_generator.state) for x, y in zip(a, b))


def test_raw_integers_equal_numpy_draws_and_end_states():
    # with and without a buffered half-word, ranges where Lemire's method often redraws, end states compared
    assert S.raw_matches_numpy()
    assert S.raw_matches_numpy(force_redraw=True)  # every row through NumPy's own redraw after a rewind
    assert S._raw_ok()


def test_chunked_integers_uniforms_normals_equal_numpy():
    # drawn several iterations ahead (GA's tournament, SBX and mutation draws), handed out one by one
    assert S.chunks_match_numpy()
    assert S.chunks_match_numpy(force_redraw=True)  # a redraw by NumPy from the state saved at the chunk's start


def test_chunked_draws_many_rows_and_uneven_buffers():
    a, b = gens(250, 3), gens(250, 3)
    for i, (x, y) in enumerate(zip(a, b)):  # half the generators hold a buffered uint32 half-word
        x.integers(0, 9, i % 2)
        y.integers(0, 9, i % 2)
    P = S.Streams(a)
    for _ in range(7):
        I, U, N = P.integers_random_normal(30, 112, 50, 20, ahead=3)
        np.testing.assert_array_equal(I, [g.integers(0, 30, 112) for g in b])
        np.testing.assert_array_equal(U, [g.random(50) for g in b])
        np.testing.assert_array_equal(N, [g.standard_normal(20) for g in b])
    for g in b:  # the last chunk drew two iterations ahead
        for _ in range(2):
            g.integers(0, 30, 112), g.random(50), g.standard_normal(20)
    P.finish()
    assert same_states(a, b)


def test_raw_integers_many_rows_then_other_draws():
    a, b = gens(300, 7), gens(300, 7)
    P = S.Streams(a)
    assert P._raw
    for high, ni, nd in ((30, 112, 100), (9, 7, 3), (30, 112, 100)):
        I, U = P.integers_random(high, ni, nd)
        np.testing.assert_array_equal(I, [g.integers(0, high, ni) for g in b])
        np.testing.assert_array_equal(U, [g.random(nd) for g in b])
        np.testing.assert_array_equal(P.standard_normal(5), [g.standard_normal(5) for g in b])
    np.testing.assert_array_equal(P.permutation(13), [g.permutation(13) for g in b])  # reads the buffered half
    P.finish()
    assert same_states(a, b)


@pytest.mark.parametrize("bit", [np.random.PCG64, np.random.MT19937])
def test_streams_equal_numpy(bit):
    a, b = gens(5, 3, bit), gens(5, 3, bit)
    P = S.Streams(a)
    assert P._raw == (bit is np.random.PCG64)  # raw words only where their layout is known
    np.testing.assert_array_equal(P.permutation(9), [g.permutation(9) for g in b])
    c = np.array([0, 3, 1, 4, 2])
    A, B = P.random_split(c, 4, 6)
    for k, g in enumerate(b):
        u = g.random(c[k] + 6)
        np.testing.assert_array_equal(A[k, :c[k]], u[:c[k]])
        np.testing.assert_array_equal(B[k], u[c[k]:])
    I, U = P.integers_random(11, 8, 3)
    np.testing.assert_array_equal(I, [g.integers(0, 11, 8) for g in b])
    np.testing.assert_array_equal(U, [g.random(3) for g in b])
    np.testing.assert_array_equal(P.standard_normal(7), [g.standard_normal(7) for g in b])
    P.finish()
    assert same_states(a, b)


def test_uniform_only_prefetch_gives_the_same_values():
    a, b = gens(4, 1), gens(4, 1)
    P = S.Streams(a, uniform_only=True)
    for count in (5, 300, 7, 300_000, 2):
        np.testing.assert_array_equal(P.random(count), [g.random(count) for g in b])


def test_shared_generator_is_not_read_raw():
    g = np.random.default_rng(0)
    assert not S.Streams([g, g])._raw


@pytest.mark.parametrize("method", ["psoga", "ga"])
def test_minimize_many_on_another_bit_generator_equals_single_runs(method):
    C = np.random.default_rng(5).uniform(-2, 2, (4, 3))
    kw = dict(max_iter=8, pop_size=10)
    r = minimize_many(lambda X: np.sum((X - C[:, None]) ** 2, -1), [-4] * 3, [4] * 3, method, n_problems=4,
                      seeds=gens(4, 11, np.random.MT19937), **kw)
    for k, g in enumerate(gens(4, 11, np.random.MT19937)):
        s = minimize(Problem(lambda X, k=k: np.sum((X - C[k]) ** 2, -1), [-4] * 3, [4] * 3), method, seed=g, **kw)
        np.testing.assert_array_equal(r.x[k], s.x)
        np.testing.assert_array_equal(r[k].history.best, s.history.best)
