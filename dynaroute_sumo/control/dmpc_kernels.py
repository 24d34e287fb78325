"""The DMPC's per-step set-up as numba kernels (``controller.dmpc.compiled``).

Each kernel does what one block of ``DmpcController._solve`` does with numpy, the same
operations on the same values in the same order, written as loops: elementwise
arithmetic without fast-math (no reassociation, no fused multiply-add), and the
matrix products through ``np.dot``, which numba hands to scipy's OpenBLAS (numpy's
``@`` uses numpy's own OpenBLAS build): the two gave the same bits on the CPU the
tests ran on (tests/control/test_compiled.py, whole runs included), which another CPU
or build need not repeat. Where the kernels and numpy may part (found by review, no
reachable case known): ``max``/``min`` of two zeros of opposite sign (numba keeps the
first, numpy's SIMD loop the second; the sums after them absorb the sign), and
finiteness tested per element where numpy tests a sum (they differ only when a sum of
finite speeds overflows, near 1e308 m/s). Importing this module imports numba (and,
for ``np.dot``, scipy) and compiles the kernels once per machine (``cache=True`` keeps
them in ``__pycache__``; ``NUMBA_CACHE_DIR`` moves them).
"""

from __future__ import annotations

import warnings

import numba as nb
import numpy as np
from numba.core.errors import NumbaPerformanceWarning

# The profile leader's kernel (in vehicles/, below control/), handed down with these
from dynaroute_sumo.vehicles.profile_kernel import profile_plan  # noqa: F401

# Gamma's rows are strided views (of the prediction matrices): numba copies them for
# np.dot, which costs nothing at this size and changes no value; say nothing about it.
warnings.filterwarnings("ignore", message=r"np\.dot\(\) is faster on contiguous arrays",
                        category=NumbaPerformanceWarning)

FOLLOWING, BRAKING, LANE_CHANGE = 0, 1, 2  # safety's modes


@nb.njit(cache=True)
def held_plans(inbox_t, inbox_plans, receiver, sender, now, dt, length, horizon, a_radar):
    """(the assumed plans of (receiver, sender), (2nf, T+1, 3); how far past each
    predecessor plan's end step k lies [s], (nf, T+1); the predecessor plans continued
    with the radar's acceleration, (nf, T+1, 3)): ``Inbox.assumed_and_age``'s plans,
    ``_beyond_plan`` and ``_continue_plans`` of the first nf pairs."""
    m, last = len(receiver), inbox_plans.shape[2] - 1
    nf = len(a_radar)
    steps = np.empty(m, dtype=np.int64)
    shifted = np.empty((m, length + 1, 3))
    any_beyond = False
    for i in range(m):
        steps[i] = np.int64(np.rint((now - inbox_t[receiver[i], sender[i]]) / dt))
        for k in range(length + 1):
            src = min(steps[i] + k, last)
            if steps[i] + k > last:
                any_beyond = True
            for c in range(3):
                shifted[i, k, c] = inbox_plans[receiver[i], sender[i], src, c]
    if any_beyond:
        for i in range(m):
            v_last = inbox_plans[receiver[i], sender[i], last, 1]
            for k in range(length + 1):
                b = max(steps[i] + k - last, 0)
                shifted[i, k, 0] += b * dt * v_last
                shifted[i, k, 2] *= 1.0 if b == 0 else 0.0
    beyond = np.empty((nf, length + 1))
    pp = np.empty((nf, length + 1, 3))
    for i in range(nf):
        for k in range(length + 1):
            beyond[i, k] = max(k + steps[i] - horizon[i], 0) * dt
            v_end = shifted[i, k, 1]
            extra_v = np.maximum(v_end + a_radar[i] * beyond[i, k], 0.0) - v_end
            pp[i, k, 0] = shifted[i, k, 0] + 0.5 * extra_v * beyond[i, k]
            pp[i, k, 1] = v_end + extra_v
            pp[i, k, 2] = a_radar[i] if beyond[i, k] > 0 else shifted[i, k, 2]
    return shifted, beyond, pp


