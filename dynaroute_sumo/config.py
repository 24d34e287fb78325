"""Typed scenario configuration: frozen dataclasses with units, loaded from TOML.

A scenario folder holds ``scenario.toml``; every field below can be set there
or overridden by a TOML fragment (``dynaroute run --override FILE.toml``) that
is deep-merged into it. Field names in error messages are dotted paths
(``simulation.step_s``, ``platoons.p1.lane``), the same names an override uses.

Defaults follow Table 1 of the paper where it gives a value (d_i = 10 m,
a in [-2.5, 2.5] m/s^2, K = 30 s, 0.1 s control step).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import math
import os
import re
import tomllib
import types
import typing
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A bad scenario or override: says which file, which field, what was expected."""

    def __init__(self, source: str | Path, field_name: str, expected: str):
        self.source = str(source)
        self.field_name = field_name
        self.expected = expected
        where = f"field '{field_name}': " if field_name else ""
        super().__init__(f"{self.source}: {where}{expected}")


def _field(default: Any = dataclasses.MISSING, *, doc: str, check: str | None = None,
           choices: tuple | None = None, ref: str = "", unit: str | None = None, **kw):
    """A dataclass field carrying its documentation and what ``dynaroute fields`` lists.

    ``check`` names a value check of ``_CHECKS``; ``choices`` are the allowed values
    (of every item, for a list field); ``ref`` is the paper's equation or section the
    field belongs to; ``unit`` defaults to the ``[...]`` that ends ``doc``.
    """
    if unit is None:
        found = re.search(r"\[([^\[\]]*)\]\s*$", doc)
        unit = found.group(1) if found else ""
    meta = {"doc": doc, "check": check, "choices": choices, "ref": ref, "unit": unit}
    if default is dataclasses.MISSING and "default_factory" not in kw:
        return field(metadata=meta, **kw)
    return field(default=default, metadata=meta, **kw)


@dataclass(frozen=True, kw_only=True)
class SimulationConfig:
    step_s: float = _field(0.1, doc="control and SUMO step length [s]", check="positive",
                            ref="Table 1")
    duration_s: float = _field(30.0, doc="simulated time K [s]", check="positive",
                                ref="Table 1")
    seed: int = _field(0, doc="seed for SUMO and every random draw of ours", check="nonnegative")


@dataclass(frozen=True, kw_only=True)
class NetworkConfig:
    """Either plain SUMO inputs (nodes + edges, built with netconvert and cached) or an
    existing network (net_file, or a sumocfg naming one). Paths are relative to the
    scenario folder."""

    nodes: str = _field("", doc="SUMO plain node file (.nod.xml); with edges, instead of "
                        "net_file")
    edges: str = _field("", doc="SUMO plain edge file (.edg.xml)")
    connections: str = _field("", doc="optional plain connection file (.con.xml)")
    net_file: str = _field("", doc="an existing SUMO network (.net.xml) instead of "
                           "nodes/edges")
    sumocfg: str = _field("", doc="a SUMO configuration (.sumocfg) whose net-file and "
                          "route-files are used (instead of net_file and route_files)")
    route_files: tuple[str, ...] = _field(
        (), doc="SUMO route files loaded with the platoons' own (the user's demand): SUMO "
        "drives their vehicles, which count as background traffic (they beacon and relay)")
    route_id: str = _field("", doc="id of a <route> in route_files (or the sumocfg's) that "
                           "every platoon drives, instead of route")
    route: tuple[str, ...] = _field((), doc="edge ids every platoon vehicle drives, in order; "
                                    "the platoons start on the first")
    lanes: int = _field(2, doc="number of lanes at the start of the route", check="positive")


@dataclass(frozen=True, kw_only=True)
class SumoConfig:
    collision_mingap_factor: float = _field(
        0.5,
        doc="SUMO --collision.mingap-factor: a gap below factor * vehicle.min_gap_m counts "
        "as a collision [-]",
        check="nonnegative",
    )
    lanechange_duration_s: float = _field(
        0.0, doc="SUMO --lanechange.duration; 0 = instantaneous lane change [s]",
        check="nonnegative",
    )
    fcd_period_s: float = _field(
        1.0, doc="SUMO writes every vehicle's position, speed and lane (the background "
        "traffic too) to fcd.xml in the run folder at this period (--fcd-output); "
        "0 = off [s]", check="nonnegative")


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    length_m: float = _field(5.0, doc="vehicle length l^w [m]", check="positive",
                              ref="eq. 9")
    width_m: float = _field(1.8, doc="vehicle width [m]", check="positive")
    min_gap_m: float = _field(
        1.0, doc="SUMO minGap; with the mingap factor it sets the collision threshold [m]",
        check="nonnegative",
    )
    max_speed_mps: float = _field(40.0, doc="v_max [m/s]", check="positive")
    a_min_mps2: float = _field(-2.5, doc="a_min, strongest braking [m/s^2]",
                                check="negative", ref="Table 1, eq. 21")
    a_max_mps2: float = _field(2.5, doc="a_max [m/s^2]", check="positive",
                                ref="Table 1, eq. 21")
    actuator_lag_s: float = _field(
        0.5, doc="first-order powertrain lag from commanded to actual acceleration; "
        "0 = none [s]", check="nonnegative",
    )


LEADER_MODES = ("profile", "stochastic", "traffic", "sinusoid")


@dataclass(frozen=True, kw_only=True)
class StochasticLeaderConfig:
    """The profile plus an Ornstein-Uhlenbeck acceleration (vehicles/leader.py)."""

    sigma_mps2: float = _field(0.5, doc="stationary standard deviation of the random "
                               "acceleration [m/s^2]", check="nonnegative")
    tau_s: float = _field(2.0, doc="correlation time of the random acceleration [s]",
                          check="positive")


@dataclass(frozen=True, kw_only=True)
class TrafficLeaderConfig:
    """Background traffic ahead of each leader, driven by SUMO's car-following model;
    its front vehicle brakes at random times (vehicles/leader.py)."""

    vehicles: int = _field(3, doc="vehicles queued ahead of each leader in its lane",
                           check="positive")
    headway_m: float = _field(30.0, doc="front-to-front distance between them and from the "
                              "last of them to the leader at t = 0 [m]", check="positive")
    brake_interval_s: float = _field(8.0, doc="mean time between braking events of the "
                                     "front vehicle (exponential) [s]", check="positive")
    first_brake_s: float = _field(2.0, doc="no braking event before this time [s]",
                                  check="nonnegative")
    brake_mps2: float = _field(2.0, doc="deceleration of a braking event; at most "
                               "-vehicle.a_min_mps2 [m/s^2]", check="positive")
    brake_duration_s: float = _field(2.0, doc="length of a braking event [s]",
                                     check="positive")
    recover_mps2: float = _field(1.0, doc="acceleration back to the cruising speed after an "
                                 "event [m/s^2]", check="positive")
    predict_decay_s: float = _field(
        1.0, doc="the leader's prediction: its measured acceleration decays exponentially "
        "with this time constant over the horizon [s]", check="positive")


@dataclass(frozen=True, kw_only=True)
class SinusoidLeaderConfig:
    """Plexe's string-stability test: the leader's speed v0 + A sin(2 pi f (t - t0)) from
    t0 on, v0 its platoon's initial speed (vehicles/leader.py)."""

    amplitude_mps: float = _field(1.0, doc="speed amplitude A [m/s]", check="nonnegative")
    frequency_hz: float = _field(0.2, doc="oscillation frequency f (Plexe's default) [Hz]",
                                 check="positive")
    start_s: float = _field(0.0, doc="t0, when the oscillation starts [s]",
                            check="nonnegative")


@dataclass(frozen=True, kw_only=True)
class LeaderConfig:
    profile: tuple[tuple[float, float, float], ...] = _field(
        (), doc="leader acceleration profile: rows [t_start s, t_end s, accel m/s^2]; "
        "0 outside every row", ref="section 6.1")
    mode: str = _field("profile", doc="profile (the prearranged profile, broadcast "
                       "controller.dmpc.leader_plan_steps ahead), stochastic (profile + "
                       "Ornstein-Uhlenbeck acceleration) or traffic (SUMO car-following "
                       "behind background traffic) or sinusoid (speed oscillating around "
                       "the initial speed, Plexe's string-stability test); all but profile "
                       "broadcast their own prediction over the horizon T only",
                       choices=LEADER_MODES)
    stochastic: StochasticLeaderConfig = _field(default_factory=StochasticLeaderConfig,
                                                doc="mode = stochastic")
    traffic: TrafficLeaderConfig = _field(default_factory=TrafficLeaderConfig,
                                          doc="mode = traffic")
    sinusoid: SinusoidLeaderConfig = _field(default_factory=SinusoidLeaderConfig,
                                            doc="mode = sinusoid")


@dataclass(frozen=True, kw_only=True)
class SensorsConfig:
    """On-board radar to the predecessor (vehicles/sensors.py). The defaults are the ideal
    radar of the paper's experiment (exact, unlimited, every step)."""

    radar_range_m: float = _field(1e9, doc="beyond this gap the radar sees no target [m]",
                                  check="positive")
    gap_noise_std_m: float = _field(0.0, doc="standard deviation of the measured gap [m]",
                                    check="nonnegative")
    speed_noise_std_mps: float = _field(0.0, doc="standard deviation of the measured "
                                        "relative speed [m/s]", check="nonnegative")
    update_rate_hz: float = _field(10.0, doc="radar updates per second; between updates the "
                                   "last measurement is extrapolated [1/s]", check="positive")
    margin_sigmas: float = _field(3.0, doc="the barrier takes the gap this many standard "
                                  "deviations shorter and the predecessor this many slower "
                                  "than measured [-]", check="nonnegative")
    accel_filter_s: float = _field(
        0.0, doc="time constant of the low-pass filter on the predecessor acceleration "
        "derived from the radar's speed; 0 = the raw one-step difference [s]",
        check="nonnegative")


