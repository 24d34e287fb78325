"""Path-value metrics (eqs. 14-20) against hand-computed values."""

import numpy as np
import pytest

from dynaroute_sumo.routing import metrics as m


def test_vehicle_status():
    assert m.vehicle_status(np.array([0, 19, 20, 25]), 20).tolist() == [1, 1, 0, 0]


def test_neighbour_relays_on_a_hand_placed_graph():
    # 0 - 1 - 2, 1 - 3; node 2 is full
    adjacency = np.array([[0, 1, 0, 0], [1, 0, 1, 1], [0, 1, 0, 0], [0, 1, 0, 0]])
    status = np.array([1, 1, 0, 1])
    src, dst = np.nonzero(adjacency)
    assert m.neighbour_relays(src, dst, status).tolist() == [1, 2, 1, 1]


def test_relay_reliability_with_its_prior():
    assert m.relay_reliability(0, 0) == pytest.approx(0.5)  # (0 + 1) / (0 + 2)
    assert m.relay_reliability(8, 10) == pytest.approx(9 / 12)


def test_staying_time_is_eq_14():
    assert m.staying_time(100.0, 161.0, 20.0, 22.0, 100.0) == pytest.approx(30.5)


def test_direction_ratio_by_hand():
    # source 600 m from z; j 450 m from z: the hop covers 1 - 450/600 = 0.25
    assert m.direction_ratio([[150, 0]], [[0, 0]], [[600, 0]]) == pytest.approx([0.25])
    assert m.direction_ratio([[-100, 0]], [[0, 0]], [[600, 0]]) == pytest.approx([-1 / 6])
    assert m.direction_ratio([[600, 0]], [[0, 0]], [[600, 0]]) == pytest.approx([1.0])


def test_velocity_std_by_hand():
    assert m.velocity_std([20.0, 35.0]) == pytest.approx(7.5)
    assert m.velocity_std([[20, 20, 20], [18, 20, 22]]) == pytest.approx([0.0, np.sqrt(8 / 3)])


def test_velocity_std_is_np_means_form_bit_for_bit():
    """velocity_std (np.add.reduce, divided by the count) gives the bits of
    sqrt(np.mean((v - v.mean()) ** 2)) on rows of 1 to 40 speeds (numpy's pairwise
    summation from 8), on 1-D and 2-D arrays and lists, and its type (a numpy float for
    one row)."""
    rng = np.random.default_rng(8)
    for n in range(1, 41):
        v = rng.uniform(0.0, 40.0, (int(rng.integers(1, 70)), n)) * rng.choice([1e-3, 1.0, 1e3])
        for speeds in (v, v[0], v[0].tolist()):
            a = np.asarray(speeds)
            expected = np.sqrt(np.mean((a - a.mean(axis=-1, keepdims=True)) ** 2, axis=-1))
            got = m.velocity_std(speeds)
            assert type(got) is type(expected) and got.tobytes() == expected.tobytes()


def test_slots_and_multi_slot_success_by_hand():
    assert m.slots_needed(8000, 4000) == 2 and m.slots_needed(8001, 4000) == 3
    # theta = 4000 bit per slot: gamma = 2^(4000 / (1e7 * 1e-3)) - 1 = 2^0.4 - 1
    gamma = 2 ** 0.4 - 1
    p = m.multi_slot_success_probability(8000, 1, 150.0, 18460.0, 50.0, 1e7, 1e-3, 4000)
    assert p == pytest.approx(np.exp(-gamma * (150**2 + 50**2) / 18460.0) ** 2)


def test_node_weight_by_hand():
    w = m.node_weight(np.array([1, 0]), np.array([10, 10]), np.array([0.5, 0.5]), 1.0, 0.05,
                      1.0)
    assert w.tolist() == pytest.approx([1 + 0.5 + 0.5, 1.0])


def test_path_value_by_hand():
    assert m.path_value(2.0, 3.0, 0.25, 0.5, 0.8) == pytest.approx(2 * 3 * 0.25 / 0.5 * 0.8)
    # equal speeds: sigma_v = 0 is floored
    assert m.path_value(2.0, 3.0, 0.25, 0.0, 0.8, 1.0) == pytest.approx(1.2)


