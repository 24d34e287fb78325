"""Leader models (``[leader] mode``): how each platoon's leader drives and what it
predicts about itself.

- ``profile``: the prearranged acceleration profile of the paper (section 6.1).
  Algorithm 1 "prearranges" the leader's x and u, so the leader knows its future
  and broadcasts its plan ``controller.dmpc.leader_plan_steps`` ahead.
- ``stochastic``: the profile plus a random acceleration w(t), an Ornstein-Uhlenbeck
  process with stationary standard deviation sigma and correlation time tau,
  discretised exactly at the step dt:  w(k+1) = phi w(k) + sigma sqrt(1 - phi^2) xi(k),
  phi = exp(-dt / tau), xi ~ N(0, 1), seeded by ``simulation.seed``, w(0) = 0. The
  executed acceleration a(k) = profile(t_k) + w(k) is clipped to [a_min, a_max] and so
  that 0 <= v <= v_max; the speed is its exact integral v(k+1) = v(k) + a(k) dt.
- ``traffic``: the leader is driven by SUMO's own car-following model (Krauss, in the
  platoon vType's limits) behind ``leader.traffic.vehicles`` background vehicles;
  the front one cruises at the platoon's initial speed and brakes at random times
  (:func:`front_vehicle_speeds`).
- ``sinusoid``: Plexe's string-stability test. The leader's speed is
  v(t) = v0 + A sin(2 pi f (t - t0)) from t0 on (v0: its platoon's initial speed); over
  each step it executes the constant acceleration (v(t + dt) - v(t)) / dt, so its speed
  is exactly v at every step. It knows its future but broadcasts it over the horizon T
  only, as the two unforeseeable leaders do, so a follower sees no further ahead than in
  Plexe (a plan 50 steps long would make the test trivial).

In stochastic and traffic the leader cannot know its future, so its broadcast plan is
its own prediction over the horizon T only (:func:`leader_plan_length`): it predicts the
random part by its conditional mean, an exponential decay of the present deviation.
The stochastic leader knows its intended profile and w(k): it predicts
a(k + j) = profile(t_{k+j}) + w(k) phi^j, the OU process's exact conditional mean
(clipped like the executed acceleration). The traffic leader knows only its measured
acceleration a(k): it predicts a(k + j) = a(k) exp(-j dt / ``predict_decay_s``), i.e.
that whatever it is reacting to fades (it does not see the traffic's future either).
"""

from __future__ import annotations

import numpy as np

from dynaroute_sumo.config import LeaderConfig, ScenarioConfig, VehicleConfig
from dynaroute_sumo.vehicles.dynamics import clip
from dynaroute_sumo.vehicles.profile import (
    leader_acceleration,
    leader_speed,
    planned_trajectory,
    profile_rows,
    step_offsets,
)
from dynaroute_sumo.vehicles.states import VehicleStates


def leader_plan_length(config: ScenarioConfig) -> int:
    """Steps a leader's broadcast plan covers: ``leader_plan_steps`` for the prearranged
    profile, the followers' horizon T when the leader cannot know its future."""
    dmpc = config.controller.dmpc
    return dmpc.leader_plan_steps if config.leader.mode == "profile" else dmpc.horizon_steps


def ou_step(w: np.ndarray, xi: np.ndarray, sigma: float, tau: float, dt: float) -> np.ndarray:
    """One exact step of the Ornstein-Uhlenbeck process [m/s^2]: stationary standard
    deviation ``sigma`` [m/s^2], correlation time ``tau`` [s], step ``dt`` [s]."""
    phi = np.exp(-dt / tau)
    return phi * w + sigma * np.sqrt(1.0 - phi * phi) * xi


def limited_acceleration(a: np.ndarray, v: np.ndarray, vehicle: VehicleConfig,
                         dt: float) -> np.ndarray:
    """``a`` clipped to [a_min, a_max] and so that the speed after dt stays in [0, v_max]."""
    return _speed_limited(np.clip(a, vehicle.a_min_mps2, vehicle.a_max_mps2), np.asarray(v),
                          vehicle.max_speed_mps, dt)


def _speed_limited(a: np.ndarray, v: np.ndarray, max_speed: float, dt: float) -> np.ndarray:
    """``a`` clipped so that the speed after dt stays in [0, max_speed]."""
    return clip(a, -v / dt, (max_speed - v) / dt)