CONTROLLER_NAMES = ("dmpc", "cacc", "ploeg", "acc")


@dataclass(frozen=True, kw_only=True)
class PlatoonVehicleConfig:
    """A platoon's own vehicle model (heterogeneous platoons, as in Plexe); a field not
    given is [vehicle]'s. The MPC's prediction model, its bounds and the barrier use each
    vehicle's own values."""

    length_m: float | None = _field(None, doc="vehicle length l^w [m]", check="positive")
    actuator_lag_s: float | None = _field(None, doc="first-order powertrain lag; 0 = none "
                                          "[s]", check="nonnegative")
    a_min_mps2: float | None = _field(None, doc="a_min, strongest braking [m/s^2]",
                                      check="negative")
    a_max_mps2: float | None = _field(None, doc="a_max [m/s^2]", check="positive")


@dataclass(frozen=True, kw_only=True)
class PlatoonConfig:
    lane: int = _field(doc="lane index at the start (0 = rightmost)", check="nonnegative")
    leader_position_m: float = _field(
        doc="leader's front bumper at t = 0, along the route [m]", check="positive"
    )
    n_followers: int = _field(3, doc="followers behind the leader", check="nonnegative")
    spacing_m: float = _field(
        10.0, doc="desired bumper-to-bumper spacing d_i [m]", check="positive",
        ref="Table 1, eq. 21")
    initial_speed_mps: float = _field(20.0, doc="speed of every member at t = 0 [m/s]",
                                      check="nonnegative")
    controller: str = _field("", doc="this platoon's follower controller (Plexe-style mixed "
                             "platoons); '' = controller.name", choices=("",) + CONTROLLER_NAMES)
    vehicle: PlatoonVehicleConfig = _field(default_factory=PlatoonVehicleConfig,
                                           doc="this platoon's own vehicle model")


@dataclass(frozen=True, kw_only=True)
class CaccConfig:
    """PATH CACC gains (Rajamani et al. 2000; the defaults of Plexe)."""

    c1: float = _field(0.5, doc="C1, weight of leader vs predecessor feed-forward [-]",
                       check="unit")
    xi: float = _field(1.0, doc="damping ratio xi, >= 1 [-]", check="at_least_one")
    omega_n_radps: float = _field(0.2, doc="bandwidth omega_n [rad/s]", check="positive")


TOPOLOGIES = ("predecessor-leader", "predecessor", "two-predecessors")


@dataclass(frozen=True, kw_only=True)
class DmpcConfig:
    """Distributed MPC of each follower (paper eqs. 21-23, Algorithm 1)."""

    horizon_steps: int = _field(20, doc="prediction horizon T [steps]", check="positive",
                                ref="eq. 21")
    leader_plan_steps: int = _field(
        50, doc="how far ahead a leader's broadcast plan reaches (>= T); a follower that "
        "misses its beacons for a while still knows the leader's profile [steps]",
        check="positive")
    r_weight: float = _field(1.0, doc="R: weight of u^2 [1/(m/s^2)^2]", check="nonnegative",
                             ref="eq. 21")
    f_position_weight: float = _field(
        0.5, doc="F: weight of the deviation from the own assumed trajectory, position "
        "[1/m^2]", check="nonnegative")
    f_speed_weight: float = _field(0.5, doc="F: same for speed [1/(m/s)^2]",
                                   check="nonnegative")
    g_position_weight: float = _field(
        10.0, doc="G: weight of the deviation from a neighbour's assumed trajectory plus "
        "the desired spacing, position [1/m^2]", check="nonnegative")
    g_speed_weight: float = _field(5.0, doc="G: same for speed [1/(m/s)^2]",
                                   check="nonnegative")
    stale_half_life_s: float = _field(
        0.5, doc="while no beacon of the predecessor arrives, its weight halves every "
        "this long (if the leader is tracked too) [s]", check="positive")
    gamma: float = _field(
        1.0, doc="gamma of eq. 22: the largest deviation from the own assumed trajectory "
        "may be at most 1/gamma of the last step's", check="positive")
    self_deviation_floor_m: float = _field(
        1.0, doc="eq. 22 never forces the deviation bound below this [m]", check="positive")
    cbf_alpha: float = _field(0.3, doc="alpha of h(k+1) >= (1 - alpha) h(k), in (0, 1]",
                              check="unit_positive", ref="eq. 9")
    terminal_speed_margin_mps: float = _field(
        0.5, doc="terminal condition: v_i(T) <= v_pred(T) + this [m/s]", check="nonnegative")
    topology: str = _field("predecessor-leader", doc="whose trajectories a follower "
                           "tracks: predecessor-leader, predecessor, two-predecessors",
                           choices=TOPOLOGIES, ref="eq. 21 (neighbour set)")
    eps: float = _field(1e-5, doc="OSQP absolute and relative tolerance [-]",
                        check="positive")
    max_iter: int = _field(4000, doc="OSQP iteration limit [-]", check="positive")
    compiled: bool = _field(
        False, doc="the control block's set-up (the followers' QPs, the barrier "
        "diagnostics, the plan broadcast, the profile leader's plan) as numba kernels: the "
        "same operations in the same order, the same results bit for bit on the CPU "
        "tested (scripts/bench_compiled.py checks it on yours); numba and scipy load only "
        "then, and the kernels compile once per machine (cached); heterogeneous platoons "
        "keep numpy's QP set-up; needs the optional extra: pip install -e '.[compiled]'")


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    """Collision cone (eqs. 6-8) and the control barrier function of eq. 9."""

    safe_radius_m: float = _field(
        1.6, doc="W = max(W_1, W_2), half a 3.2 m lane: h >= 0 needs a gap of 2W [m]",
        check="positive")
    tau1_s: float = _field(0.3, doc="tau_1, response time of the braking mode D2 [s]",
                           check="nonnegative")
    tau2_s: float = _field(0.5, doc="tau_2, first stage of the lane-change mode D3 [s]",
                           check="nonnegative")
    tau3_s: float = _field(0.5, doc="tau_3, second stage of the lane-change mode D3 [s]",
                           check="nonnegative")
    cone_horizon_s: float = _field(
        5.0, doc="a collision course (Lemma 1) counts only if contact would come within "
        "this time [s]", check="positive")
    brake_mode_mps2: float = _field(
        0.8, doc="the braking mode is active while the predecessor plans to brake harder "
        "than this within the horizon [m/s^2]", check="positive")
    plan_max_age_s: float = _field(
        2.0, doc="a predecessor plan made at most this long ago is fresh: the barrier may use "
        "it (rule 2); older, the barrier uses the radar and the worst case (rule 1) [s]",
        check="positive")
    predecessor_max_brake_mps2: float = _field(
        2.5, doc="worst case of rule 1: the predecessor may brake this hard from now on, "
        "without lag; at least -vehicle.a_min_mps2 [m/s^2]", check="positive")
    plan_deviation_mps2: float = _field(
        0.5, doc="emergency-braking bound of rule 2: a predecessor may brake up to this much "
        "harder than its fresh plan says [m/s^2]", check="nonnegative")
    plan_speed_tolerance_mps: float = _field(
        0.2, doc="a young plan is refused when the radar shows the predecessor slower than "
        "the plan said by more than the emergency-braking bound allows plus this [m/s]",
        check="nonnegative")
    safe_gap_buffer_m: float = _field(
        0.5, doc="without a fresh plan the follower aims this far beyond the radar-only safe "
        "gap [m]", check="nonnegative")
    gap_rate_mps: float = _field(
        1.0, doc="rate at which the desired gap opens to the radar-only safe gap and closes "
        "back to d_i when fresh plans return (a reference governor) [m/s]", check="positive")


@dataclass(frozen=True, kw_only=True)
class PloegConfig:
    """Ploeg et al. 2011 CACC (the defaults of Plexe)."""

    time_headway_s: float = _field(0.5, doc="h of the spacing policy r + h v [s]",
                                   check="positive")
    standstill_m: float = _field(0.0, doc="r, the gap at standstill [m]",
                                 check="nonnegative")
    kp: float = _field(0.2, doc="k_p [1/s^2]", check="positive")
    kd: float = _field(0.7, doc="k_d [1/s]", check="positive")


@dataclass(frozen=True, kw_only=True)
class AccConfig:
    """Radar-only ACC with a constant time gap (Plexe's ACC)."""

    time_headway_s: float = _field(1.2, doc="h of the spacing policy r + h v [s]",
                                   check="positive")
    standstill_m: float = _field(2.0, doc="r, the gap at standstill [m]",
                                 check="nonnegative")
    spacing_gain: float = _field(0.1, doc="lambda, weight of the spacing error [1/s]",
                            check="positive")


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    name: str = _field("cacc", doc="follower controller (see `dynaroute run --help`)",
                       choices=CONTROLLER_NAMES)
    cacc: CaccConfig = _field(default_factory=CaccConfig, doc="gains of `cacc`")
    ploeg: PloegConfig = _field(default_factory=PloegConfig, doc="gains of `ploeg`")
    acc: AccConfig = _field(default_factory=AccConfig, doc="gains of `acc`")
    dmpc: DmpcConfig = _field(default_factory=DmpcConfig, doc="settings of `dmpc`")


