"""Safety: the collision cone (paper eqs. 6-8, Lemma 1), the CBF of eq. 9, and the
radar-only worst case that the barrier falls back on when plans are stale.

All functions are vectorised over vehicle pairs. Distances in metres, speeds
in m/s, angles in radians.

How eq. 9 is read here (the printed form is ambiguous):

- ``h = D |D| - (2W)^2`` with ``D = gap - margin``: eq. 9's ``D^2 - (2W)^2``
  with the sign of D kept, so h keeps falling when vehicles overlap
  (D^2 alone would turn positive again).
- D1 (following): ``D = gap``, the bumper-to-bumper distance (Delta p - l^w).
- D2 (braking in time) and D3 (lane change): eq. 9 adds the response-time
  and braking (or accelerating) distances under the square root, which
  would make those modes *less* demanding than following. We subtract them
  as clearance instead, and measure them relative to the predecessor (it
  moves too, and an absolute braking distance of v^2 / 2a = 80 m at 20 m/s
  could never hold in a 10 m platoon): with dv = max(0, v_i - v_p),
  D^1 = dv tau_1 + dv^2 / (2 a_max),
  D^2 = dv tau_2 + a_max tau_2^2 / 2,
  D^3 = ((dv + a_max tau_3)^2 - dv^2) / (2 a_max).

The radar-only worst case (``worst_case_closing``, ``radar_safe_gap``): the
predecessor may brake at b (``safety.predecessor_max_brake_mps2``) from now,
without lag; the follower brakes at B = -a_min through its first-order lag tau.
Under the lag, a follower at speed v with acceleration a that commands -B
has speed v(t) = v_e - B t - (a + B) tau exp(-t / tau) <= v_e - B t with the
*virtual speed* v_e = v + (a + B) tau (which falls at exactly B while it brakes:
d v_e / dt = u), and v(t) <= v + max(a, 0) tau; so it moves no farther than a
vehicle that holds c = v + max(a, 0) tau for (v_e - c) / B, then brakes at B
(``follower_braking_path``). So the follower
never closes in by more than the largest value over t of that bound minus the
predecessor's braking path, and ``gap >= closing + 2W`` (the radar-only safe gap)
is invariant under full braking: ``h_w = D |D| - (2W)^2`` with
``D = gap - closing`` never falls while the follower brakes, whatever the
predecessor does within its limit. The discrete loop (the lag's exact ZOH, speed
from the end-of-step acceleration, ballistic positions) brakes a little earlier
than the continuous bound, so the bound holds there too (tested). At 20 m/s
cruising with tau = 0.5 s and b = B = 2.5 m/s^2 the safe gap is 13.2 m (17.5 m
accelerating at +1 m/s^2): the paper's 10 m spacing is safe only while the
predecessor's plan is known.
"""

from __future__ import annotations

import math

import numpy as np

from dynaroute_sumo.config import SafetyConfig
from dynaroute_sumo.vehicles.dynamics import clip

FOLLOWING, BRAKING, LANE_CHANGE = 0, 1, 2
MODE_NAMES = ("following", "braking", "lane_change")


# ---------------------------------------------------------------------------
# Collision cone (eqs. 6-8)