def integrate(s0: np.ndarray, v0: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """Plans (m, H+1, 3) from (s0, v0) under piecewise-constant accelerations (m, H+1)
    [m/s^2] (the last one is only reported): exact, the loop's ballistic update."""
    m, length = accel.shape
    out = np.zeros((m, length, 3))
    out[:, 0, 0], out[:, 0, 1] = s0, v0
    # Each step's terms for every step at once (elementwise: the same values as one step
    # at a time), then the recursion on rows of the position and speed columns.
    gain_s, gain_v = (0.5 * accel * dt * dt).T, (accel * dt).T
    s, v = out[:, :, 0].T, out[:, :, 1].T  # views: row j is step j
    for j in range(1, length):
        s[j] = s[j - 1] + v[j - 1] * dt + gain_s[j - 1]
        v[j] = v[j - 1] + gain_v[j - 1]
    out[:, :, 2] = accel
    return out


class ProfileLeader:
    """Today's leader: the prearranged profile, exactly integrated."""

    driven_by_sumo = False

    def __init__(self, config: ScenarioConfig, depart_speed: np.ndarray, kernels=None):
        """``kernels``: the numba kernels of ``controller.dmpc.compiled`` (they hold
        ``profile_kernel.profile_plan``), None for numpy."""
        self.profile = config.leader.profile
        self.depart_speed = depart_speed
        self.dt = config.simulation.step_s
        self.length = leader_plan_length(config)
        # The plan from the numba kernel, which adds the profile's rows in numpy's order
        # for fewer than 8 of them
        self.kernels = None
        rows = profile_rows(self.profile)
        if kernels is not None and len(rows[0]) < 8:
            self.kernels = kernels
            self._kernel_args = (step_offsets(self.length, self.dt), rows)

    def acceleration(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        """The acceleration each leader in ``led`` (a mask) executes over this step."""
        return leader_acceleration(states.t, self.profile)

    def next_speed(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        return leader_speed(states.t + self.dt, self.depart_speed[led], self.profile)

    def plans(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        if self.kernels is not None:
            offsets, rows = self._kernel_args
            return self.kernels.profile_plan(states.t, offsets, states.s[led],
                                             states.speed[led], *rows)
        return planned_trajectory(states.t, states.s[led], states.speed[led], self.profile,
                                  self.length, self.dt)


class StochasticLeader:
    """Profile + Ornstein-Uhlenbeck acceleration (module docstring). Call
    :meth:`acceleration` once per step: it draws the next random value."""

    driven_by_sumo = False

    def __init__(self, config: ScenarioConfig, depart_speed: np.ndarray, kernels=None):
        # (``kernels``: make_leader's one signature; only ProfileLeader reads them)
        self.cfg = config.leader
        self.vehicle = config.vehicle
        self.dt = config.simulation.step_s
        self.length = leader_plan_length(config)
        n = len(depart_speed)
        self.rng = np.random.default_rng(np.random.SeedSequence([config.simulation.seed, 14]))
        self.w = np.zeros(n)  # the OU deviation w(k) [m/s^2]
        self.v = np.asarray(depart_speed, dtype=float).copy()  # speed, exactly integrated
        # The acceleration executed over the current step, and w when it was drawn
        # (before the first step: what the leader would do at t = 0).
        self._w_now = self.w.copy()
        self.a = limited_acceleration(leader_acceleration(0.0, self.cfg.profile) + self.w,
                                      self.v, self.vehicle, self.dt)

    def acceleration(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        wanted = leader_acceleration(states.t, self.cfg.profile) + self.w
        self.a = limited_acceleration(wanted, self.v, self.vehicle, self.dt)
        self._w_now = self.w.copy()
        st = self.cfg.stochastic
        self.w = ou_step(self.w, self.rng.standard_normal(len(self.w)), st.sigma_mps2,
                         st.tau_s, self.dt)
        return self.a[led]

    def next_speed(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        self.v = self.v + self.a * self.dt
        return self.v[led]

    def plans(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        """Profile + w(k) phi^j over T steps, clipped along the predicted speed."""
        st, T, dt = self.cfg.stochastic, self.length, self.dt
        t_j = states.t + dt * np.arange(T + 1)
        decay = np.exp(-dt * np.arange(T + 1) / st.tau_s)
        wanted = leader_acceleration(t_j, self.cfg.profile)[None, :] \
            + self._w_now[led][:, None] * decay[None, :]
        wanted[:, 0] = self.a[led]  # what it executes now is known exactly
        return _limited_plan(wanted, states, led, self.vehicle, dt)


class TrafficLeader:
    """The leader SUMO drives (module docstring); it only predicts."""

    driven_by_sumo = True

    def __init__(self, config: ScenarioConfig, depart_speed: np.ndarray, kernels=None):
        # (``kernels``: make_leader's one signature; only ProfileLeader reads them)
        self.cfg = config.leader.traffic
        self.vehicle = config.vehicle
        self.dt = config.simulation.step_s
        self.length = leader_plan_length(config)

    def acceleration(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        """Not commanded: what it did over the last step, for the record."""
        return states.accel[led]

    def next_speed(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        return np.full(int(np.sum(led)), np.nan)  # NaN: SUMO decides

    def plans(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        T, dt = self.length, self.dt
        decay = np.exp(-dt * np.arange(T + 1) / self.cfg.predict_decay_s)
        wanted = states.accel[led][:, None] * decay[None, :]
        return _limited_plan(wanted, states, led, self.vehicle, dt)


class SinusoidLeader:
    """Speed v0 + A sin(2 pi f (t - t0)), broadcast over the horizon T (module docstring)."""

    driven_by_sumo = False

    def __init__(self, config: ScenarioConfig, depart_speed: np.ndarray, kernels=None):
        # (``kernels``: make_leader's one signature; only ProfileLeader reads them)
        self.cfg = config.leader.sinusoid
        self.depart_speed = np.asarray(depart_speed, dtype=float)
        self.dt = config.simulation.step_s
        self.length = leader_plan_length(config)

    def speed(self, t: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """v(t) [m/s] for leaders of initial speed ``v0`` (m,) at times ``t`` (H,): (m, H)."""
        c = self.cfg
        phase = 2 * np.pi * c.frequency_hz * np.maximum(np.asarray(t, float) - c.start_s, 0.0)
        return np.asarray(v0, float)[:, None] + c.amplitude_mps * np.sin(phase)[None, :]

    def _steps(self, t: float, v0: np.ndarray, n: int) -> np.ndarray:
        """Accelerations (m, n) over the steps starting at t, t + dt, ... [m/s^2]."""
        v = self.speed(t + self.dt * np.arange(n + 1), v0)
        return np.diff(v, axis=1) / self.dt

    def acceleration(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        return self._steps(states.t, self.depart_speed[led], 1)[:, 0]

    def next_speed(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        return self.speed(np.array([states.t + self.dt]), self.depart_speed[led])[:, 0]

    def plans(self, states: VehicleStates, led: np.ndarray) -> np.ndarray:
        accel = self._steps(states.t, self.depart_speed[led], self.length + 1)
        return integrate(states.s[led], states.speed[led], accel, self.dt)


def _limited_plan(wanted: np.ndarray, states: VehicleStates, led: np.ndarray,
                  vehicle, dt: float) -> np.ndarray:
    """The plans (m, T+1, 3) of leaders ``led`` that accelerate as ``wanted`` (m, T+1)
    [m/s^2] within the vehicle's acceleration and speed limits."""
    accel = np.empty_like(wanted)
    v = states.speed[led].astype(float).copy()
    # [a_min, a_max] does not depend on the speed: one clip for the whole plan
    within = np.clip(wanted, vehicle.a_min_mps2, vehicle.a_max_mps2)
    for j in range(wanted.shape[1]):
        accel[:, j] = _speed_limited(within[:, j], v, vehicle.max_speed_mps, dt)
        v = v + accel[:, j] * dt
    return integrate(states.s[led], states.speed[led], accel, dt)


LEADERS = {"profile": ProfileLeader, "stochastic": StochasticLeader, "traffic": TrafficLeader,
           "sinusoid": SinusoidLeader}


def make_leader(config: ScenarioConfig, depart_speed: np.ndarray, kernels=None):
    """The leader model of ``leader.mode`` for the roster's vehicles; ``kernels``: those of
    ``controller.dmpc.compiled`` (the profile leader's plan), None for numpy."""
    return LEADERS[config.leader.mode](config, depart_speed, kernels)


def front_vehicle_speeds(cfg: LeaderConfig, v_cruise: float, steps: int, dt: float,
                         rng: np.random.Generator) -> np.ndarray:
    """Speed [m/s] of the front vehicle of a leader's traffic at every step (steps + 1):
    cruising at ``v_cruise``; braking events start at exponential intervals (mean
    ``brake_interval_s``, none before ``first_brake_s``), each braking at ``brake_mps2``
    for ``brake_duration_s`` (never below 0), then accelerating back at
    ``recover_mps2``; an event that starts during recovery brakes from where it is."""
    tr = cfg.traffic
    starts, t = [], tr.first_brake_s
    horizon = steps * dt
    while True:
        t += rng.exponential(tr.brake_interval_s)
        if t > horizon:
            break
        starts.append(t)
    v = np.empty(steps + 1)
    v[0] = v_cruise
    for k in range(steps):
        tk = k * dt
        braking = any(s <= tk < s + tr.brake_duration_s for s in starts)
        if braking:
            v[k + 1] = max(v[k] - tr.brake_mps2 * dt, 0.0)
        else:
            v[k + 1] = min(v[k] + tr.recover_mps2 * dt, v_cruise)
    return v
