"""Filtered-white-noise wind, eqs. 8-9 (defaults eqs. 40-41), discretised exactly.

One white-noise source ``nu`` of power spectral density ``intensity`` (unit by default: what
Simulink's band-limited white noise gives at noise power 1) drives every filter
``k/(a2 s^2 + a1 s + 1)`` of the force sum and of the moment sum (docs/conventions.md). The filters are
linear, so over one frame of length dt the state propagates exactly as

    w[k+1] = Ad w[k] + e[k],   Ad = expm(A dt),   e ~ N(0, Qd),   Qd = int_0^dt e^As b q b' e^A's ds

(Van Loan's method), whatever dt is: the wind's statistics do not depend on the frame rate. The
state starts from the stationary distribution, so the wind is statistically steady from t = 0.
The force and moment are held over a frame (the filters' bandwidth is below 1 rad/s).
"""
from __future__ import annotations

import math
from itertools import repeat

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

from tandem_common import jit
from tandem_common.jit import kernel

from .sensors import block_stream

# eq. 40: F_W = nu [15/(6s^2+5s+1) - 40/(16s^2+8s+1)];  eq. 41: M_W = nu 2/(4s^2+4s+1)
PAPER_FORCE_FILTERS = ((15.0, 6.0, 5.0), (-40.0, 16.0, 8.0))
PAPER_MOMENT_FILTERS = ((2.0, 4.0, 4.0),)

_BLOCK = 2048  # frames of noise drawn per numpy call


def state_space(force_filters, moment_filters):
    """Continuous (A, b, c_F, c_M) of all filters side by side, driven by the one nu.

    Each filter ``k/(a2 s^2 + a1 s + 1)`` is a 2-state block (1 state if a2 = 0).
    """
    blocks = []
    for k, a2, a1 in list(force_filters) + list(moment_filters):
        if a2 > 0.0:
            blocks.append((np.array([[0.0, 1.0], [-1.0 / a2, -a1 / a2]]), np.array([0.0, k / a2]), np.array([1.0, 0.0])))
        else:
            blocks.append((np.array([[-1.0 / a1]]), np.array([k / a1]), np.array([1.0])))
    n = sum(len(b) for _, b, _ in blocks)
    A = np.zeros((n, n))
    b = np.zeros(n)
    cF = np.zeros(n)
    cM = np.zeros(n)
    i = 0
    for j, (Ab, bb, cb) in enumerate(blocks):
        m = len(bb)
        A[i:i + m, i:i + m] = Ab
        b[i:i + m] = bb
        (cF if j < len(force_filters) else cM)[i:i + m] = cb
        i += m
    return A, b, cF, cM


def stationary_std(force_filters, moment_filters, intensity: float = 1.0) -> tuple[float, float]:
    """Steady-state standard deviations (F_W in N, M_W in N m) from the Lyapunov equation."""
    A, b, cF, cM = state_space(force_filters, moment_filters)
    P = solve_continuous_lyapunov(A, -intensity * np.outer(b, b))
    return math.sqrt(max(cF @ P @ cF, 0.0)), math.sqrt(max(cM @ P @ cM, 0.0))


