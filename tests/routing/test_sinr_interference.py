"""The packet network's per-slot SINR rule against eq. 11 written out by hand: which
transmissions interfere in which slot, summed in milliwatts at the receiver, each slot
valued by eq. 17's Rayleigh law at the MCS the sender picked on the quiet link."""

import numpy as np
import pytest

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.routing import metrics as m
from dynaroute_sumo.routing.network import PacketNetwork

C = 2  # channels: an access code is slot * C + channel

# five vehicles on a line and the RSU (node 5) of the scenario below
POS = np.array([[0.0, 0.0], [60.0, 0.0], [130.0, 0.0], [250.0, 0.0], [330.0, 0.0],
                [400.0, 15.0]])
NV = 5


@pytest.fixture
def network(straight_road):
    config = load_scenario(straight_road, extra={
        "data": {"enabled": True}, "rsu": {"positions_m": [[400.0, 15.0]]},
        "channel": {"loss_model": "sinr", "channels": C}})
    return PacketNetwork(config, ("s0", "s1", "s2"), 0)


def _power_mw(c, sender: int, receiver: int) -> float:
    """Eq. 11's signal term P_TX + G - PL at sqrt(d^2 + L_0^2), in mW: the RSU's gain and
    L_V2I,0 when either end is the RSU."""
    v2i = sender >= NV or receiver >= NV
    d = float(np.hypot(*(POS[sender] - POS[receiver])))
    gain = c.rsu_antenna_gain_dbi if v2i else 0.0
    dbm = c.tx_power_dbm + gain - float(ch.path_loss_db(
        np.hypot(d, c.l0_v2i_m if v2i else c.l0_v2v_m), c.carrier_hz, c.eta_los_db,
        c.min_distance_m))
    return 10.0 ** (dbm / 10.0)


def _by_hand(network, sender, receiver, channel, bits, k, slot, beacons, active) -> float:
    """P of one attempt: the product over its slots inside the step of
    exp(-max(10^((theta_m - SINR)/10), 10^((S_m - S)/10))), SINR = S / (N + I) with I the
    received power of every other data sender and beacon on the attempt's slot and
    channel, m the MCS of the interference-free link."""
    c = network.channel
    v2i = sender >= NV or receiver >= NV
    d = float(np.hypot(*(POS[sender] - POS[receiver])))
    mcs = int(ch.best_mcs(m.link_sinr_db(d, v2i, c), bits, c.slot_s, network.noise_dbm,
                          c.implementation_margin_db))
    noise_mw = 10.0 ** (network.noise_dbm / 10.0)
    signal_mw = _power_mw(c, sender, receiver)
    p = 1.0
    for s in range(slot, min(slot + k, network.slots)):
        code = s * C + channel
        others = {n for n in active.get(code, ()) if n != sender}
        others |= {b for b in range(NV) if beacons[b] == code and b != sender}
        interference = sum(_power_mw(c, n, receiver) for n in others)
        sinr = 10.0 * np.log10(signal_mw / (noise_mw + interference))
        gap = max(ch.MCS_SINR_THRESHOLD_DB[mcs] + c.implementation_margin_db - sinr,
                  ch.MCS_SENSITIVITY_DBM[mcs] - 10.0 * np.log10(signal_mw))
        p *= float(np.exp(-(10.0 ** (gap / 10.0))))
    return p


def test_each_slot_counts_its_own_interferers_data_and_beacons(network):
    """Three slots, three interference sets: slot 3 one data sender, slot 4 two (and one on
    the other channel, which does not count), slot 5 a beacon; on channel 1 only channel 1's
    sender. Each attempt's P is the
    hand formula's; without the beacon or the second sender P rises."""
    beacons = np.array([90 * C, 91 * C, 3 * C + 1, 92 * C, 5 * C])  # 4 beacons in slot 5
    active = {3 * C: [0, 3], 3 * C + 1: [2, 4], 4 * C: [0, 3, 4], 4 * C + 1: [2],
              5 * C: [0]}
    attempts = [(0, 1, 0, 8000, 3),  # 0 -> 1 over slots 3, 4 and 5
                (3, 5, 0, 8000, 2),  # 3 -> the RSU over slots 3 and 4 (V2I)
                (2, 1, 1, 2400, 1)]  # 2 -> 1 on the other channel, 4 beside it
    got = network._sinr_batch(attempts, 3, POS, NV, beacons, active)
    want = [_by_hand(network, i, hop, c, bits, k, 3, beacons, active)
            for i, hop, c, bits, k in attempts]
    assert got == pytest.approx(want, rel=1e-12, abs=0.0)
    assert all(0.0 < p < 1.0 for p in got)
    # each interferer matters: the same attempts with one of them gone succeed more often
    quiet_beacons = beacons.copy()
    quiet_beacons[4] = 93 * C
    (no_beacon,) = network._sinr_batch(attempts[:1], 3, POS, NV, quiet_beacons, active)
    fewer = {**active, 4 * C: [0, 3]}
    (no_second,) = network._sinr_batch(attempts[:1], 3, POS, NV, beacons, fewer)
    assert no_beacon > got[0] and no_second > got[0]
    assert no_beacon == pytest.approx(
        _by_hand(network, 0, 1, 0, 8000, 3, 3, quiet_beacons, active), rel=1e-12, abs=0.0)


def test_only_the_slots_inside_the_step_count_and_a_sending_receiver_fails(network):
    """An attempt starting in the step's last slot is valued on that slot alone (the later
    ones are the next step's); one whose receiver sends data (any channel) or its beacon
    in one of its slots gets None (half-duplex)."""
    last = network.slots - 1
    beacons = np.array([90 * C, 91 * C, 92 * C, 93 * C, last * C])
    active = {last * C: [0]}
    (tail,) = network._sinr_batch([(0, 1, 0, 8000, 3)], last, POS, NV, beacons, active)
    assert tail == pytest.approx(_by_hand(network, 0, 1, 0, 8000, 3, last, beacons, active),
                                 rel=1e-12, abs=0.0)
    assert tail == pytest.approx(_by_hand(network, 0, 1, 0, 8000, 1, last, beacons, active),
                                 rel=1e-12, abs=0.0)
    # receiver 1 sends data on the other channel in the attempt's second slot
    busy = {3 * C: [0], 4 * C + 1: [1]}
    assert network._sinr_batch([(0, 1, 0, 8000, 2)], 3, POS, NV, beacons, busy) == [None]
    assert network._sinr_batch([(0, 1, 0, 8000, 1)], 3, POS, NV, beacons, busy) != [None]
    # receiver 1's beacon falls in the attempt's third slot
    beacons = beacons.copy()  # a new array, as every step gives (the network caches by it)
    beacons[1] = 5 * C + 1
    assert network._sinr_batch([(0, 1, 0, 8000, 3)], 3, POS, NV, beacons, {}) == [None]
