"""The steering function of kinodynamic RRT*: the published check, closed form against the
numerical path, boundary conditions, the dynamics, the cost integral, the reachable-set box."""
import math

import numpy as np
import pytest

from autopilot.planning import kinodynamic as K
from autopilot.planning.kinodynamic import LinearModel, steer, steer_numeric


def _integral(f, t):
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def test_published_check_one_axis_from_rest_to_position_1_velocity_1():
    # c(tau) = tau + 4/tau - 12/tau^2 + 12/tau^3; c_dot = 0 is tau^4 - 4 tau^2 + 24 tau - 36 = 0,
    # whose positive root is sqrt(7) - 1
    m = LinearModel.double_integrator(1, 1.0)
    c = steer(m, [0.0, 0.0], [1.0, 1.0])
    tau = math.sqrt(7.0) - 1.0
    assert c.tau_s == pytest.approx(tau, abs=1e-12)
    assert c.cost == pytest.approx(tau + 4 / tau - 12 / tau ** 2 + 12 / tau ** 3, abs=1e-12)
    assert c.cost == pytest.approx(2.338, abs=5e-4)
    n = steer_numeric(m, [0.0, 0.0], [1.0, 1.0])
    assert n.tau_s == pytest.approx(tau, abs=1e-6)
    assert n.cost == pytest.approx(c.cost, abs=1e-10)


def _pairs(n, seed=0):
    rng = np.random.default_rng(seed)
    X0 = np.hstack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-3, 3, (n, 2))])
    X1 = np.hstack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-3, 3, (n, 2))])
    return X0, X1


def test_closed_form_and_numerical_path_agree_on_the_double_integrator():
    m = LinearModel.double_integrator_2d(0.5)
    X0, X1 = _pairs(12)
    done = 0
    for x0, x1 in zip(X0, X1):
        c = steer(m, x0, x1)
        if c.tau_s > 9.0:            # the numerical path searches tau up to 10 s
            continue
        n = steer_numeric(m, x0, x1)
        assert n.tau_s == pytest.approx(c.tau_s, rel=1e-6)
        assert n.cost == pytest.approx(c.cost, rel=1e-10)
        t = np.linspace(0.0, c.tau_s, 9)
        assert np.allclose(n.state(t), c.state(t), atol=1e-6)
        assert np.allclose(n.input(t), c.input(t), atol=1e-5)
        done += 1
    assert done >= 6


def test_the_cheapest_positive_root_is_taken_not_the_first():
    """Against a dense scan of c(tau): the closed form is never above the scan's minimum, and
    some pairs have c with two local minima where the smaller root is not the cheaper."""
    r = 0.5
    X0, X1 = _pairs(400, seed=3)
    tau, cost = K.di_cost_batch(X0, X1, r)
    a, b, q = K.di_coefficients(X0, X1, r)
    ts = np.geomspace(1e-2, 100.0, 4000)[:, None]
    scan = ts + a / ts - b / ts ** 2 + q / ts ** 3
    assert np.all(cost <= scan.min(axis=0) * (1 + 1e-9))
    assert np.all(cost >= scan.min(axis=0) * (1 - 1e-3))
    # pairs with three positive critical points: the cost at the smallest root is higher
    roots = K._quartic_ferrari(a, b, q)
    two_minima = 0
    for i in range(len(a)):
        rr = np.sort(roots[i][np.isfinite(roots[i]) & (roots[i] > 0)])
        if len(rr) == 3:
            c_small = rr[0] + a[i] / rr[0] - b[i] / rr[0] ** 2 + q[i] / rr[0] ** 3
            if c_small > cost[i] * (1 + 1e-9):
                two_minima += 1
    assert two_minima > 0


def test_ferrari_and_companion_eigenvalues_agree():
    X0, X1 = _pairs(3000, seed=5)
    X0[:100, 2:] = X1[:100, 2:] = 0.0          # rest to rest: b = 0, the biquadratic case
    X0[100:200, :2] = X1[100:200, :2]          # same position: q = 0
    X0[200:300, 2:] = 0.0
    X1[200:300] = X0[200:300]                  # the same state at rest: nothing to do
    few = np.vstack([K.di_cost_batch(X0[i:i + 10], X1[i:i + 10], 0.5)[1] for i in range(0, 3000, 10)]).ravel()
    many = K.di_cost_batch(X0, X1, 0.5)[1]
    assert np.allclose(few, many, rtol=1e-10, atol=1e-12)
    assert np.all(many[200:300] == 0.0)
    # the same position and velocity in motion is a loop, with a cost: 2 sqrt(a), tau = sqrt(a)
    a = K.di_coefficients(X0[300], X0[300], 0.5)[0]
    assert K.di_cost_batch(X0[300], X0[300], 0.5)[1][0] == pytest.approx(2.0 * math.sqrt(a))


