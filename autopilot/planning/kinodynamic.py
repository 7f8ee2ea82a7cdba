"""Optimal connection of two states of a linear plant: the steering function of kinodynamic RRT*
(Webb and van den Berg, ICRA 2013), pure (no I/O, no clock, no random state).

The plant is ``xdot = A x + B u + c`` (eq. 10); a connection from ``x0`` to ``x1`` of free
duration ``tau`` costs ``c(pi) = integral_0^tau (1 + u^T R u) dt`` (eq. 11). For a fixed
``tau`` the optimal cost is

    c(tau) = tau + (x1 - xbar(tau))^T G(tau)^-1 (x1 - xbar(tau))

with ``xbar`` the zero-input solution from ``x0`` (with ``c``) and the weighted controllability
Gramian ``G_dot = A G + G A^T + B R^-1 B^T``, ``G(0) = 0`` (eq. 14). The best duration ``tau*``
minimises it (``c_dot`` of eq. 12 vanishes there). With ``d = G(tau*)^-1 (x1 - xbar(tau*))``
(eq. 13) the trajectory solves the composite system (eqs. 15-16)

    [x; y]' = [[A, B R^-1 B^T], [0, -A^T]] [x; y] + [c; 0],   x(tau*) = x1, y(tau*) = d,

and the input is ``u = R^-1 B^T y``.

Two paths:

- the double integrator in closed form (``tau*`` a root of a quartic; every positive real root is
  evaluated and the cheapest taken), vectorised over many pairs (``di_cost_batch``);
- any linear model numerically: ``c(tau)`` on a log grid then refined with scipy's bounded scalar
  minimiser; ``G`` and ``xbar`` from one matrix exponential of an augmented matrix (Van Loan), the
  trajectory from the exponential of the composite matrix itself (no ODE stepping).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

DOUBLE_INTEGRATOR = "double_integrator"
EXPM_THETA = 0.5      # scale each matrix to a 1-norm at most this, then Taylor to degree 14
EXPM_DEGREE = 14


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of one matrix or a stack ``(..., k, k)``: scaling and squaring with a
    Taylor polynomial, matrix products only. The truncation at norm 0.5 is below
    ``0.5^15/15! = 2e-17``. (scipy.linalg.expm would do, but its LAPACK solves run on threaded
    OpenBLAS: on a busy machine each call of these small matrices took 200 times longer, 18 ms
    instead of 0.09; products do not suffer.)"""
    M = np.asarray(M, float)
    shape = M.shape
    X = M.reshape((-1,) + shape[-2:])
    k = shape[-1]
    norm = np.abs(X).sum(axis=-2).max(axis=-1)
    with np.errstate(divide="ignore"):
        sq = np.where(norm > EXPM_THETA, np.ceil(np.log2(np.maximum(norm, 1e-300) / EXPM_THETA)), 0.0)
    sq = sq.astype(int)
    out = np.empty_like(X)
    eye = np.eye(k)
    for s_ in np.unique(sq):
        sel = sq == s_
        Y = X[sel] / (2.0 ** s_)
        E = eye + Y / EXPM_DEGREE
        for j in range(EXPM_DEGREE - 1, 0, -1):     # Horner: I + Y/1 (I + Y/2 (I + ...))
            E = eye + (Y @ E) / j
        for _ in range(s_):
            E = E @ E
        out[sel] = E
    return out.reshape(shape)


HOVER = "hover"


