"""The paper's reparameterized user state (appendix, Eq. 7) and its inverse.

From poses ``(x, y, alpha)`` sampled every ``dt_s``, each step ``k`` (pose ``k`` to pose
``k + 1``) becomes ``s_hat = [rho, beta_dot, alpha_dot]``:

- ``rho`` [m/s]: speed, the magnitude of the velocity ``(dx, dy) / dt``;
- ``beta_dot`` [rad/s]: change of the velocity's direction ``beta`` since the previous
  step, wrapped to [-pi, pi) and divided by ``dt``;
- ``alpha_dot`` [rad/s]: heading rate, the wrapped heading change over ``dt``.

``beta`` is undefined while the walker stands still (``rho`` = 0): it is carried over
from the last moving step, so ``beta_dot`` is 0 then and the next moving step's
``beta_dot`` is measured from the carried direction. The first step's ``beta_dot`` is
measured from ``beta_ref_rad`` (by default the first heading: walkers move along their
heading). :func:`integrate` recovers the poses exactly (to float precision) from the
first pose, ``beta_ref_rad`` and the steps. Arrays may carry leading batch dimensions:
poses are ``... x (T + 1)``, steps ``... x T``.
"""

from __future__ import annotations

import numpy as np

from pingnav.building.route import wrap_angle

STILL_M = 1e-9
"""Displacements below this [m] count as standing still (no velocity direction)."""


wrap = wrap_angle
"""Angles wrapped to [-pi, pi) (:func:`pingnav.building.route.wrap_angle`)."""


def _carried_direction(beta: np.ndarray, moving: np.ndarray, beta_ref: np.ndarray) -> np.ndarray:
    """``beta`` where moving, else the last moving value (``beta_ref`` before any)."""
    t = beta.shape[-1]
    idx = np.where(moving, np.arange(t), -1)
    idx = np.maximum.accumulate(idx, axis=-1)
    taken = np.take_along_axis(beta, np.clip(idx, 0, None), axis=-1)
    return np.where(idx >= 0, taken, beta_ref[..., None])


def reparameterize(
    x: np.ndarray,
    y: np.ndarray,
    alpha: np.ndarray,
    dt_s: float,
    beta_ref_rad: np.ndarray | float | None = None,
) -> np.ndarray:
    """``... x T x 3`` steps ``[rho, beta_dot, alpha_dot]`` of poses ``... x (T + 1)``."""
    x, y, alpha = (np.asarray(v, dtype=float) for v in (x, y, alpha))
    if not (x.shape == y.shape == alpha.shape) or x.shape[-1] < 2:
        raise ValueError("x, y and alpha need one shape with at least two poses")
    if not dt_s > 0:
        raise ValueError("dt_s must be positive")
    ref = alpha[..., 0] if beta_ref_rad is None else np.broadcast_to(beta_ref_rad, x.shape[:-1])
    dx, dy = np.diff(x, axis=-1), np.diff(y, axis=-1)
    dist = np.hypot(dx, dy)
    moving = dist > STILL_M
    beta = _carried_direction(np.arctan2(dy, dx), moving, np.asarray(ref, dtype=float))
    prev = np.concatenate([np.asarray(ref, dtype=float)[..., None], beta[..., :-1]], axis=-1)
    rho = np.where(moving, dist, 0.0) / dt_s
    beta_dot = wrap(beta - prev) / dt_s
    alpha_dot = wrap(np.diff(alpha, axis=-1)) / dt_s
    return np.stack([rho, beta_dot, alpha_dot], axis=-1)


def integrate(
    x0: np.ndarray | float,
    y0: np.ndarray | float,
    alpha0: np.ndarray | float,
    steps: np.ndarray,
    dt_s: float,
    beta_ref_rad: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses ``(x, y, alpha)``, each ``... x (T + 1)``, from the first pose and ``... x T x 3``
    steps (the paper's 'Integrate'); headings wrapped to [-pi, pi)."""
    s = np.asarray(steps, dtype=float)
    if s.shape[-1] != 3:
        raise ValueError("steps must end in a dimension of 3: rho, beta_dot, alpha_dot")
    lead = s.shape[:-2]
    x0a, y0a, a0 = (np.broadcast_to(np.asarray(v, dtype=float), lead) for v in (x0, y0, alpha0))
    ref = (
        a0 if beta_ref_rad is None else np.broadcast_to(np.asarray(beta_ref_rad, dtype=float), lead)
    )
    beta = ref[..., None] + np.cumsum(s[..., 1] * dt_s, axis=-1)
    step = s[..., 0] * dt_s
    x = np.concatenate(
        [x0a[..., None], x0a[..., None] + np.cumsum(step * np.cos(beta), axis=-1)], axis=-1
    )
    y = np.concatenate(
        [y0a[..., None], y0a[..., None] + np.cumsum(step * np.sin(beta), axis=-1)], axis=-1
    )
    a = np.concatenate(
        [a0[..., None], a0[..., None] + np.cumsum(s[..., 2] * dt_s, axis=-1)], axis=-1
    )
    return x, y, wrap(a)
