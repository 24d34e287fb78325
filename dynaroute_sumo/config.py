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
import tomllib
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


def _field(default: Any = dataclasses.MISSING, *, doc: str, check: str | None = None, **kw):
    """A dataclass field carrying its documentation (with units) and a value check."""
    meta = {"doc": doc, "check": check}
    if default is dataclasses.MISSING and "default_factory" not in kw:
        return field(metadata=meta, **kw)
    return field(default=default, metadata=meta, **kw)


@dataclass(frozen=True, kw_only=True)
class SimulationConfig:
    step_s: float = _field(0.1, doc="control and SUMO step length [s]", check="positive")
    duration_s: float = _field(30.0, doc="simulated time K [s]", check="positive")
    seed: int = _field(0, doc="seed for SUMO and every random draw of ours", check="nonnegative")


@dataclass(frozen=True, kw_only=True)
class NetworkConfig:
    nodes: str = _field(doc="SUMO plain node file (.nod.xml), relative to the scenario folder")
    edges: str = _field(doc="SUMO plain edge file (.edg.xml), relative to the scenario folder")
    connections: str = _field("", doc="optional plain connection file (.con.xml)")
    route: tuple[str, ...] = _field(doc="edge ids every platoon vehicle drives, in order")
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


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    length_m: float = _field(5.0, doc="vehicle length l^w [m]", check="positive")
    width_m: float = _field(1.8, doc="vehicle width [m]", check="positive")
    min_gap_m: float = _field(
        1.0, doc="SUMO minGap; with the mingap factor it sets the collision threshold [m]",
        check="nonnegative",
    )
    max_speed_mps: float = _field(40.0, doc="v_max [m/s]", check="positive")
    a_min_mps2: float = _field(-2.5, doc="a_min, strongest braking [m/s^2]", check="negative")
    a_max_mps2: float = _field(2.5, doc="a_max [m/s^2]", check="positive")
    actuator_lag_s: float = _field(
        0.5, doc="first-order powertrain lag from commanded to actual acceleration; "
        "0 = none [s]", check="nonnegative",
    )


LEADER_MODES = ("profile", "stochastic", "traffic")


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
class LeaderConfig:
    profile: tuple[tuple[float, float, float], ...] = _field(
        (), doc="leader acceleration profile: rows [t_start s, t_end s, accel m/s^2]; "
        "0 outside every row"
    )
    mode: str = _field("profile", doc="profile (the prearranged profile, broadcast "
                       "controller.dmpc.leader_plan_steps ahead), stochastic (profile + "
                       "Ornstein-Uhlenbeck acceleration) or traffic (SUMO car-following "
                       "behind background traffic); the last two broadcast their own "
                       "prediction over the horizon T only")
    stochastic: StochasticLeaderConfig = _field(default_factory=StochasticLeaderConfig,
                                                doc="mode = stochastic")
    traffic: TrafficLeaderConfig = _field(default_factory=TrafficLeaderConfig,
                                          doc="mode = traffic")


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


@dataclass(frozen=True, kw_only=True)
class PlatoonConfig:
    lane: int = _field(doc="lane index at the start (0 = rightmost)", check="nonnegative")
    leader_position_m: float = _field(
        doc="leader's front bumper at t = 0, along the route [m]", check="positive"
    )
    n_followers: int = _field(3, doc="followers behind the leader", check="nonnegative")
    spacing_m: float = _field(
        10.0, doc="desired bumper-to-bumper spacing d_i [m]", check="positive"
    )
    initial_speed_mps: float = _field(20.0, doc="speed of every member at t = 0 [m/s]",
                                      check="nonnegative")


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

    horizon_steps: int = _field(20, doc="prediction horizon T [steps]", check="positive")
    leader_plan_steps: int = _field(
        50, doc="how far ahead a leader's broadcast plan reaches (>= T); a follower that "
        "misses its beacons for a while still knows the leader's profile [steps]",
        check="positive")
    r_weight: float = _field(1.0, doc="R: weight of u^2 [1/(m/s^2)^2]", check="nonnegative")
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
                              check="unit")
    terminal_speed_margin_mps: float = _field(
        0.5, doc="terminal condition: v_i(T) <= v_pred(T) + this [m/s]", check="nonnegative")
    topology: str = _field("predecessor-leader", doc="whose trajectories a follower "
                           "tracks: predecessor-leader, predecessor, two-predecessors")
    eps: float = _field(1e-5, doc="OSQP absolute and relative tolerance [-]",
                        check="positive")
    max_iter: int = _field(4000, doc="OSQP iteration limit [-]", check="positive")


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
    name: str = _field("cacc", doc="follower controller (see `dynaroute run --help`)")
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
        "'perfect' (every message within range arrives)")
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
        "18, 24 or 27; 6 as 802.11p's control channel and the ns-3 reference) [Mbit/s]")
    backend: str = _field(
        "abstract", doc="who carries the control beacons: 'abstract' (loss_model's rule) or "
        "'ns3' (an ns-3 802.11p network in the loop, comm/ns3_backend.py; needs the optional "
        "ns3 extra, GPL-2.0-only; data stays on the abstract network)")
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


