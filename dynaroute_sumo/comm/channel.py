"""The paper's communication model (section 3.4), vectorised over links.

Every function takes numpy arrays (or scalars) over links and returns arrays.
Powers are in dBm, gains and losses in dB unless a name says ``_mw`` or
``_lin``; distances in metres; bandwidth in Hz; times in seconds.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

SPEED_OF_LIGHT_MPS = 299_792_458.0
THERMAL_NOISE_DBM_PER_HZ = -174.0  # kT at 290 K


def dbm_to_mw(p_dbm):
    return 10.0 ** (np.asarray(p_dbm, dtype=float) / 10.0)


def mw_to_dbm(p_mw):
    return 10.0 * np.log10(np.asarray(p_mw, dtype=float))


def path_loss_db(distance_m, carrier_hz: float, eta_los_db: float, min_distance_m: float = 1.0):
    """LoS path loss, eq. 10: PL = 20 log10(4 pi f_c / c) + 20 log10(d) + eta_LoS [dB].

    ``distance_m`` is the Euclidean (V2V) or ground-projected (V2I) distance.
    Distances below ``min_distance_m`` are raised to it: the far-field formula
    diverges at d -> 0 and two vehicles are never closer than about a metre.
    """
    d = np.maximum(np.asarray(distance_m, dtype=float), min_distance_m)
    return (20.0 * np.log10(4.0 * np.pi * carrier_hz / SPEED_OF_LIGHT_MPS)
            + 20.0 * np.log10(d) + eta_los_db)


def received_power_dbm(tx_power_dbm, distance_m, l0_m, carrier_hz: float, eta_los_db: float,
                       min_distance_m: float = 1.0, antenna_gain_db=0.0):
    """Mean received power P_TX + G - PL (eq. 11's signal term, eq. 10's loss) at the 3-D
    distance sqrt(d^2 + L_0^2) [dBm]: ``distance_m`` the ground distance, ``l0_m`` L_0 (the
    antenna-height difference), ``antenna_gain_db`` G (the RSU's, on a link with an RSU)."""
    gain = np.asarray(tx_power_dbm, dtype=float) + antenna_gain_db
    return gain - path_loss_db(np.hypot(distance_m, l0_m), carrier_hz, eta_los_db,
                               min_distance_m)


def noise_power_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    """Receiver noise N_noise = -174 dBm/Hz + 10 log10(B) + NF [dBm]."""
    return THERMAL_NOISE_DBM_PER_HZ + 10.0 * np.log10(bandwidth_hz) + noise_figure_db


def sinr_db(tx_power_dbm, path_loss, noise_dbm, interference_mw=0.0):
    """SINR, eq. 11, with interference: P_TX - PL - 10 log10(N + I) [dB].

    ``interference_mw`` is the summed received power of concurrent same-channel
    transmitters [mW]; with none it is the printed form P_TX - PL - N_noise.
    """
    floor_mw = dbm_to_mw(noise_dbm) + np.asarray(interference_mw, dtype=float)
    return np.asarray(tx_power_dbm, dtype=float) - path_loss - mw_to_dbm(floor_mw)


def shannon_rate_bps(bandwidth_hz, sinr):
    """Shannon rate, eq. 12: R = B log2(1 + 10^(SINR/10)) [bit/s]; ``sinr`` in dB."""
    return np.asarray(bandwidth_hz, dtype=float) * np.log2(1.0 + 10.0 ** (np.asarray(sinr) / 10))


def varpi_linear(varpi_dbm: float, tx_power_dbm: float, carrier_hz: float,
                 eta_los_db: float, antenna_gain_db: float = 0.0) -> float:
    """The normalised power parameter varpi of eq. 17 as a linear number [m^2].

    Eq. 17, exp(-(2^(theta N / (B tau)) - 1) L^2 / varpi), is the success
    probability of a Rayleigh-faded link whose mean SNR falls as 1 / L^2:
    P(|h|^2 SNR(L) >= gamma) = exp(-gamma / SNR(L)), gamma = 2^(rate / B) - 1.
    So varpi / L^2 is the mean SNR at distance L, against the power varpi_dBm.
    The paper's varpi = -96 dBm is the noise floor that normalises the received
    power (-174 dBm/Hz + 70 dB for 10 MHz + an 8 dB noise figure = -96 dBm); the
    received power comes from eq. 10's path loss with exponent 2:

        varpi = P_TX G (c / (4 pi f_c))^2 10^(-eta_LoS / 10) / 10^(varpi_dBm / 10)

    with P_TX in mW and G the receiver's antenna gain. Then
    varpi / L^2 = 10^((P_TX + G - PL(L) - varpi_dBm) / 10): eq. 11's link budget
    offset by varpi_dBm - N_noise. With L the 3-D distance (L_0 the antenna-height
    difference) the two fall alike with distance; the default varpi (-72 dBm,
    fitted to ns-3's 802.11p) sits 24 dB above the noise floor, a margin for what
    eq. 17's Shannon-type threshold leaves out of a real 6 Mbit/s receiver
    (preamble detection, modulation and coding).
    """
    budget_db = (tx_power_dbm + antenna_gain_db - varpi_dbm - eta_los_db
                 - 20.0 * np.log10(4.0 * np.pi * carrier_hz / SPEED_OF_LIGHT_MPS))
    return float(10.0 ** (budget_db / 10.0))


def success_probability(theta_bits, n_contending, bandwidth_hz: float, slot_s: float,
                        varpi_lin, distance_m, l0_m):
    """Per-slot success probability, eq. 17 [-].

    prob = exp(-(2^(theta N / (B tau_l)) - 1) / varpi * L^2), L = sqrt(d^2 + L_0^2).
    ``theta_bits``: data sent in the slot [bit]; ``n_contending``: N, vehicles
    contending for the channel in the slot (>= 1); ``varpi_lin`` from
    :func:`varpi_linear` [m^2]; ``l0_m``: L_0, the vertical offset (50 m V2V,
    200 m V2I in the paper) [m].
    """
    theta = np.asarray(theta_bits, dtype=float)
    n = np.asarray(n_contending, dtype=float)
    gamma = np.exp2(theta * n / (bandwidth_hz * slot_s)) - 1.0
    l_squared = np.asarray(distance_m, dtype=float) ** 2 + np.asarray(l0_m, dtype=float) ** 2
    return np.exp(-gamma / np.asarray(varpi_lin, dtype=float) * l_squared)


def multi_slot_success(per_slot, axis: int = -1):
    """Success over the K slots a packet needs, eq. 18: the product of eq. 17 [-]."""
    return np.prod(np.asarray(per_slot, dtype=float), axis=axis)


# ---------------------------------------------------------------------------
# The SINR reception rule: 802.11p's rates and thresholds, eq. 17's fading

# IEEE 802.11 OFDM PHY at 10 MHz channel spacing (802.11p): the eight data rates and
# the receiver minimum input sensitivity of IEEE Std 802.11-2016, Table 17-18 (10 MHz
# column: a PER of at most 10% for 1000-byte PSDUs) [bit/s], [dBm].
MCS_RATES_BPS = np.array([3.0, 4.5, 6.0, 9.0, 12.0, 18.0, 24.0, 27.0]) * 1e6
MCS_SENSITIVITY_DBM = np.array([-85.0, -84.0, -82.0, -80.0, -77.0, -73.0, -69.0, -68.0])
# The standard derives those sensitivities for a 10 dB noise figure and a 5 dB
# implementation margin: the SINR an ideal receiver needs is the sensitivity over that
# noise floor (-174 dBm/Hz + 10 log10(10 MHz) + 10 dB = -94 dBm) less the margin: 4, 5,
# 7, 9, 12, 16, 20, 21 dB for 3 ... 27 Mbit/s. A receiver's own margin
# (``channel.implementation_margin_db``, 5 dB as the standard) is added to them [dB].
STANDARD_IMPLEMENTATION_MARGIN_DB = 5.0
MCS_SINR_THRESHOLD_DB = (MCS_SENSITIVITY_DBM - (THERMAL_NOISE_DBM_PER_HZ + 70.0 + 10.0)
                         - STANDARD_IMPLEMENTATION_MARGIN_DB)


def mcs_index(rate_bps) -> np.ndarray:
    """Index of each rate in :data:`MCS_RATES_BPS` (ValueError for a rate not in it)."""
    rate = np.atleast_1d(np.asarray(rate_bps, dtype=float))
    k = np.searchsorted(MCS_RATES_BPS, rate)
    k = np.minimum(k, len(MCS_RATES_BPS) - 1)
    if not np.allclose(MCS_RATES_BPS[k], rate):
        raise ValueError(f"rates {rate.tolist()} not all among 802.11p's "
                         f"{(MCS_RATES_BPS / 1e6).tolist()} Mbit/s")
    return k if np.ndim(rate_bps) else k[0]


def fading_success(sinr, threshold_db, signal_dbm=None, sensitivity_dbm=None):
    """P(|h|^2 SINR >= threshold and |h|^2 S >= sensitivity) under Rayleigh fading,
    |h|^2 ~ Exp(1): eq. 17's law [-].

    exp(-max(10^((threshold - SINR) / 10), 10^((sensitivity - S) / 10))), all in dB or
    dBm; without ``signal_dbm`` (the mean received power S) only the SINR condition.
    Eq. 17 is the SINR condition with the Shannon threshold 2^(theta N / (B tau)) - 1
    and the mean SNR varpi / L^2; the SINR rule uses eq. 11's SINR (interference
    included), an 802.11p MCS threshold and that MCS's receiver sensitivity.
    """
    gap = np.asarray(threshold_db, dtype=float) - np.asarray(sinr, dtype=float)
    if signal_dbm is not None:
        gap = np.maximum(gap, np.asarray(sensitivity_dbm, dtype=float)
                         - np.asarray(signal_dbm, dtype=float))
    return np.exp(-(10.0 ** (gap / 10.0)))


def slot_success(signal_dbm: float, interference_mw: float, noise_mw: float,
                 threshold_db: float, sensitivity_dbm: float) -> float:
    """:func:`fading_success` at :func:`sinr_db`'s SINR (path loss 0: ``signal_dbm`` is
    the received power) of one transmission in one slot, on plain floats: the packet
    network values single slots, where numpy's per-call cost is most of the time. The same
    operations in the same order; Python's float ``**``, ``math.log10`` and ``math.exp``
    call the C library as numpy's float64 loops do on x86-64 without AVX-512, so the
    result is the same bits (``noise_mw`` = ``dbm_to_mw(noise_dbm)``)."""
    sinr = signal_dbm - 0.0 - 10.0 * math.log10(noise_mw + interference_mw)
    gap = threshold_db - sinr
    other = sensitivity_dbm - signal_dbm
    if other > gap:
        gap = other
    return math.exp(-(10.0 ** (gap / 10.0)))


def mcs_slots(size_bits, rate_bps, slot_s: float) -> np.ndarray:
    """K: slots a packet of ``size_bits`` occupies at ``rate_bps`` (the rate sets the
    packet's duration; a slot holds one packet's start) [-]."""
    bits = np.asarray(size_bits, dtype=float)
    per_slot = np.asarray(rate_bps, dtype=float) * slot_s
    return np.maximum(1, np.ceil(bits / per_slot - 1e-9)).astype(int)


def mcs_success(sinr, noise_dbm: float, margin_db: float = STANDARD_IMPLEMENTATION_MARGIN_DB,
                interference_db=0.0):
    """Per-slot success of every MCS (last axis) at SINR ``sinr`` [dB]: the SINR over the
    MCS threshold + ``margin_db`` and the received power S = SINR + noise + interference
    (``interference_db``: 10 log10((N + I) / N)) over its sensitivity [-]."""
    s = np.asarray(sinr, dtype=float)[..., None]
    signal = s + noise_dbm + np.asarray(interference_db, dtype=float)[..., None]
    return fading_success(s, MCS_SINR_THRESHOLD_DB + margin_db, signal, MCS_SENSITIVITY_DBM)


def best_mcs(sinr, size_bits, slot_s: float, noise_dbm: float,
             margin_db: float = STANDARD_IMPLEMENTATION_MARGIN_DB) -> np.ndarray:
    """The MCS a sender picks for a link of interference-free mean SINR ``sinr`` [dB]: the
    index into :data:`MCS_RATES_BPS` of the highest expected goodput, size / (K tau) x P^K,
    with K from :func:`mcs_slots` and P from :func:`mcs_success`. With 1 ms slots the
    rates that fit a packet into the same K tie, and the most robust of them wins.

    An ideal rate adaptation (what Minstrel-type algorithms converge to) on the
    interference-free link budget: interference is not known ahead of the slot.
    """
    return _best_of(mcs_success(sinr, noise_dbm, margin_db), size_bits, slot_s)


@lru_cache(maxsize=64)
def _slots_per_mcs(size_bits: float, slot_s: float) -> np.ndarray:
    """:func:`mcs_slots` of one packet size at every rate (read-only, cached)."""
    k = mcs_slots(np.asarray(size_bits, dtype=float)[..., None], MCS_RATES_BPS, slot_s)
    k.flags.writeable = False
    return k


def _best_of(success, size_bits, slot_s: float) -> np.ndarray:
    """:func:`best_mcs` from the per-slot success of every MCS (last axis)."""
    size = np.asarray(size_bits, dtype=float)[..., None]
    k = (_slots_per_mcs(float(size_bits), slot_s) if np.ndim(size_bits) == 0
         else mcs_slots(size, MCS_RATES_BPS, slot_s))
    goodput = size / (k * slot_s) * success ** k
    return np.argmax(goodput, axis=-1)


def sinr_rule_success(size_bits, sinr, slot_s: float, noise_dbm: float,
                      margin_db: float = STANDARD_IMPLEMENTATION_MARGIN_DB
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(P, K) of a packet under the SINR rule at interference-free mean SINR ``sinr`` [dB]
    with the MCS of :func:`best_mcs`: P = per-slot success^K, one independent fading draw
    per slot (eq. 18's product; at 5.9 GHz and 30 m/s the coherence time is about
    0.7 ms)."""
    success, m = mcs_choice(sinr, size_bits, slot_s, noise_dbm, margin_db)
    return chosen_success(success, m, size_bits, slot_s)


def mcs_choice(sinr, size_bits, slot_s: float, noise_dbm: float,
               margin_db: float = STANDARD_IMPLEMENTATION_MARGIN_DB
               ) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`mcs_success` of every MCS, :func:`best_mcs`) at once, from one array."""
    success = mcs_success(sinr, noise_dbm, margin_db)
    return success, _best_of(success, size_bits, slot_s)


def chosen_slots(m, size_bits, slot_s: float) -> np.ndarray:
    """K, the slots a packet of ``size_bits`` takes at MCS ``m`` (:func:`mcs_slots`; one
    scalar size: from the cached per-MCS table)."""
    return (_slots_per_mcs(float(size_bits), slot_s)[m] if np.ndim(size_bits) == 0
            else mcs_slots(size_bits, MCS_RATES_BPS[m], slot_s))


def chosen_per_slot(success, m) -> np.ndarray:
    """The per-slot success at the chosen MCS ``m`` from every MCS's (``success[..., m]``
    element by element)."""
    return np.take_along_axis(success, np.asarray(m)[..., None], axis=-1)[..., 0]


def chosen_success(success, m, size_bits, slot_s: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sinr_rule_success`'s (P, K) from :func:`mcs_choice`'s (success, MCS m)."""
    k = chosen_slots(m, size_bits, slot_s)
    return chosen_per_slot(success, m) ** k, k


# ---------------------------------------------------------------------------
# Gilbert-Elliott (two-state Markov) packet loss


def gilbert_elliott_stationary_loss(p_gb: float, p_bg: float, loss_good: float,
                                    loss_bad: float) -> float:
    """Long-run loss rate: pi_G loss_good + pi_B loss_bad, pi_B = p_gb / (p_gb + p_bg)."""
    total = p_gb + p_bg
    pi_bad = p_gb / total if total > 0 else 0.0
    return (1.0 - pi_bad) * loss_good + pi_bad * loss_bad


class GilbertElliott:
    """A Gilbert-Elliott loss process per link, all links advanced at once.

    State G (good) or B (bad); each step a good link turns bad with
    probability ``p_gb`` and a bad one turns good with ``p_bg``; a packet is
    then lost with ``loss_good`` or ``loss_bad``. With p_gb + p_bg = 1 the
    state is i.i.d. and the loss Bernoulli. States start from the stationary
    distribution.
    """

    def __init__(self, shape, p_gb: float, p_bg: float, loss_good: float, loss_bad: float,
                 rng: np.random.Generator):
        self.p_gb, self.p_bg = p_gb, p_bg
        self.loss_good, self.loss_bad = loss_good, loss_bad
        self.rng = rng
        total = p_gb + p_bg
        pi_bad = p_gb / total if total > 0 else 0.0
        self.bad = rng.random(shape) < pi_bad

    def step(self) -> np.ndarray:
        """Advance every link one step; return the mask of packets lost this step."""
        u = self.rng.random(self.bad.shape)
        self.bad = np.where(self.bad, u >= self.p_bg, u < self.p_gb)
        loss = np.where(self.bad, self.loss_bad, self.loss_good)
        return self.rng.random(self.bad.shape) < loss

    @property
    def stationary_loss(self) -> float:
        return gilbert_elliott_stationary_loss(self.p_gb, self.p_bg, self.loss_good,
                                               self.loss_bad)
