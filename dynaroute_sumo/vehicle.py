"""Vehicle models.

The longitudinal plant our code adds on top of SUMO: SUMO executes the speed
we command exactly (speed mode 0), so the powertrain is modelled here as a
first-order lag from commanded acceleration u to actual acceleration a, as in
Plexe and in the platooning literature:  tau * da/dt = u - a.
"""

from __future__ import annotations

import numpy as np


def lagged_acceleration(a: np.ndarray, u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Actual acceleration after one step of ``tau * da/dt = u - a`` [m/s^2].

    Exact zero-order-hold discretisation: a(k+1) = u + (a(k) - u) exp(-dt / tau).
    ``tau = 0`` means no lag (a(k+1) = u). ``dt``, ``tau`` in [s].
    """
    a = np.asarray(a, dtype=float)
    u = np.asarray(u, dtype=float)
    if tau <= 0.0:
        return u.copy()
    return u + (a - u) * np.exp(-dt / tau)


def next_speed(v: np.ndarray, a_next: np.ndarray, dt: float) -> np.ndarray:
    """Speed after one step at acceleration ``a_next``, never below 0 [m/s]."""
    return np.maximum(np.asarray(v, dtype=float) + np.asarray(a_next, dtype=float) * dt, 0.0)
