"""Distributed MPC with CBF safety for every follower (paper eqs. 21-23, Algorithm 1).

Each follower i solves its own QP every step over a horizon of T steps, with
the longitudinal model x(k+1) = A x(k) + F u(k) of ``vehicle.longitudinal_model``
(x = [p, v, a], u the commanded acceleration, first-order powertrain lag).
Condensed: the decision is U = (u(0), ..., u(T-1)) and x(k) = Phi x(0) + Gamma U.

Cost (eq. 21), summed over k = 1..T:
    R u^2
  + F_p (p - p_hat_i)^2 + F_v (v - v_hat_i)^2           own assumed trajectory
  + sum_j G_p (p - p_hat_j + Delta_ij)^2 + G_v (v - v_hat_j)^2   neighbours j
where x_hat_i is the plan i broadcast last step, x_hat_j the newest plan of j
that arrived, shifted to now ("prearrange" of Algorithm 1 when it did not
arrive), and Delta_ij the desired front-to-front distance (sum of d + l^w
along the chain from i to j). The predecessor's plan is re-anchored to the
radar (gap and speed now), which is never lost; where it has run out it is
continued with the acceleration the radar shows; and while it is stale its
weight G halves every ``stale_half_life_s`` when the leader's plan is also
tracked (eq. 23 weighs a neighbour's term by delta_ij: this is its smooth
form).

Constraints:
  a_min <= u(k) <= a_max;  0 <= v(k) <= v_max;
  eq. 22, read with the max-norm as a box (Dunbar and Caveney's compatibility
  constraint): |p(k) - p_hat_i(k)| <= max(floor, dev_prev / gamma), with
  dev_prev the largest such deviation of the previous step's solution;
  the discrete-time CBF h(k+1) >= (1 - alpha) h(k), k = 0..T-1, linearised
  around the own assumed trajectory (h(0) is measured), under one of two rules
  chosen per follower and step (below);
  terminal condition v(T) <= v_pred(T) + margin (rule 2 only): at the end of the
  horizon the follower is not closing in, so the shifted plan stays feasible.

What the barrier trusts (``BARRIER_RULES``):
  rule 2, "plan": the predecessor's plan was made at most ``safety.plan_max_age_s``
    ago and the radar does not contradict it (the predecessor is not slower than the
    plan said by more than the bound below allows, plus
    ``safety.plan_speed_tolerance_mps``). h is eq. 9's, for the active behaviour,
    against the plan (radar-anchored) lowered by the emergency-braking bound: the
    predecessor may brake up to ``safety.plan_deviation_mps2`` harder than it
    announced. Where the plan runs out within the horizon it is continued with braking
    at the predecessor's limit, never with an extrapolation. Safe as long as the
    predecessor keeps to its plan within that bound.
  rule 1, "radar": no fresh plan. h_w = D |D| - (2W)^2 with D = gap minus the
    worst-case closing of ``safety.worst_case_closing`` (the predecessor brakes at
    ``safety.predecessor_max_brake_mps2`` from now, the follower at a_min through
    its lag), h_w >= 0 at every step of the horizon (alpha = 1: h_w holds the whole
    worst-case stop already), along the radar's picture of the predecessor (constant
    speed, or the braking it shows) with the first step at the braking limit. h_w is
    invariant under full braking, so h_w >= 0 holds for any predecessor within its
    limit. The first step is checked exactly on the nonlinear h_w after the solve and
    u(0) lowered (bisection) where the linearisation was optimistic; where the
    linearised rows beyond the first step leave no feasible point they are dropped.
  "safe" mode: no fresh plan and the gap is below the radar-only safe gap (h_w < 0),
    e.g. at the paper's 10 m after an outage starts. Nothing can guarantee safety
    there; the barrier is eq. 9's following mode against the predecessor braking at
    its limit over the horizon, and the desired gap opens to the safe gap.
Without a fresh plan the desired gap d_i is raised towards the radar-only safe gap
plus ``safety.safe_gap_buffer_m`` and lowered back to d_i when fresh plans return,
both at ``safety.gap_rate_mps`` (a reference governor, so the opening is smooth).
The spacing error is still measured against d_i: an opened gap is an error.

Solver: the followers' QPs are set up together with vectorised numpy (or, with
``controller.dmpc.compiled``, with the numba kernels of ``dmpc_kernels``: the same
operations in the same order, so the same bits) and solved in one call of a CasADi
``map`` over DAQP, an exact dual active-set solver for small dense QPs, through
``Function.buffer`` (no per-call argument conversion). Measured in ``make bench``:
several times faster than one warm-started OSQP problem per follower, whose KKT
factorisation must be redone every step because the CBF rows change (and OSQP's default
tolerance gave wrong first inputs when the CBF was active). Every solution is checked
against its own bounds and constraints. Where the check fails, the problem is solved
again without eq. 22's box (safety comes before compatibility with the old plan; counted
as ``self_deviation_relaxed``); where it still fails (the CBF cannot be met over the
horizon, or the solver failed) that follower applies the safe action, maximum braking
a_min, and the failure is counted (``solver_failures``). A failure never crashes the
run."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from dynaroute_sumo.comm.beacons import Inbox, constant_acceleration_plans, shift_plans
from dynaroute_sumo.config import ScenarioConfig, heterogeneous
from dynaroute_sumo.control import safety as sf
from dynaroute_sumo.vehicles.dynamics import (
    clip,
    lagged_acceleration,
    longitudinal_model,
    next_speed,
    prediction_matrices,
)
from dynaroute_sumo.vehicles.leader import leader_plan_length
from dynaroute_sumo.vehicles.platoon import NO_VEHICLE, Topology, VehicleModels
from dynaroute_sumo.vehicles.sensors import RadarReading
from dynaroute_sumo.vehicles.states import VehicleStates

FEASIBILITY_TOL = 1e-5
# What the barrier trusts, per follower and step (module docstring); -1 for leaders.
RULE_PLAN, RULE_RADAR, RULE_SAFE = 0, 1, 2
BARRIER_RULES = ("plan", "radar", "safe")


def neighbours(topology: Topology, i: int, kind: str) -> list[int]:
    """The vehicles whose plans follower ``i`` tracks (predecessor first), per
    ``controller.dmpc.topology``."""
    pred = int(topology.predecessor[i])
    if kind == "predecessor":
        return [pred]
    if kind == "two-predecessors":
        second = int(topology.predecessor[pred])
        return [pred] if second == NO_VEHICLE else [pred, second]
    lead = int(topology.leader[i])
    return [pred] if lead in (pred, NO_VEHICLE) else [pred, lead]


def desired_offset(topology: Topology, i: int, j: int, length) -> float:
    """Delta_ij: desired front-to-front distance from i to j along the predecessor chain
    [m]; ``length``: one vehicle length for all, or one per vehicle (each predecessor's
    counts)."""
    offset, cur = 0.0, i
    while cur != j and cur != NO_VEHICLE:
        ahead = int(topology.predecessor[cur])
        offset += topology.spacing[cur] + (length if np.ndim(length) == 0 else length[ahead])
        cur = ahead
    return offset


def _times(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """x @ m per follower: ``m`` shared (2-D) or one per follower (3-D, heterogeneous)."""
    return x @ m if m.ndim == 2 else np.einsum("fi,fij->fj", x, m)


class BatchedQP:
    """``nf`` dense QPs  min 1/2 U'HU + g'U  s.t. lbx <= U <= ubx, lba <= A U <= uba,
    solved in one call of CasADi's DAQP interface mapped over the problems.

    The inputs live in arrays owned here and handed to CasADi once
    (``Function.buffer``); callers write into them in place. CasADi reads
    column-major, so problem f's matrices are stored transposed: ``h[f]`` is
    H_f' (H_f is symmetric anyway) and ``a[f]`` is A_f', shape (T, m).
    """

    NAMES = ("h", "g", "a", "lba", "uba", "lbx", "ubx")

    def __init__(self, horizon: int, rows: int, count: int):
        qp = ca.conic("dmpc_qp", "daqp", {"h": ca.Sparsity.dense(horizon, horizon),
                                          "a": ca.Sparsity.dense(rows, horizon)},
                      {"error_on_fail": False})
        self.function = qp.map(count)
        self.buffer, self.trigger = self.function.buffer()
        shapes = {"h": (count, horizon, horizon), "g": (count, horizon),
                  "a": (count, horizon, rows), "lba": (count, rows), "uba": (count, rows),
                  "lbx": (count, horizon), "ubx": (count, horizon)}
        self.inputs = {name: np.zeros(shape) for name, shape in shapes.items()}
        for name, value in self.inputs.items():
            self.buffer.set_arg(self.function.index_in(name), memoryview(value))
        self.x = np.zeros((count, horizon))
        self.buffer.set_res(0, memoryview(self.x))
        self.key: object = None  # what the constant parts of h and a were built for
        self.weights = np.full((2, count), np.nan)  # (w_p, w_v) each problem's h holds

    def changed_weights(self, wp: np.ndarray, wv: np.ndarray, every: bool = False
                        ) -> np.ndarray:
        """The problems whose weights (w_p, w_v) differ from those their h was built
        with (all of them with ``every``); remembers the new ones."""
        rows = np.flatnonzero(every | (wp != self.weights[0]) | (wv != self.weights[1]))
        self.weights[:, rows] = wp[rows], wv[rows]
        return rows

    def solve(self) -> np.ndarray:
        self.trigger()
        return self.x.copy()


class DmpcController:
    """DMPC + CBF for every follower; ``plans`` holds the trajectories it predicts."""

    name = "dmpc"

    def __init__(self, config: ScenarioConfig, kernels=None):
        """``kernels``: ``control.compiled_kernels(config)`` (the numba kernels of
        ``controller.dmpc.compiled``), None for numpy."""
        self.cfg = config.controller.dmpc
        self.safety = config.safety
        self.vehicle = config.vehicle
        self.dt = config.simulation.step_s
        T = self.horizon = self.cfg.horizon_steps
        phi, gamma = prediction_matrices(*longitudinal_model(self.dt,
                                                             config.vehicle.actuator_lag_s), T)
        self.phi_p, self.phi_v, self.phi_a = phi[:, 0, :], phi[:, 1, :], phi[:, 2, :]
        self.phi_all = np.concatenate([self.phi_p.T, self.phi_v.T, self.phi_a.T], axis=1)
        self.gp, self.gv, self.ga = gamma[:, 0, :], gamma[:, 1, :], gamma[:, 2, :]
        self.gp2, self.gv2 = self.gp.T @ self.gp, self.gv.T @ self.gv
        # Each vehicle's own model (heterogeneous platoons): length, limits, and with its
        # own lag its own prediction matrices; with one model for all, the shared ones.
        self.models = VehicleModels.from_config(config)
        self.heterogeneous = heterogeneous(config)
        self._per_vehicle = _prediction_stacks(self.dt, self.models.actuator_lag_s, T) \
            if self.heterogeneous else None
        self._model_cache = None
        # The set-up as numba kernels (``compiled``), for one vehicle model for all; the
        # same values as the numpy blocks they replace (dmpc_kernels)
        self.kernels = None if self.heterogeneous else kernels
        self.solvers: dict[int, BatchedQP] = {}
        # The horizon's times t_k = k dt, k = 1..T [s], their squares, R I, and rule 2's
        # emergency-braking bound on the predecessor's speed and position (dev t_k and
        # dev t_k^2 / 2): the same every step.
        self.t_k = self.dt * np.arange(1, T + 1)
        self.t_k2 = self.t_k**2
        self.r_eye = self.cfg.r_weight * np.eye(T)[None]
        dev = config.safety.plan_deviation_mps2
        self.plan_bound = (dev * self.t_k, 0.5 * dev * self.t_k2)
        self.plans: np.ndarray | None = None  # (n, T+1, 3) made this step
        self.deviation: np.ndarray | None = None  # eq. 22: last largest |p - p_hat| [m]
        self.solver_failures = 0
        self.relaxed = 0  # problems solved only after dropping eq. 22's box
        self.recorded: list[dict[str, np.ndarray]] | None = None  # set to [] to keep QPs
        self.step_times_ms: list[float] = []
        n = sum(p.n_followers + 1 for p in config.platoons.values())
        self._neighbour_cache = None
        self.offsets = np.zeros((n, 3))  # (p*, v*, a*) per vehicle, set by the joint scheme
        self.last_qp: dict | None = None
        self.radar_pred = np.full(n, NO_VEHICLE)  # whom each follower's radar saw last step
        self.radar_speed = np.zeros(n)  # and that vehicle's speed then [m/s]
        self.radar_accel = np.zeros(n)  # its filtered acceleration [m/s^2]
        self.accel_filter_s = config.sensors.accel_filter_s
        # How far a leader's broadcast plan reaches: ahead for the prearranged profile,
        # the horizon T when the leader cannot know its future (vehicles/leader.py).
        self.leader_plan_steps = leader_plan_length(config)
        self.gap_offset = np.zeros(0)  # the governor's desired gap minus d_i [m]
        self.rule = np.full(n, -1)  # BARRIER_RULES index per vehicle this step
        self.safe_action = np.zeros(n, dtype=bool)  # braked at a_min after a failed QP
        self.rule_steps = np.zeros(len(BARRIER_RULES), dtype=np.int64)
        self.barrier_corrections = 0  # first inputs lowered by the exact rule-1 check
        self.rows_dropped = 0  # rule-1 problems solved again with the first CBF row only
        self.plans_contradicted = 0  # young plans not trusted because the radar disagreed

    def step(self, states: VehicleStates, topology: Topology, inbox: Inbox,
             radar: RadarReading | None = None) -> np.ndarray:
        """Commanded accelerations; ``radar``: what the radars measured (None: the ideal
        radar, exact)."""
        t0 = time.perf_counter()
        n, T = len(states.s), self.horizon
        if not self.heterogeneous and len(self.models.length_m) != n:
            self.models = VehicleModels.uniform(self.vehicle, n)  # one model for all
        if radar is None:
            radar = RadarReading.ideal(states, topology, self.models.length_m)
        if self.plans is None:
            self.plans = np.zeros((n, T + 1, 3))
            self.planned = np.zeros(n, dtype=bool)
            self.deviation = np.full(n, np.inf)
            self.gap_offset = np.zeros(n)
            self.rule, self.safe_action = np.full(n, -1), np.zeros(n, dtype=bool)
        u = np.zeros(n)
        f = (topology.predecessor != NO_VEHICLE).nonzero()[0]  # (np.flatnonzero's result)
        plans = np.zeros((n, T + 1, 3))  # rows of followers only; the loop fills the rest
        if len(f):
            own = (self.kernels.shift_one(self.plans, f, self.dt) if self.kernels is not None
                   else shift_plans(self.plans, 1, self.dt, rows=f))
            fresh = ~self.planned[f]  # no plan of its own yet (first step, new follower)
            if fresh.any():
                own[fresh] = constant_acceleration_plans(states, T, self.dt)[f[fresh]]
                self.deviation[f[fresh]] = np.inf
            U, ok, (p, v, a) = self._solve(f, states, topology, inbox, own, radar)
            self.solver_failures += int(np.count_nonzero(~ok))
            self.safe_action[:] = False
            self.safe_action[f] = ~ok
            u[f] = U[:, 0]
            s_f = states.s[f]
            if self.kernels is not None:
                plans[f], self.deviation[f] = self.kernels.plan_rows(
                    s_f, states.speed[f], states.accel[f], p, v, a, own[:, 1:, 0])
            else:
                mine = np.empty((len(f), T + 1, 3))  # the followers' rows, scattered once
                mine[:, 0, 0], mine[:, 0, 1], mine[:, 0, 2] = (s_f, states.speed[f],
                                                               states.accel[f])
                mine[:, 1:, 0] = s_f[:, None] + p
                mine[:, 1:, 1], mine[:, 1:, 2] = v, a
                plans[f] = mine
                self.deviation[f] = np.abs(p - (own[:, 1:, 0] - s_f[:, None])).max(axis=1)
            self.step_times_ms.append(1e3 * (time.perf_counter() - t0))
        self.plans = plans
        self.planned = np.zeros(n, dtype=bool)
        self.planned[f] = True
        return u

    def _offset_shift(self, f, pred, second, trust, m2, wp, wv
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The followers' target shifts (positions, speeds; (followers, T)) for the joint
        optimiser's offsets: each neighbour term, weighted as in the targets (the
        predecessor's by ``trust``, the second neighbour's by ``m2``), moves by the
        follower's offset relative to that neighbour's."""
        t, t2, mine = self.t_k, self.t_k2, self.offsets[f]
        shift_p, shift_v = 0.0, 0.0
        for weight, j in ((trust, pred), (m2, second)):
            rel = mine - self.offsets[j]
            cp = (weight * self.cfg.g_position_weight / wp)[:, None]
            cv = (weight * self.cfg.g_speed_weight / wv)[:, None]
            shift_p = shift_p + cp * (rel[:, :1] + rel[:, 1:2] * t + 0.5 * rel[:, 2:3] * t2)
            shift_v = shift_v + cv * (rel[:, 1:2] + rel[:, 2:3] * t)
        return shift_p, shift_v

    def _model(self, f):
        """(phi_all, gp, gv, ga, gp2, gv2) of the followers ``f``: shared (2-D) when every
        vehicle has the same model, else one per follower (3-D)."""
        if self._per_vehicle is None:
            return self.phi_all, self.gp, self.gv, self.ga, self.gp2, self.gv2
        key = f.tobytes()  # gathered again only when the followers change
        if self._model_cache is None or self._model_cache[0] != key:
            self._model_cache = (key, tuple(m[f] for m in self._per_vehicle))
        return self._model_cache[1]

    def _solve(self, f, states, topology, inbox, own, radar):
        cfg, sc, models = self.cfg, self.safety, self.models
        T, nf = self.horizon, len(f)
        length = models.length_m[topology.predecessor[f]]  # the predecessors' [m]
        a_min, a_max = models.a_min_mps2[f], models.a_max_mps2[f]
        phi_all, gp, gv, ga, gp2, gv2 = self._model(f)
        s_i, v_i = states.s[f], states.speed[f]
        x0 = np.zeros((nf, 3))  # [p, v, a] with p from the follower's position now
        x0[:, 1], x0[:, 2] = v_i, states.accel[f]
        free = _times(x0, phi_all)
        free_p, free_v, free_a = free[:, :T], free[:, T:2 * T], free[:, 2 * T:]
        own_p, own_v = own[:, 1:, 0] - s_i[:, None], own[:, 1:, 1]

        # Neighbours: slot 0 the predecessor (radar-anchored), slot 1 the leader or the
        # second predecessor when the topology has one.
        second, has_second, off, pairs, (horizon, length_second) = self._neighbourhood(
            f, topology)
        pred = pairs[1][:nf]
        # The radar's picture of the predecessor: measured for the cost; for the barrier,
        # the gap shorter and the predecessor slower by what the measurement may be off.
        gap, v_pm = radar.gap[f], radar.pred_speed[f]
        gap_bound, speed_bound = radar.gap_bound[f], radar.speed_bound[f]
        gap_c = gap - gap_bound
        v_pc = np.maximum(v_pm - speed_bound, 0.0)
        seen = (gap, v_pm, gap_c, v_pc, gap_bound, speed_bound)
        a_radar = self._radar_acceleration(f, pred, v_pm)
        kern = self.kernels
        if kern is not None:
            both, beyond, pp = kern.held_plans(inbox.t, inbox.plans, *pairs, states.t,
                                                  self.dt, T, horizon, a_radar)
        else:
            both, age_steps = inbox.assumed_and_age(*pairs, states.t, self.dt, T)
            beyond = self._beyond_plan(age_steps[:nf], horizon)
            pp = _continue_plans(both[:nf].copy(), beyond, a_radar)
        raw = both[:nf]
        other = both[nf:]
        rule, closing = self._rule_and_govern(f, pred, states, inbox, topology, raw, seen)
        # Without a fresh plan the follower drives on the radar alone and never assumes
        # that the predecessor speeds up: constant speed, or the braking the radar sees.
        stale = rule != RULE_PLAN
        if stale.any():
            pp[stale] = _radar_prediction(v_pm[stale], a_radar[stale], T,
                                          self.dt)
        safe = rule == RULE_SAFE
        off = off.copy()
        off[:, 0] += self.gap_offset[f]
        off[:, 1] += self.gap_offset[f]
        # A stale predecessor plan is trusted less, as long as there is a second
        # neighbour (the leader) to follow: its weight halves every half-life of age.
        age = states.t - self.dt - inbox.t[f, pred]
        trust = np.where(has_second, 0.5 ** (np.maximum(age, 0.0) / cfg.stale_half_life_s),
                         1.0)
        # Without a fresh predecessor plan the predecessor term is the radar's picture
        # (never stale), and the second neighbour counts only while its plan is fresh:
        # a stale leader plan would pull the follower towards where the leader was
        # going to be.
        trust = np.where(stale, 1.0, trust)
        # And with any rule, a second neighbour's plan counts only while it still covers
        # the present (its sender's plan length): past that it is an extrapolation.
        age_second = states.t - inbox.t[f, second]
        covers = age_second <= length_second * self.dt + 1e-9
        second_fresh = age_second <= self.safety.plan_max_age_s + 1e-9
        m2 = (has_second & covers & (~stale | second_fresh)).astype(float)
        if kern is not None:
            wp, wv, tgt_p, tgt_v, v_pred = kern.targets(
                own_p, own_v, pp, length, gap, v_pm, other, s_i, off, trust, m2,
                cfg.f_position_weight, cfg.g_position_weight, cfg.f_speed_weight,
                cfg.g_speed_weight)
        else:
            p_pred = (length + gap)[:, None] + (pp[:, :, 0] - pp[:, :1, 0])
            v_pred = np.maximum(v_pm[:, None] + (pp[:, :, 1] - pp[:, :1, 1]), 0.0)
            wp = cfg.f_position_weight + (trust + m2) * cfg.g_position_weight
            wv = cfg.f_speed_weight + (trust + m2) * cfg.g_speed_weight
            tgt_p = (cfg.f_position_weight * own_p
                     + trust[:, None] * cfg.g_position_weight * (p_pred[:, 1:] - off[:, :1])
                     + m2[:, None] * cfg.g_position_weight
                     * (other[:, 1:, 0] - s_i[:, None] - off[:, 1:])) / wp[:, None]
            tgt_v = (cfg.f_speed_weight * own_v
                     + trust[:, None] * cfg.g_speed_weight * v_pred[:, 1:]
                     + m2[:, None] * cfg.g_speed_weight * other[:, 1:, 1]) / wv[:, None]
        # The joint optimiser's desired offsets (p*, v*, a*) shift the targets: each
        # neighbour's term by the follower's offset less the neighbour's own, which the
        # neighbour's plan already carries (a leader's is 0), so that held offsets move
        # the followers as one: the first follower's gap shrinks by p*, the others keep
        # theirs. The own term is the follower's own plan: it carries its offset already.
        self.last_qp = {"f": f, "r_p": free_p - tgt_p, "r_v": free_v - tgt_v, "wp": wp,
                        "wv": wv, "pred": pred, "pred_weight": trust,
                        "second": second, "second_weight": m2}
        if self.offsets.any() or not (tgt_p.all() and tgt_v.all()):  # else they add 0 to each
            dp, dv = self._offset_shift(f, pred, second, trust, m2, wp, wv)
            tgt_p, tgt_v = tgt_p + dp, tgt_v + dv
        solver = self.solvers.get(nf)
        if solver is None:
            solver = self.solvers[nf] = BatchedQP(T, 3 * T, nf)
        qp = solver.inputs
        key = (wp.tobytes() + wv.tobytes()
               + (f.tobytes() if self.heterogeneous else b""))
        if solver.key != key:  # H and the constant rows of A
            # H is rebuilt only for the problems whose weights changed (the others'
            # rows would come out the same): a stale plan changes one follower's
            # weights, not all of theirs.
            rows = solver.changed_weights(wp, wv, self.heterogeneous or solver.key is None)
            solver.key = key
            gp2_r, gv2_r = (gp2, gv2) if gp2.ndim == 2 else (gp2[rows], gv2[rows])
            qp["h"][rows] = 2.0 * (self.r_eye + wp[rows, None, None]
                                   * gp2_r + wv[rows, None, None] * gv2_r)
            qp["a"][:, :, :T] = np.swapaxes(gv, -1, -2)
            qp["a"][:, :, T:2 * T] = np.swapaxes(gp, -1, -2)
            qp["lbx"][:], qp["ubx"][:] = a_min[:, None], a_max[:, None]
        # Below the radar-only safe gap, a follower that sees the gap closing does not
        # accelerate towards its predecessor, whatever any plan says.
        closing_in = safe & (v_i > v_pc)
        # Speed bounds with the terminal condition, eq. 22's box.
        same_lane = states.lane[f] == states.lane[pred]
        guarded = topology.changing_lane[f] | same_lane
        terminal = guarded & (rule == RULE_PLAN)
        delta = np.maximum(cfg.self_deviation_floor_m, self.deviation[f] / cfg.gamma)[:, None]

        # CBF rows h(k+1) - (1 - alpha) h(k) >= 0, linearised on the own assumed trajectory,
        # for the barrier of each follower's rule.
        own_a = own[:, 1:, 2]
        mode = sf.active_mode(topology.changing_lane[f], pp[:, :, 2].min(axis=1), sc)
        on_radar = rule == RULE_RADAR
        if kern is not None and not stale.any():  # rule 2 for all: the paper's conditions
            pred_bar, margin, dm_dv, dm_da, h0 = kern.plan_barrier(
                raw, beyond, sc.predecessor_max_brake_mps2, v_pc, gap_c, length, own_v, v_i,
                mode, *self.plan_bound, a_max, sc.tau1_s, sc.tau2_s, sc.tau2_s**2, sc.tau3_s,
                sc.safe_radius_m)
        else:
            pred_bar, margin, dm_dv, dm_da, h0 = self._barrier_terms(
                rule, mode, raw, beyond, gap_c, f, states, own_v, own_a, a_radar, v_pc,
                closing, length)
        if kern is not None:
            kern.assemble(free_p, free_v, free_a, own_p, own_v, own_a, tgt_p, tgt_v, wp, wv,
                          gp, gv, ga, pred_bar, margin, dm_dv, dm_da, h0, length, guarded,
                          on_radar, cfg.cbf_alpha, sc.safe_radius_m, models.max_speed_mps[f],
                          terminal, v_pred[:, -1], cfg.terminal_speed_margin_mps, delta[:, 0],
                          closing_in, a_max, qp["g"], qp["a"], qp["lba"], qp["uba"], qp["ubx"])
        else:
            self._assemble(qp, free_p, free_v, free_a, own_p, own_v, own_a, tgt_p, tgt_v, wp,
                           wv, gp, gv, ga, pred_bar, margin, dm_dv, dm_da, h0, length, guarded,
                           on_radar, models.max_speed_mps[f], terminal, v_pred, delta,
                           closing_in, a_max)
        if self.recorded is not None:
            self.recorded.append({name: value.copy() for name, value in qp.items()})
        self.last_qp["h"] = qp["h"]
        U = solver.solve()
        ok = self._feasible(U, qp)
        if not ok.all():
            # Safety before compatibility: drop eq. 22's box where it made the problem
            # infeasible and solve again.
            qp["lba"][~ok, T:2 * T], qp["uba"][~ok, T:2 * T] = -np.inf, np.inf
            U = np.where(ok[:, None], U, solver.solve())
            self.relaxed += int(np.count_nonzero(~ok))
            ok = self._feasible(U, qp)
        later = ~ok & on_radar
        if later.any():
            # Rule 1's rows beyond the first step only shape the plan (h_w holds the whole
            # worst-case stop, and the first step is checked exactly below); where their
            # linearisation leaves no feasible point, drop them and solve again.
            qp["lba"][later, 2 * T + 1:] = -np.inf
            U = np.where(later[:, None], solver.solve(), U)
            self.rows_dropped += int(np.count_nonzero(later))
            ok = self._feasible(U, qp)
        if not ok.all():
            U[~ok] = np.repeat(a_min[~ok, None], T, axis=1)  # the safe action: maximum braking
        U = clip(U, a_min[:, None], a_max[:, None])
        check = ok & guarded & on_radar
        if check.any():
            U[check, 0] = self._exact_first_step(U[check, 0], gap_c[check], f[check],
                                                 v_pc[check], states, h0[check])
        if kern is not None:
            return U, ok, kern.trajectories(U, free_p, free_v, free_a, gp.T, gv.T, ga.T)
        return U, ok, tuple(free + _times(U, np.swapaxes(g, -1, -2))
                            for free, g in ((free_p, gp), (free_v, gv), (free_a, ga)))

    def _assemble(self, qp, free_p, free_v, free_a, own_p, own_v, own_a, tgt_p, tgt_v, wp, wv,
                  gp, gv, ga, pred_bar, margin, dm_dv, dm_da, h0, length, guarded, on_radar,
                  v_max, terminal, v_pred, delta, closing_in, a_max) -> None:
        """The QP's gradient, speed bounds with the terminal condition, eq. 22's box and the
        CBF rows, written into the solver's arrays ``qp`` (``dmpc_kernels.assemble``'s
        numpy form)."""
        cfg, T = self.cfg, self.horizon
        qp["g"][:] = 2.0 * (_times(wp[:, None] * (free_p - tgt_p), gp)
                            + _times(wv[:, None] * (free_v - tgt_v), gv))
        qp["ubx"][:, 0] = np.where(closing_in, 0.0, a_max)
        v_hi = np.repeat(v_max[:, None], T, axis=1)
        v_hi[:, -1] = np.where(terminal, np.minimum(v_hi[:, -1], v_pred[:, -1]
                                                    + cfg.terminal_speed_margin_mps), v_hi[:, -1])
        gap_bar = pred_bar - length[:, None] - own_p
        slope = sf.barrier_slope(gap_bar, margin)
        hp, hv, ha = -slope, -slope * dm_dv, -slope * dm_da
        h_const = (sf.barrier(gap_bar, margin, self.safety.safe_radius_m)
                   + hp * (free_p - own_p) + hv * (free_v - own_v)
                   + ha * (free_a - own_a))  # h(k) at U = 0
        # dh(k)/dU_j, stored as A' is: [f, j, k] (each product the same value as in the
        # [f, k, j] layout, so no transposed copy of the rows is needed)
        dh = (hp[:, None, :] * np.swapaxes(gp, -1, -2) + hv[:, None, :] * np.swapaxes(gv, -1, -2)
              + ha[:, None, :] * np.swapaxes(ga, -1, -2))
        # Rule 1 keeps h_w >= 0 (alpha = 1): h_w already holds the whole worst-case stop,
        # so a rate on top would only keep the follower from closing a large gap.
        keep = np.where(on_radar, 0.0, 1.0 - cfg.cbf_alpha)[:, None]
        rhs = keep * np.concatenate([h0[:, None], h_const[:, :-1]], axis=1) - h_const
        rhs = np.where(guarded[:, None], rhs, -np.inf)
        cbf = qp["a"][:, :, 2 * T:]  # row k: dh(k) - keep dh(k-1)
        cbf[:, :, 0] = dh[:, :, 0]
        np.subtract(dh[:, :, 1:], keep[:, :, None] * dh[:, :, :-1], out=cbf[:, :, 1:])
        qp["lba"][:, :T], qp["uba"][:, :T] = -free_v, v_hi - free_v
        box = own_p - free_p  # eq. 22: |p - p_hat_i| <= delta
        qp["lba"][:, T:2 * T], qp["uba"][:, T:2 * T] = box - delta, box + delta
        qp["lba"][:, 2 * T:], qp["uba"][:, 2 * T:] = rhs, np.inf

    def _feasible(self, U: np.ndarray, qp: dict[str, np.ndarray]) -> np.ndarray:
        if self.kernels is not None:
            return self.kernels.feasible(U, qp["a"], qp["lba"], qp["uba"], qp["lbx"],
                                         qp["ubx"], FEASIBILITY_TOL)
        return _feasible(U, qp)

    # -- the barrier's rules (module docstring) ------------------------------------

    def _worst_case(self, f):
        """(lag, follower brake B, predecessor brake b) of the radar-only worst case, the
        first two of followers ``f``' own models."""
        return (self.models.actuator_lag_s[f], -self.models.a_min_mps2[f],
                self.safety.predecessor_max_brake_mps2)

    def _rule_and_govern(self, f, pred, states, inbox, topology, raw, seen):
        """This step's barrier rule per follower and rule 1's worst-case closing (NaN
        where unused), with the governor moved on (:meth:`_rule`, :meth:`_govern`); with
        the kernels, their fast path decides when every plan is fresh and no rule changes
        (the same values), else numpy does. ``raw``: the held predecessor plans shifted to
        now; ``seen``: the followers' radar picture (gap, predecessor speed, both lowered
        by their error bounds, the two bounds), gathered once by the caller."""
        sc, nf = self.safety, len(f)
        gap, v_pm, gap_c, v_pc, gap_bound, speed_bound = seen
        previous_rule = self.rule[f].copy()
        if self.kernels is not None:
            fast, offset = self.kernels.plan_rule(
                states.t - inbox.t[f, pred], raw[:, 0, 1], v_pm, speed_bound,
                previous_rule, self.gap_offset[f], sc.plan_deviation_mps2,
                sc.plan_speed_tolerance_mps, sc.plan_max_age_s, sc.gap_rate_mps * self.dt)
            if fast:
                rule = np.full(nf, RULE_PLAN, dtype=np.int64)
                self._keep_rule(f, rule)
                self.gap_offset[f] = offset
                return rule, np.full(nf, np.nan)
        rule, closing = self._rule(f, pred, states, inbox, gap_c, raw, v_pm, v_pc, speed_bound)
        self._govern(f, rule, previous_rule, gap, v_pm, topology.spacing[f], gap_bound)
        return rule, closing

    def _keep_rule(self, f, rule) -> None:
        """Remember each follower's rule (-1 for the others) and count the steps per rule."""
        self.rule[:] = -1
        self.rule[f] = rule
        self.rule_steps += np.bincount(rule, minlength=len(BARRIER_RULES))

    def _rule(self, f, pred, states, inbox, gap, held, v_measured, v_p, speed_bound):
        """Each follower's barrier rule this step; ``held``: the predecessor plans it holds,
        shifted to now (row 0 is what the plan said about now); ``gap`` and ``v_p``: the
        radar's, lowered by its error bounds; ``v_measured``: the radar's speed as
        measured, with ``speed_bound`` what it may be off by."""
        sc = self.safety
        age = states.t - inbox.t[f, pred]
        # A plan is fresh while it is young and the radar does not contradict it: a
        # predecessor that is now slower than its plan said by more than the emergency-
        # braking bound allows (plus a tolerance for re-planning) is not keeping to it.
        # With a noisy radar the measured speed may be off by ``speed_bound``: noise alone
        # must not refuse a plan.
        allowed = sc.plan_deviation_mps2 * age + sc.plan_speed_tolerance_mps
        kept = v_measured >= held[:, 0, 1] - allowed - speed_bound
        young = age <= sc.plan_max_age_s + 1e-9
        fresh = young & kept
        if not fresh.all():
            self.plans_contradicted += int(np.count_nonzero(young & ~kept))
        # Rules 1 and safe, and the worst-case closing they rest on, only for the followers
        # without a fresh plan (elementwise per follower: the same values as for all);
        # the closing is NaN for the others, which do not use it.
        closing = np.full(len(f), np.nan)
        radar = np.zeros(len(f), dtype=bool)
        stale = np.flatnonzero(~fresh)
        if len(stale):  # none in the paper's conditions: rule 2 for all
            lag, B, b = self._worst_case(f[stale])
            fs, gs = f[stale], gap[stale]
            closing[stale] = sf.worst_case_closing(states.speed[fs], states.accel[fs],
                                                   v_p[stale], lag, B, b)
            inside = sf.barrier(gs, closing[stale], sc.safe_radius_m) >= -1e-9
            # Hysteresis: safe mode hands over to rule 1 only once the gap exceeds the safe
            # gap by the buffer, so rule 1 does not start on its boundary with a hard brake.
            clear = sf.barrier(gs, closing[stale] + sc.safe_gap_buffer_m,
                               sc.safe_radius_m) >= 0.0
            radar[stale] = np.where(self.rule[fs] == RULE_SAFE, clear, inside)
        rule = np.where(fresh, RULE_PLAN, np.where(radar, RULE_RADAR, RULE_SAFE))
        self._keep_rule(f, rule)
        return rule, closing

    def _govern(self, f, rule, previous_rule, gap, v_pred, spacing, bound) -> None:
        """Move the desired gap towards d_i (rule 2) or, without a fresh plan, towards the
        radar-only safe gap of steady following at the predecessor's speed plus the
        buffer, at ``safety.gap_rate_mps``. When the rule changes the ramp starts from the
        gap the follower has (a bumpless transfer: no jump in what the cost asks): back on
        rule 2 from any larger gap, on leaving it from a gap between d_i and the target."""
        sc = self.safety
        target = np.zeros(len(f))
        stale = rule != RULE_PLAN
        if stale.any():  # the paper's conditions: every plan fresh, nothing to compute
            lag, B, b = self._worst_case(f[stale])
            steady = sf.radar_safe_gap(v_pred[stale], 0.0, v_pred[stale], lag, B, b,
                                       sc.safe_radius_m)
            target[stale] = np.maximum(steady + sc.safe_gap_buffer_m + bound[stale]
                                       - spacing[stale], 0.0)
        offset = self.gap_offset[f]
        changed = (rule != previous_rule) & (previous_rule >= 0)  # -1: first step
        if changed.any():  # else both np.where below would give ``offset`` back
            excess = gap - spacing
            back = changed & (rule == RULE_PLAN)
            leaving = changed & (previous_rule == RULE_PLAN)
            offset = np.where(back, np.maximum(offset, excess), offset)
            offset = np.where(leaving, np.clip(excess, np.minimum(offset, target),
                                               np.maximum(offset, target)), offset)
        step = sc.gap_rate_mps * self.dt
        self.gap_offset[f] = offset + clip(target - offset, -step, step)

    def _barrier_terms(self, rule, mode, raw, beyond, gap, f, states, own_v, own_a,
                       a_radar, v_p, closing, length):
        """What the CBF rows are linearised on, per follower and horizon step k = 1..T:
        the predecessor's front position [m] (from the follower's position now), the
        clearance margin [m] and its derivatives in the follower's speed [s] and
        acceleration [s^2], and h(0) measured [m^2] (``closing``: rule 1's worst-case
        closing now, from :meth:`_rule`). Each rule's terms are computed for its own
        followers only; ``length``: their predecessors' lengths [m])."""
        sc, T = self.safety, self.horizon
        lag, B, b = self._worst_case(f)
        a_max, v_i = self.models.a_max_mps2[f], states.speed[f]
        t_k = self.t_k
        nf = len(f)
        pred_bar, margin = np.empty((nf, T)), np.zeros((nf, T))
        dm_dv, dm_da, h0 = np.zeros((nf, T)), np.zeros((nf, T)), np.empty(nf)
        front = (length + gap)[:, None]
        r = _rows(rule == RULE_PLAN)
        if r is not None:  # the plan, continued at the braking limit, lowered by the bound
            plan = _continue_plans(raw[r].copy(), beyond[r], np.full(len(beyond[r]), -b))
            dev_v, dev_p = self.plan_bound
            v_plan = np.maximum(v_p[r, None] + plan[:, 1:, 1] - plan[:, :1, 1] - dev_v, 0.0)
            pred_bar[r] = front[r] + plan[:, 1:, 0] - plan[:, :1, 0] - dev_p
            # Every pair in following mode with finite terms: both are 0 everywhere, which
            # the arrays already hold. Else the gradient's formulas (this is its test);
            # the margin makes its own, on the closing speed max(dv, 0), which can pass
            # where this one does not (a -inf term), and then gives 0.
            dv = own_v[r] - v_plan
            if not sf.all_following(mode[r, None], dv, a_max[r, None]):
                margin[r] = sf.clearance_margin(mode[r, None], own_v[r], v_plan, sc,
                                                a_max[r, None])
                dm_dv[r] = sf.margin_gradient_terms(mode[r, None], dv, sc, a_max[r, None])
            h0[r] = sf.cbf_value(mode[r], gap[r], v_i[r], v_p[r], sc, a_max[r])
        r = rule == RULE_RADAR
        if r.any():
            # h_w (the worst case from each step on) along the radar's picture of the
            # predecessor, which within the first step brakes at its limit (that step is
            # also checked exactly, in _exact_first_step)
            seen = _radar_prediction(v_p[r], a_radar[r], T, self.dt)[:, 1:]
            seen[:, 0, 1] = np.minimum(seen[:, 0, 1], np.maximum(v_p[r] - b * self.dt, 0.0))
            seen[:, 0, 0] = np.minimum(seen[:, 0, 0], sf.braking_path(v_p[r], b, self.dt))
            pred_bar[r] = front[r] + seen[:, :, 0]
            margin[r] = sf.worst_case_closing(own_v[r], own_a[r], seen[:, :, 1],
                                              lag[r, None], B[r, None], b)
            dm_dv[r], dm_da[r] = sf.closing_gradients(own_v[r], own_a[r], seen[:, :, 1],
                                                      lag[r, None], B[r, None], b)
            h0[r] = sf.barrier(gap[r], closing[r], sc.safe_radius_m)
        r = rule == RULE_SAFE
        if r.any():  # eq. 9's following barrier, the predecessor braking at its limit
            pred_bar[r] = front[r] + sf.braking_path(v_p[r, None], b, t_k)
            h0[r] = sf.barrier(gap[r], 0.0, sc.safe_radius_m)
        return pred_bar, margin, dm_dv, dm_da, h0

    def _exact_first_step(self, u0, gap, f, v_p, states, h0, iterations: int = 30):
        """u(0) of rule-1 followers, lowered where the exact (nonlinear) h_w after one
        step, with the predecessor braking at its limit within it, is negative: the
        largest u in [a_min, u(0)] that keeps h_w(1) >= 0, by bisection (h_w(1) grows as
        u falls; at a_min it is at least h_w(0) >= 0, module docstring of safety)."""
        lag, B, b = self._worst_case(f)
        a_min, dt = self.models.a_min_mps2[f], self.dt
        keep = np.zeros_like(h0)
        v_i, a_i = states.speed[f], states.accel[f]
        v_p1 = np.maximum(v_p - b * dt, 0.0)
        gap_p = gap + sf.braking_path(v_p, b, dt)  # the gap if i stood still

        def h_next(u, r):
            a1 = lagged_acceleration(a_i[r], u, dt, lag[r])
            v1 = next_speed(v_i[r], a1, dt)
            closing = sf.worst_case_closing(v1, a1, v_p1[r], lag[r], B[r], b)
            return sf.barrier(gap_p[r] - 0.5 * dt * (v_i[r] + v1), closing,
                              self.safety.safe_radius_m)

        bad = np.flatnonzero(h_next(u0, slice(None)) < keep - 1e-9)
        if not len(bad):
            return u0
        self.barrier_corrections += len(bad)
        lo, hi = a_min[bad].copy(), u0[bad].copy()
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            good = h_next(mid, bad) >= keep[bad]
            lo, hi = np.where(good, mid, lo), np.where(good, hi, mid)
        out = u0.copy()
        out[bad] = lo
        return out

    def _neighbourhood(self, f: np.ndarray, topology: Topology):
        """(second neighbour, has one, Delta to predecessor and second, (receivers,
        senders) of the predecessor plans then the second neighbour's, (plan length of
        the predecessor, of the second neighbour) [steps]) per follower, cached while the
        topology stays the same."""
        key = (f.tobytes(), topology.predecessor.tobytes(), topology.leader.tobytes(),
               topology.spacing.tobytes())
        if self._neighbour_cache is None or self._neighbour_cache[0] != key:
            length = self.models.length_m
            lists = [neighbours(topology, int(i), self.cfg.topology) for i in f]
            second = np.array([js[-1] for js in lists])
            has_second = np.array([len(js) > 1 for js in lists])
            off = np.array([[desired_offset(topology, int(i), js[0], length),
                             desired_offset(topology, int(i), js[-1], length)]
                            for i, js in zip(f, lists, strict=True)])
            pred = topology.predecessor[f]
            pairs = (np.concatenate([f, f]), np.concatenate([pred, second]))
            plan_steps = tuple(np.where(topology.profile_driven[j], self.leader_plan_steps,
                                        self.horizon) for j in (pred, second))
            self._neighbour_cache = (key, (second, has_second, off, pairs, plan_steps))
        return self._neighbour_cache[1]

    def _radar_acceleration(self, f, pred, v_now) -> np.ndarray:
        """The predecessor's acceleration as the radar shows it: the change of its
        measured speed ``v_now`` over the last step (0 for a vehicle the radar did not see
        last step), low-passed with ``sensors.accel_filter_s`` when that is set (a noisy
        speed differenced over 0.1 s would be noise of 14 sigma per m/s^2)."""
        same = self.radar_pred[f] == pred
        a_radar = np.where(same, (v_now - self.radar_speed[f]) / self.dt, 0.0)
        if self.accel_filter_s > 0:
            gain = self.dt / (self.dt + self.accel_filter_s)
            a_radar = np.where(same, self.radar_accel[f] + gain * (a_radar
                                                                  - self.radar_accel[f]), 0.0)
            self.radar_accel[f] = a_radar
        self.radar_pred[f], self.radar_speed[f] = pred, v_now
        return a_radar

    def _beyond_plan(self, age, horizon) -> np.ndarray:
        """How far past the end of each held predecessor plan step k of the horizon lies
        [s], (nf, T+1): a plan runs out when its beacons were lost for longer than its
        sender's ``horizon`` (T for a follower, the leader plan length for a leader);
        ``age``: the held plans' ages [steps]."""
        k = np.arange(self.horizon + 1)
        return np.maximum(k[None, :] + age[:, None] - horizon[:, None], 0) * self.dt

    def stats(self) -> dict:
        times = np.asarray(self.step_times_ms)
        return {"solver_failures": self.solver_failures,
                "self_deviation_relaxed": self.relaxed,
                **{f"steps_barrier_{name}": int(count)
                   for name, count in zip(BARRIER_RULES, self.rule_steps, strict=True)},
                "barrier_corrections": self.barrier_corrections,
                "barrier_rows_dropped": self.rows_dropped,
                "plans_contradicted": self.plans_contradicted,
                "dmpc_solve_ms_median": float(np.median(times)) if times.size else None,
                "dmpc_solve_ms_p99": float(np.percentile(times, 99)) if times.size else None}