def test_hop_success_sees_the_rate_under_the_sinr_rule():
    from dynaroute_sumo.config import ChannelConfig, DataConfig

    sinr_channel, data = ChannelConfig(loss_model="sinr"), DataConfig()
    p_near, k_near = m.hop_success(8000, 50.0, False, 5, sinr_channel, data, 1.0, 1.0)
    p_far, k_far = m.hop_success(8000, 2500.0, False, 5, sinr_channel, data, 1.0, 1.0)
    assert k_near == 1 and k_far >= 2 and p_near > 0.95 > 0.01 > p_far
    # the expected contention does not enter the SINR rule's estimate; it does eq. 17's
    assert m.hop_success(8000, 50.0, False, 1, sinr_channel, data, 1.0, 1.0)[0] == p_near
    paper = ChannelConfig(loss_model="paper")
    varpi = 18460.0
    assert m.hop_success(8000, 150.0, False, 1, paper, data, varpi, varpi)[1] == 2
    assert m.hop_success(8000, 150.0, False, 3, paper, data, varpi, varpi)[0] < \
        m.hop_success(8000, 150.0, False, 1, paper, data, varpi, varpi)[0]
    # V2I: the RSU's antenna gain and mast height enter the link's SINR
    assert m.link_sinr_db(100.0, True, sinr_channel) > m.link_sinr_db(100.0, False,
                                                                       sinr_channel)


def test_sinr_hop_success_with_known_interferers_is_the_networks_rule_by_hand():
    from dynaroute_sumo.comm import channel as ch
    from dynaroute_sumo.config import ChannelConfig, DataConfig

    c = ChannelConfig(loss_model="sinr")
    # no interferer: the router's estimate (hop_success), array in, array out
    d = np.array([50.0, 400.0])
    p0, k0 = m.sinr_hop_success(8000, d, False, c)
    hop = m.hop_success(8000, d, False, 1, c, DataConfig(), 1.0, 1.0)
    assert np.allclose(p0, hop[0]) and (k0 == hop[1]).all()
    # one interferer 300 m from the receiver in the hop's slots, by hand
    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    sig = c.tx_power_dbm - ch.path_loss_db(np.hypot(400.0, c.l0_v2v_m), c.carrier_hz,
                                           c.eta_los_db)
    i_dbm = c.tx_power_dbm - ch.path_loss_db(np.hypot(300.0, c.l0_v2v_m), c.carrier_hz,
                                             c.eta_los_db)
    mcs = int(ch.best_mcs(sig - noise, 8000, c.slot_s, noise, c.implementation_margin_db))
    k = int(ch.mcs_slots(8000, ch.MCS_RATES_BPS[mcs], c.slot_s))
    sinr = sig - ch.mw_to_dbm(ch.dbm_to_mw(noise) + ch.dbm_to_mw(i_dbm))
    per = ch.fading_success(sinr, ch.MCS_SINR_THRESHOLD_DB[mcs] + c.implementation_margin_db,
                            sig, ch.MCS_SENSITIVITY_DBM[mcs])
    interferer = np.full(k, m.received_power_mw(300.0, False, c))
    assert interferer[0] == pytest.approx(ch.dbm_to_mw(i_dbm))
    p1, k1 = m.sinr_hop_success(8000, 400.0, False, c, interferer)
    assert k1 == k and p1 == pytest.approx(per ** k) and p1 < p0[1]
    # an interferer in one slot only; the receiver sending in a slot: nothing gets through
    one = interferer * (np.arange(k) == 0)
    assert m.sinr_hop_success(8000, 400.0, False, c, one)[0] == pytest.approx(
        per * p0[1] ** ((k - 1) / k))
    assert m.sinr_hop_success(8000, 400.0, False, c, interferer,
                              np.eye(k, dtype=bool)[0])[0] == 0.0
    assert m.received_power_mw(np.inf, False, c) == 0.0


