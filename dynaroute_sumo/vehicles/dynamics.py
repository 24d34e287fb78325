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
    if np.ndim(tau) == 0 and tau <= 0.0:
        return u.copy()
    tau = np.asarray(tau, dtype=float)  # one per vehicle (heterogeneous platoons)
    decay = np.exp(-dt / np.where(tau > 0.0, tau, 1.0))
    return u + (a - u) * np.where(tau > 0.0, decay, 0.0)


def clip(x: np.ndarray, lower, upper) -> np.ndarray:
    """``np.clip(x, lower, upper)`` as the two comparisons np.clip's loop makes (the same
    values, signed zeros and NaN included) without its argument handling, which costs
    several times the work on the loop's small arrays."""
    return np.minimum(np.maximum(x, lower), upper)


def next_speed(v: np.ndarray, a_next: np.ndarray, dt: float) -> np.ndarray:
    """Speed after one step at acceleration ``a_next``, never below 0 [m/s]."""
    return np.maximum(np.asarray(v, dtype=float) + np.asarray(a_next, dtype=float) * dt, 0.0)


# ---------------------------------------------------------------------------
# Nonholonomic model (eqs. 4-5)


def clip_inputs(turn_rate, accel, r_max: float, a_max: float):
    """Project inputs onto U = {|r| <= r_max, |a| <= a_max} (eq. 5)."""
    return np.clip(turn_rate, -r_max, r_max), np.clip(accel, -a_max, a_max)


def nonholonomic_step(state: np.ndarray, turn_rate, accel, dt: float) -> np.ndarray:
    """Exact step of eq. 4 for inputs held constant over ``dt`` (zero-order hold).

    ``state`` = [p_x, p_y, psi, v] (rows: vehicles) [m, m, rad, m/s]; eq. 4:
    p_x' = v cos psi, p_y' = v sin psi, psi' = r, v' = a. With psi(t) = psi0 + r t
    and v(t) = v0 + a t the position integrals have the closed form used here;
    r -> 0 falls back to the straight-line limit.
    """
    s = np.atleast_2d(np.asarray(state, dtype=float))
    px, py, psi, v = s.T
    r = np.broadcast_to(np.asarray(turn_rate, dtype=float), psi.shape)
    a = np.broadcast_to(np.asarray(accel, dtype=float), psi.shape)
    psi1, v1 = psi + r * dt, v + a * dt
    straight = np.abs(r) < 1e-9
    rs = np.where(straight, 1.0, r)
    # integral of (v0 + a t) cos(psi0 + r t) dt and the sine analogue, from 0 to dt
    dx_turn = (v1 * np.sin(psi1) - v * np.sin(psi)) / rs + a * (np.cos(psi1) - np.cos(psi)) / rs**2
    dy_turn = (-v1 * np.cos(psi1) + v * np.cos(psi)) / rs + a * (np.sin(psi1) - np.sin(psi)) / rs**2
    dist = v * dt + 0.5 * a * dt * dt
    dx = np.where(straight, dist * np.cos(psi), dx_turn)
    dy = np.where(straight, dist * np.sin(psi), dy_turn)
    out = np.column_stack([px + dx, py + dy, np.angle(np.exp(1j * psi1)), v1])
    return out.reshape(np.shape(state))


# ---------------------------------------------------------------------------
# Longitudinal prediction model of the MPC (eq. 13 without the coupling term)


def longitudinal_model(dt: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, F) of x(k+1) = A x(k) + F u(k), x = [p, v, a] [m, m/s, m/s^2].

    Exactly what the co-simulation executes each step: the lag gives
    a(k+1) = lam a + (1 - lam) u with lam = exp(-dt / tau) (see
    :func:`lagged_acceleration`), the speed command is v(k+1) = v + dt a(k+1),
    and SUMO's ballistic update moves p(k+1) = p + dt (v(k) + v(k+1)) / 2.
    """
    lam = 0.0 if tau <= 0.0 else float(np.exp(-dt / tau))
    A = np.array([[1.0, dt, 0.5 * dt * dt * lam],
                  [0.0, 1.0, dt * lam],
                  [0.0, 0.0, lam]])
    F = np.array([0.5 * dt * dt * (1.0 - lam), dt * (1.0 - lam), 1.0 - lam])
    return A, F


def prediction_matrices(A: np.ndarray, F: np.ndarray, horizon: int
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) with x(k) = Phi[k-1] x(0) + Gamma[k-1] @ U for k = 1..T.

    Phi: (T, 3, 3); Gamma: (T, 3, T), lower block-triangular (u(j) acts from k = j+1).
    """
    n = A.shape[0]
    phi = np.empty((horizon, n, n))
    gamma = np.zeros((horizon, n, horizon))
    power = np.eye(n)
    for k in range(horizon):
        power = A @ power
        phi[k] = power
    for k in range(horizon):
        for j in range(k + 1):
            gamma[k, :, j] = (phi[k - j - 1] if k > j else np.eye(n)) @ F
    return phi, gamma