@dataclass(frozen=True, eq=False)
class LinearModel:
    """``xdot = A x + B u + c`` with control weight ``R`` (eq. 10-11).

    ``kind`` names the structure the planner and the world rely on: where position, velocity and
    acceleration sit (``outputs``), and for ``hover`` the vehicle constants that turn the state and
    input into pitch and thrust.
    """
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    R: np.ndarray
    kind: str = "generic"
    consts: dict = field(default_factory=dict)

    def __post_init__(self):
        A = np.asarray(self.A, float)
        B = np.asarray(self.B, float)
        n = A.shape[0]
        B = B.reshape(n, -1)
        c = np.zeros(n) if self.c is None else np.asarray(self.c, float).reshape(n)
        R = np.atleast_2d(np.asarray(self.R, float))
        if A.shape != (n, n) or R.shape != (B.shape[1], B.shape[1]):
            raise ValueError(f"LinearModel: A is {A.shape}, B {B.shape}, R {R.shape}: not conformable")
        if np.any(np.linalg.eigvalsh(0.5 * (R + R.T)) <= 0.0):
            raise ValueError("LinearModel: R must be positive definite")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "R", R)
        Rinv = np.linalg.inv(R)
        object.__setattr__(self, "Rinv", Rinv)
        object.__setattr__(self, "Q", B @ Rinv @ B.T)      # B R^-1 B^T

    @property
    def n(self) -> int:
        return self.A.shape[0]

    # -- constructors -----------------------------------------------------------------------
    @staticmethod
    def double_integrator(n_axes: int, r_weight: float) -> "LinearModel":
        """State ``[p_1..p_n, v_1..v_n]``, input the accelerations, ``R = r_weight I``."""
        if not r_weight > 0.0:
            raise ValueError(f"double integrator: r_weight = {r_weight!r} must be > 0")
        k = n_axes
        A = np.zeros((2 * k, 2 * k))
        A[:k, k:] = np.eye(k)
        B = np.zeros((2 * k, k))
        B[k:, :] = np.eye(k)
        return LinearModel(A, B, np.zeros(2 * k), r_weight * np.eye(k), DOUBLE_INTEGRATOR,
                           {"r": float(r_weight), "axes": k})

    @staticmethod
    def double_integrator_2d(r_weight: float) -> "LinearModel":
        """The planning model: state ``[x, z, xd, zd]``, input ``[xdd, zdd]`` (the kinematic
        acceleration; gravity enters only the limits: pitch ``th = -atan2(xdd, zdd + g)``, thrust
        ``F = (m+m_p) |(xdd, zdd + g)|``).

        Why the double integrator and not the triple (jerk input): the acceleration it plans is
        what the outer loop takes, ``x_d, xd_d, xdd_d`` directly (eqs. 19-21), with no further
        differentiation; its optimal duration ``tau*`` stays a root of a quartic, so steering is a
        closed form vectorised over many pairs (the triple integrator gives a degree-6 polynomial
        and a 6-D state to sample); and the steps of the planned acceleration at the nodes (the
        input is linear in time within a connection, continuous in neither its value nor slope at
        a node) are smoothed by the controller's command filter on ``th_d`` (``CTL_CMD_WN``).
        """
        return LinearModel.double_integrator(2, r_weight)

    @staticmethod
    def hover_linearisation(m_kg: float, m_p_kg: float, l_m: float, l_p_m: float, g: float,
                            R) -> "LinearModel":
        """Eq. 3, the paper's linearisation at hover, state ``[x, z, th, xd, zd, thd]``, input
        ``[dF, M]`` (collective above hover, moment), with the sign of docs/conventions.md:

            xdd = -g th,   zdd = dF/(m+m_p),   thdd = (m_p l_p g/I_yy) th + M/I_yy,
            I_yy = m l^2/8 + m_p l_p^2.

        Not nilpotent (the payload term makes the pitch open-loop unstable), so it takes the
        numerical steering path."""
        mt = m_kg + m_p_kg
        I = m_kg * l_m ** 2 / 8.0 + m_p_kg * l_p_m ** 2
        if not (mt > 0 and I > 0):
            raise ValueError(f"hover linearisation: mass {mt!r} kg and inertia {I!r} kg m^2 must be > 0")
        return LinearModel.hover(mt, I, m_p_kg * l_p_m * g / I, g, R)

    @staticmethod
    def hover(mass_kg: float, I_yy: float, k_pitch_ps2: float, g: float, R) -> "LinearModel":
        """Eq. 3 from its three terms: the mass ``m+m_p``, the inertia ``I_yy`` and the payload's
        pitch term ``k = m_p l_p g/I_yy`` (``thdd = k th + M/I_yy``). The mission planner builds
        it so from the adaptive loops' estimates (``mission_plan.PlanVehicle``)."""
        mt, I = mass_kg, I_yy
        if not (mt > 0 and I > 0 and math.isfinite(k_pitch_ps2)):
            raise ValueError(f"hover linearisation: mass {mt!r} kg and inertia {I!r} kg m^2 must be > 0, "
                             f"the pitch term {k_pitch_ps2!r} finite")
        A = np.zeros((6, 6))
        A[0, 3] = A[1, 4] = A[2, 5] = 1.0
        A[3, 2] = -g
        A[5, 2] = k_pitch_ps2
        B = np.zeros((6, 2))
        B[4, 0] = 1.0 / mt
        B[5, 1] = 1.0 / I
        R = np.diag([R, R]) if np.ndim(R) == 0 else np.asarray(R, float)
        return LinearModel(A, B, np.zeros(6), R, HOVER, {"mass_kg": mt, "I_yy": I, "g": float(g)})

    # -- what the planner and the world read ------------------------------------------------
    def state_from(self, x_m, z_m, xd_mps=0.0, zd_mps=0.0) -> np.ndarray:
        """A full state at this position and velocity (level and not rotating for ``hover``)."""
        if self.kind == DOUBLE_INTEGRATOR and self.consts["axes"] == 2:
            return np.array([x_m, z_m, xd_mps, zd_mps], float)
        if self.kind == HOVER:
            return np.array([x_m, z_m, 0.0, xd_mps, zd_mps, 0.0], float)
        raise ValueError(f"state_from: the {self.kind} model has no planar position")

    @property
    def pos_idx(self) -> tuple[int, int]:
        return (0, 1)

    @property
    def vel_idx(self) -> tuple[int, int]:
        return (2, 3) if self.kind == DOUBLE_INTEGRATOR else (3, 4)

    def outputs(self, x: np.ndarray, u: np.ndarray):
        """``(x, z, xd, zd, xdd, zdd)`` from states ``(..., n)`` and inputs ``(..., m)``."""
        x = np.asarray(x)
        u = np.asarray(u)
        if self.kind == DOUBLE_INTEGRATOR:
            return x[..., 0], x[..., 1], x[..., 2], x[..., 3], u[..., 0], u[..., 1]
        if self.kind == HOVER:
            g, mt = self.consts["g"], self.consts["mass_kg"]
            return x[..., 0], x[..., 1], x[..., 3], x[..., 4], -g * x[..., 2], u[..., 0] / mt
        raise ValueError(f"outputs: the {self.kind} model has no planar position")