ROUTERS = ("dynaroute", "erp", "dmpc_routing", "gpsr")
PATH_FACTORS = ("staying_time", "node_weight", "direction_ratio", "velocity_variance",
                "success_probability")
ARRIVALS = ("poisson", "periodic")


@dataclass(frozen=True, kw_only=True)
class DataConfig:
    """Data flows from vehicles to RSUs and the slotted packet network (section 4.3)."""

    enabled: bool = _field(False, doc="data flows on; off, only control beacons use the channel")
    router: str = _field("dynaroute", doc="next-hop choice: dynaroute, erp, dmpc_routing, "
                         "gpsr")
    sources: str = _field("platoon", doc="who sends data: platoon (the platoon vehicles) or "
                          "all (background traffic too)")
    arrival: str = _field("poisson", doc="packet generation: poisson (rate load_pps) or "
                          "periodic (every interval_s)")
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
        "velocity_variance, success_probability")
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

    scheme: str = _field("none", doc="none, joint, sequential, route-only, control-only")
    max_packets: int = _field(8, doc="head-of-line packets optimised per step [-]",
                              check="positive")
    candidates: int = _field(3, doc="candidate paths per packet [-]", check="positive")
    generations: int = _field(1, doc="NSGA-II generations per step (population carried "
                              "over; make bench shows 1 x 20 executes the same Y as 4 x 40) "
                              "[-]", check="positive")
    population: int = _field(20, doc="NSGA-II population [-]", check="positive")
    period_steps: int = _field(1, doc="re-optimise every this many steps [-]",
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
        values[name] = value
    return cls(**values)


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
    validate(config, source)
    return config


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


def validate(config: ScenarioConfig, source: str) -> None:
    """Cross-field checks the per-field checks cannot make."""
    _check_names_and_limits(config, source)
    sim = config.simulation
    steps = sim.duration_s / sim.step_s
    if abs(steps - round(steps)) > 1e-6:
        raise ConfigError(source, "simulation.duration_s",
                          f"expected a multiple of simulation.step_s = {sim.step_s}")
    if not config.network.route:
        raise ConfigError(source, "network.route", "expected at least one edge id")
    for name in ("nodes", "edges", "connections"):
        rel = getattr(config.network, name)
        if rel and not (Path(config.directory) / rel).is_file():
            raise ConfigError(source, f"network.{name}", f"file {rel!r} not found in "
                              f"{config.directory}")
    for i, (t0, t1, _) in enumerate(config.leader.profile):
        if not 0 <= t0 < t1:
            raise ConfigError(source, f"leader.profile[{i}]",
                              f"expected 0 <= t_start < t_end, got [{t0}, {t1}]")
    for pid, platoon in config.platoons.items():
        if platoon.lane >= config.network.lanes:
            raise ConfigError(source, f"platoons.{pid}.lane",
                              f"expected a lane index below network.lanes = "
                              f"{config.network.lanes}, got {platoon.lane}")
    if config.controller.dmpc.topology not in TOPOLOGIES:
        raise ConfigError(source, "controller.dmpc.topology", f"expected one of "
                          f"{', '.join(TOPOLOGIES)}, got {config.controller.dmpc.topology!r}")
    if config.controller.dmpc.leader_plan_steps < config.controller.dmpc.horizon_steps:
        raise ConfigError(source, "controller.dmpc.leader_plan_steps",
                          "expected at least controller.dmpc.horizon_steps")
    if config.safety.predecessor_max_brake_mps2 < -config.vehicle.a_min_mps2 - 1e-9:
        raise ConfigError(source, "safety.predecessor_max_brake_mps2", "expected at least "
                          f"-vehicle.a_min_mps2 = {-config.vehicle.a_min_mps2} (a predecessor "
                          f"can brake as hard as any vehicle), got "
                          f"{config.safety.predecessor_max_brake_mps2}")
    if config.controller.dmpc.cbf_alpha <= 0:
        raise ConfigError(source, "controller.dmpc.cbf_alpha", "expected a number in (0, 1]")
    for key, allowed in (("router", ROUTERS), ("arrival", ARRIVALS),
                         ("sources", ("platoon", "all"))):
        if getattr(config.data, key) not in allowed:
            raise ConfigError(source, f"data.{key}", f"expected one of {', '.join(allowed)}, "
                              f"got {getattr(config.data, key)!r}")
    unknown = set(config.data.path_factors) - set(PATH_FACTORS)
    if unknown:
        raise ConfigError(source, "data.path_factors", f"expected names among "
                          f"{', '.join(PATH_FACTORS)}, got {sorted(unknown)}")
    if config.data.destination_rsu >= len(config.rsu.positions_m):
        raise ConfigError(source, "data.destination_rsu", f"expected -1 or an index below the "
                          f"{len(config.rsu.positions_m)} RSUs of rsu.positions_m")
    if config.joint.scheme not in SCHEME_NAMES:
        raise ConfigError(source, "joint.scheme", f"expected one of {', '.join(SCHEME_NAMES)}, "
                          f"got {config.joint.scheme!r}")
    if config.joint.scheme == "joint" and config.controller.name != "dmpc":
        raise ConfigError(source, "controller.name", "the joint scheme needs the dmpc "
                          f"controller (its cost is objective 2), got {config.controller.name!r}")
    if config.channel.loss_model not in LOSS_MODELS:
        raise ConfigError(source, "channel.loss_model", f"expected one of "
                          f"{', '.join(LOSS_MODELS)}, got {config.channel.loss_model!r}")
    if config.channel.backend not in ("abstract", "ns3"):
        raise ConfigError(source, "channel.backend", "expected 'abstract' or 'ns3', got "
                          f"{config.channel.backend!r}")
    if config.channel.backend == "ns3" and importlib.util.find_spec("ns") is None:
        raise ConfigError(source, "channel.backend", "'ns3' needs the optional ns3 package "
                          "(GPL-2.0-only, not bundled): pip install -e '.[ns3]'")
    rates = (3.0, 4.5, 6.0, 9.0, 12.0, 18.0, 24.0, 27.0)
    if config.channel.beacon_rate_mbps not in rates:
        raise ConfigError(source, "channel.beacon_rate_mbps", "expected an 802.11p rate among "
                          f"{', '.join(f'{r:g}' for r in rates)}, got "
                          f"{config.channel.beacon_rate_mbps!r}")
    _validate_leader(config, source)
    merge = config.merge
    if merge.merging_platoon:
        for key in ("merging_platoon", "target_platoon"):
            if getattr(merge, key) not in config.platoons:
                raise ConfigError(source, f"merge.{key}", "expected one of the platoon ids "
                                  f"{sorted(config.platoons)}, got {getattr(merge, key)!r}")
        if merge.merging_platoon == merge.target_platoon:
            raise ConfigError(source, "merge.target_platoon",
                              "expected a platoon other than merge.merging_platoon")


def _validate_leader(config: ScenarioConfig, source: str) -> None:
    """Leader modes (issue 14): a known mode, braking within the vehicle's limits."""
    mode = config.leader.mode
    if mode not in LEADER_MODES:
        raise ConfigError(source, "leader.mode", f"expected one of {', '.join(LEADER_MODES)}, "
                          f"got {mode!r}")
    if config.leader.traffic.brake_mps2 > -config.vehicle.a_min_mps2 + 1e-9:
        raise ConfigError(source, "leader.traffic.brake_mps2", "expected at most "
                          f"-vehicle.a_min_mps2 = {-config.vehicle.a_min_mps2}")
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


def _route_edge_lengths(config: ScenarioConfig) -> dict[str, float]:
    """Length [m] of every edge of the plain edge file (``length`` or node to node)."""
    folder = Path(config.directory)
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
    if not (folder / config.network.nodes).is_file() or \
            not (folder / config.network.edges).is_file():
        return  # validate() names the missing file
    lengths = _route_edge_lengths(config)
    for i, edge in enumerate(config.network.route):
        if edge not in lengths:
            raise ConfigError(source, f"network.route[{i}]", f"expected an edge id of "
                              f"{config.network.edges} ({', '.join(sorted(lengths))}), got "
                              f"{edge!r}")
    _check_road_capacity(config, source, lengths[config.network.route[0]])


def _check_road_capacity(config: ScenarioConfig, source: str, first_edge_m: float) -> None:
    """Every vehicle inserted at t = 0 must fit on the route's first edge.

    SUMO's departPos is along the first edge; a vehicle placed beyond either
    end would be dropped or refused, changing the scenario without a word.
    """
    length = config.vehicle.length_m
    fronts, rears = [], []
    for pid, p in config.platoons.items():
        rear = p.leader_position_m - p.n_followers * (length + p.spacing_m) - length
        if p.leader_position_m > first_edge_m or rear < 0:
            raise ConfigError(source, f"platoons.{pid}.leader_position_m", f"expected the "
                              f"platoon to fit on edge {config.network.route[0]!r} "
                              f"([0, {first_edge_m:g}] m), got front {p.leader_position_m:g} m "
                              f"and rear {rear:g} m")
        fronts.append(p.leader_position_m)
        rears.append(rear)
    tr = config.traffic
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

    return plain(config)