@nb.njit(cache=True)
def targets(own_p, own_v, pp, length, gap, v_pm, other, s_i, off, trust, m2,
            fpw, gpw, fsw, gsw):
    """(w_p, w_v, p target, v target, v_pred) of the cost, from the predecessor's
    picture ``pp`` re-anchored to the radar (``gap``, ``v_pm``)."""
    nf, T = own_p.shape
    wp, wv = np.empty(nf), np.empty(nf)
    tgt_p, tgt_v, v_pred = np.empty((nf, T)), np.empty((nf, T)), np.empty((nf, T + 1))
    for i in range(nf):
        wp[i] = fpw + (trust[i] + m2[i]) * gpw
        wv[i] = fsw + (trust[i] + m2[i]) * gsw
        tp, tv, mp, mv = trust[i] * gpw, trust[i] * gsw, m2[i] * gpw, m2[i] * gsw
        v_pred[i, 0] = np.maximum(v_pm[i] + (pp[i, 0, 1] - pp[i, 0, 1]), 0.0)
        for k in range(T):
            p_pred = (length[i] + gap[i]) + (pp[i, k + 1, 0] - pp[i, 0, 0])
            v_pred[i, k + 1] = np.maximum(v_pm[i] + (pp[i, k + 1, 1] - pp[i, 0, 1]), 0.0)
            tgt_p[i, k] = (fpw * own_p[i, k] + tp * (p_pred - off[i, 0])
                           + mp * (other[i, k + 1, 0] - s_i[i] - off[i, 1])) / wp[i]
            tgt_v[i, k] = (fsw * own_v[i, k] + tv * v_pred[i, k + 1]
                           + mv * other[i, k + 1, 1]) / wv[i]
    return wp, wv, tgt_p, tgt_v, v_pred


@nb.njit(cache=True)
def plan_barrier(raw, beyond, b, v_p, gap, length, own_v, v_i, mode, dev_v, dev_p, a_max,
                 tau1, tau2, tau2sq, tau3, radius):
    """``_barrier_terms`` when every follower is on rule 2 (the plan): (pred_bar, margin,
    dm_dv, dm_da, h0), the margins through ``safety.all_following``'s test."""
    nf, T = own_v.shape
    pred_bar, v_plan = np.empty((nf, T)), np.empty((nf, T))
    margin, dm_dv, dm_da = np.zeros((nf, T)), np.zeros((nf, T)), np.zeros((nf, T))
    h0 = np.empty(nf)
    finite, finite_closing = True, True  # of v_i - v_p, and of max(v_i - v_p, 0)
    for i in range(nf):
        # the plan continued at the braking limit (``_continue_plans`` with -b)
        extra0 = np.maximum(raw[i, 0, 1] + -b * beyond[i, 0], 0.0) - raw[i, 0, 1]
        p0, v0 = raw[i, 0, 0] + 0.5 * extra0 * beyond[i, 0], raw[i, 0, 1] + extra0
        for k in range(T):
            v_end = raw[i, k + 1, 1]
            extra = np.maximum(v_end + -b * beyond[i, k + 1], 0.0) - v_end
            pk = raw[i, k + 1, 0] + 0.5 * extra * beyond[i, k + 1]
            v_plan[i, k] = np.maximum(v_p[i] + (v_end + extra) - v0 - dev_v[k], 0.0)
            pred_bar[i, k] = (length[i] + gap[i]) + pk - p0 - dev_p[k]
            dv = own_v[i, k] - v_plan[i, k]
            finite = finite and np.isfinite(dv)
            finite_closing = finite_closing and np.isfinite(np.maximum(dv, 0.0))
    following = True  # every mode following, every a_max > 0
    for i in range(nf):
        following = following and mode[i] == FOLLOWING and a_max[i] > 0
    if not (following and finite):
        for i in range(nf):
            for k in range(T):
                if not (following and finite_closing):
                    margin[i, k] = _margin(mode[i], own_v[i, k], v_plan[i, k], a_max[i],
                                           tau1, tau2, tau2sq, tau3)
                dv = own_v[i, k] - v_plan[i, k]
                closing = 1.0 if dv > 0 else 0.0
                brake = closing * (tau1 + dv / a_max[i])
                lane = closing * (tau2 + tau3)
                dm_dv[i, k] = ((1.0 if mode[i] == BRAKING else 0.0) * brake
                               + (1.0 if mode[i] == LANE_CHANGE else 0.0) * lane)
    # h(0): eq. 9's value now (``cbf_value``: no margin when every pair is following)
    now_following = following
    for i in range(nf):
        now_following = now_following and np.isfinite(np.maximum(v_i[i] - v_p[i], 0.0))
    for i in range(nf):
        m = 0.0 if now_following else _margin(mode[i], v_i[i], v_p[i], a_max[i], tau1, tau2,
                                              tau2sq, tau3)
        d = gap[i] - m
        h0[i] = d * np.abs(d) - (2.0 * radius) ** 2
    return pred_bar, margin, dm_dv, dm_da, h0