def _psd_factor(Q: np.ndarray) -> np.ndarray:
    """L with L L' = Q for a symmetric positive semi-definite Q (Cholesky fails on rank loss)."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


class Wind:
    """Wind force and moment, one frame at a time, from a seeded generator."""

    def __init__(self, rng: np.random.Generator, dt_s: float, intensity: float,
                 force_filters=PAPER_FORCE_FILTERS, moment_filters=PAPER_MOMENT_FILTERS):
        self.enabled = intensity > 0.0 and (len(force_filters) + len(moment_filters)) > 0
        self.F_W_N = 0.0
        self.M_W_Nm = 0.0
        #: ``step`` without setting ``F_W_N`` and ``M_W_Nm``: the next frame's pair, one call into C
        #: (a caller that keeps the pair itself, the session)
        self.next_frame = repeat((0.0, 0.0)).__next__
        if not self.enabled:
            return
        A, b, cF, cM = state_space(force_filters, moment_filters)
        n = len(b)
        q = intensity * np.outer(b, b)
        # Van Loan: expm([[-A, Q], [0, A']] dt) = [[., G12], [0, G22]]; Ad = G22', Qd = Ad G12
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = -A
        M[:n, n:] = q
        M[n:, n:] = A.T
        G = expm(M * dt_s)
        Ad = G[n:, n:].T
        Qd = Ad @ G[:n, n:]
        self._rng = rng
        self._L = _psd_factor(Qd)
        # Ad is block diagonal: keep each row's non-zero entries only
        self._Ad = [tuple((j, a) for j, a in enumerate(row) if a != 0.0) for row in Ad.tolist()]
        self._cF = cF.tolist()
        self._cM = cM.tolist()
        self._n = n
        self._advance = frame_step(self._Ad, self._cF, self._cM)
        P = solve_continuous_lyapunov(A, -q)
        self._w = (_psd_factor(P) @ rng.standard_normal(n)).tolist()
        if jit.ENABLED:     # the block kernel's operands: Ad's rows padded, with their lengths
            m = max(len(row) for row in self._Ad)
            self._rows_j = np.zeros((n, m), dtype=np.int64)
            self._rows_a = np.zeros((n, m))
            for i, row in enumerate(self._Ad):
                for t, (j, a) in enumerate(row):
                    self._rows_j[i, t], self._rows_a[i, t] = j, a
            self._row_n = np.array([len(row) for row in self._Ad], dtype=np.int64)
            self._cF_a, self._cM_a = np.array(self._cF), np.array(self._cM)
        # one block of frames at a time (``_block``), handed out a frame a call: one call into C
        self._next = self.next_frame = block_stream(self._block)
        self._output()

    def _output(self) -> None:
        w = self._w
        self.F_W_N = sum(c * v for c, v in zip(self._cF, w))
        self.M_W_Nm = sum(c * v for c, v in zip(self._cM, w))

    def step(self) -> tuple[float, float]:
        """Advance one frame; returns (F_W_N, M_W_Nm) to hold over the next frame."""
        if not self.enabled:
            return 0.0, 0.0
        fm = self._next()
        self.F_W_N, self.M_W_Nm = fm
        return fm

    def _block(self):
        """The next ``_BLOCK`` frames' (F_W_N, M_W_Nm), as an iterator, and the filters' state
        ``_w`` after them: the block's noise drawn as one array (each frame's ``e``, the same
        numbers in the same order as a draw a frame), the filters stepped through the block by
        ``_wind_block`` when kernels are compiled, else by ``frame_step``'s ``advance`` a frame
        at a time; both are the same arithmetic in the same order, to the last bit
        (tests/unit/test_wind.py)."""
        E = self._rng.standard_normal((_BLOCK, self._n)) @ self._L.T
        if jit.ENABLED:
            w, F, M = _wind_block(np.array(self._w), E, self._rows_j, self._rows_a, self._row_n,
                                  self._cF_a, self._cM_a)
            self._w = w.tolist()
            return zip(F.tolist(), M.tolist())
        advance, w, F, M = self._advance, self._w, [], []
        for e in E.tolist():
            w, f, m = advance(w, e)
            F.append(f)
            M.append(m)
        self._w = w
        return zip(F, M)


@kernel
def _wind_block(w, E, rows_j, rows_a, row_n, cF, cM):
    """``frame_step``'s ``advance`` over the frames of ``E`` (one row of noise a frame) from the
    state ``w``: the state after them and each frame's force and moment. The same sums as the
    straight-line code, term by term: each row of ``Ad`` from 0.0 over its non-zero entries in
    order (``rows_j``, ``rows_a``, the first ``row_n`` of each row), then its noise; ``c_F w'``
    and ``c_M w'`` from 0.0 over every entry, zeros included."""
    frames, n = E.shape
    F = np.empty(frames)
    M = np.empty(frames)
    w = w.copy()
    new = np.empty(n)
    for k in range(frames):
        for i in range(n):
            acc = 0.0
            for t in range(row_n[i]):
                acc = acc + rows_a[i, t] * w[rows_j[i, t]]
            new[i] = acc + E[k, i]
        f = 0.0
        m = 0.0
        for i in range(n):
            f = f + cF[i] * new[i]
        for i in range(n):
            m = m + cM[i] * new[i]
        F[k] = f
        M[k] = m
        for i in range(n):
            w[i] = new[i]
    return w, F, M


def frame_step(Ad_rows, cF, cM):
    """``advance(w, e) -> (w', F_W, M_W)``: one frame of the filters, ``w' = Ad w + e``, and the
    force and moment of ``w'`` (``c_F w'``, ``c_M w'``), as straight-line code written for these
    coefficients (``Ad_rows``: each row's non-zero entries as ``(column, value)``).

    The arithmetic is the loops' it replaces, term by term: each sum starts from 0.0 and adds its
    products left to right (what ``sum`` does on Python 3.11; 3.12's ``sum`` compensates its
    rounding, this does not), zero coefficients of ``c_F`` and ``c_M`` included, so the wind is
    the same to the last bit; the interpreter's cost is about a quarter of the loops'. The coefficients
    are written as ``repr`` of the floats, which reads back to the same doubles.
    """
    n = len(Ad_rows)
    ws = ", ".join(f"w{j}" for j in range(n)) + ","
    es = ", ".join(f"e{j}" for j in range(n)) + ","

    def total(terms):
        return " + ".join(["0.0"] + [f"{a!r} * {v}" for a, v in terms])

    lines = ["def advance(w, e):", f"    {ws} = w", f"    {es} = e"]
    lines += [f"    n{i} = {total([(a, f'w{j}') for j, a in row])} + e{i}" for i, row in enumerate(Ad_rows)]
    new = [f"n{i}" for i in range(n)]
    lines.append(f"    return [{', '.join(new)}], {total(zip(cF, new))}, {total(zip(cM, new))}")
    scope: dict = {}
    exec("\n".join(lines), scope)     # noqa: S102 - our own source, built from floats
    return scope["advance"]
