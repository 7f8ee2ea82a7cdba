"""Filtered-white-noise wind of eqs. 8-9 / 40-41 against its theory."""
import numpy as np
import pytest

from simulator.wind import PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS, Wind, stationary_std


def _spectral_std(filters):
    """Standard deviation of nu * sum(k/(a2 s^2 + a1 s + 1)) for unit-PSD nu, from |H(jw)|^2."""
    w = np.linspace(0.0, 400.0, 4_000_001)
    s = 1j * w
    H = sum(k / (a2 * s ** 2 + a1 * s + 1.0) for k, a2, a1 in filters)
    return float(np.sqrt(np.trapezoid(np.abs(H) ** 2, w) / np.pi))


def test_theory_gives_the_papers_figures():
    F_sd, M_sd = stationary_std(PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS)
    assert F_sd == pytest.approx(5.95, abs=0.01)
    assert M_sd == pytest.approx(0.71, abs=0.005)
    assert F_sd == pytest.approx(_spectral_std(PAPER_FORCE_FILTERS), rel=1e-4)
    assert M_sd == pytest.approx(_spectral_std(PAPER_MOMENT_FILTERS), rel=1e-4)


def _sample(dt, n, seed, intensity=1.0):
    w = Wind(np.random.default_rng(seed), dt, intensity)
    out = np.array([w.step() for _ in range(n)])
    return out[:, 0], out[:, 1]


def test_simulated_standard_deviations_match_theory():
    # 20000 s of wind in 0.1 s steps (the discretisation is exact for any step, next test): the
    # force's correlation time is about 10 s, so about 2000 independent samples and a standard
    # error near 1.6 %; the tolerance is 4 standard errors
    F, M = _sample(0.1, 200_000, seed=1)
    assert F.std() == pytest.approx(5.95, rel=0.064)
    assert M.std() == pytest.approx(0.71, rel=0.064)
    assert abs(F.mean()) < 4 * 5.95 * np.sqrt(20.0 / 20000)


def test_statistics_do_not_depend_on_the_step():
    # the frame step (4 ms) gives the same variance (looser: 1200 s only) and the same
    # autocorrelation at 0.1 s as 0.1 s steps
    F_fine, M_fine = _sample(0.004, 300_000, seed=2)
    assert F_fine.std() == pytest.approx(5.95, rel=0.25)
    assert M_fine.std() == pytest.approx(0.71, rel=0.15)
    F_coarse, _ = _sample(0.1, 200_000, seed=3)
    sub = F_fine[::25]
    r_fine = np.corrcoef(sub[:-1], sub[1:])[0, 1]
    r_coarse = np.corrcoef(F_coarse[:-1], F_coarse[1:])[0, 1]
    assert r_fine == pytest.approx(r_coarse, abs=0.01)


def test_intensity_scales_the_standard_deviation_by_its_square_root():
    F1, M1 = _sample(0.1, 50_000, seed=4, intensity=1.0)
    F4, M4 = _sample(0.1, 50_000, seed=4, intensity=4.0)
    assert F4.std() / F1.std() == pytest.approx(2.0, rel=1e-9)
    assert M4.std() / M1.std() == pytest.approx(2.0, rel=1e-9)


def test_calm_air_and_seeds():
    w = Wind(np.random.default_rng(0), 0.004, 0.0)
    assert [w.step() for _ in range(10)] == [(0.0, 0.0)] * 10
    assert [w.next_frame() for _ in range(10)] == [(0.0, 0.0)] * 10
    a, _ = _sample(0.004, 1000, seed=7)
    b, _ = _sample(0.004, 1000, seed=7)
    c, _ = _sample(0.004, 1000, seed=8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_force_and_moment_share_one_noise_source():
    # one nu drives both: F and M are correlated (independent sources would give ~0)
    F, M = _sample(0.1, 100_000, seed=5)
    A_r = np.corrcoef(F, M)[0, 1]
    # theory from the joint stationary covariance
    from scipy.linalg import solve_continuous_lyapunov
    from simulator.wind import state_space
    A, b, cF, cM = state_space(PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS)
    P = solve_continuous_lyapunov(A, -np.outer(b, b))
    r = cF @ P @ cM / np.sqrt((cF @ P @ cF) * (cM @ P @ cM))
    assert abs(r) > 0.2
    assert A_r == pytest.approx(r, abs=0.06)


@pytest.mark.parametrize("force, moment", [(PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS),
                                           (((3.0, 0.0, 2.0),), ((1.5, 2.0, 3.0), (0.5, 0.0, 1.0)))])
def test_frame_step_is_the_loops_to_the_last_bit(force, moment):
    # the straight-line step (wind.frame_step) against the loops it replaced (Python 3.11's sum:
    # from 0.0, left to right), on the wind's own coefficients, one and two-state filters,
    # zero coefficients and zero noise included
    def dot(pairs):
        acc = 0.0
        for a, v in pairs:
            acc += a * v
        return acc

    w = Wind(np.random.default_rng(5), 0.004, 1.3, force, moment)
    rng = np.random.default_rng(6)
    state = list(w._w)
    for k in range(2000):
        e = (rng.standard_normal(w._n) * (0.0 if k % 97 == 0 else 1e-2)).tolist()
        loops = [dot((a, state[j]) for j, a in row) + ei for row, ei in zip(w._Ad, e)]
        F = dot(zip(w._cF, loops))
        M = dot(zip(w._cM, loops))
        got, gF, gM = w._advance(state, e)
        assert [x.hex() for x in got] == [x.hex() for x in loops]
        assert (gF.hex(), gM.hex()) == (F.hex(), M.hex())
        state = loops


@pytest.mark.parametrize("force, moment", [(PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS),
                                           (((3.0, 0.0, 2.0),), ((1.5, 2.0, 3.0), (0.5, 0.0, 1.0)))])
def test_the_blocks_are_frame_step_a_frame_at_a_time_to_the_last_bit(force, moment):
    # Wind.step hands out a block of frames at a time (the compiled _wind_block when kernels are
    # compiled, frame_step's advance in a loop otherwise): against the straight-line step taken a
    # frame at a time on the same noise (each block's draw as Wind draws it), over three blocks
    from simulator.wind import _BLOCK
    w = Wind(np.random.default_rng(9), 0.004, 1.7, force, moment)
    ref = Wind(np.random.default_rng(9), 0.004, 1.7, force, moment)
    state, want = list(ref._w), []
    for _ in range(3):
        for e in (ref._rng.standard_normal((_BLOCK, ref._n)) @ ref._L.T).tolist():
            state, F, M = ref._advance(state, e)
            want.append((F.hex(), M.hex()))
    got = []
    for _ in range(3 * _BLOCK):
        F, M = w.step()
        assert (w.F_W_N, w.M_W_Nm) == (F, M)
        got.append((F.hex(), M.hex()))
    assert got == want
    quiet = Wind(np.random.default_rng(9), 0.004, 1.7, force, moment)     # next_frame: step's pairs
    before = (quiet.F_W_N, quiet.M_W_Nm)
    assert [tuple(v.hex() for v in quiet.next_frame()) for _ in range(3 * _BLOCK)] == want
    assert (quiet.F_W_N, quiet.M_W_Nm) == before                           # (the attributes left alone)
    assert [x.hex() for x in w._w] == [x.hex() for x in state]      # the state after the last block