def collision_cone(p_i, v_i, p_j, v_j, d_min):
    """(beta_ij, lambda_ij) of eqs. 7 and 8 [rad], shape (n,).

    ``p_*``, ``v_*``: (n, 2) positions [m] and velocity vectors [m/s];
    ``d_min``: the radius d_min,j of the zone around j [m].
    beta = arcsin(d_min / d_j) (pi/2 when already inside), lambda = the angle
    between the relative velocity v_{j,i} = v_i - v_j and r_j = p_j - p_i
    (pi when there is no relative motion: nothing approaches).
    """
    r = np.atleast_2d(np.asarray(p_j, dtype=float) - np.asarray(p_i, dtype=float))
    rel_v = np.atleast_2d(np.asarray(v_i, dtype=float) - np.asarray(v_j, dtype=float))
    d = np.hypot(r[:, 0], r[:, 1])
    beta = np.arcsin(np.clip(np.asarray(d_min, dtype=float) / np.maximum(d, 1e-12), 0.0, 1.0))
    speed = np.hypot(rel_v[:, 0], rel_v[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_lam = np.einsum("ij,ij->i", rel_v, r) / (speed * d)
    lam = np.where(speed * d > 1e-12, np.arccos(np.clip(cos_lam, -1.0, 1.0)), np.pi)
    return beta, lam


def on_collision_course(p_i, v_i, p_j, v_j, d_min, horizon_s: float = np.inf) -> np.ndarray:
    """Lemma 1 negated: True where lambda_ij < beta_ij, i.e. keeping both velocities
    would bring i within d_min of j, and (with ``horizon_s``) would do so within
    that time [s]: at 0.01 m/s of closing speed a 10 m gap closes in 1000 s,
    which no manoeuvre needs to worry about."""
    beta, lam = collision_cone(p_i, v_i, p_j, v_j, d_min)
    r = np.atleast_2d(np.asarray(p_j, dtype=float) - np.asarray(p_i, dtype=float))
    rel_v = np.atleast_2d(np.asarray(v_i, dtype=float) - np.asarray(v_j, dtype=float))
    d = np.hypot(r[:, 0], r[:, 1])
    closing = np.einsum("ij,ij->i", rel_v, r) / np.maximum(d, 1e-12)  # speed towards j
    with np.errstate(invalid="ignore"):
        soon = (closing > 0) & (np.maximum(d - d_min, 0.0) < closing * horizon_s)
    return (lam < beta) & soon


# ---------------------------------------------------------------------------
# Control barrier function (eq. 9)


def clearance_margin(mode, v_i, v_p, safety: SafetyConfig, a_max: float):
    """Extra clearance each mode demands beyond 2W [m] (module docstring)."""
    mode = np.asarray(mode)
    dv = np.maximum(np.asarray(v_i, dtype=float) - np.asarray(v_p, dtype=float), 0.0)
    if all_following(mode, dv, a_max):
        return np.zeros(np.broadcast(mode, dv, a_max).shape)
    braking = dv * safety.tau1_s + dv * dv / (2.0 * a_max)
    d2 = dv * safety.tau2_s + 0.5 * a_max * safety.tau2_s**2
    d3 = ((dv + a_max * safety.tau3_s) ** 2 - dv * dv) / (2.0 * a_max)
    return (mode == BRAKING) * braking + (mode == LANE_CHANGE) * (d2 + d3)


def margin_gradient_terms(mode: np.ndarray, dv: np.ndarray, safety: SafetyConfig, a_max):
    """d(margin)/d(v_i) [s], for linearising h in the MPC, by its full formulas from
    ``dv = v_i - v_p`` [m/s]. Where ``all_following`` holds on the same values they give
    +0.0 everywhere, so a caller (the DMPC) may skip them then."""
    closing = dv > 0
    braking = closing * (safety.tau1_s + dv / a_max)
    lane = closing * (safety.tau2_s + safety.tau3_s)
    return (mode == BRAKING) * braking + (mode == LANE_CHANGE) * lane


def all_following(mode: np.ndarray, dv: np.ndarray, a_max) -> bool:
    """Every pair in following mode with finite terms: the margin and its gradient are
    then 0 everywhere (the full formulas give exactly +0.0 there), so the loop skips
    them; a NaN or infinite term takes the full formulas, which propagate it."""
    # (ufunc reductions: the loop calls this several times a step on a few values)
    return (np.count_nonzero(mode) == 0 and math.isfinite(np.add.reduce(dv, axis=None))
            and np.minimum.reduce(np.asarray(a_max, dtype=float), axis=None) > 0)


def barrier(gap, margin, safe_radius: float):
    """h = D |D| - (2W)^2 with D = gap - margin [m^2]; h >= 0 is safe."""
    d = np.asarray(gap, dtype=float) - np.asarray(margin, dtype=float)
    return d * np.abs(d) - (2.0 * safe_radius) ** 2


def barrier_slope(gap, margin):
    """dh/dgap = 2 |D| [m]."""
    return 2.0 * np.abs(np.asarray(gap, dtype=float) - np.asarray(margin, dtype=float))


def cbf_value(mode, gap, v_i, v_p, safety: SafetyConfig, a_max: float):
    """h of eq. 9 for the given behaviour(s) [m^2]."""
    return barrier(gap, clearance_margin(mode, v_i, v_p, safety, a_max), safety.safe_radius_m)


def active_mode(changing_lane, predecessor_min_planned_accel, safety: SafetyConfig):
    """The behaviour of eq. 9 that applies: lane change while changing lanes, else
    braking while the predecessor plans to brake harder than ``brake_mode_mps2``
    within the horizon, else following."""
    braking = np.asarray(predecessor_min_planned_accel) < -safety.brake_mode_mps2
    return np.where(changing_lane, LANE_CHANGE, np.where(braking, BRAKING, FOLLOWING))


# ---------------------------------------------------------------------------
# Radar-only worst case (module docstring)


def braking_path(v, brake, t):
    """Distance covered in time ``t`` braking at ``brake`` from speed ``v`` until it stops."""
    stop = v / brake
    tt = np.minimum(t, stop)
    return v * tt - 0.5 * brake * tt * tt


def follower_braking_path(v, a, lag_s: float, brake: float, t):
    """An upper bound on how far a follower at speed ``v`` with actual acceleration ``a``
    moves in time ``t`` [s] when it commands ``-brake`` through its lag [m].

    Its speed is at most v_e - B t (v_e = v + (a + B) tau, module docstring) and at most
    c = v + max(a, 0) tau (the lag adds no more than a tau), so it moves at most as a
    vehicle holding c for t_1 = (v_e - c) / B, then braking at B from c.
    """
    c = v + np.maximum(a, 0.0) * lag_s
    v_e = v + np.maximum(a + brake, 0.0) * lag_s
    t1 = np.maximum(v_e - c, 0.0) / brake
    return c * np.minimum(t, t1) + braking_path(c, brake, np.maximum(t - t1, 0.0))


def worst_case_closing(v_i, a_i, v_p, lag_s: float, follower_brake: float,
                       predecessor_brake: float):
    """The most follower i can close in on its predecessor when the predecessor brakes
    at ``predecessor_brake`` from now and i at ``follower_brake`` through its lag [m], >= 0.

    ``v_i``, ``a_i``: the follower's speed [m/s] and actual acceleration [m/s^2];
    ``v_p``: the predecessor's speed [m/s]; brakes are positive decelerations.
    """
    v_i, a_i, v_p = _same_shape(*(np.asarray(x, dtype=float) for x in (v_i, a_i, v_p)))
    v_i, v_p = np.maximum(v_i, 0.0), np.maximum(v_p, 0.0)
    B, b, tau = follower_brake, predecessor_brake, lag_s
    c = v_i + np.maximum(a_i, 0.0) * tau
    t1 = (np.maximum(a_i + B, 0.0) * tau - np.maximum(a_i, 0.0) * tau) / B
    t_f, t_p = t1 + c / B, v_p / b
    # The closing is piecewise quadratic in t: its largest value is where the two speeds
    # are equal, at a change of phase, or where one of them stops.
    eq1 = clip((v_p - c) / b, 0.0, t1)  # i holds c, the predecessor brakes
    if np.ndim(B) == 0:
        eq2 = ((v_p - c - B * t1) / (b - B) if b != B else t1)  # both braking
    else:  # one brake per follower (heterogeneous platoons)
        differ = b != B
        eq2 = np.where(differ, (v_p - c - B * t1) / np.where(differ, b - B, 1.0), t1)
    # follower_braking_path(v_i, a_i, tau, B, t) - braking_path(v_p, b, max(t, 0)) at
    # each candidate t, with the parts that do not depend on t computed once
    v_e = v_i + np.maximum(a_i + B, 0.0) * tau
    hold = np.maximum(v_e - c, 0.0) / B
    stop_i, stop_p = c / B, v_p / b
    # (all candidates at once: one array operation each instead of one per candidate)
    # (np.maximum is what np.clip does without an upper bound)
    t = np.stack(_same_shape(t1, eq1, np.maximum(eq2, t1), t_f, t_p))
    tt = clip(t - hold, 0.0, stop_i)
    tp = clip(t, 0.0, stop_p)
    closing = ((c * np.minimum(t, hold) + (c * tt - 0.5 * B * tt * tt))
               - (v_p * tp - 0.5 * b * tp * tp))
    best = np.zeros(v_i.shape)
    for candidate in closing:
        best = np.maximum(best, candidate)
    return best


def _same_shape(*arrays: np.ndarray):
    """``np.broadcast_arrays(*arrays)``, without its cost when they already share a shape
    (the loop's case: one value per follower)."""
    shape = arrays[0].shape
    if all(x.shape == shape for x in arrays):
        return arrays
    return np.broadcast_arrays(*arrays)


def closing_gradients(v_i, a_i, v_p, lag_s: float, follower_brake: float,
                      predecessor_brake: float, eps: float = 1e-4):
    """(d/d v_i [s], d/d a_i [s^2]) of ``worst_case_closing``, by central differences:
    it is piecewise smooth in the follower's state."""
    v_i, a_i, v_p = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (v_i, a_i, v_p)))
    # the four evaluations (v_i +- eps, a_i +- eps) in one call
    up, down = np.stack([v_i + eps, v_i + -eps, v_i + 0.0, v_i + 0.0]), np.stack(
        [a_i + 0.0, a_i + 0.0, a_i + eps, a_i + -eps])
    c = worst_case_closing(up, down, np.broadcast_to(v_p, up.shape), lag_s, follower_brake,
                           predecessor_brake)
    return (c[0] - c[1]) / (2.0 * eps), (c[2] - c[3]) / (2.0 * eps)


def radar_safe_gap(v_i, a_i, v_p, lag_s: float, follower_brake: float,
                   predecessor_brake: float, safe_radius: float):
    """The bumper-to-bumper gap that rule 1 needs: worst-case closing + 2W [m]."""
    return worst_case_closing(v_i, a_i, v_p, lag_s, follower_brake,
                              predecessor_brake) + 2.0 * safe_radius
