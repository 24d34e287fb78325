"""Mobility-aware link and node metrics of the path value (paper section 4.1).

Vectorised over candidate relays. Staying time (eq. 14, with the 2-D link
expiration time when headings differ) is computed per link by
``linkgraph.staying_time`` / ``linkgraph.link_expiration_time`` and is an
edge attribute of the link graph.
"""

from __future__ import annotations

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.comm.linkgraph import link_expiration_time, staying_time

__all__ = ["direction_ratio", "hop_success", "link_expiration_time", "link_sinr_db",
           "multi_slot_success_probability", "neighbour_relays", "node_weight",
           "nominal_slots", "path_value", "received_power_mw", "relay_reliability",
           "slots_needed", "sinr_hop_success", "staying_time", "vehicle_status", "velocity_std"]


def vehicle_status(queue, q_max: int) -> np.ndarray:
    """vs_i: 1 if vehicle i can take another packet (q_i < q_max), else 0.

    The paper writes q_i <= q_max; a queue holding q_max packets is full
    here, so "can process the request" is read as strictly below.
    """
    return (np.asarray(queue) < q_max).astype(int)


def neighbour_relays(src, dst, status) -> np.ndarray:
    """N_i^path = sum of vs_j over i's neighbours j: how many of them could relay.

    ``src``, ``dst``: the links i -> j (index arrays); ``status``: vs per node.
    """
    status = np.asarray(status, dtype=float)
    return np.bincount(np.asarray(src), weights=status[np.asarray(dst)],
                       minlength=len(status))


def relay_reliability(relayed, received, prior_relayed: float = 1.0,
                      prior_received: float = 2.0) -> np.ndarray:
    """R_r = relayed / received for relay, with a Beta(1, 1) prior.

    (relayed + 1) / (received + 2): a vehicle that has relayed nothing yet
    counts as 0.5, and the prior fades as the vehicle's own record grows.
    """
    return ((np.asarray(relayed, dtype=float) + prior_relayed)
            / (np.asarray(received, dtype=float) + prior_received))


def direction_ratio(p_candidate, p_source, p_destination):
    """d, eq. 15: the fraction of the source's distance to the destination that the hop
    to the candidate removes, 1 - |p_j - p_z| / |p_s - p_z| [-].

    Eq. 15 relates the candidate's distance vector to the destination z to the
    source's. Taken as a plain ratio it would be smaller for a candidate
    nearer z and so lower the path value, which eq. 19 maximises; read as
    the fraction covered, it rewards progress (1 for a hop straight to z,
    0 for none, negative for a step away), and with eq. 18's success
    probability in the product it balances long, lossy hops against short,
    reliable ones.
    """
    pj, ps, pz = (np.atleast_2d(np.asarray(p, dtype=float)) for p in
                  (p_candidate, p_source, p_destination))
    # positions on the last axis; leading axes broadcast (a router values the candidates
    # (r, n, 2) of r sources (r, 1, 2) at once)
    to_z = ps - pz
    source_to_z = np.maximum(np.hypot(to_z[..., 0], to_z[..., 1]), 1e-9)
    to_z = pj - pz
    return 1.0 - np.hypot(to_z[..., 0], to_z[..., 1]) / source_to_z


def velocity_std(speeds, axis: int = -1) -> np.ndarray:
    """sigma_v, eq. 16 with the square restored: sqrt(mean((v - v_bar)^2)) [m/s].

    The means are ``np.mean``'s own operations (``np.add.reduce``, then a division by
    the count) without its Python-level checks: a router calls this per packet on a few
    speeds, where those checks were most of the time."""
    v = np.asarray(speeds, dtype=float)
    n = v.shape[axis]
    mean = np.add.reduce(v, axis=axis, keepdims=True) / n
    return np.sqrt(np.add.reduce(np.square(v - mean), axis=axis) / n)


