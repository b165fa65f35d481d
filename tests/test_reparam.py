"""The reparameterized state [rho, beta_dot, alpha_dot] and its inverse (paper Eq. 7)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pingnav.mdp.reparam import integrate, reparameterize, wrap

DT = 0.5


def _random_walk(
    seed: int, n: int, still_share: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    speed = rng.uniform(0.0, 1.5, n) * (rng.random(n) > still_share)
    turn = rng.normal(0.0, 0.6, n)
    beta = np.cumsum(turn) + rng.uniform(-math.pi, math.pi)
    x = np.concatenate([[rng.uniform(-50, 50)], speed * DT * np.cos(beta)]).cumsum()
    y = np.concatenate([[rng.uniform(-50, 50)], speed * DT * np.sin(beta)]).cumsum()
    alpha = wrap(np.concatenate([[beta[0]], beta + rng.normal(0.0, 0.4, n)]) * 1.0)
    return x, y, alpha


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 60),
    still=st.sampled_from([0.0, 0.3, 0.9, 1.0]),
)
def test_integrate_recovers_random_trajectories(seed: int, n: int, still: float) -> None:
    x, y, alpha = _random_walk(seed, n, still)
    s = reparameterize(x, y, alpha, DT)
    xr, yr, ar = integrate(x[0], y[0], alpha[0], s, DT)
    assert np.allclose(xr, x, atol=1e-9) and np.allclose(yr, y, atol=1e-9)
    assert np.allclose(wrap(ar - alpha), 0.0, atol=1e-9)


def test_rotation_in_place_and_side_step_are_told_apart() -> None:
    # rotating in place: alpha changes, the walker does not move
    s = reparameterize(np.zeros(3), np.zeros(3), np.array([0.0, 0.5, 1.0]), DT)
    assert np.allclose(s[:, 0], 0.0) and np.allclose(s[:, 1], 0.0) and np.allclose(s[:, 2], 1.0)
    # stepping to the right while facing +x: beta turns by -90 deg, alpha does not
    s = reparameterize(np.array([0.0, 1.0, 1.0]), np.array([0.0, 0.0, -1.0]), np.zeros(3), DT)
    assert np.allclose(s[:, 2], 0.0)
    assert math.isclose(s[1, 1] * DT, -math.pi / 2) and math.isclose(s[0, 0], 1.0 / DT)


def test_same_turn_same_signal_whatever_the_initial_direction() -> None:
    """A left turn gives the same [rho, beta_dot, alpha_dot] from any starting heading."""
    t = np.arange(11)
    h = np.where(t < 4, 0.0, np.minimum((t - 4) * math.pi / 8, math.pi / 2))
    sig = []
    for start in (0.0, 1.0, -2.5, 3.1):
        heading = h + start
        x = np.concatenate([[0.0], np.cumsum(0.5 * np.cos(heading[:-1]))])
        y = np.concatenate([[0.0], np.cumsum(0.5 * np.sin(heading[:-1]))])
        sig.append(reparameterize(x, y, wrap(heading), DT))
    for other in sig[1:]:
        assert np.allclose(other, sig[0], atol=1e-9)


def test_heading_wraps_around() -> None:
    alpha = np.array([math.pi - 0.05, -math.pi + 0.05])
    s = reparameterize(np.array([0.0, 0.0]), np.array([0.0, 0.0]), alpha, DT)
    assert math.isclose(s[0, 2], 0.1 / DT, rel_tol=1e-9)


def test_batches() -> None:
    paths = [_random_walk(k, 20, 0.2) for k in range(4)]
    x, y, a = (np.stack(v) for v in zip(*paths, strict=True))
    s = reparameterize(x, y, a, DT)
    assert s.shape == (4, 20, 3)
    xr, yr, ar = integrate(x[:, 0], y[:, 0], a[:, 0], s, DT)
    assert np.allclose(xr, x) and np.allclose(yr, y) and np.allclose(wrap(ar - a), 0.0, atol=1e-9)


def test_the_one_angle_wrap_on_edge_cases() -> None:
    from pingnav.building.route import wrap_angle

    assert wrap is wrap_angle  # one function, in the building layer
    pi = math.pi
    edge = [0.0, -0.0, pi, -pi, 3 * pi, -3 * pi, 2 * pi, np.nextafter(pi, 0), np.nextafter(-pi, 0)]
    # just below pi rounds over to -pi: (pi - ulp) + pi is 2 pi in floating point
    expect = [0.0, 0.0, -pi, -pi, -pi, -pi, 0.0, -pi, np.nextafter(-pi, 0)]
    arr = wrap(np.array(edge))
    assert isinstance(arr, np.ndarray) and arr.dtype == np.float64
    assert arr.tolist() == expect
    assert all(
        type(wrap_angle(float(a))) is float and wrap_angle(float(a)) == e
        for a, e in zip(edge, expect, strict=True)
    )
    # a float32 array stays float32, a 0-d array an array; every value in [-pi, pi)
    big = np.random.default_rng(0).uniform(-1e4, 1e4, 10_000)
    assert wrap(big.astype(np.float32)).dtype == np.float32
    assert wrap(np.asarray(pi)).shape == ()
    w = wrap(big)
    assert ((w >= -pi) & (w < pi)).all()
    assert np.allclose(np.cos(w), np.cos(big)) and np.allclose(np.sin(w), np.sin(big))
    assert [wrap_angle(float(v)) for v in big[:200]] == w[:200].tolist()