@nb.njit(cache=True)
def _margin(mode, v_i, v_p, a_max, tau1, tau2, tau2sq, tau3):
    """``safety.clearance_margin`` of one pair by its full formulas."""
    dv = np.maximum(v_i - v_p, 0.0)
    braking = dv * tau1 + dv * dv / (2.0 * a_max)
    d2 = dv * tau2 + 0.5 * a_max * tau2sq
    x = dv + a_max * tau3
    d3 = (x * x - dv * dv) / (2.0 * a_max)
    return ((1.0 if mode == BRAKING else 0.0) * braking
            + (1.0 if mode == LANE_CHANGE else 0.0) * (d2 + d3))


@nb.njit(cache=True)
def assemble(free_p, free_v, free_a, own_p, own_v, own_a, tgt_p, tgt_v, wp, wv, gp, gv, ga,
             pred_bar, margin, dm_dv, dm_da, h0, length, guarded, on_radar, alpha, radius,
             v_max, terminal, v_pred_end, term_margin, delta, closing_in, a_max,
             g_out, a_out, lba, uba, ubx):
    """The QP's gradient, speed bounds with the terminal condition, eq. 22's box and the
    CBF rows, written into the solver's arrays (``a_out`` holds A')."""
    nf, T = free_p.shape
    xp, xv = np.empty((nf, T)), np.empty((nf, T))
    for i in range(nf):
        for k in range(T):
            xp[i, k] = wp[i] * (free_p[i, k] - tgt_p[i, k])
            xv[i, k] = wv[i] * (free_v[i, k] - tgt_v[i, k])
    g1, g2 = np.dot(xp, gp), np.dot(xv, gv)
    r2 = (2.0 * radius) ** 2
    for i in range(nf):
        for k in range(T):
            g_out[i, k] = 2.0 * (g1[i, k] + g2[i, k])
        ubx[i, 0] = 0.0 if closing_in[i] else a_max[i]
        keep = 0.0 if on_radar[i] else 1.0 - alpha
        h_prev = h0[i]
        for k in range(T):
            d = pred_bar[i, k] - length[i] - own_p[i, k] - margin[i, k]
            slope = 2.0 * np.abs(d)
            hp, hv, ha = -slope, -slope * dm_dv[i, k], -slope * dm_da[i, k]
            h_const = (d * np.abs(d) - r2 + hp * (free_p[i, k] - own_p[i, k])
                       + hv * (free_v[i, k] - own_v[i, k]) + ha * (free_a[i, k] - own_a[i, k]))
            for j in range(T):
                a_out[i, j, 2 * T + k] = hp * gp[k, j] + hv * gv[k, j] + ha * ga[k, j]
            rhs = keep * h_prev - h_const
            lba[i, 2 * T + k] = rhs if guarded[i] else -np.inf
            uba[i, 2 * T + k] = np.inf
            h_prev = h_const
        for k in range(T - 1, 0, -1):  # row k: dh(k) - keep dh(k-1), from the last back
            for j in range(T):
                a_out[i, j, 2 * T + k] = (a_out[i, j, 2 * T + k]
                                          - keep * a_out[i, j, 2 * T + k - 1])
        for k in range(T):
            v_hi = v_max[i]
            if k == T - 1 and terminal[i]:
                v_hi = np.minimum(v_hi, v_pred_end[i] + term_margin)
            lba[i, k] = -free_v[i, k]
            uba[i, k] = v_hi - free_v[i, k]
            box = own_p[i, k] - free_p[i, k]
            lba[i, T + k] = box - delta[i]
            uba[i, T + k] = box + delta[i]


@nb.njit(cache=True)
def feasible(U, a, lba, uba, lbx, ubx, tol):
    """``_feasible``: per problem, is U finite and within its bounds and rows?"""
    nf, T = U.shape
    ok = np.ones(nf, dtype=np.bool_)
    for i in range(nf):
        u = U[i].copy()
        for j in range(T):
            if not np.isfinite(u[j]):
                ok[i] = False
                u[j] = 0.0
        au = np.dot(u, a[i])
        for r in range(len(au)):
            t = tol * (1.0 + np.abs(au[r]))
            if not (au[r] >= lba[i, r] - t and au[r] <= uba[i, r] + t):
                ok[i] = False
        for j in range(T):
            if not (u[j] >= lbx[i, j] - tol and u[j] <= ubx[i, j] + tol):
                ok[i] = False
    return ok


@nb.njit(cache=True)
def trajectories(U, free_p, free_v, free_a, gpt, gvt, gat):
    """The predicted (p, v, a) of each follower under U: free response + U Gamma'."""
    return (free_p + np.dot(U, gpt), free_v + np.dot(U, gvt), free_a + np.dot(U, gat))