def slots_needed(size_bits, bits_per_slot: float) -> np.ndarray:
    """K: slots a packet of ``size_bits`` occupies at ``bits_per_slot`` [-]."""
    return np.maximum(1, np.ceil(np.asarray(size_bits, dtype=float) / bits_per_slot)).astype(int)


def multi_slot_success_probability(size_bits, n_contending, distance_m, varpi_lin, l0_m,
                                   bandwidth_hz: float, slot_s: float, bits_per_slot: float):
    """P of eq. 18: eq. 17 for theta = size / K bits in each of the K slots, multiplied."""
    k = slots_needed(size_bits, bits_per_slot)
    per_slot = ch.success_probability(np.asarray(size_bits, dtype=float) / k, n_contending,
                                      bandwidth_hz, slot_s, varpi_lin, distance_m, l0_m)
    return per_slot ** k


def link_sinr_db(distance_m, v2i, channel) -> np.ndarray:
    """Eq. 11 without interference at the 3-D distance sqrt(d^2 + L_0^2) (L_V2I,0 and the
    RSU's antenna gain for V2I links) [dB]; ``channel`` a ChannelConfig."""
    c = channel
    l0 = np.where(v2i, c.l0_v2i_m, c.l0_v2v_m)
    gain = np.where(v2i, c.rsu_antenna_gain_dbi, 0.0)
    loss = ch.path_loss_db(np.hypot(distance_m, l0), c.carrier_hz, c.eta_los_db,
                           c.min_distance_m)
    return ch.sinr_db(c.tx_power_dbm + gain, loss,
                      ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db))


def nominal_slots(size_bits, channel, data) -> np.ndarray:
    """K a packet is planned with before its link is known: at the beacons' 802.11p rate
    under ``loss_model = "sinr"``, else at ``data.bits_per_slot`` (eq. 17's theta) [-]."""
    if channel.loss_model == "sinr":
        return ch.mcs_slots(size_bits, channel.beacon_rate_mbps * 1e6, channel.slot_s)
    return slots_needed(size_bits, data.bits_per_slot)


def hop_success(size_bits, distance_m, v2i, n_contending, channel, data, varpi_v2v: float,
                varpi_v2i: float) -> tuple[np.ndarray, np.ndarray]:
    """(P of eq. 18, K) of one hop as a router values it [-].

    ``loss_model = "sinr"``: the sender's MCS (``channel.best_mcs`` on the link's
    interference-free SINR) sets the rate, so K and the per-slot threshold, and P is
    the Rayleigh success at that MCS over the K slots; the interference of the slot is
    unknown ahead of it, so ``n_contending`` does not enter. Otherwise eq. 17-18 with
    theta = size / K at ``data.bits_per_slot`` and N = ``n_contending``.
    """
    if channel.loss_model == "sinr":
        noise = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
        return ch.sinr_rule_success(size_bits, link_sinr_db(distance_m, v2i, channel),
                                    channel.slot_s, noise, channel.implementation_margin_db)
    varpi = np.where(v2i, varpi_v2i, varpi_v2v)
    l0 = np.where(v2i, channel.l0_v2i_m, channel.l0_v2v_m)
    return (multi_slot_success_probability(size_bits, n_contending, distance_m, varpi, l0,
                                           channel.bandwidth_hz, channel.slot_s,
                                           data.bits_per_slot),
            slots_needed(size_bits, data.bits_per_slot))


def received_power_mw(distance_m, v2i, channel) -> np.ndarray:
    """Mean power a sender's transmission arrives with at a receiver ``distance_m`` away,
    eq. 10 at the 3-D distance (RSU gain and L_V2I,0 when ``v2i``) [mW]: an interferer's
    contribution to eq. 11's I (inf: 0)."""
    c = channel
    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    return ch.dbm_to_mw(link_sinr_db(np.asarray(distance_m, dtype=float), v2i, c) + noise)