# ============================================================================================
# connections
# ============================================================================================

class Connection:
    """An optimal trajectory from ``x0`` to ``x1`` of duration ``tau_s`` and cost ``cost``;
    ``state(t)`` and ``input(t)`` take a scalar or an array of times in ``[0, tau_s]``."""
    model: LinearModel
    x0: np.ndarray
    x1: np.ndarray
    tau_s: float
    cost: float

    def state(self, t):
        raise NotImplementedError

    def input(self, t):
        raise NotImplementedError

    def speed_bound(self) -> float:
        """An upper bound of the planar speed ``|(xd, zd)|`` over the connection."""
        raise NotImplementedError

    def outputs(self, t):
        return self.model.outputs(self.state(t), self.input(t))


class PolyConnection(Connection):
    """The double integrator's closed form: per axis ``u(t) = alpha + beta t``, so velocity is
    quadratic and position cubic in ``t``."""

    def __init__(self, model, x0, x1, tau_s, cost):
        self.model, self.x0, self.x1 = model, np.asarray(x0, float), np.asarray(x1, float)
        self.tau_s, self.cost = float(tau_s), float(cost)
        k = model.consts["axes"]
        r = model.consts["r"]
        p0, v0, p1, v1 = self.x0[:k], self.x0[k:], self.x1[:k], self.x1[k:]
        tau = self.tau_s
        if tau > 0.0:
            dp = p1 - p0 - v0 * tau
            dv = v1 - v0
            # d = G^-1 (x1 - xbar), G^-1 = r [[12/tau^3, -6/tau^2], [-6/tau^2, 4/tau]] per axis
            d1 = r * (12.0 * dp / tau ** 3 - 6.0 * dv / tau ** 2)
            d2 = r * (-6.0 * dp / tau ** 2 + 4.0 * dv / tau)
            # y(t) = exp(A^T (tau - t)) d: y_v = d2 + (tau - t) d1, u = y_v / r
            self.alpha = (d2 + tau * d1) / r
            self.beta = -d1 / r
        else:
            self.alpha = np.zeros(k)
            self.beta = np.zeros(k)
        self.k = k

    def state(self, t):
        t = np.asarray(t, float)[..., None]
        k = self.k
        p0, v0 = self.x0[:k], self.x0[k:]
        a, b = self.alpha, self.beta
        p = p0 + v0 * t + a * t ** 2 / 2.0 + b * t ** 3 / 6.0
        v = v0 + a * t + b * t ** 2 / 2.0
        return np.concatenate([p, v], axis=-1)

    def input(self, t):
        t = np.asarray(t, float)[..., None]
        return self.alpha + self.beta * t

    def velocity_extremes(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact least and largest velocity of each axis over ``[0, tau]``."""
        v0 = self.x0[self.k:]
        a, b, tau = self.alpha, self.beta, self.tau_s
        cands = [v0, v0 + a * tau + b * tau ** 2 / 2.0]
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = np.where(b != 0.0, -a / b, -1.0)
        inside = (ts > 0.0) & (ts < tau)
        vt = v0 + a * ts + b * ts ** 2 / 2.0
        cands.append(np.where(inside, vt, v0))
        c = np.stack(cands)
        return c.min(axis=0), c.max(axis=0)

    def speed_bound(self) -> float:
        lo, hi = self.velocity_extremes()
        return float(np.sqrt(np.sum(np.maximum(np.abs(lo), np.abs(hi)) ** 2)))


class ExpmConnection(Connection):
    """Any linear model: ``[x; y; 1](t) = expm(W (t - tau/2)) [x(tau/2); y(tau/2); 1]`` with the
    composite matrix ``W = [[A, B R^-1 B^T, c], [0, -A^T, 0], [0, 0, 0]]`` (eqs. 15-16)."""

    def __init__(self, model, x0, x1, tau_s, cost, x_mid, y_mid):
        self.model, self.x0, self.x1 = model, np.asarray(x0, float), np.asarray(x1, float)
        self.tau_s, self.cost = float(tau_s), float(cost)
        self.W = composite_matrix(model)
        # propagated from the midpoint tau/2 both ways (see _midpoint_solve: the same solution
        # as from the final condition of eq. 16, with half the growth of an unstable mode)
        self.mid = np.concatenate([np.asarray(x_mid, float), np.asarray(y_mid, float), [1.0]])
        self._vmax = None

    def _xy(self, t):
        t = np.asarray(t, float)
        s = t.reshape(-1) - 0.5 * self.tau_s
        if len(s) >= 8 and np.ptp(np.diff(s)) <= 1e-9 * max(abs(s[1] - s[0]), 1e-300) and s[1] != s[0]:
            # evenly spaced (the collision check, dense sampling): powers of one step's
            # exponential, outwards from the sample nearest the midpoint
            E = expm((s[1] - s[0]) * self.W)
            Einv = expm(-(s[1] - s[0]) * self.W)
            k = int(np.argmin(np.abs(s)))
            out = np.empty((len(s), len(self.mid)))
            out[k] = expm(s[k] * self.W) @ self.mid
            for i in range(k + 1, len(s)):
                out[i] = E @ out[i - 1]
            for i in range(k - 1, -1, -1):
                out[i] = Einv @ out[i + 1]
            xy = out
        else:
            xy = expm(s[:, None, None] * self.W) @ self.mid
        return xy.reshape(t.shape + (xy.shape[-1],))

    def state(self, t):
        return self._xy(t)[..., :self.model.n]

    def input(self, t):
        n = self.model.n
        y = self._xy(t)[..., n:2 * n]
        return y @ (self.model.Rinv @ self.model.B.T).T

    def speed_bound(self) -> float:
        """Largest speed on a grid of 201 points plus the largest acceleration times half the
        grid step (the speed between two grid points exceeds the nearer one's by at most that, to
        first order), plus 5 %."""
        if self._vmax is None:
            t = np.linspace(0.0, self.tau_s, 201)
            _, _, xd, zd, xdd, zdd = self.outputs(t)
            h = self.tau_s / 200.0
            v = np.hypot(xd, zd).max() + np.hypot(xdd, zdd).max() * h / 2.0
            self._vmax = float(1.05 * v + 1e-9)
        return self._vmax


# ============================================================================================
# the double integrator in closed form, vectorised
# ============================================================================================

def di_coefficients(x0, x1, r):
    """``(a, b, q)`` of ``c(tau) = tau + a/tau - b/tau^2 + q/tau^3`` for batches of double-
    integrator pairs ``(..., 2k)``: per axis with ``P = p1 - p0``,

        a = 4 r (v0^2 + v0 v1 + v1^2),  b = 12 r P (v0 + v1),  q = 12 r P^2

    (from ``G^-1 = r [[12/tau^3, -6/tau^2], [-6/tau^2, 4/tau]]`` and ``x1 - xbar = [P - v0 tau,
    v1 - v0]``), summed over the axes."""
    x0 = np.asarray(x0, float)
    x1 = np.asarray(x1, float)
    k = x0.shape[-1] // 2
    if k == 2:          # the planar case column by column (sums over a short axis are slow)
        x0, x1 = np.broadcast_arrays(x0, x1)
        Px, Pz = x1[..., 0] - x0[..., 0], x1[..., 1] - x0[..., 1]
        ux, uz, wx, wz = x0[..., 2], x0[..., 3], x1[..., 2], x1[..., 3]
        a = (4.0 * r) * ((ux * ux + ux * wx + wx * wx) + (uz * uz + uz * wz + wz * wz))
        b = (12.0 * r) * (Px * (ux + wx) + Pz * (uz + wz))
        q = (12.0 * r) * (Px * Px + Pz * Pz)
        return a, b, q
    P = x1[..., :k] - x0[..., :k]
    v0, v1 = x0[..., k:], x1[..., k:]
    a = 4.0 * r * np.sum(v0 * v0 + v0 * v1 + v1 * v1, axis=-1)
    b = 12.0 * r * np.sum(P * (v0 + v1), axis=-1)
    q = 12.0 * r * np.sum(P * P, axis=-1)
    return a, b, q


FERRARI_MIN_PAIRS = 24


def _quartic_ferrari(a, b, q):
    """Roots of ``tau^4 - a tau^2 + 2 b tau - 3 q`` by Ferrari (the quartic is already depressed):
    the largest root ``m`` of the resolvent cubic ``m^3 - a m^2 + (a^2/4 + 3 q) m - b^2/2``
    (Cardano or the trigonometric form, polished by Newton) splits it into ``(tau^2 - w tau + m -
    a/2 + b/w) (tau^2 + w tau + m - a/2 - b/w)`` with ``w = sqrt(2 m)``; ``b = 0`` is biquadratic.
    Returns the candidate positive roots ``(N, 3)`` (NaN where not real; the second factor's
    other root ``(-w - sqrt(.))/2`` is never positive). About 5 times cheaper per pair than the
    eigenvalues of the companion matrix, dearer for a handful of pairs."""
    a = np.asarray(a, float); b = np.asarray(b, float); q = np.asarray(q, float)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        a2 = a * a
        hb2 = 0.5 * b * b
        B = 0.25 * a2 + 3.0 * q           # resolvent m^3 - a m^2 + B m - b^2/2, m = y + a/3:
        P = 3.0 * q - a2 / 12.0           # y^3 + P y + Qc
        Qc = a * (a2 / 108.0 + q) - hb2
        D = 0.25 * Qc * Qc + P * P * P / 27.0
        sq = np.sqrt(np.maximum(D, 0.0))
        y1 = np.cbrt(-0.5 * Qc + sq) + np.cbrt(-0.5 * Qc - sq)
        Pn = np.minimum(P, -1e-300)
        arg = np.clip((1.5 * Qc / Pn) * np.sqrt(-3.0 / Pn), -1.0, 1.0)
        y3 = 2.0 * np.sqrt(-Pn / 3.0) * np.cos(np.arccos(arg) / 3.0)
        m = np.where(D > 0, y1, y3) + a / 3.0
        for _ in range(2):
            f = ((m - a) * m + B) * m - hb2
            fp = (3.0 * m - 2.0 * a) * m + B
            m = m - np.where(fp > 0, f / fp, 0.0)
        m = np.maximum(m, 0.0)
        w = np.sqrt(2.0 * m)
        bq = ~(w > 1e-12 * (1.0 + np.abs(a)))      # b = 0: biquadratic, Ferrari's m is 0 there
        k = np.where(bq, 0.0, b / w)
        tol = 1e-12 * (2.0 * m + 4.0 * np.abs(m - 0.5 * a) + 4.0 * np.abs(k) + 1e-300)
        d1 = 2.0 * (a - m) - 4.0 * k          # tau^2 - w tau + (m - a/2 + k)
        d2 = 2.0 * (a - m) + 4.0 * k          # tau^2 + w tau + (m - a/2 - k)
        s1 = np.where(d1 >= -tol, np.sqrt(np.maximum(d1, 0.0)), np.nan)
        s2 = np.where(d2 >= -tol, np.sqrt(np.maximum(d2, 0.0)), np.nan)
        tb = np.sqrt(np.maximum(0.5 * (a + np.sqrt(a2 + 12.0 * q)), 0.0))
        t = np.empty(a.shape + (3,))
        t[..., 0] = np.where(bq, tb, 0.5 * (w + s1))
        t[..., 1] = np.where(bq, np.nan, 0.5 * (w - s1))
        t[..., 2] = np.where(bq, np.nan, 0.5 * (s2 - w))
    return t


def di_cost_batch(x0, x1, r, ferrari: bool | None = None):
    """Optimal ``(tau, cost)`` of double-integrator pairs, arrays broadcast to ``(N, 2k)``.

    ``c_dot(tau) = 0`` is ``tau^4 - a tau^2 + 2 b tau - 3 q = 0``. Its roots come from the
    eigenvalues of the companion matrices (one batched call), are polished by two Newton steps,
    and the cost is evaluated at every positive real one; the cheapest wins (``c`` may have two
    local minima). From ``FERRARI_MIN_PAIRS`` pairs on, the roots come from Ferrari's formula
    instead (the same roots to about 1e-13, cheaper in bulk). The same state at rest gives ``tau =
    cost = 0`` (in motion it is a loop, of cost ``2 sqrt(a)``). ``ferrari`` forces the path
    (None: by the number of pairs)."""
    x0, x1 = np.broadcast_arrays(np.atleast_2d(np.asarray(x0, float)), np.atleast_2d(np.asarray(x1, float)))
    a, b, q = di_coefficients(x0, x1, r)
    N = a.shape[0]
    if (N >= FERRARI_MIN_PAIRS) if ferrari is None else ferrari:
        t = _quartic_ferrari(a, b, q)
    else:
        C = np.zeros((N, 4, 4))
        C[:, 0, 1] = a            # monic tau^4 + 0 tau^3 - a tau^2 + 2b tau - 3q
        C[:, 0, 2] = -2.0 * b
        C[:, 0, 3] = 3.0 * q
        C[:, 1, 0] = C[:, 2, 1] = C[:, 3, 2] = 1.0
        roots = np.linalg.eigvals(C)                       # (N, 4) complex
        tr = roots.real
        real = np.abs(roots.imag) <= 1e-6 * (1.0 + np.abs(roots))
        t = np.where(real & (tr > 0.0), tr, np.nan)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # the cheapest candidate root: the cost is flat at a root (c_dot = 0), so the roots'
        # rounding hardly moves it; then two Newton steps on the quartic polish the chosen one
        u = 1.0 / t
        cost = t + u * (a[:, None] + u * (q[:, None] * u - b[:, None]))
        cost = np.where(t > 0.0, cost, np.inf)
        cost = np.where(np.isnan(cost), np.inf, cost)
        j = np.argmin(cost, axis=1)
        rows = np.arange(N)
        tau = t[rows, j]
        same = ~np.isfinite(cost[rows, j])      # no positive real root: a = b = q = 0, at rest
        tau = np.where(same, 1.0, tau)
        for _ in range(2):
            t2 = tau * tau
            f = ((t2 - a) * tau + 2.0 * b) * tau - 3.0 * q
            fp = (4.0 * t2 - 2.0 * a) * tau + 2.0 * b
            step = f / fp
            tau = np.where(np.abs(step) < 0.5 * tau, tau - step, tau)
        u = 1.0 / tau
        best = tau + u * (a + u * (q * u - b))
    if same.any():
        tau = np.where(same, 0.0, tau)
        best = np.where(same, 0.0, best)
    return tau, best


def di_cost_at(x0, x1, tau, r):
    """``c(tau) = tau + a/tau - b/tau^2 + q/tau^3`` of double-integrator pairs at given durations
    (arrays broadcast; ``tau > 0``)."""
    a, b, q = di_coefficients(x0, x1, r)
    u = 1.0 / np.asarray(tau, float)
    return tau + u * (a + u * (q * u - b))


def di_poly(x0, x1, tau):
    """``(alpha, beta)`` of the connections of double-integrator pairs ``(N, 2k)`` with durations
    ``tau`` (N): per axis ``u(t) = alpha + beta t`` (as ``PolyConnection``; zero where ``tau <=
    0``). ``r`` cancels: ``u = R^-1 B^T y``."""
    x0 = np.asarray(x0, float)
    x1 = np.asarray(x1, float)
    k = x0.shape[-1] // 2
    tau = np.asarray(tau, float)
    pos = tau > 0.0
    ts = np.where(pos, tau, 1.0)[:, None]
    dp = x1[:, :k] - x0[:, :k] - x0[:, k:] * ts
    dv = x1[:, k:] - x0[:, k:]
    d1 = 12.0 * dp / ts ** 3 - 6.0 * dv / ts ** 2
    d2 = -6.0 * dp / ts ** 2 + 4.0 * dv / ts
    alpha = np.where(pos[:, None], d2 + ts * d1, 0.0)
    beta = np.where(pos[:, None], -d1, 0.0)
    return alpha, beta


def di_velocity_extremes(v0, alpha, beta, tau):
    """Exact least and largest velocity per axis over ``[0, tau]``: ``(lo, hi)``, each ``(N, k)``."""
    tau = np.asarray(tau, float)[:, None]
    v1 = v0 + alpha * tau + 0.5 * beta * tau * tau
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(beta != 0.0, -alpha / beta, -1.0)
    inside = (ts > 0.0) & (ts < tau)
    vt = np.where(inside, v0 + alpha * ts + 0.5 * beta * ts * ts, v0)
    return np.minimum(np.minimum(v0, v1), vt), np.maximum(np.maximum(v0, v1), vt)


# Time-scaled steering: when the optimal duration breaks a limit, the durations tau* times these
# factors are tried and the cheapest that holds the limits is taken (docs/planner.md).
TAU_LADDER = 1.15 ** np.arange(1, 17)


def steer_double_integrator(model: LinearModel, x0, x1) -> PolyConnection:
    tau, cost = di_cost_batch(x0, x1, model.consts["r"])
    return PolyConnection(model, x0, x1, tau[0], cost[0])


# ============================================================================================
# any linear model, numerically
# ============================================================================================

def composite_matrix(model: LinearModel) -> np.ndarray:
    """``W = [[A, B R^-1 B^T, c], [0, -A^T, 0], [0, 0, 0]]``, size ``2n + 1``."""
    n = model.n
    W = np.zeros((2 * n + 1, 2 * n + 1))
    W[:n, :n] = model.A
    W[:n, n:2 * n] = model.Q
    W[:n, 2 * n] = model.c
    W[n:2 * n, n:2 * n] = -model.A.T
    return W


def _van_loan(A, Q, c, h):
    """``(Phi, G, f)`` at the durations ``h`` (array) for ``xdot = A x + Q y + c``: with ``W =
    [[A, Q, c], [0, -A^T, 0], [0, 0, 0]]``, ``expm(W h) = [[Phi, E12, f], [0, e^{-A^T h}, 0],
    [0, 0, 1]]``, ``E12 = integral_0^h e^{A (h-s)} Q e^{-A^T s} ds``, so the Gramian is
    ``G = E12 Phi^T`` and ``f = integral_0^h e^{A s} c ds`` the drift (Van Loan, one batched
    ``expm``)."""
    n = A.shape[0]
    W = np.zeros((2 * n + 1, 2 * n + 1))
    W[:n, :n] = A
    W[:n, n:2 * n] = Q
    W[:n, 2 * n] = c
    W[n:2 * n, n:2 * n] = -A.T
    E = expm(np.asarray(h, float)[:, None, None] * W)
    Phi = E[:, :n, :n]
    G = E[:, :n, n:2 * n] @ np.swapaxes(Phi, 1, 2)
    return Phi, 0.5 * (G + np.swapaxes(G, 1, 2)), E[:, :n, 2 * n]


def gramian_and_drift(model: LinearModel, tau):
    """``(Phi, G, f)`` of eq. 14 and the zero-input drift, stacked over an array of durations."""
    return _van_loan(model.A, model.Q, model.c, np.atleast_1d(np.asarray(tau, float)))


# Above this condition number of the midpoint Gramian the trajectory of an unstable plant misses
# its end states by more than about 1e-6 (the hover model: about tau = 4 s at R = 1).
COND_MAX = 1e8
END_TOL = 1e-6


def _midpoint_solve(model: LinearModel, x0, x1, tau):
    """Cost and the midpoint ``[x; y](tau/2)`` for an array of durations.

    ``G(tau)`` of an unstable plant (the hover model's pitch mode) is conditioned like
    ``e^{2 lam tau}``; split at ``h = tau/2`` it is like ``e^{lam tau}``: with ``Phi+, G+, f+`` of
    ``A`` and ``Phi-, G-, f-`` of ``-A`` at ``h``,

        G(tau) = Phi+ (G+ + G-) Phi+^T,   x1 - xbar(tau) = Phi+ (Phi- x1 - Phi+ x0 - f+ - f-) = Phi+ dm,

    so ``c(tau) = tau + dm^T Gm^-1 dm`` with ``Gm = G+ + G-``; the costate at the midpoint is
    ``y(h) = e^{A^T h} d = Gm^-1 dm`` and the state ``x(h) = Phi+ x0 + f+ + G+ y(h)``. Returns
    ``(cost, x_h, y_h)``, the cost ``inf`` where ``Gm`` is singular or its condition above
    ``COND_MAX``."""
    tau = np.atleast_1d(np.asarray(tau, float))
    h = 0.5 * tau
    Pp, Gp, fp = _van_loan(model.A, model.Q, model.c, h)
    Pm, Gn, fn = _van_loan(-model.A, model.Q, model.c, h)
    Gm = Gp + Gn
    dm = Pm @ np.asarray(x1, float) - Pp @ np.asarray(x0, float) - fp - fn
    n = model.n
    cost = np.full(len(tau), np.inf)
    yh = np.zeros((len(tau), n))
    for i in range(len(tau)):
        if not np.all(np.isfinite(Gm[i])) or np.linalg.cond(Gm[i]) > COND_MAX:
            continue
        yh[i] = np.linalg.solve(Gm[i], dm[i])
        cost[i] = tau[i] + float(dm[i] @ yh[i])
    xh = np.einsum("kij,j->ki", Pp, np.asarray(x0, float)) + fp + np.einsum("kij,kj->ki", Gp, yh)
    return cost, xh, yh


def cost_at(model: LinearModel, x0, x1, tau):
    """``c(tau)`` for an array of durations (``inf`` where it cannot be computed)."""
    with np.errstate(all="ignore"):
        return _midpoint_solve(model, x0, x1, tau)[0]


def steer_numeric(model: LinearModel, x0, x1, tau_min_s=1e-2, tau_max_s=10.0, grid=40):
    """``tau*`` by minimising ``c(tau)``: a log grid over ``[tau_min_s, tau_max_s]`` (``c`` may
    have several local minima), then scipy's bounded minimiser between the best grid point's
    neighbours. ``None`` when no duration on the grid gives a finite cost, or when the trajectory
    misses its end states by more than ``END_TOL`` (relative)."""
    x0 = np.asarray(x0, float)
    x1 = np.asarray(x1, float)
    if np.array_equal(x0, x1) and not np.any(model.A @ x0 + model.c):
        return ExpmConnection(model, x0, x1, 0.0, 0.0, x0, np.zeros(model.n))
    taus = np.geomspace(tau_min_s, tau_max_s, grid)
    cs = cost_at(model, x0, x1, taus)
    i = int(np.argmin(cs))
    if not np.isfinite(cs[i]):
        return None
    lo, hi = taus[max(i - 1, 0)], taus[min(i + 1, grid - 1)]
    res = minimize_scalar(lambda s: float(cost_at(model, x0, x1, [s])[0]), bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-10 * max(1.0, hi)})
    tau = float(res.x) if res.fun <= cs[i] else float(taus[i])
    with np.errstate(all="ignore"):
        cost, xh, yh = _midpoint_solve(model, x0, x1, [tau])
    if not np.isfinite(cost[0]):
        return None
    conn = ExpmConnection(model, x0, x1, tau, float(cost[0]), xh[0], yh[0])
    ends = conn.state(np.array([0.0, tau]))
    if np.abs(ends - np.stack([x0, x1])).max() > END_TOL * (1.0 + max(np.abs(x0).max(), np.abs(x1).max())):
        return None      # numerically unreliable (an unstable mode over a long duration)
    return conn


def steer(model: LinearModel, x0, x1) -> Connection | None:
    """The optimal connection from ``x0`` to ``x1`` (closed form for the double integrator,
    numerical otherwise), or ``None`` if there is none."""
    if model.kind == DOUBLE_INTEGRATOR:
        return steer_double_integrator(model, x0, x1)
    return steer_numeric(model, x0, x1)


def cost_batch(model: LinearModel, x0, x1):
    """``(tau, cost)`` of many pairs: vectorised for the double integrator, a loop otherwise."""
    if model.kind == DOUBLE_INTEGRATOR:
        return di_cost_batch(x0, x1, model.consts["r"])
    x0, x1 = np.broadcast_arrays(np.atleast_2d(x0), np.atleast_2d(x1))
    tau = np.full(len(x0), np.inf)
    cost = np.full(len(x0), np.inf)
    for i in range(len(x0)):
        c = steer_numeric(model, x0[i], x1[i])
        if c is not None:
            tau[i], cost[i] = c.tau_s, c.cost
    return tau, cost


def di_cost_lower(x0, x1, r, tau_max, rungs: int = 12, rho: float = 0.75):
    """A cheap lower bound of the optimal cost of double-integrator pairs ``(N, 4)``, valid for
    every pair whose optimal cost is below ``tau_max`` (the others cost at least ``tau_max``).

    Per pair ``c(tau) = tau + (r/tau) (12 |P/tau - vbar|^2 + |dv|^2)`` (``vbar = (v0 + v1)/2``,
    ``dv = v1 - v0``; the coefficients of ``di_coefficients`` regrouped), which is at least
    ``g(tau) = tau + (r/tau) (12 (|P|/tau - |vbar|)_+^2 + |dv|^2)``. Its optimum ``tau* <= c* <
    tau_max``; on each interval ``[lo, hi]`` of ``(0, tau_max]`` (ends ``tau_max rho^k``, the
    last down to 0) ``g >= lo + (r/hi) (12 (|P|/hi - |vbar|)_+^2 + |dv|^2)``, every term being
    monotone in ``tau``. The least of these over the intervals is below ``c*``."""
    x0 = np.asarray(x0, float)
    x1 = np.asarray(x1, float)
    P = np.hypot(x1[:, 0] - x0[:, 0], x1[:, 1] - x0[:, 1])[:, None]
    V = 0.5 * np.hypot(x0[:, 2] + x1[:, 2], x0[:, 3] + x1[:, 3])[:, None]
    dv2 = ((x1[:, 2] - x0[:, 2]) ** 2 + (x1[:, 3] - x0[:, 3]) ** 2)[:, None]
    hi = tau_max * rho ** np.arange(rungs)
    lo = hi * rho
    lo[-1] = 0.0
    e = np.maximum(P / hi - V, 0.0)
    g = lo + r * (12.0 * e * e + dv2) / hi
    return g.min(axis=1) * (1.0 - 1e-12)


def di_reach_box(x, J, r, forward=True):
    """Bounding box ``(lo, hi)`` of the states a double-integrator state ``x`` (``2k``) reaches
    (``forward``) or is reached from (backward) at cost at most ``J``.

    With ``c(tau) = tau + delta^T G^-1 delta <= J``, ``delta`` lies in the ellipsoid of ``G``
    scaled by ``J - tau``; its extent on axis ``i`` is ``sqrt((J - tau) G_ii)``: position
    ``sqrt((J - tau) tau^3/(3r)) <= 3 J^2/(16 sqrt r)`` (at ``tau = 3J/4``), velocity
    ``sqrt((J - tau) tau/r) <= J/(2 sqrt r)``; the drift ``v0 tau`` spans ``[min(0, v0 J),
    max(0, v0 J)]``. Backward is the same with the velocity reversed (time symmetry of the cost).
    A superset of the exact reachable set of the paper, so no neighbour is missed."""
    x = np.asarray(x, float)
    k = x.shape[-1] // 2
    p, v = x[:k], x[k:]
    vd = v if forward else -v
    hp = 3.0 * J * J / (16.0 * math.sqrt(r))
    hv = J / (2.0 * math.sqrt(r))
    lo = np.concatenate([p + np.minimum(0.0, vd * J) - hp, v - hv])
    hi = np.concatenate([p + np.maximum(0.0, vd * J) + hp, v + hv])
    return lo, hi