@nb.njit(cache=True)
def plan_rule(age, held_v0, v_measured, speed_bound, previous_rule, offset, dev, tolerance,
              max_age, step):
    """``_rule`` and ``_govern`` when every predecessor plan is fresh and no follower
    leaves another rule: (True, the governor's new gap offsets); (False, offset) when
    some plan is not fresh or a rule changes (the numpy path decides then)."""
    nf = len(age)
    for i in range(nf):
        allowed = dev * age[i] + tolerance
        kept = v_measured[i] >= held_v0[i] - allowed - speed_bound[i]
        young = age[i] <= max_age + 1e-9
        if not (young and kept) or previous_rule[i] > 0:
            return False, offset
    out = np.empty(nf)
    for i in range(nf):
        out[i] = offset[i] + np.minimum(np.maximum(0.0 - offset[i], -step), step)
    return True, out


@nb.njit(cache=True)
def plan_rows(s, v, a, p_pred, v_pred, a_pred, own_p):
    """The followers' new plans (nf, T+1, 3) from their state and predicted trajectory, and
    eq. 22's largest deviation from the own assumed trajectory [m]."""
    nf, T = p_pred.shape
    out = np.empty((nf, T + 1, 3))
    deviation = np.empty(nf)
    for i in range(nf):
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = s[i], v[i], a[i]
        largest = -np.inf
        for k in range(T):
            out[i, k + 1, 0] = s[i] + p_pred[i, k]
            out[i, k + 1, 1], out[i, k + 1, 2] = v_pred[i, k], a_pred[i, k]
            d = np.abs(p_pred[i, k] - (own_p[i, k] - s[i]))
            if np.isnan(d) or np.isnan(largest):
                largest = np.nan
            elif d > largest:
                largest = d
        deviation[i] = largest
    return out, deviation


@nb.njit(cache=True)
def barrier_diagnostics(predecessor, changing, speed, lane, gap, a_max, inbox_t, inbox_plans,
                        now, dt, length, brake_mode, tau1, tau2, tau2sq, tau3, radius):
    """``sim.cosim.barrier_diagnostics``: (active behaviour, h of eq. 9) per vehicle from
    the true ``gap``, with the lowest acceleration of each held predecessor plan."""
    n, last = len(speed), inbox_plans.shape[2] - 1
    mode, h = np.zeros(n, dtype=np.int64), np.full(n, np.nan)
    following = True  # ``cbf_value``'s test: every pair following with finite terms
    for i in range(n):
        p = predecessor[i]
        if p < 0:
            continue
        steps = np.int64(np.rint((now - inbox_t[i, p]) / dt))
        lowest, nan = np.inf, False
        for k in range(length + 1):
            ahead = steps + k
            a = inbox_plans[i, p, min(ahead, last), 2] * (1.0 if ahead <= last else 0.0)
            nan = nan or np.isnan(a)
            lowest = min(lowest, a)
        braking = not nan and lowest < -brake_mode
        mode[i] = LANE_CHANGE if changing[i] else (BRAKING if braking else FOLLOWING)
        following = (following and mode[i] == FOLLOWING
                     and np.isfinite(np.maximum(speed[i] - speed[p], 0.0)) and a_max[i] > 0)
    for i in range(n):
        p = predecessor[i]
        if p < 0 or not (changing[i] or lane[i] == lane[p]):
            continue
        m = 0.0 if following else _margin(mode[i], speed[i], speed[p], a_max[i], tau1, tau2,
                                          tau2sq, tau3)
        d = gap[i] - m
        h[i] = d * np.abs(d) - (2.0 * radius) ** 2
    return mode, h


@nb.njit(cache=True)
def extend_into(out, rows, plans, dt):
    """``sim.cosim._extend`` of ``plans[rows]`` written into ``out[rows]``: each plan (T+1
    points) continued at its last speed to out's length."""
    T, length = plans.shape[1] - 1, out.shape[1] - 1
    for i in rows:
        for k in range(T + 1):
            for c in range(3):
                out[i, k, c] = plans[i, k, c]
        for j in range(1, length - T + 1):
            out[i, T + j, 0] = plans[i, T, 0] + j * dt * plans[i, T, 1]
            out[i, T + j, 1], out[i, T + j, 2] = plans[i, T, 1], 0.0


@nb.njit(cache=True)
def shift_one(plans, rows, dt):
    """``beacons.shift_plans(plans, 1, dt, rows=rows)``: ``plans[rows]`` one step on, the
    last point held at its speed."""
    T = plans.shape[1] - 1
    out = np.empty((len(rows), T + 1, 3))
    for n in range(len(rows)):
        i = rows[n]
        for k in range(T):
            for c in range(3):
                out[n, k, c] = plans[i, k + 1, c]
        out[n, T, 0] = plans[i, T, 0] + dt * plans[i, T, 1]
        out[n, T, 1], out[n, T, 2] = plans[i, T, 1], 0.0
    return out