@dataclass(frozen=True, kw_only=True)
class MergeConfig:
    merging_platoon: str = _field("", doc="id of the platoon whose lane ends; '' = no merge")
    target_platoon: str = _field("", doc="id of the platoon it joins behind")
    start_s: float = _field(1.0, doc="time the merge manoeuvre starts [s]", check="nonnegative")
    target_lane: int = _field(0, doc="lane that continues", check="nonnegative")
    min_change_gap_m: float = _field(
        8.0, doc="bumper-to-bumper gap to the new predecessor needed before a lane change [m]",
        check="positive",
    )
    max_relative_speed_mps: float = _field(
        1.0, doc="|own speed - new predecessor speed| allowed at a lane change [m/s]",
        check="positive",
    )
    rear_clearance_m: float = _field(
        10.0, doc="free road needed behind the changing vehicle in the target lane [m]",
        check="nonnegative",
    )
    gap_rate_mps: float = _field(
        2.5, doc="rate at which the merging leader's desired gap grows from its gap at "
        "the start to the platoon spacing [m/s]", check="positive")
    lane_change_time_s: float = _field(
        1.0, doc="a vehicle counts as changing lanes this long after its command [s]",
        check="nonnegative")


# The 802.11p 10 MHz rates (comm/channel.py's MCS table, in Mbit/s).
BEACON_RATES_MBPS = (3.0, 4.5, 6.0, 9.0, 12.0, 18.0, 24.0, 27.0)
LOSS_MODELS = ("sinr", "paper", "markov", "perfect")


@dataclass(frozen=True, kw_only=True)
class MarkovConfig:
    """Gilbert-Elliott loss per link and step (the paper's "Markov packet loss model")."""

    p_gb: float = _field(0.05, doc="P(good -> bad) per step [-]", check="unit")
    p_bg: float = _field(0.5, doc="P(bad -> good) per step [-]", check="unit")
    loss_good: float = _field(0.01, doc="loss probability in the good state [-]", check="unit")
    loss_bad: float = _field(0.8, doc="loss probability in the bad state [-]", check="unit")


@dataclass(frozen=True, kw_only=True)
class ChannelConfig:
    """Physical layer (eqs. 10-12, 17-18) and control-message loss.

    Sources: IEEE 802.11p / ETSI ITS-G5 at 5.9 GHz with 10 MHz channels, 20 dBm
    (ETSI EN 302 571 allows up to 33 dBm EIRP; 20-23 dBm is usual); thermal
    noise -174 dBm/Hz; Table 1 of the paper for B, varpi, L_0 and L_V2I,0.
    The defaults are calibrated against ns-3's 802.11p (validation/, README
    "Channel validation"): eta_LoS = 0 dB makes eq. 10 ns-3's Friis loss; varpi,
    xi_0 and R_v are fitted to its PDR vs distance with Nakagami fading at three
    densities. Table 1's parameter set (L_0 = 50 m, L_V2I,0 = 200 m, varpi =
    -96 dBm, with our earlier eta_LoS = 24 dB) is
    ``sumo_scenarios/presets/channel_paper_table1.toml``.
    """

    loss_model: str = _field(
        "sinr", doc="reception rule for beacons and data: 'sinr' (eq. 11's SINR with the "
        "same-slot, same-channel interferers and eq. 17's Rayleigh fading draw must clear "
        "the threshold of the 802.11p MCS used, half-duplex; data rates from the MCS table; "
        "x Gilbert-Elliott), 'paper' (eq. 17 with contention N x Gilbert-Elliott, data at "
        "data.bits_per_slot: the paper's equations), 'markov' (Gilbert-Elliott alone), "
        "'perfect' (every message within range arrives)",
        choices=LOSS_MODELS, ref="eqs. 11, 17, section 6.1")
    carrier_hz: float = _field(5.9e9, doc="carrier frequency f_c [Hz]", check="positive")
    bandwidth_hz: float = _field(10e6, doc="channel bandwidth B [Hz]", check="positive")
    tx_power_dbm: float = _field(20.0, doc="vehicle transmit power P_TX [dBm]")
    rsu_antenna_gain_dbi: float = _field(10.0, doc="RSU antenna gain on V2I links [dBi]")
    noise_figure_db: float = _field(8.0, doc="receiver noise figure; N = -174 dBm/Hz + "
                                    "10 log10 B + NF [dB]", check="nonnegative")
    eta_los_db: float = _field(
        0.0, doc="excess LoS loss eta_LoS of eq. 10; 0 dB is ns-3's Friis loss exactly [dB]")
    min_distance_m: float = _field(1.0, doc="distance floor in eq. 10 [m]", check="positive")
    sinr_threshold_db: float = _field(
        9.0, doc="xi_0: a link enters the link graph (and a router's neighbour table) only "
        "if its interference-free SINR reaches it; 9 dB: 900 m V2V before R_v (fitted to "
        "ns-3, validation/) [dB]")
    v2v_range_m: float = _field(700.0, doc="V2V range R_v: bounds the links and the "
                                "contention N around a receiver (fitted to ns-3) [m]",
                                check="positive")
    rsu_range_m: float = _field(1000.0, doc="V2I range, ground distance to an RSU [m]",
                                check="positive")
    l0_v2v_m: float = _field(
        0.0, doc="L_0 of eq. 17 for V2V links: L = sqrt(d^2 + L_0^2) is the 3-D distance, d "
        "the 2-D one; vehicle antennas are at one height (Table 1's 50 m: presets/) [m]",
        check="nonnegative")
    l0_v2i_m: float = _field(
        5.0, doc="L_V2I,0 of eq. 17: the RSU antenna's height above the vehicles' (a 6.5 m "
        "mast, 1.5 m vehicle antennas; Table 1's 200 m: presets/) [m]", check="nonnegative")
    varpi_dbm: float = _field(
        -72.0, doc="varpi, the normalising power of eq. 17, fitted to ns-3's 802.11p with "
        "Nakagami fading (Table 1's -96 dBm: presets/) [dBm]")
    slot_s: float = _field(1e-3, doc="slot length tau_l [s]", check="positive")
    channels: int = _field(2, doc="orthogonal channels C [-]", check="positive")
    beacon_bits: int = _field(2400, doc="control message (beacon) size, sent in one slot "
                              "[bit]", check="positive")
    beacon_rate_mbps: float = _field(
        6.0, doc="802.11p rate of the beacons under loss_model = 'sinr' (3, 4.5, 6, 9, 12, "
        "18, 24 or 27; 6 as 802.11p's control channel and the ns-3 reference) [Mbit/s]",
        choices=BEACON_RATES_MBPS, ref="IEEE 802.11-2016 Table 17-18")
    backend: str = _field(
        "abstract", doc="who carries the control beacons: 'abstract' (loss_model's rule) or "
        "'ns3' (an ns-3 802.11p network in the loop, comm/ns3_backend.py; needs the optional "
        "ns3 extra, GPL-2.0-only; data stays on the abstract network)",
        choices=("abstract", "ns3"))
    implementation_margin_db: float = _field(
        -6.0, doc="receiver margin over an ideal receiver's MCS SINR thresholds (loss_model "
        "'sinr'; IEEE 802.11's sensitivities assume +5 dB); -6 dB is fitted to ns-3 "
        "(validation/calibration.csv): 6 Mbit/s then needs 1 dB, the fit absorbing what the "
        "slotted rule lacks (faded interferers, asynchronous frames) [dB]")
    carrier_sense_range_m: float = _field(
        100.0, doc="beacon carrier sense: a sender defers from a slot and channel that a "
        "beacon sender within this range already uses; 0 = off; 100 m is fitted to ns-3, "
        "a stand-in for 802.11p's CSMA on 1 ms slots, not its ~500 m sensing range [m]",
        check="nonnegative")
    markov: MarkovConfig = _field(default_factory=MarkovConfig, doc="Gilbert-Elliott loss")


RELAY_MODES = ("none", "platoon", "platoon+rsu")


@dataclass(frozen=True, kw_only=True)
class BeaconsConfig:
    """Control messages beyond the single-hop beacon (comm/beacons.py, routing/control_relay.py).

    The beacon's size and the channel it crosses are ``channel.beacon_bits`` and
    ``[channel]``; whether a held plan is fresh enough for a follower (delta_ij) is
    ``safety.plan_max_age_s``.
    """

    relay: str = _field(
        "none", doc="how the leader's and predecessor's messages reach a follower besides "
        "the single-hop beacon: none; platoon (also relayed vehicle by vehicle along the "
        "platoon, V2V); platoon+rsu (and through an RSU, V2I then I2V). Relayed copies are "
        "packets of the packet network: they share queues, slots and contention with data",
        choices=RELAY_MODES, ref="Algorithm 1")
    period_s: float = _field(
        0.1, doc="time between two beacons (and relay rounds) of a vehicle, a multiple of "
        "simulation.step_s [s]", check="positive")
    relay_max_age_s: float = _field(
        0.2, doc="a relayed copy still queued this long after it was sent is dropped "
        "(a newer one is on its way) [s]", check="positive")


@dataclass(frozen=True, kw_only=True)
class RsuConfig:
    positions_m: tuple[tuple[float, float], ...] = _field(
        (), doc="roadside units as [x, y] ground positions [m]")


