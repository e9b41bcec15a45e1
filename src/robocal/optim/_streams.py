"""K random streams drawn in lockstep, for the vectorised path of :func:`robocal.optim.minimize_many`.

Problem k of a batched run must draw from its own Generator exactly what the
single-problem optimizer would draw, in the same order, so that its run is the
single run. :class:`Streams` hands out one kind of draw for all K problems at
once, as a (K, count) array whose row k is what ``rngs[k].<method>(count)``
returns:

* ``random(count)``: ``Generator.random(count)``;
* ``random_split(counts, width, count)``: ``Generator.random(counts[k] +
  count)`` for each problem, split into its first ``counts[k]`` values
  (left-aligned in a row of ``width``) and the ``count`` after them (a draw
  whose length depends on earlier draws);
* ``standard_normal(count)``, ``permutation(n)``;
* ``integers_random(high, n_int, n_dbl)``: ``Generator.integers(0, high,
  n_int)``, then ``Generator.random(n_dbl)``; ``integers_random_normal`` adds
  ``Generator.standard_normal(n_norm)`` after them.

What a method returns lives in a work array kept for its next call (large
temporaries allocated every iteration cost more than the arithmetic on them).

Costs that matter at K problems times a few draws per iteration:

* When a run draws nothing but uniforms (``uniform_only``: pso, ipso), each
  Generator is asked for a chunk of many iterations at once (consecutive
  ``random`` calls concatenate in NumPy). Each Generator then ends the run past
  the point its single run would have left it (as it already did when the batch
  ran past a stopped problem); the values drawn are the single runs' values.
* ``Generator.integers`` costs about 10 us a call in Python-side overhead, most
  of a GA iteration. Where every Generator runs on NumPy's default bit
  generator (PCG64), ``integers_random`` takes each problem's raw 64-bit words
  with one ``random_raw`` call (exactly the words the two NumPy calls use) and
  turns them into the same integers and uniforms, vectorised over the problems:
  a uint32 draw is the low, then the buffered high half of a word, bounded
  integers use Lemire's multiply-shift, a uniform is ``(word >> 11) / 2**53``.
  The rare draw Lemire's method rejects (probability below ``high / 2**32``) is
  redrawn by NumPy itself after rewinding that generator, and the buffered
  half-word is kept per problem and written back before any other NumPy call
  that reads it and at :meth:`Streams.finish`, so the streams and the generator
  states stay NumPy's own. A self-check against NumPy runs once per process; if
  it fails (another NumPy's algorithms), the plain calls are used.
* ``integers_random_normal(..., ahead=T)`` (GA, whose draws do not depend on
  the losses) draws T iterations at once, each generator's calls back to back
  and the conversions vectorised over the chunk; a rejected Lemire draw is
  redrawn by NumPy from the state saved at the chunk's start.

Permutations and normals stay NumPy calls: a vectorised replay of masked
rejection and of the ziggurat (tried, exact, with the tables read off NumPy)
was no faster than NumPy's own C loops at these sizes on a busy machine.
"""

from __future__ import annotations

import numpy as np

#: doubles prefetched per chunk over all problems in the uniform-only mode (about 8 MB)
_CHUNK = 1 << 20
_M32 = np.uint64(0xFFFFFFFF)
_U11, _U32 = np.uint64(11), np.uint64(32)
_TWO53 = 1.0 / 9007199254740992.0


