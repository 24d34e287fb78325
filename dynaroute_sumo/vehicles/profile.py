"""The leader's planned acceleration profile (paper section 6.1) and its integrals.

A profile is a tuple of rows ``(t_start, t_end, accel)`` [s, s, m/s^2]; the
acceleration is ``accel`` on ``[t_start, t_end)`` and 0 elsewhere. Overlapping
rows add up.
"""

from __future__ import annotations

import functools

import numpy as np

from dynaroute_sumo.vehicles.dynamics import clip

Profile = tuple[tuple[float, float, float], ...]


def _table(profile) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    table = np.asarray(profile, dtype=float).reshape(-1, 3)
    table.flags.writeable = False
    return table[:, 0], table[:, 1], table[:, 2]


_cached_table = functools.lru_cache(maxsize=32)(_table)


def profile_rows(profile: Profile) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_start, t_end, accel) columns, read-only; built once per profile (the loop asks
    several times a step)."""
    try:
        return _cached_table(profile)
    except TypeError:  # a profile given as lists (unhashable)
        return _table(profile)


def leader_acceleration(t: np.ndarray | float, profile: Profile) -> np.ndarray:
    """a_0(t) [m/s^2] at times ``t`` [s]."""
    t = np.asarray(t, dtype=float)
    start, end, accel = profile_rows(profile)
    active = (t[..., None] >= start) & (t[..., None] < end)
    return (active * accel).sum(axis=-1)


def leader_speed(t: np.ndarray | float, v0: float, profile: Profile) -> np.ndarray:
    """v_0(t) = v0 + integral of a_0 from 0 to t [m/s], exact for the piecewise profile."""
    t = np.asarray(t, dtype=float)
    start, end, accel = profile_rows(profile)
    elapsed = clip(t[..., None] - start, 0.0, end - start)
    return v0 + (elapsed * accel).sum(axis=-1)


def leader_position(t: np.ndarray | float, s0: float, v0: float, profile: Profile) -> np.ndarray:
    """s_0(t) = s0 + integral of v_0 from 0 to t [m], exact for the piecewise profile."""
    t = np.asarray(t, dtype=float)
    start, end, accel = profile_rows(profile)
    duration = end - start
    inside = clip(t[..., None] - start, 0.0, duration)
    after = np.maximum(t[..., None] - end, 0.0)  # what np.clip does without an upper bound
    # Each row contributes a ramp while active, then a constant speed gain.
    gain = accel * (0.5 * inside**2 + duration * after)
    return s0 + v0 * t + gain.sum(axis=-1)


def _position_and_speed(t: np.ndarray, profile: Profile) -> tuple[np.ndarray, np.ndarray]:
    """(leader_position(t, 0, 0), leader_speed(t, 0)) sharing their common terms: the same
    operations on the same values, so the same bits."""
    start, end, accel = profile_rows(profile)
    duration = end - start
    inside = clip(t[..., None] - start, 0.0, duration)  # leader_speed's ``elapsed``
    after = np.maximum(t[..., None] - end, 0.0)  # what np.clip does without an upper bound
    gain = accel * (0.5 * inside**2 + duration * after)
    # leader_position's ``0.0 + 0.0 * t`` is +0.0 for every finite t, and adding +0.0 is
    # commutative: the same bits without two operations over the horizon
    return gain.sum(axis=-1) + 0.0, 0.0 + (inside * accel).sum(axis=-1)


@functools.lru_cache(maxsize=8)
def step_offsets(horizon: int, dt: float) -> np.ndarray:
    """j dt for j = 0..horizon [s], read-only: the same every step."""
    steps = np.arange(horizon + 1) * dt
    steps.flags.writeable = False
    return steps


def planned_trajectory(t: float, s_now: np.ndarray, v_now: np.ndarray, profile: Profile,
                       horizon: int, dt: float) -> np.ndarray:
    """The leaders' plans from time ``t``: (m, T+1, 3) rows of (s, v, a).

    Starts from each leader's measured position and speed and follows the
    profile over the next ``horizon`` steps: what a leader broadcasts, since
    it knows its own plan (Algorithm 1 "prearranges" the leader's x and u).
    """
    k = t + step_offsets(horizon, dt)  # k[0] is t itself: the profile at t is row 0
    position, speed = _position_and_speed(k, profile)
    ds, dv = position - position[0], speed - speed[0]
    s_now, v_now = np.asarray(s_now, dtype=float), np.asarray(v_now, dtype=float)
    # ds integrates the profile's speed gain g only; the rest of the speed,
    # v_now - g(t), is constant.
    base = v_now - speed[0]
    plans = np.empty((len(s_now), horizon + 1, 3))
    plans[:, :, 0] = s_now[:, None] + ds[None, :] + base[:, None] * (k - t)[None, :]
    plans[:, :, 1] = v_now[:, None] + dv[None, :]
    plans[:, :, 2] = leader_acceleration(k, profile)
    return plans