@dataclass(frozen=True, kw_only=True)
class TrafficConfig:
    """Background traffic inserted by SUMO (case 2): driven by SUMO's Krauss model."""

    behind: int = _field(0, doc="vehicles per lane queued behind the platoons at t = 0",
                         check="nonnegative")
    ahead: int = _field(0, doc="vehicles per lane ahead of the platoons at t = 0",
                        check="nonnegative")
    headway_m: float = _field(30.0, doc="front-to-front distance between the vehicles "
                              "behind [m]", check="positive")
    headway_ahead_m: float = _field(50.0, doc="front-to-front distance between the vehicles "
                                    "ahead [m]", check="positive")
    clearance_m: float = _field(
        40.0, doc="free road between the platoons and the nearest background vehicle [m]",
        check="nonnegative")
    speed_ahead_mps: float = _field(28.0, doc="desired speed of the vehicles ahead [m/s]",
                                    check="positive")
    speed_behind_mps: float = _field(20.0, doc="initial speed of the vehicles behind [m/s]",
                                     check="nonnegative")
    vehicles: int = _field(
        0, doc="a scale scenario's total number of vehicles, platoon and background: "
        "platoon_share of them drive in platoons shaped like the first [platoons] entry, "
        "placed with the rest along every lane at headway_m (layout in config.scale_layout); "
        "0 = the behind / ahead layout and the [platoons] as written", check="nonnegative")
    platoon_share: float = _field(0.1, doc="share of traffic.vehicles in platoons (at least "
                                  "one platoon) [-]", check="unit")
    platoon_front_gap_m: float = _field(
        60.0, doc="scale layout: free road ahead of each platoon leader; SUMO inserts a "
        "background vehicle ahead of a platoon only where the leader, braking at "
        "vehicle.a_min_mps2 (weaker than SUMO's default 4.5 m/s^2), could stop behind it "
        "(about 56 m at 20 m/s) [m]", check="nonnegative")


ROUTERS = ("dynaroute", "erp", "dmpc_routing", "gpsr")
PATH_FACTORS = ("staying_time", "node_weight", "direction_ratio", "velocity_variance",
                "success_probability")
ARRIVALS = ("poisson", "periodic")


@dataclass(frozen=True, kw_only=True)
class DataConfig:
    """Data flows from vehicles to RSUs and the slotted packet network (section 4.3)."""

    enabled: bool = _field(False, doc="data flows on; off, only control beacons use the channel")
    router: str = _field("dynaroute", doc="next-hop choice: dynaroute, erp, dmpc_routing, "
                         "gpsr", choices=ROUTERS, ref="eq. 19, section 6.2")
    sources: str = _field("platoon", doc="who sends data: platoon (the platoon vehicles) or "
                          "all (background traffic too)", choices=("platoon", "all"))
    arrival: str = _field("poisson", doc="packet generation: poisson (rate load_pps) or "
                          "periodic (every interval_s)", choices=ARRIVALS,
                          ref="section 6.2")
    load_pps: float = _field(10.0, doc="network load: packets per second per source "
                             "(poisson) [1/s]", check="nonnegative")
    interval_s: float = _field(0.1, doc="time between packets of a source (periodic) [s]",
                               check="positive")
    packet_bits: int = _field(8000, doc="data packet size [bit]", check="positive")
    bits_per_slot: int = _field(4000, doc="theta of eq. 17 under channel.loss_model = "
                                "'paper' or 'markov' (the paper gives no value): bits a link "
                                "carries in one slot, a packet needs ceil(size / this) slots "
                                "(K of eq. 18); under 'sinr' the link's MCS rate sets K [bit]",
                                check="positive")
    deadline_s: float = _field(1.0, doc="a packet not delivered this long after creation is "
                               "dropped [s]", check="positive")
    q_max: int = _field(20, doc="queue capacity of each vehicle per channel [packets]",
                        check="positive")
    processing_limit: int = _field(
        25, doc="q_max of the vehicle status vs (eq. 20): a relay whose heard backlog is at "
        "least this can still queue a packet (below its q_max x C capacity) but not forward "
        "it within the step, so its status is 0. 25 = the packets one radio forwards in a "
        "0.1 s step: 100 slots / K = 2 slots per attempt / about 2 attempts per hop "
        "(eq. 18 gives 0.50-0.66 per attempt on 120-160 m hops alone, less under "
        "contention) [packets]",
        check="positive")
    path_factors: tuple[str, ...] = _field(
        PATH_FACTORS, doc="factors of eq. 19 that enter DynaRoute's path value (the "
        "ablation drops one): staying_time, node_weight, direction_ratio, "
        "velocity_variance, success_probability", choices=PATH_FACTORS, ref="eq. 19")
    queue_aware: bool = _field(
        False, doc="opt-in variant, not in the paper: DynaRoute's path value divided by "
        "1 + q_j, the relay's heard backlog in hop airtimes (a latency term)")
    retry_limit: int = _field(4, doc="failed attempts on one hop before the packet is "
                              "dropped [-]", check="nonnegative")
    route_wait_s: float = _field(0.5, doc="a packet with no next hop for this long is "
                                 "dropped as no_route [s]", check="positive")
    destination_rsu: int = _field(-1, doc="RSU index every flow sends to; -1 = the nearest "
                                  "RSU to the source at creation")
    direct_min_prob: float = _field(0.5, doc="send straight to the destination RSU when eq. 18 "
                                    "gives at least this [-]", check="unit")
    min_link_s: float = _field(0.05, doc="staying time counted for a packet about to expire "
                               "[s]", check="positive")
    sigma_floor_mps: float = _field(
        1.0, doc="sigma_v of eq. 19 is taken as at least this: equal speeds along a path "
        "(sigma_v = 0) would otherwise make its value infinite [m/s]", check="positive")
    kappa1: float = _field(1.0, doc="kappa_1 of eq. 20 (vehicle status)", check="nonnegative")
    kappa2: float = _field(0.05, doc="kappa_2 of eq. 20 (neighbours able to relay)",
                           check="nonnegative")
    kappa3: float = _field(1.0, doc="kappa_3 of eq. 20 (relay reliability)",
                           check="nonnegative")


SCHEME_NAMES = ("none", "joint", "sequential", "route-only", "control-only")


@dataclass(frozen=True, kw_only=True)
class JointConfig:
    """Routing-control scheme (eqs. 24-25); see dynaroute_sumo/joint/scheme.py."""

    scheme: str = _field("none", doc="none, joint, sequential, route-only, control-only",
                         choices=SCHEME_NAMES, ref="eqs. 24-25")
    max_packets: int = _field(8, doc="head-of-line packets optimised per step [-]",
                              check="positive")
    candidates: int = _field(3, doc="candidate paths per packet [-]", check="positive")
    generations: int = _field(1, doc="NSGA offspring generations per step after the initial "
                              "(carried-over) population [-]", check="positive")
    population: int = _field(56, doc="NSGA population (NSGA-III takes at least its 55 "
                             "reference directions) [-]", check="positive")
    algorithm: str = _field("nsga3", doc="nsga3 (the paper's Step 2: 55 Das-Dennis reference "
                            "points over the three objectives -Y, J_track, J_comm) or nsga2",
                            choices=("nsga3", "nsga2"), ref="section 5, Step 2")
    j_budget: float = _field(0.1, doc="selection rule: the executed point has the largest Y "
                             "among the front's points with J <= (1 + j_budget) J_0, J_0 the "
                             "greedy decision's J [-]", check="nonnegative")
    y_tie: float = _field(1e-3, doc="selection rule: Y within this fraction of the greedy "
                          "decision's Y of the best counts as a tie (ties go to the smaller J) "
                          "[-]", check="nonnegative")
    hold_steps: int = _field(10, doc="a packet's first hop may be held up to this many steps "
                             "minus one (time-indexed y^{gk}: decided again each step) [steps]",
                             check="positive")
    hold_discount: float = _field(0.9, doc="a packet held k steps is worth hold_discount^k of "
                                  "its value (deadline risk, the queue it blocks) [-]",
                                  check="unit")
    offset_step_p_m: float = _field(0.3, doc="rate limit: executed p* changes by at most this "
                                    "per step [m]", check="nonnegative")
    offset_step_v_mps: float = _field(0.3, doc="rate limit on v* per step [m/s]",
                                      check="nonnegative")
    offset_step_a_mps2: float = _field(0.5, doc="rate limit on a* per step [m/s^2]",
                                       check="nonnegative")
    stale_accel_mps2: float = _field(0.5, doc="J_comm: a stale predecessor plan costs what "
                                     "an unforeseen predecessor acceleration of at least this "
                                     "costs over the horizon [m/s^2]", check="nonnegative")
    period_steps: int = _field(1, doc="re-optimise every this many steps; in between, the "
                               "last decision's offsets and holds stay in force and the other "
                               "packets go to the MAC, routed by DynaRoute [-]",
                               check="positive")
    gap_margin_m: float = _field(3.0, doc="offsets must leave the first follower 2W + this "
                                 "from its leader [m]", check="nonnegative")
    ip_slots: int = _field(20, doc="the transmission IP's window (sequential): it schedules "
                           "the first this many slots of each step, re-solved every "
                           "period_steps; 20 slots = 20 ms = 10 hops of K = 2 slots [slots]",
                           check="positive")
    ip_time_limit_s: float = _field(5.0, doc="HiGHS wall-clock limit per IP, a safety net "
                                    "(the node limit normally stops it first; the "
                                    "time-indexed IP takes 0.1-4 s in the multi-hop set-up) "
                                    "[s]", check="positive")
    ip_node_limit: int = _field(50, doc="HiGHS branch-and-bound node limit per IP: "
                                "deterministic, unlike a time limit [-]", check="positive")
    products: str = _field("einsum", doc="how the optimiser's follower model (J_track and "
                           "the offsets' displacement) multiplies its small matrices: einsum "
                           "(the reference results) or blas (numpy matmul, several times "
                           "faster; it rounds differently in the last bits, so a decision "
                           "near a tie can differ)", choices=("einsum", "blas"))


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig:
    name: str = _field(doc="scenario name; results go to results/<name>/")
    network: NetworkConfig = _field(doc="SUMO network inputs")
    platoons: dict[str, PlatoonConfig] = _field(doc="platoons by id, e.g. [platoons.p0]")
    simulation: SimulationConfig = _field(default_factory=SimulationConfig, doc="time")
    sumo: SumoConfig = _field(default_factory=SumoConfig, doc="SUMO options")
    vehicle: VehicleConfig = _field(default_factory=VehicleConfig, doc="vehicle type")
    leader: LeaderConfig = _field(default_factory=LeaderConfig, doc="leader plan")
    sensors: SensorsConfig = _field(default_factory=SensorsConfig, doc="on-board radar")
    controller: ControllerConfig = _field(default_factory=ControllerConfig, doc="controller")
    merge: MergeConfig = _field(default_factory=MergeConfig, doc="lane-merge manoeuvre")
    channel: ChannelConfig = _field(default_factory=ChannelConfig, doc="wireless channel")
    beacons: BeaconsConfig = _field(default_factory=BeaconsConfig,
                                    doc="control-message rate and relaying")
    rsu: RsuConfig = _field(default_factory=RsuConfig, doc="roadside units")
    traffic: TrafficConfig = _field(default_factory=TrafficConfig, doc="background traffic")
    safety: SafetyConfig = _field(default_factory=SafetyConfig, doc="collision cone and CBF")
    data: DataConfig = _field(default_factory=DataConfig, doc="data flows and routing")
    joint: JointConfig = _field(default_factory=JointConfig, doc="routing-control scheme")
    case: int = _field(1, doc="experiment case: 1 = packet loss, 2 = overload; selects the "
                       "fragment [cases.<case>] merged over this file", check="positive")
    directory: str = _field("", doc="scenario folder (set by the loader, not by TOML)")

    @property
    def steps(self) -> int:
        """Number of control steps in the run."""
        return int(round(self.simulation.duration_s / self.simulation.step_s))