def _sinr_hop_success_in_full(size_bits, distance_m, v2i, c, interference_mw, blocked, mcs):
    """sinr_hop_success composed plainly from the channel's pieces: every MCS's
    interference-free per-slot law always, the chosen MCS's factor for every slot past
    the S given (x ** 0 = 1 included)."""
    from dynaroute_sumo.comm import channel as ch

    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    sinr0 = m.link_sinr_db(distance_m, v2i, c)
    every = ch.mcs_success(sinr0, noise, c.implementation_margin_db)
    if mcs is None:
        mcs = ch.best_mcs(sinr0, size_bits, c.slot_s, noise, c.implementation_margin_db)
    mcs = np.broadcast_to(mcs, np.shape(sinr0))
    k = ch.mcs_slots(size_bits, ch.MCS_RATES_BPS[mcs], c.slot_s)
    clear = np.take_along_axis(every, mcs[..., None], axis=-1)[..., 0]
    signal = np.asarray(sinr0)[..., None] + noise
    sinr = ch.sinr_db(signal, 0.0, noise, interference_mw)
    per = ch.fading_success(sinr, (ch.MCS_SINR_THRESHOLD_DB[mcs]
                                   + c.implementation_margin_db)[..., None], signal,
                            ch.MCS_SENSITIVITY_DBM[mcs][..., None])
    if blocked is not None:
        per = np.where(blocked, 0.0, per)
    s = per.shape[-1]
    counted = np.where(np.arange(s) < k[..., None], per, 1.0)
    return np.prod(counted, axis=-1) * clear ** np.maximum(k - s, 0), k


@pytest.mark.parametrize("bits", [300, 2400, 8000, 20000])
@pytest.mark.parametrize("mcs", [None, 0, 2, 7])
def test_sinr_hop_success_is_its_full_composition_bit_for_bit(bits, mcs):
    """The shortcuts (every MCS's law once; none of it at a fixed MCS whose K slots are
    all given, as the joint optimiser's beacons) keep the plain composition's bits, over
    S = 1..8 slots, with and without half-duplex blocking, V2V, V2I and mixed links."""
    from dynaroute_sumo.config import ChannelConfig

    c = ChannelConfig(loss_model="sinr")
    rng = np.random.default_rng(bits + (mcs or 0))
    for s in range(1, 9):
        for v2i in (False, True, rng.random((40, 50)) < 0.5):
            d = rng.uniform(5.0, 900.0, (40, 50))
            interference = rng.exponential(1e-9, (40, 50, s)) * (rng.random((40, 50, s)) < 0.6)
            for blocked in (None, rng.random((40, 50, s)) < 0.2):
                p, k = m.sinr_hop_success(bits, d, v2i, c, interference, blocked, mcs=mcs)
                p0, k0 = _sinr_hop_success_in_full(bits, d, v2i, c, interference, blocked, mcs)
                assert p.tobytes() == p0.tobytes() and (k == k0).all()


def test_sinr_hop_success_at_a_fixed_mcs_by_hand():
    """A beacon at a fixed MCS: with its K slots all given, the product of their laws at
    that MCS; with fewer given, the rest at the interference-free law of that MCS."""
    from dynaroute_sumo.comm import channel as ch
    from dynaroute_sumo.config import ChannelConfig

    c = ChannelConfig(loss_model="sinr")
    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    sig = m.link_sinr_db(300.0, False, c) + noise
    thr = ch.MCS_SINR_THRESHOLD_DB[2] + c.implementation_margin_db
    i_mw = m.received_power_mw(250.0, False, c)
    hit = ch.fading_success(sig - ch.mw_to_dbm(ch.dbm_to_mw(noise) + i_mw), thr, sig,
                            ch.MCS_SENSITIVITY_DBM[2])
    clear = ch.fading_success(sig - noise, thr, sig, ch.MCS_SENSITIVITY_DBM[2])
    assert hit < clear
    k_one = int(ch.mcs_slots(2400, ch.MCS_RATES_BPS[2], c.slot_s))
    assert k_one == 1
    p, k = m.sinr_hop_success(2400, 300.0, False, c, np.array([i_mw]), mcs=2)
    assert k == 1 and p == pytest.approx(hit)
    assert m.sinr_hop_success(2400, 300.0, False, c, np.array([i_mw]), np.array([True]),
                              mcs=2)[0] == 0.0
    # 18000 bits at MCS 2 (6 Mbit/s, 6000 bits a 1 ms slot) take 3 slots; one given, two clear
    p, k = m.sinr_hop_success(18000, 300.0, False, c, np.array([i_mw]), mcs=2)
    assert k == 3 and p == pytest.approx(hit * clear ** 2)