def test_boundary_conditions_dynamics_and_cost_integral_of_the_closed_form():
    m = LinearModel.double_integrator_2d(0.5)
    X0, X1 = _pairs(10, seed=1)
    for x0, x1 in zip(X0, X1):
        c = steer(m, x0, x1)
        assert np.allclose(c.state(0.0), x0, atol=1e-9)
        assert np.allclose(c.state(c.tau_s), x1, atol=1e-9)
        t = np.linspace(0.0, c.tau_s, 20001)
        x, u = c.state(t), c.input(t)
        xdot = np.gradient(x, t, axis=0, edge_order=2)
        assert np.allclose(xdot, x @ m.A.T + u @ m.B.T, atol=1e-5)
        J = _integral(1.0 + np.einsum("ki,ij,kj->k", u, m.R, u), t)
        assert J == pytest.approx(c.cost, rel=1e-6)


def test_hover_linearisation_connects_and_meets_its_end_state():
    m = LinearModel.hover_linearisation(3.0, 2.0, 0.5, 0.4, 9.81, 1.0)
    assert m.consts["I_yy"] == pytest.approx(0.41375)
    assert m.A[5, 2] > 0.0                      # the payload term: pitch open-loop unstable
    x0 = m.state_from(0.0, 5.0)
    x1 = m.state_from(3.0, 6.0, 0.5, 0.0)
    c = steer(m, x0, x1)
    assert c is not None and 0.0 < c.tau_s < 10.0
    assert np.allclose(c.state(0.0), x0, atol=1e-5)      # an unstable mode: about 1e-6 (COND_MAX)
    assert np.allclose(c.state(c.tau_s), x1, atol=1e-5)
    t = np.linspace(0.0, c.tau_s, 2001)
    x, u = c.state(t), c.input(t)
    assert np.allclose(np.gradient(x, t, axis=0, edge_order=2), x @ m.A.T + u @ m.B.T, atol=2e-3)
    J = _integral(1.0 + np.einsum("ki,ij,kj->k", u, m.R, u), t)
    assert J == pytest.approx(c.cost, rel=1e-4)
    # the planar outputs: xdd = -g th, zdd = dF/(m + m_p)
    _, _, xd, zd, xdd, zdd = c.outputs(t)
    assert np.allclose(xdd, -9.81 * x[:, 2]) and np.allclose(zdd, u[:, 0] / 5.0)


def test_reach_box_holds_every_state_within_the_cost():
    r, J = 0.5, 4.0
    rng = np.random.default_rng(7)
    x = np.array([1.0, 2.0, 1.5, -0.5])
    Y = x + np.hstack([rng.uniform(-8, 8, (20000, 2)), rng.uniform(-4, 4, (20000, 2))])
    _, fwd = K.di_cost_batch(x, Y, r)
    _, bwd = K.di_cost_batch(Y, x, r)
    for forward, cost in ((True, fwd), (False, bwd)):
        lo, hi = K.di_reach_box(x, J, r, forward=forward)
        inside = np.all((Y >= lo) & (Y <= hi), axis=1)
        reach = cost <= J
        assert reach.sum() > 50
        assert np.all(inside[reach])


def test_expm_agrees_with_scipy():
    from scipy.linalg import expm as scipy_expm
    m = LinearModel.hover_linearisation(3.0, 2.0, 0.5, 0.4, 9.81, 1.0)
    W = K.composite_matrix(m)
    hs = np.array([1e-4, 0.01, 0.3, 1.0, 2.5])
    ours = K.expm(hs[:, None, None] * W)
    for h, E in zip(hs, ours):
        ref = scipy_expm(h * W)
        assert np.abs(E - ref).max() <= 1e-12 * np.abs(ref).max()


def test_bad_models_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="r_weight"):
        LinearModel.double_integrator_2d(0.0)
    with pytest.raises(ValueError, match="positive definite"):
        LinearModel(np.zeros((2, 2)), np.array([[0.0], [1.0]]), None, [[-1.0]])