def _prediction_stacks(dt: float, lags: np.ndarray, horizon: int) -> tuple[np.ndarray, ...]:
    """Per vehicle (phi_all, gp, gv, ga, gp2, gv2) of its own lag, stacked along axis 0."""
    out = []
    for lag in lags:
        phi, gamma = prediction_matrices(*longitudinal_model(dt, float(lag)), horizon)
        gp, gv, ga = gamma[:, 0, :], gamma[:, 1, :], gamma[:, 2, :]
        out.append((np.concatenate([phi[:, 0, :].T, phi[:, 1, :].T, phi[:, 2, :].T], axis=1),
                    gp, gv, ga, gp.T @ gp, gv.T @ gv))
    return tuple(np.stack(parts) for parts in zip(*out, strict=True))


def _rows(mask: np.ndarray):
    """Index of the rows where ``mask`` holds: every row as a slice (views, no gather or
    scatter: the same values) when all do, None when none does, else the mask."""
    if mask.all():
        return slice(None)
    return mask if mask.any() else None


def _continue_plans(pp: np.ndarray, beyond: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Plans ``pp`` (nf, T+1, 3) continued past their end (``beyond`` [s]) with a constant
    acceleration per plan [m/s^2] and speed kept >= 0: for the cost, the radar's
    acceleration (the best guess); for rule 2's barrier, braking at the predecessor's
    limit (never an optimistic extrapolation)."""
    v_end = pp[:, :, 1]
    extra_v = np.maximum(v_end + accel[:, None] * beyond, 0.0) - v_end
    pp[:, :, 0] += 0.5 * extra_v * beyond
    pp[:, :, 1] += extra_v
    pp[:, :, 2] = np.where(beyond > 0, accel[:, None], pp[:, :, 2])
    return pp


def _radar_prediction(v_p: np.ndarray, a_radar: np.ndarray, horizon: int, dt: float
                      ) -> np.ndarray:
    """The predecessor's trajectory (m, T+1, 3) from the radar alone, from position 0: its
    speed held, or the braking the radar shows continued until it stops."""
    t = dt * np.arange(horizon + 1)
    brake = np.maximum(-a_radar, 1e-9)[:, None]
    out = np.zeros((len(v_p), horizon + 1, 3))
    out[:, :, 0] = sf.braking_path(v_p[:, None], brake, t)
    out[:, :, 1] = np.maximum(v_p[:, None] - brake * t, 0.0)
    out[:, :, 2] = np.where(out[:, :, 1] > 0, -brake, 0.0)
    return out


def _feasible(U: np.ndarray, qp: dict[str, np.ndarray]) -> np.ndarray:
    """Per problem: is U finite and within its bounds and constraints (to a tolerance)?"""
    isfinite = np.isfinite(U)
    if isfinite.all():  # the usual case: np.where would give U back
        finite, Ux = np.ones(len(U), dtype=bool), U
    else:
        finite = isfinite.all(axis=1)
        Ux = np.where(isfinite, U, 0.0)
    au = np.matmul(Ux[:, None, :], qp["a"])[:, 0, :]
    tol = FEASIBILITY_TOL * (1.0 + np.abs(au))
    rows_ok = ((au >= qp["lba"] - tol) & (au <= qp["uba"] + tol)).all(axis=1)
    bounds_ok = ((Ux >= qp["lbx"] - FEASIBILITY_TOL)
                 & (Ux <= qp["ubx"] + FEASIBILITY_TOL)).all(axis=1)
    return finite & rows_ok & bounds_ok