# ---------------------------------------------------------------------------
# Loading and validation


_CHECKS = {
    "positive": (lambda v: v > 0, "a positive number"),
    "nonnegative": (lambda v: v >= 0, "a number >= 0"),
    "negative": (lambda v: v < 0, "a negative number"),
    "unit": (lambda v: 0 <= v <= 1, "a number in [0, 1]"),
    "unit_positive": (lambda v: 0 < v <= 1, "a number in (0, 1]"),
    "at_least_one": (lambda v: v >= 1, "a number >= 1"),
}


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true or false"
    return "a table" if dataclasses.is_dataclass(tp) else "a list"


def _convert(tp: Any, value: Any, name: str, source: str) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise ConfigError."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, name, f"expected a table, got {value!r}")
        return _build(tp, value, name, source)
    if origin in (typing.Union, types.UnionType):  # X | None: TOML gives X or nothing
        (inner,) = [a for a in typing.get_args(tp) if a is not type(None)]
        return _convert(inner, value, name, source)
    if origin is dict:
        _, item_type = typing.get_args(tp)
        if not isinstance(value, dict) or not value:
            raise ConfigError(source, name, "expected a non-empty table of named entries")
        return {key: _convert(item_type, item, f"{name}.{key}", source)
                for key, item in value.items()}
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(source, name, f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{name}[{i}]", source)
                         for i, item in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, name, f"expected a list of {len(args)} values, "
                              f"got {value!r}")
        return tuple(_convert(a, item, f"{name}[{i}]", source)
                     for i, (a, item) in enumerate(zip(args, value, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, name, f"expected a number, got {value!r}")
        if not math.isfinite(value):  # TOML and float() accept inf and nan
            raise ConfigError(source, name, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, name, f"expected an integer, got {value!r}")
        return value
    if (tp is str and isinstance(value, str)) or (tp is bool and isinstance(value, bool)):
        return value
    raise ConfigError(source, name, f"expected {_type_name(tp)}, got {value!r}")


def _build(cls: type, data: dict, prefix: str, source: str) -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.name != "directory"}
    for key in data:
        if key not in known:
            dotted = f"{prefix}.{key}" if prefix else key
            raise ConfigError(source, dotted, f"unknown field (known: {', '.join(known)})")
    values = {}
    for name, f in known.items():
        dotted = f"{prefix}.{name}" if prefix else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(source, dotted, f"missing; expected {f.metadata['doc']}")
            continue
        value = _convert(hints[name], data[name], dotted, source)
        check = f.metadata.get("check")
        if check:
            ok, what = _CHECKS[check]
            if not ok(value):
                raise ConfigError(source, dotted, f"expected {what}, got {value!r}")
        _check_choices(f.metadata.get("choices"), value, dotted, source)
        values[name] = value
    return cls(**values)


def _check_choices(choices: tuple | None, value: Any, name: str, source: str) -> None:
    """The field's allowed values (for a list field, of each item), or a ConfigError."""
    if not choices:
        return
    if isinstance(value, tuple):
        unknown = [v for v in value if v not in choices]
        if unknown:
            raise ConfigError(source, name, f"expected names among {', '.join(map(str, choices))}, "
                              f"got {sorted(unknown)}")
    elif value not in choices:
        shown = (f"{c:g}" if isinstance(c, float) else str(c) for c in choices)
        raise ConfigError(source, name, f"expected one of {', '.join(shown)}, got {value!r}")


def parse_section(cls: type, data: dict, prefix: str, source: str) -> Any:
    """Build one config dataclass (e.g. ChannelConfig) from its TOML table."""
    return _build(cls, data, prefix, source)


def deep_merge(base: dict, override: dict) -> dict:
    """Return ``base`` with ``override`` merged in; tables merge, other values replace."""
    merged = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def read_toml(path: Path) -> dict:
    """Parse a TOML file, turning every failure into a one-line ConfigError."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(path, "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(path, "", "expected a TOML file, got a directory") from None
    except PermissionError:
        raise ConfigError(path, "", "file not readable (permission denied)") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "", f"expected UTF-8 text: {exc.reason} at byte {exc.start}"
                          ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", f"malformed TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror}") from None


def load_scenario(
    scenario_dir: str | Path, override: str | Path | None = None, extra: dict | None = None
) -> ScenarioConfig:
    """Load ``<scenario_dir>/scenario.toml``, deep-merge ``override`` and ``extra``, validate.

    ``extra`` holds values given on the command line (``--seed`` and the like),
    as a nested dict; it is applied last.
    """
    scenario_dir = Path(scenario_dir)
    toml_path = scenario_dir / "scenario.toml"
    if not scenario_dir.is_dir():
        raise ConfigError(scenario_dir, "", "scenario folder not found")
    if not toml_path.is_file():
        raise ConfigError(toml_path, "", "file not found; a scenario folder needs scenario.toml")
    base = read_toml(toml_path)
    layers = [read_toml(Path(override))] if override is not None else []
    source = str(toml_path) + (f" + {override}" if override is not None else "")
    if extra:
        layers.append(extra)
        source = f"{source} + command line"
    # The case is chosen by the last layer that names it; its fragment sits
    # between the scenario and the overrides, so overrides still win.
    chosen = base
    for layer in layers:
        chosen = deep_merge(chosen, layer)
    data = case_fragment_applied(base, chosen.get("case", 1), source)
    for layer in layers:
        data = deep_merge(data, layer)
    data.pop("cases", None)
    config = _build(ScenarioConfig, data, "", source)
    config = dataclasses.replace(config, directory=str(scenario_dir.resolve()))
    config = _resolved_network(config, source)
    validate(config, source)
    return _apply_scale(config, source)


def route_length_m(directory: str | Path, network: NetworkConfig) -> float:
    """Length of ``network.route`` from the plain node and edge files: the straight
    distance between each edge's end nodes, summed (edge shapes are not read) [m]."""
    root = Path(directory)
    nodes = {n.get("id"): (float(n.get("x")), float(n.get("y")))
             for n in ET.parse(root / network.nodes).getroot().iter("node")}
    edges = {e.get("id"): (e.get("from"), e.get("to"))
             for e in ET.parse(root / network.edges).getroot().iter("edge")}
    total = 0.0
    for edge in network.route:
        a, b = (nodes[n] for n in edges[edge])
        total += math.dist(a, b)
    return total


@dataclass(frozen=True)
class ScaleLayout:
    """Where a scale scenario's vehicles start (``traffic.vehicles`` > 0)."""

    platoons: dict[str, PlatoonConfig]
    background: tuple[tuple[int, float], ...]  # (lane, front position [m]) per vehicle
    rear_m: float  # rear bumper of the rearmost vehicle [m]; < 0: the road is too short
    front_m: float  # where the foremost vehicles' fronts start [m]


def scale_layout(config: ScenarioConfig, vehicles: int | None = None) -> ScaleLayout:
    """The start of a scale scenario of ``vehicles`` (default ``traffic.vehicles``).

    P = max(1, round(vehicles * platoon_share / size)) platoons of the first
    [platoons] entry's size, the rest background. Platoons are spread evenly through
    one sequence of items (a platoon or a background vehicle), dealt to the lanes in
    turn and stacked in each lane from the front backwards: a background vehicle takes
    ``traffic.headway_m`` of its lane (front to front), a platoon its own length plus
    the same free gap behind it and ``platoon_front_gap_m`` ahead. The foremost fronts
    start ``simulation.duration_s`` at ``traffic.speed_ahead_mps`` (plus the clearance)
    before the end of the route, so nothing drives off the road during the run; the
    density is the same at every size.
    """
    tr, length = config.traffic, config.vehicle.length_m
    n = tr.vehicles if vehicles is None else vehicles
    template = next(iter(config.platoons.values()))
    size = template.n_followers + 1
    count = max(1, round(n * tr.platoon_share / size))
    items = n - count * (size - 1)  # each platoon is one item
    at = {int((k + 0.5) * items / count) for k in range(count)}
    lanes = config.network.lanes
    front = (route_length_m(config.directory, config.network)
             - config.simulation.duration_s * tr.speed_ahead_mps - tr.clearance_m)
    head = [front] * lanes
    platoons, background = {}, []
    platoon_pitch = template.n_followers * (template.spacing_m + length) + tr.headway_m
    rear = front
    for item in range(items):
        lane = item % lanes
        x = head[lane]
        if item in at:
            if x < front:  # behind another vehicle of its lane: the gap SUMO needs
                x -= max(tr.platoon_front_gap_m - (tr.headway_m - length), 0.0)
            pid = f"p{len(platoons)}"
            platoons[pid] = dataclasses.replace(template, lane=lane, leader_position_m=x)
            head[lane] = x - platoon_pitch
            rear = min(rear, x - platoon_pitch + tr.headway_m - length)
        else:
            background.append((lane, x))
            head[lane] -= tr.headway_m
            rear = min(rear, x - length)
    return ScaleLayout(platoons, tuple(background), rear, front)


def _apply_scale(config: ScenarioConfig, source: str) -> ScenarioConfig:
    """A scale scenario's platoons from its layout; a one-line error when the vehicles do
    not fit on the road (before anything runs)."""
    tr = config.traffic
    if tr.vehicles == 0:
        return config
    template = next(iter(config.platoons.values()))
    if tr.vehicles < template.n_followers + 1:
        raise ConfigError(source, "traffic.vehicles", f"expected at least one platoon's "
                          f"{template.n_followers + 1} vehicles, got {tr.vehicles}")
    if tr.behind or tr.ahead or config.leader.mode == "traffic" or config.merge.merging_platoon:
        raise ConfigError(source, "traffic.vehicles", "expected traffic.behind = "
                          "traffic.ahead = 0, no leader traffic and no merge with a scale "
                          "layout (it places every vehicle itself)")
    layout = scale_layout(config)
    road = route_length_m(config.directory, config.network)
    ahead = road - layout.front_m
    if layout.rear_m < 0:
        fits = 0
        lo, hi = template.n_followers + 1, tr.vehicles  # largest count that fits
        while lo <= hi:
            mid = (lo + hi) // 2
            if scale_layout(config, mid).rear_m >= 0:
                fits, lo = mid, mid + 1
            else:
                hi = mid - 1
        raise ConfigError(
            source, "traffic.vehicles",
            f"{tr.vehicles - fits} of {tr.vehicles} vehicles do not fit (at most {fits}): "
            f"at traffic.headway_m = {tr.headway_m:g} on {config.network.lanes} lanes they "
            f"take {layout.front_m - layout.rear_m:.0f} m of each lane, plus {ahead:.0f} m "
            "kept free ahead to drive in for the run (simulation.duration_s at "
            f"traffic.speed_ahead_mps, plus traffic.clearance_m), = "
            f"{layout.front_m - layout.rear_m + ahead:.0f} m; the route is {road:.0f} m")
    return dataclasses.replace(config, platoons=layout.platoons)


def _xml_root(path: Path, source: str, field_name: str) -> ET.Element:
    if not path.is_file():
        raise ConfigError(source, field_name, f"file {str(path)!r} not found")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(path, "", f"malformed SUMO XML: {exc}") from None


def _resolved_network(config: ScenarioConfig, source: str) -> ScenarioConfig:
    """The network with a sumocfg's net-file and route-files and a route_id's edges filled
    in (paths relative to the scenario folder), so the rest of the code reads one form."""
    net, folder = config.network, Path(config.directory)
    changes: dict = {}
    if net.sumocfg:
        if net.net_file or net.route_files:
            raise ConfigError(source, "network.sumocfg", "expected either sumocfg or "
                              "net_file / route_files, not both")
        cfg_path = folder / net.sumocfg
        root = _xml_root(cfg_path, source, "network.sumocfg")
        values = {e.tag: e.get("value", "") for e in root.iter() if e.get("value") is not None}
        if not values.get("net-file"):
            raise ConfigError(cfg_path, "net-file", "expected <net-file value=...> in <input>")

        def rel(name: str) -> str:
            return os.path.relpath((cfg_path.parent / name.strip()).resolve(), folder)

        changes["net_file"] = rel(values["net-file"])
        changes["route_files"] = tuple(rel(r) for r in values.get("route-files", "").split(",")
                                       if r.strip())
    if net.route_id:
        if net.route:
            raise ConfigError(source, "network.route_id", "expected either route_id or route, "
                              "not both")
        found = None
        for name in changes.get("route_files", net.route_files):
            for r in _xml_root(folder / name, source, "network.route_files").iter("route"):
                if r.get("id") == net.route_id:
                    found = tuple(r.get("edges", "").split())
        if not found:
            raise ConfigError(source, "network.route_id", f"expected the id of a <route> in "
                              f"the route files, got {net.route_id!r}")
        changes["route"] = found
    if not changes:
        return config
    return dataclasses.replace(config, network=dataclasses.replace(net, **changes))


def case_fragment_applied(data: dict, case, source: str) -> dict:
    """``data`` with its fragment ``[cases.<case>]`` merged in and ``cases`` dropped.

    A scenario describes its experiment cases (e.g. case 2 = overload) as
    TOML fragments, so ``case = 2`` or ``--case 2`` switches all of their
    fields at once while any single field can still be overridden.
    """
    data = dict(data)
    cases = data.pop("cases", {})
    if not isinstance(cases, dict):
        raise ConfigError(source, "cases", "expected a table of fragments like [cases.2]")
    if isinstance(case, bool) or not isinstance(case, int):
        raise ConfigError(source, "case", f"expected an integer, got {case!r}")
    if case == 1 and "1" not in cases:
        return {**data, "case": case}
    if str(case) not in cases:
        known = ", ".join(sorted({"1", *cases}))
        raise ConfigError(source, "case", f"expected one of {known}, got {case}")
    fragment = cases[str(case)]
    if not isinstance(fragment, dict):
        raise ConfigError(source, f"cases.{case}", "expected a table")
    return deep_merge(data, {**fragment, "case": case})


def require_numba(source: str) -> None:
    """A ConfigError naming ``controller.dmpc.compiled`` in ``source`` unless numba (the
    optional extra ``compiled``) imports: the field's one check, by ``validate`` and by
    ``control.compiled_kernels`` (for a config made without ``validate``)."""
    try:
        import numba  # noqa: F401  (pip install -e '.[compiled]')
    except ImportError as exc:
        raise ConfigError(source, "controller.dmpc.compiled",
                          f"true needs numba, which did not import ({exc}): install it with "
                          "pip install -e '.[compiled]', or set the field false") from None

def validate(config: ScenarioConfig, source: str) -> None:
    """Cross-field checks the per-field checks cannot make."""
    _check_names_and_limits(config, source)
    sim = config.simulation
    steps = sim.duration_s / sim.step_s
    if abs(steps - round(steps)) > 1e-6:
        raise ConfigError(source, "simulation.duration_s",
                          f"expected a multiple of simulation.step_s = {sim.step_s}")
    if not config.network.route:
        raise ConfigError(source, "network.route", "expected at least one edge id (or "
                          "network.route_id)")
    net = config.network
    if net.net_file and (net.nodes or net.edges):
        raise ConfigError(source, "network.net_file", "expected either net_file or "
                          "nodes / edges, not both")
    if not net.net_file and not (net.nodes and net.edges):
        raise ConfigError(source, "network.nodes", "expected nodes and edges (plain SUMO "
                          "files), or net_file (an existing network)")
    for name in ("nodes", "edges", "connections", "net_file"):
        rel = getattr(config.network, name)
        if rel and not (Path(config.directory) / rel).is_file():
            raise ConfigError(source, f"network.{name}", f"file {rel!r} not found in "
                              f"{config.directory}")
    for i, rel in enumerate(net.route_files):
        if not (Path(config.directory) / rel).is_file():
            raise ConfigError(source, f"network.route_files[{i}]", f"file {rel!r} not found "
                              f"in {config.directory}")
    for i, (t0, t1, _) in enumerate(config.leader.profile):
        if not 0 <= t0 < t1:
            raise ConfigError(source, f"leader.profile[{i}]",
                              f"expected 0 <= t_start < t_end, got [{t0}, {t1}]")
    for pid, platoon in config.platoons.items():
        if platoon.lane >= config.network.lanes:
            raise ConfigError(source, f"platoons.{pid}.lane",
                              f"expected a lane index below network.lanes = "
                              f"{config.network.lanes}, got {platoon.lane}")
    if config.controller.dmpc.leader_plan_steps < config.controller.dmpc.horizon_steps:
        raise ConfigError(source, "controller.dmpc.leader_plan_steps",
                          "expected at least controller.dmpc.horizon_steps")
    if config.controller.dmpc.compiled:
        # here, where the files that set the field are known, before any run starts
        require_numba(source)
    if config.joint.scheme == "joint" and heterogeneous(config):
        raise ConfigError(source, "joint.scheme", "the joint scheme needs one vehicle model "
                          "for every platoon (it predicts with [vehicle]'s); drop the "
                          "[platoons.<id>.vehicle] fields or use another scheme")
    for pid in config.platoons:
        brake = -platoon_vehicle(config, pid).a_min_mps2
        if config.safety.predecessor_max_brake_mps2 < brake - 1e-9:
            raise ConfigError(source, "safety.predecessor_max_brake_mps2", "expected at least "
                              f"the strongest braking of any vehicle, {brake} (platoon {pid}), "
                              f"got {config.safety.predecessor_max_brake_mps2}")
    if config.safety.predecessor_max_brake_mps2 < -config.vehicle.a_min_mps2 - 1e-9:
        raise ConfigError(source, "safety.predecessor_max_brake_mps2", "expected at least "
                          f"-vehicle.a_min_mps2 = {-config.vehicle.a_min_mps2} (a predecessor "
                          f"can brake as hard as any vehicle), got "
                          f"{config.safety.predecessor_max_brake_mps2}")
    if config.data.destination_rsu >= len(config.rsu.positions_m):
        raise ConfigError(source, "data.destination_rsu", f"expected -1 or an index below the "
                          f"{len(config.rsu.positions_m)} RSUs of rsu.positions_m")
    if config.joint.scheme == "joint" and config.controller.name != "dmpc":
        raise ConfigError(source, "controller.name", "the joint scheme needs the dmpc "
                          f"controller (its cost is objective 2), got {config.controller.name!r}")
    for pid, p in config.platoons.items():
        if config.joint.scheme == "joint" and p.controller not in ("", "dmpc"):
            raise ConfigError(source, f"platoons.{pid}.controller", "the joint scheme needs "
                              "dmpc on every platoon (its cost is objective 2), got "
                              f"{p.controller!r}")
    if config.channel.backend == "ns3" and importlib.util.find_spec("ns") is None:
        raise ConfigError(source, "channel.backend", "'ns3' needs the optional ns3 package "
                          "(GPL-2.0-only, not bundled): pip install -e '.[ns3]'")
    if config.channel.backend == "ns3" and config.beacons.relay != "none":
        raise ConfigError(source, "beacons.relay", "relayed control messages travel on the "
                          "abstract packet network: expected 'none' with channel.backend = "
                          f"'ns3', got {config.beacons.relay!r}")
    _validate_leader(config, source)
    _validate_beacons(config, source)
    merge = config.merge
    if merge.merging_platoon:
        for key in ("merging_platoon", "target_platoon"):
            if getattr(merge, key) not in config.platoons:
                raise ConfigError(source, f"merge.{key}", "expected one of the platoon ids "
                                  f"{sorted(config.platoons)}, got {getattr(merge, key)!r}")
        if merge.merging_platoon == merge.target_platoon:
            raise ConfigError(source, "merge.target_platoon",
                              "expected a platoon other than merge.merging_platoon")


def _validate_beacons(config: ScenarioConfig, source: str) -> None:
    """The beacon period a whole number of control steps; RSUs for platoon+rsu (the
    relay mode's allowed values are checked from the field's metadata)."""
    b = config.beacons
    ratio = b.period_s / config.simulation.step_s
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(source, "beacons.period_s", f"expected a multiple of "
                          f"simulation.step_s = {config.simulation.step_s}, got {b.period_s:g}")
    if b.relay == "platoon+rsu" and not config.rsu.positions_m:
        raise ConfigError(source, "beacons.relay", "platoon+rsu needs RSUs in rsu.positions_m")


def _validate_leader(config: ScenarioConfig, source: str) -> None:
    """Leader modes (issue 14): a known mode, braking within the vehicle's limits."""
    mode = config.leader.mode
    if config.leader.traffic.brake_mps2 > -config.vehicle.a_min_mps2 + 1e-9:
        raise ConfigError(source, "leader.traffic.brake_mps2", "expected at most "
                          f"-vehicle.a_min_mps2 = {-config.vehicle.a_min_mps2}")
    if mode == "sinusoid":
        _validate_sinusoid(config, source)
    if mode == "traffic" and config.merge.merging_platoon:
        raise ConfigError(source, "leader.mode", "the traffic leader cannot be combined with "
                          "a lane merge (the merging leader becomes a follower)")
# SUMO's --seed is a C int; a larger seed would fail inside SUMO after the run
# folder was claimed.
MAX_SEED = 2**31 - 1
# ETSI EN 302 571: at most 33 dBm EIRP at 5.9 GHz. Far above it the channel
# model delivers everything to the range limit, silently.
MAX_TX_POWER_DBM = 33.0
# What a run id and a scenario name may contain: one path component, so a run
# folder can never land outside --out.
NAME_CHARACTERS = "letters, digits, '.', '_' and '-' (not starting with '.')"


def check_name(name: str, source: str, field_name: str) -> str:
    """``name`` if it is a safe single folder name, else a ConfigError.

    Run ids and scenario names become folder names under ``--out``; ``..``,
    ``/`` or an absolute path would write elsewhere.
    """
    ok = bool(name) and name[0] != "." and len(name) <= 200 and all(
        c.isascii() and (c.isalnum() or c in "._-") for c in name)
    if not ok:
        raise ConfigError(source, field_name, f"expected a name of {NAME_CHARACTERS}, "
                          f"got {name!r}")
    return name


def net_edges(path: Path) -> dict[str, tuple[float, int]]:
    """(length [m], lanes) of every normal (not internal) edge of a SUMO ``.net.xml``."""
    out = {}
    for e in ET.parse(path).getroot().iter("edge"):
        lanes = e.findall("lane")
        if e.get("function") == "internal" or not lanes:
            continue
        out[e.get("id")] = (float(lanes[0].get("length")), len(lanes))
    return out


def _route_edge_lengths(config: ScenarioConfig) -> dict[str, float]:
    """Length [m] of every edge of the plain edge file (``length`` or node to node), or of
    the net_file."""
    folder = Path(config.directory)
    if config.network.net_file:
        try:
            return {k: length for k, (length, _) in net_edges(folder / config.network.net_file)
                    .items()}
        except (ET.ParseError, ValueError, TypeError) as exc:
            raise ConfigError(folder / config.network.net_file, "", f"malformed SUMO network: "
                              f"{exc}") from None
    try:
        nodes = {n.get("id"): (float(n.get("x", 0)), float(n.get("y", 0)))
                 for n in ET.parse(folder / config.network.nodes).getroot().iter("node")}
        edges = ET.parse(folder / config.network.edges).getroot().iter("edge")
        out = {}
        for e in edges:
            if e.get("length") is not None:
                out[e.get("id")] = float(e.get("length"))
            elif e.get("from") in nodes and e.get("to") in nodes:
                (x0, y0), (x1, y1) = nodes[e.get("from")], nodes[e.get("to")]
                out[e.get("id")] = math.hypot(x1 - x0, y1 - y0)
            else:
                out[e.get("id")] = math.inf  # netconvert will say what is wrong
        return out
    except (ET.ParseError, ValueError) as exc:
        raise ConfigError(folder / config.network.edges, "", f"malformed SUMO XML: {exc}"
                          ) from None


def _check_names_and_limits(config: ScenarioConfig, source: str) -> None:
    """Reject what is well-typed but cannot run: unsafe names, physically impossible
    plans, a road too short for its vehicles, rates above what a slot carries."""
    check_name(config.name, source, "name")
    if config.simulation.seed > MAX_SEED:
        raise ConfigError(source, "simulation.seed", f"expected an integer in [0, {MAX_SEED}] "
                          f"(SUMO's seed is a 32-bit int), got {config.simulation.seed}")
    v = config.vehicle
    for i, (_, _, accel) in enumerate(config.leader.profile):
        if not v.a_min_mps2 <= accel <= v.a_max_mps2:
            raise ConfigError(source, f"leader.profile[{i}]", f"expected an acceleration "
                              f"within vehicle limits [{v.a_min_mps2}, {v.a_max_mps2}] m/s^2, "
                              f"got {accel}")
        for pid in config.platoons:
            own = platoon_vehicle(config, pid)
            if not own.a_min_mps2 <= accel <= own.a_max_mps2:
                raise ConfigError(source, f"platoons.{pid}.vehicle", f"expected limits that "
                                  f"hold leader.profile[{i}] ({accel} m/s^2, driven by the "
                                  f"platoon's leader), got [{own.a_min_mps2}, "
                                  f"{own.a_max_mps2}] m/s^2")
    for pid, p in config.platoons.items():
        if p.initial_speed_mps > v.max_speed_mps:
            raise ConfigError(source, f"platoons.{pid}.initial_speed_mps", f"expected at most "
                              f"vehicle.max_speed_mps = {v.max_speed_mps}, got "
                              f"{p.initial_speed_mps}")
    if config.channel.tx_power_dbm > MAX_TX_POWER_DBM:
        raise ConfigError(source, "channel.tx_power_dbm", f"expected at most "
                          f"{MAX_TX_POWER_DBM} dBm (ETSI EN 302 571 limit), got "
                          f"{config.channel.tx_power_dbm}")
    slot = config.channel.slot_s
    if config.data.enabled and config.data.arrival == "poisson" \
            and config.data.load_pps * slot > 1:
        raise ConfigError(source, "data.load_pps", f"expected at most one packet per slot per "
                          f"source ({1 / slot:g} per second at channel.slot_s = {slot}), got "
                          f"{config.data.load_pps:g}")
    if config.data.enabled and config.data.arrival == "periodic" \
            and config.data.interval_s < slot:
        raise ConfigError(source, "data.interval_s", f"expected at least one slot "
                          f"(channel.slot_s = {slot}), got {config.data.interval_s:g}")
    folder = Path(config.directory)
    net = config.network
    inputs = [net.net_file] if net.net_file else [net.nodes, net.edges]
    if not all(name and (folder / name).is_file() for name in inputs) or not net.route:
        return  # validate() names the missing file
    lengths = _route_edge_lengths(config)
    for i, edge in enumerate(config.network.route):
        if edge not in lengths:
            known = sorted(lengths)
            raise ConfigError(source, f"network.route[{i}]", f"expected an edge id of "
                              f"{net.net_file or net.edges} ({', '.join(known[:20])}"
                              f"{', ...' if len(known) > 20 else ''}), got {edge!r}")
    if net.net_file:
        lanes = net_edges(folder / net.net_file)[net.route[0]][1]
        if net.lanes > lanes:
            raise ConfigError(source, "network.lanes", f"expected at most the {lanes} lanes of "
                              f"edge {net.route[0]!r}, got {net.lanes}")
    _check_road_capacity(config, source, lengths[config.network.route[0]])


def _check_road_capacity(config: ScenarioConfig, source: str, first_edge_m: float) -> None:
    """Every vehicle inserted at t = 0 must fit on the route's first edge.

    SUMO's departPos is along the first edge; a vehicle placed beyond either
    end would be dropped or refused, changing the scenario without a word.
    """
    fronts, rears = [], []
    for pid, p in config.platoons.items():
        length = platoon_vehicle(config, pid).length_m
        rear = p.leader_position_m - p.n_followers * (length + p.spacing_m) - length
        if p.leader_position_m > first_edge_m or rear < 0:
            raise ConfigError(source, f"platoons.{pid}.leader_position_m", f"expected the "
                              f"platoon to fit on edge {config.network.route[0]!r} "
                              f"([0, {first_edge_m:g}] m), got front {p.leader_position_m:g} m "
                              f"and rear {rear:g} m")
        fronts.append(p.leader_position_m)
        rears.append(rear)
    tr, length = config.traffic, config.vehicle.length_m
    if tr.behind:
        last = min(rears) - tr.clearance_m - (tr.behind - 1) * tr.headway_m
        if last < length:
            fits = max(0, int((min(rears) - tr.clearance_m - length) // tr.headway_m) + 1)
            raise ConfigError(source, "traffic.behind", f"expected at most {fits} vehicles per "
                              f"lane behind the platoons (the road before them holds no "
                              f"more at traffic.headway_m = {tr.headway_m:g}), got {tr.behind}")
    if tr.ahead:
        first = max(fronts) + tr.clearance_m + length
        last = first + (tr.ahead - 1) * tr.headway_ahead_m
        if last > first_edge_m:
            fits = max(0, int((first_edge_m - first) // tr.headway_ahead_m) + 1)
            raise ConfigError(source, "traffic.ahead", f"expected at most {fits} vehicles per "
                              f"lane ahead of the platoons (edge {config.network.route[0]!r} "
                              f"ends at {first_edge_m:g} m), got {tr.ahead}")


def platoon_vehicle(config: ScenarioConfig, platoon: str) -> VehicleConfig:
    """The vehicle model of a platoon's members: [vehicle] with its own fields over it."""
    own = config.platoons[platoon].vehicle
    return dataclasses.replace(config.vehicle, **{
        f.name: getattr(own, f.name) for f in dataclasses.fields(own)
        if getattr(own, f.name) is not None})


def heterogeneous(config: ScenarioConfig) -> bool:
    """Whether any platoon has a vehicle model of its own."""
    return any(platoon_vehicle(config, pid) != config.vehicle for pid in config.platoons)


def to_toml_dict(config: ScenarioConfig) -> dict:
    """The resolved config as plain TOML-writable data (tuples become lists)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        return value

    def dropped_none(value: Any) -> Any:  # TOML has no null: a field not given is absent
        if isinstance(value, dict):
            return {k: dropped_none(v) for k, v in value.items() if v is not None}
        return value

    return dropped_none(plain(config))


# ---------------------------------------------------------------------------
# Field reference (``dynaroute fields``, docs/configuration.md)

_CHECK_TEXT = {"positive": "> 0", "nonnegative": ">= 0", "negative": "< 0",
               "unit": "[0, 1]", "unit_positive": "(0, 1]", "at_least_one": ">= 1"}
# Paper references a field's doc or its section's docstring already names.
_REF_PATTERN = re.compile(r"\b(?:eqs?\. \d+(?:-\d+)?|Table \d|Algorithm \d|section \d(?:\.\d)?)")


def _type_text(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_text(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_text(args[0])}"
        return "[" + ", ".join(_type_text(a) for a in args) + "]"
    return {float: "float", int: "int", str: "string", bool: "bool"}.get(tp, str(tp))


def _default_text(f: dataclasses.Field) -> str:
    if f.default is dataclasses.MISSING:
        return "required"
    value = f.default
    if isinstance(value, str):
        return f'"{value}"'
    if value is None:
        return "as [vehicle]"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return "[" + ", ".join(_default_text(dataclasses.field(default=v)) for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def field_rows(cls: type = None, prefix: str = "") -> list[tuple[str, list[dict]]]:
    """Every scenario field as (section, rows); a row has name, type, unit, default,
    allowed, paper and doc. Sections are TOML tables (``[controller.dmpc]``)."""
    cls = cls or ScenarioConfig
    hints = typing.get_type_hints(cls)
    section_refs = _REF_PATTERN.findall(cls.__doc__ or "") if cls.__doc__ and \
        not cls.__doc__.startswith(cls.__name__ + "(") else []
    rows, nested = [], []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        dotted = f"{prefix}.{f.name}" if prefix else f.name
        if f.name == "directory":
            continue
        if dataclasses.is_dataclass(tp):
            nested += field_rows(tp, dotted)
            continue
        if typing.get_origin(tp) is dict:
            nested += field_rows(typing.get_args(tp)[1], f"{dotted}.<id>")
            continue
        meta = f.metadata
        if meta.get("choices"):
            allowed = ", ".join(str(c) for c in meta["choices"])
        else:
            allowed = _CHECK_TEXT.get(meta.get("check") or "", "")
        refs = [meta.get("ref")] if meta.get("ref") else \
            list(dict.fromkeys(_REF_PATTERN.findall(meta["doc"]))) or section_refs
        rows.append({"name": f.name, "type": _type_text(tp), "unit": meta.get("unit", ""),
                     "default": _default_text(f), "allowed": allowed,
                     "paper": "; ".join(dict.fromkeys(refs)), "doc": meta["doc"]})
    return ([(prefix, rows)] if rows else []) + nested


def field_reference() -> str:
    """The Markdown field reference: one table per TOML section."""

    def cell(text: str) -> str:
        return text.replace("|", "\\|").replace("\n", " ")

    lines = ["# Scenario configuration reference", "",
             "Every field of `scenario.toml` (and of an `--override` fragment), generated by "
             "`dynaroute fields` from the dataclasses in `dynaroute_sumo/config.py`; "
             "regenerate with `dynaroute fields > docs/configuration.md` "
             "(`tests/test_config_reference.py` fails when this file is out of date). "
             "*allowed*: the values the loader accepts (anything else is refused with the "
             "field's name, exit 2); *paper*: the equation, table or section of the DynaRoute "
             "paper the field belongs to (a section's fields inherit its docstring's).", ""]
    for section, rows in field_rows():
        lines += [f"## [{section}]" if section else "## top level", "",
                  "| field | type | unit | default | allowed | paper | description |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        lines += ["| " + " | ".join(cell(r[k]) for k in ("name", "type", "unit", "default",
                                                          "allowed", "paper", "doc")) + " |"
                  for r in rows]
        lines.append("")
    return "\n".join(lines)


def _validate_sinusoid(config: ScenarioConfig, source: str) -> None:
    """The sinusoid within the vehicle's limits: 0 <= v <= v_max, peak |a| = 2 pi f A."""
    sin, v = config.leader.sinusoid, config.vehicle
    for pid, p in config.platoons.items():
        if not sin.amplitude_mps <= p.initial_speed_mps <= v.max_speed_mps - sin.amplitude_mps:
            raise ConfigError(source, "leader.sinusoid.amplitude_mps", f"expected the speed "
                              f"{p.initial_speed_mps:g} +- A of platoon {pid} within [0, "
                              f"vehicle.max_speed_mps = {v.max_speed_mps:g}] m/s, got A = "
                              f"{sin.amplitude_mps:g}")
    peak = 2 * math.pi * sin.frequency_hz * sin.amplitude_mps
    if peak > min(v.a_max_mps2, -v.a_min_mps2) + 1e-9:
        raise ConfigError(source, "leader.sinusoid.amplitude_mps", f"expected a peak "
                          f"acceleration 2 pi f A within the vehicle limits ({v.a_min_mps2:g}, "
                          f"{v.a_max_mps2:g} m/s^2), got {peak:.3g} m/s^2")