def sinr_hop_success(size_bits, distance_m, v2i, channel, interference_mw=None, blocked=None,
                     mcs=None) -> tuple[np.ndarray, np.ndarray]:
    """(P, K) of a hop under the SINR rule with the slot's transmissions known: the
    packet network's rule (``PacketNetwork._sinr_success``) over arrays.

    The sender's MCS comes from the link's interference-free SINR (``channel.best_mcs``:
    interference is not known to it) unless ``mcs`` fixes it (beacons: the beacon rate),
    and with it K; slot s of the K succeeds with the Rayleigh law at that MCS
    (``channel.mcs_success``) on eq. 11's SINR with ``interference_mw`` (..., S) [mW]
    (:func:`received_power_mw` summed over the slot's other senders on the channel), and
    fails where ``blocked`` (..., S) (the receiver sends in it: half-duplex). Slots past
    the S given are interference-free. Without ``interference_mw`` and ``mcs`` this is
    :func:`hop_success` under ``loss_model = "sinr"``.

    Every MCS's interference-free per-slot law is worked out once, for the sender's choice
    and the slots past the S given, and not at all at a fixed ``mcs`` whose K slots are all
    among the S (their factor would be x ** 0 = 1): the joint optimiser's beacons.
    """
    c = channel
    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    sinr0 = link_sinr_db(distance_m, v2i, c)
    success = None  # every MCS's interference-free per-slot law, when needed
    if mcs is None:
        success, mcs = ch.mcs_choice(sinr0, size_bits, c.slot_s, noise,
                                     c.implementation_margin_db)
    k = ch.chosen_slots(mcs, size_bits, c.slot_s)  # one K at one MCS
    if interference_mw is None:
        per, n_slots = None, 0
    else:
        signal = np.asarray(sinr0)[..., None] + noise  # the mean received power [dBm]
        sinr = ch.sinr_db(signal, 0.0, noise, np.asarray(interference_mw, dtype=float))
        # mcs_success at the chosen MCS only (the per-slot law of every MCS is not needed)
        mcs_ = np.asarray(mcs)[..., None]
        per = ch.fading_success(sinr, ch.MCS_SINR_THRESHOLD_DB[mcs_]
                                + c.implementation_margin_db, signal,
                                ch.MCS_SENSITIVITY_DBM[mcs_])
        if blocked is not None:
            per = np.where(blocked, 0.0, per)
        n_slots = per.shape[-1]
    clear = None  # the interference-free slots' factor
    beyond_any = np.any(k > n_slots)
    k = np.broadcast_to(k, np.shape(sinr0))
    if beyond_any:
        if success is None:
            success = ch.mcs_success(sinr0, noise, c.implementation_margin_db)
        at = np.broadcast_to(mcs, np.shape(sinr0))
        # an array exponent (numpy's x ** scalar 2 is x * x: other bits than pow)
        clear = ch.chosen_per_slot(success, at) ** np.maximum(k - n_slots, 0)
    if per is None:
        return clear, k
    if n_slots == 1:  # K >= 1: the one slot given counts
        p = per[..., 0]
    else:
        p = np.prod(np.where(np.arange(n_slots) < k[..., None], per, 1.0), axis=-1)
    return (p if clear is None else p * clear), k


def node_weight(status, n_path, reliability, kappa1: float, kappa2: float, kappa3: float):
    """w_i, eq. 20: kappa1 vs + kappa2 N^path + kappa3 R_r if i can transmit, else 1."""
    status = np.asarray(status)
    return np.where(status > 0, kappa1 * status + kappa2 * np.asarray(n_path)
                    + kappa3 * np.asarray(reliability), 1.0)


def path_value(staying_s, weight, direction, sigma_v, success, sigma_floor: float = 0.1):
    """Delta_path, eq. 19: sd * w * d / sigma_v * P.

    ``sigma_floor`` [m/s] keeps a path of equal speeds (sigma_v = 0, the most
    stable case) finite instead of dividing by zero.
    """
    return (np.asarray(staying_s) * np.asarray(weight) * np.asarray(direction)
            / np.maximum(np.asarray(sigma_v), sigma_floor) * np.asarray(success))