class Streams:
    """Lockstep draws from K Generators.

    Parameters
    ----------
    rngs : list of numpy.random.Generator
        One per problem.
    uniform_only : bool
        The run draws only ``random``: prefetch chunks.
    raw : bool or None
        Raw-word integers in :meth:`integers_random` (None: where every
        generator is its own PCG64 and the self-check passes).
    """

    def __init__(self, rngs, *, uniform_only: bool = False, raw: bool | None = None):
        self.rngs = list(rngs)
        self.K = len(self.rngs)
        self.uniform_only = bool(uniform_only)
        self._buf = np.empty((self.K, 0))
        self._pos = 0
        if raw is None:
            raw = (not self.uniform_only and all(type(g.bit_generator) is np.random.PCG64 for g in self.rngs)
                   and len({id(g.bit_generator) for g in self.rngs}) == self.K and _raw_ok())
        self._raw = bool(raw)
        self._has: np.ndarray | None = None   # (K,) bool: a buffered uint32 half-word (raw mode)
        self._half: np.ndarray | None = None  # (K,) uint64: its value (NumPy keeps the last one, used or not)
        self._force_redraw = False            # testing hook: every row through NumPy's own redraw
        self._ws: dict = {}                   # output and work arrays, reused from call to call
        # bound methods, looked up once (K calls of each per iteration)
        self._rand = [g.random for g in self.rngs]
        self._norm = [g.standard_normal for g in self.rngs]
        self._rawf = None
        self._chunk = None

    def _work(self, key, shape, dtype=np.float64) -> np.ndarray:
        """A work array kept between calls (large temporaries allocated every iteration cost more than the
        arithmetic on them); what a method returns is valid until its next call."""
        a = self._ws.get(key)
        if a is None or a[0].shape != shape or a[0].dtype != dtype:
            arr = np.empty(shape, dtype=dtype)
            a = self._ws[key] = (arr, list(arr) if arr.ndim == 2 else None)
        return a[0]

    def _rows(self, key) -> list:
        """The row views of work array ``key`` (made once)."""
        return self._ws[key][1]

    # ------------------------------------------------------------------ uniforms
    def random(self, count: int) -> np.ndarray:
        """Row k: ``rngs[k].random(count)``; shape (K, count)."""
        if self.uniform_only:
            return self._take(count)
        out = self._work(("random", count), (self.K, count))
        for f, row in zip(self._rand, self._rows(("random", count))):
            f(out=row)
        return out

    def _take(self, count: int) -> np.ndarray:
        left = self._buf.shape[1] - self._pos
        if left < count:
            width = max(count, _CHUNK // max(self.K, 1))
            buf = np.empty((self.K, width))
            buf[:, :left] = self._buf[:, self._pos:]
            for g, row in zip(self.rngs, buf):
                g.random(out=row[left:])
            self._buf, self._pos = buf, 0
        out = self._buf[:, self._pos:self._pos + count]
        self._pos += count
        return out

    def random_split(self, counts, width: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Row k: ``rngs[k].random(counts[k] + count)`` as A[k, :counts[k]] (A is (K, width), zero beyond) and
        B[k] (B is (K, count)); the uniforms of one call are those of two consecutive calls."""
        counts = np.asarray(counts, dtype=np.int64)
        K, L = self.K, width + count
        buf = self._work("split", (K, L))
        for f, row, c in zip(self._rand, self._rows("split"), (counts + count).tolist()):
            f(out=row[:c])
        A = np.where(np.arange(width) < counts[:, None], buf[:, :width], 0.0)
        # row k's B starts at counts[k]: a strided view of each row's windows of `count`, gathered block-wise
        W = np.ndarray((K, width + 1, count), dtype=np.float64, buffer=buf, strides=(L * 8, 8, 8))
        return A, W[np.arange(K), counts]

    # ------------------------------------------------------------------ other kinds
    def standard_normal(self, count: int) -> np.ndarray:
        """Row k: ``rngs[k].standard_normal(count)``; shape (K, count)."""
        out = self._work(("normal", count), (self.K, count))
        for f, row in zip(self._norm, self._rows(("normal", count))):
            f(out=row)
        return out

    def permutation(self, n: int) -> np.ndarray:
        """Row k: ``rngs[k].permutation(n)``; shape (K, n), int64."""
        self._sync()  # it reads the buffered half-word
        out = self._work(("perm", n), (self.K, n), np.int64)
        out[:] = np.arange(n)
        for g, row in zip(self.rngs, out):  # permutation(n) is shuffle(arange(n)); a row view takes the same path
            g.shuffle(row)
        return out

    # ------------------------------------------------------------------ integers, then uniforms
    def integers_random(self, high: int, n_int: int, n_dbl: int) -> tuple[np.ndarray, np.ndarray]:
        """Row k: ``rngs[k].integers(0, high, n_int)``, then ``rngs[k].random(n_dbl)``.

        Returns
        -------
        I : ndarray of int64, shape (K, n_int)
        U : ndarray, shape (K, n_dbl)
        """
        high = int(high)
        if not self._raw or not 1 < high < 2 ** 32 or self.uniform_only:  # other ranges: other NumPy paths
            self._sync()
            I = np.empty((self.K, n_int), dtype=np.int64)
            for k, g in enumerate(self.rngs):
                I[k] = g.integers(0, high, n_int)
            return I, self.random(n_dbl)
        K = self.K
        if self._has is None:
            st = [g.bit_generator.state for g in self.rngs]
            self._has = np.array([s["has_uint32"] for s in st], dtype=bool)
            self._half = np.array([s["uinteger"] for s in st], dtype=np.uint64)
        has = self._has
        w0, w1 = (n_int + 1) // 2, n_int // 2  # words for the integers without / with a buffered half-word
        wi = np.where(has, w1, w0)
        raw = self._work("raw", (K, w0 + n_dbl), np.uint64)
        if self._rawf is None:
            self._rawf = [g.bit_generator.random_raw for g in self.rngs]
        if has.all() == has.any() and not (has[0] and w1 < w0):  # the usual case: the same words for all
            np.concatenate([f(w0 + n_dbl) for f in self._rawf], out=raw.reshape(-1))
        else:  # right-aligned: the uniforms line up
            for f, row, s in zip(self._rawf, raw, (w0 - wi).tolist()):
                row[s:] = f(w0 + n_dbl - s)
        # each problem's uint32 stream: [buffered half-word] low, high, low, high, ... of its words
        H = self._work("halves", (K, 1 + 2 * w0), np.uint64)
        area = raw[:, :w0]
        np.bitwise_and(area, _M32, out=H[:, 1::2])
        np.right_shift(area, _U32, out=H[:, 2::2])
        start = np.where(has, 2 * (w0 - w1), 1)
        if has.any():
            H[has, 2 * (w0 - w1)] = self._half[has]
        if has.all() or not has.any():  # the usual case: every problem at the same offset
            s0 = int(start[0])
            halves = H[:, s0:s0 + n_int]
        else:
            halves = H[np.arange(K)[:, None], start[:, None] + np.arange(n_int)]
        m = np.multiply(halves, np.uint64(high), out=self._work("lemire", (K, n_int), np.uint64))
        I = np.right_shift(m, _U32, out=self._work("ints", (K, n_int), np.uint64)).view(np.int64)
        u = np.right_shift(raw[:, w0:], _U11, out=self._work("u53", (K, n_dbl), np.uint64)).view(np.int64)
        U = np.multiply(u, _TWO53, out=self._work("unif", (K, n_dbl)))  # exact: u < 2**53
        new_has = has ^ bool(n_int % 2)  # a half-word is left over
        # NumPy keeps the high half of the last word a uint32 draw split
        new_half = np.where(wi > 0, area[:, -1] >> _U32, self._half) if w0 else self._half.copy()
        # Lemire's method redraws when the low 32 bits fall below (2**32 - high) % high (< high)
        low = np.bitwise_and(m, _M32, out=m)
        if self._force_redraw or low.min() < high:  # (almost never)
            sus = (low < np.uint64(high)).any(axis=1) | self._force_redraw
            thr = np.uint64((2 ** 32 - high) % high)
            for k in np.flatnonzero(sus).tolist():
                if self._force_redraw or (low[k] < thr).any():
                    I[k], U[k], new_has[k], new_half[k] = self._redraw(
                        k, int(wi[k]) + n_dbl, bool(has[k]), int(self._half[k]), high, n_int, n_dbl)
        self._has, self._half = new_has, new_half
        return I, U

    def _redraw(self, k, n_words, has, half, high, n_int, n_dbl):
        """Problem k's draws by NumPy itself: rewind the ``n_words`` words just taken, restore the buffered
        half-word, call ``integers`` and ``random``; returns them and the new buffer."""
        g = self.rngs[k]
        bg = g.bit_generator
        bg.advance(-n_words)
        st = bg.state
        st["has_uint32"], st["uinteger"] = int(has), int(half)
        bg.state = st
        I, U = g.integers(0, high, n_int), g.random(n_dbl)
        st = bg.state
        return I, U, bool(st["has_uint32"]), np.uint64(st["uinteger"])

    # ------------------------------------------------------------------ integers, uniforms, normals, in chunks
    def integers_random_normal(self, high: int, n_int: int, n_dbl: int, n_norm: int, *, ahead: int = 1):
        """Row k: ``rngs[k].integers(0, high, n_int)``, ``rngs[k].random(n_dbl)``, ``rngs[k].standard_normal(n_norm)``.

        ``ahead`` > 1 declares that the next ``ahead - 1`` calls ask for the same (the caller's draws do not
        depend on anything but the stream): the draws of that many iterations are then made at once, each
        generator's calls back to back, and handed out one iteration per call (each generator ends up that
        much further on, as in the uniform-only mode).

        Returns
        -------
        I : ndarray of int64, shape (K, n_int)
        U : ndarray, shape (K, n_dbl)
        N : ndarray, shape (K, n_norm)
        """
        ch = self._chunk
        key = (int(high), n_int, n_dbl, n_norm)
        if ch is None or ch["key"] != key or ch["pos"] >= ch["len"]:
            T = max(1, int(ahead))
            if not (self._raw and 1 < key[0] < 2 ** 32 and n_int % 2 == 0 and T > 1):
                self._chunk = None
                I, U = self.integers_random(high, n_int, n_dbl)
                return I, U, self.standard_normal(n_norm)
            self._chunk = ch = self._draw_chunk(key, T)
        t = ch["pos"]
        ch["pos"] += 1
        return ch["I"][:, t], ch["U"][:, t], ch["N"][:, t]

    def _draw_chunk(self, key, T):
        high, n_int, n_dbl, n_norm = key
        K = self.K
        if self._has is None:
            st = [g.bit_generator.state for g in self.rngs]
            self._has = np.array([x["has_uint32"] for x in st], dtype=bool)
            self._half = np.array([x["uinteger"] for x in st], dtype=np.uint64)
        if self._rawf is None:
            self._rawf = [g.bit_generator.random_raw for g in self.rngs]
        wi = n_int // 2  # an even count of uint32 draws: the same words with or without a buffered half-word
        nw = wi + n_dbl
        saved = [g.bit_generator.state for g in self.rngs]  # for the rare Lemire redraw
        raw = self._work("c_raw", (K, T, nw), np.uint64)
        N = self._work("c_norm", (K, T, n_norm))
        for f, nf, rk, Nk in zip(self._rawf, self._norm, raw, N):
            for t in range(T):
                rk[t] = f(nw)
                nf(out=Nk[t])
        has, half0 = self._has, self._half
        area = raw[..., :wi]
        H = self._work("c_halves", (K, T, 2 * wi + 1), np.uint64)  # [buffered half] low, high, ... per iteration
        np.bitwise_and(area, _M32, out=H[..., 1::2])
        np.right_shift(area, _U32, out=H[..., 2::2])
        H[:, 0, 0] = half0
        H[:, 1:, 0] = H[:, :-1, -1]  # the high half of an iteration's last word is the next one's buffered half
        m = self._work("c_lemire", (K, T, n_int), np.uint64)
        if has.any():
            np.copyto(m, np.where(has[:, None, None], H[..., :n_int], H[..., 1:n_int + 1]))
        else:
            np.copyto(m, H[..., 1:n_int + 1])
        m *= np.uint64(high)
        I = np.right_shift(m, _U32, out=self._work("c_ints", (K, T, n_int), np.uint64)).view(np.int64)
        u = np.right_shift(raw[..., wi:], _U11, out=self._work("c_u53", (K, T, n_dbl), np.uint64)).view(np.int64)
        U = np.multiply(u, _TWO53, out=self._work("c_unif", (K, T, n_dbl)))
        self._half = H[:, -1, -1].copy()  # (used up or not, NumPy keeps it)
        self._has = has.copy()
        low = np.bitwise_and(m, _M32, out=m)
        if low.min() < high or self._force_redraw:
            thr = np.uint64((2 ** 32 - high) % high)
            sus = (low < thr).any(axis=(1, 2)) | self._force_redraw
            for k in np.flatnonzero(sus).tolist():  # redrawn by NumPy itself from the saved state
                g, bg = self.rngs[k], self.rngs[k].bit_generator
                st = saved[k]
                st["has_uint32"], st["uinteger"] = int(has[k]), int(half0[k])  # the buffer as it really was
                bg.state = st
                for t in range(T):
                    I[k, t] = g.integers(0, high, n_int)
                    U[k, t] = g.random(n_dbl)
                    N[k, t] = g.standard_normal(n_norm)
                st = bg.state
                self._has[k], self._half[k] = bool(st["has_uint32"]), np.uint64(st["uinteger"])
        return {"key": key, "I": I, "U": U, "N": N, "pos": 0, "len": T}

    def _sync(self) -> None:
        """Write the buffered half-words back into the generators (before a NumPy call that reads them)."""
        if self._has is not None:
            for g, h, v in zip(self.rngs, self._has.tolist(), self._half.tolist()):
                bg = g.bit_generator
                st = bg.state
                if st["has_uint32"] != h or st["uinteger"] != v:
                    st["has_uint32"], st["uinteger"] = int(h), int(v)
                    bg.state = st
            self._has = self._half = None

    def finish(self) -> None:
        """End of the run: each generator's state as NumPy's own calls would have left it."""
        self._sync()


_RAW_OK: bool | None = None


def _raw_ok() -> bool:
    """Once per process: do raw-word integers give NumPy's own draws and end states here?"""
    global _RAW_OK
    if _RAW_OK is None:
        try:
            _RAW_OK = raw_matches_numpy() and chunks_match_numpy()
        except Exception:  # pragma: no cover - any surprise means: use NumPy's calls
            _RAW_OK = False
    return _RAW_OK


def raw_matches_numpy(*, force_redraw: bool = False) -> bool:
    """Compare raw-word :meth:`Streams.integers_random` with NumPy's calls (3 streams, several ranges, with and
    without a buffered half-word, ranges where Lemire's method often redraws); ``force_redraw`` sends every row
    through NumPy's own redraw."""
    for seed, pre, high, n_int, n_dbl in ((0, 0, 30, 112, 7), (1, 1, 30, 112, 3), (2, 1, 7, 9, 4), (3, 0, 5, 3, 0),
                                          (4, 2, 2 ** 31 + 5, 41, 2), (5, 1, 2 ** 32 - 7, 6, 1)):
        a = [np.random.default_rng(seed + i) for i in range(3)]
        b = [np.random.default_rng(seed + i) for i in range(3)]
        for i, (x, y) in enumerate(zip(a, b)):
            x.integers(0, 3, pre + i)  # leave a buffered half-word, or not
            y.integers(0, 3, pre + i)
        S = Streams(a, raw=True)
        S._force_redraw = force_redraw
        for _ in range(3):
            I, U = S.integers_random(high, n_int, n_dbl)
            for k, g in enumerate(b):
                if not (np.array_equal(I[k], g.integers(0, high, n_int)) and np.array_equal(U[k], g.random(n_dbl))):
                    return False
        S.finish()
        if any(x.bit_generator.state != y.bit_generator.state for x, y in zip(a, b)):
            return False
    return True


def chunks_match_numpy(*, force_redraw: bool = False) -> bool:
    """Compare :meth:`Streams.integers_random_normal` in chunks with NumPy's calls (3 streams, with and without
    a buffered half-word, a range where Lemire's method often redraws, end states compared)."""
    for seed, pre, high, n_int, n_dbl, n_norm, ahead, calls in ((0, 0, 30, 112, 7, 9, 4, 9), (1, 1, 30, 112, 3, 5, 3, 7),
                                                               (2, 1, 2 ** 31 + 5, 40, 2, 3, 5, 6), (3, 0, 7, 10, 0, 1, 2, 3)):
        a = [np.random.default_rng(seed + i) for i in range(3)]
        b = [np.random.default_rng(seed + i) for i in range(3)]
        for i, (x, y) in enumerate(zip(a, b)):
            x.integers(0, 3, pre + i)
            y.integers(0, 3, pre + i)
        S = Streams(a, raw=True)
        S._force_redraw = force_redraw
        for c in range(calls):
            I, U, N = S.integers_random_normal(high, n_int, n_dbl, n_norm, ahead=ahead)
            for k, g in enumerate(b):
                if not (np.array_equal(I[k], g.integers(0, high, n_int)) and np.array_equal(U[k], g.random(n_dbl))
                        and np.array_equal(N[k], g.standard_normal(n_norm))):
                    return False
        for g in b:  # the chunk drew ahead to the end of its last block
            left = (-calls) % ahead
            for _ in range(left):
                g.integers(0, high, n_int), g.random(n_dbl), g.standard_normal(n_norm)
        S.finish()
        if any(x.bit_generator.state != y.bit_generator.state for x, y in zip(a, b)):
            return False
    return True
