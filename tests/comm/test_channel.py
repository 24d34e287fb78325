"""The communication model against hand-computed values, and its laws."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dynaroute_sumo.comm import channel as ch

FSPL_1M_5_9GHZ = 47.8648  # 20 log10(4 pi 5.9e9 / 299792458) = 20 log10(247.31)


def test_path_loss_by_hand():
    # eq. 10 at 100 m, eta = 3 dB: 47.86 + 40 + 3
    assert ch.path_loss_db(100.0, 5.9e9, 3.0) == pytest.approx(FSPL_1M_5_9GHZ + 43.0, abs=1e-3)
    assert ch.path_loss_db([1.0, 10.0], 5.9e9, 0.0) == pytest.approx(
        [FSPL_1M_5_9GHZ, FSPL_1M_5_9GHZ + 20.0], abs=1e-3)


def test_path_loss_guards_zero_distance():
    assert ch.path_loss_db(0.0, 5.9e9, 0.0, min_distance_m=1.0) == pytest.approx(
        FSPL_1M_5_9GHZ, abs=1e-3)
    assert np.isfinite(ch.path_loss_db(0.0, 5.9e9, 0.0))


def test_noise_power_by_hand():
    # -174 dBm/Hz + 70 dB (10 MHz) + 8 dB = -96 dBm: the paper's varpi
    assert ch.noise_power_dbm(10e6, 8.0) == pytest.approx(-96.0)


def test_sinr_by_hand():
    assert ch.sinr_db(20.0, 90.0, -95.0) == pytest.approx(25.0)
    # interference equal to the noise doubles the floor: -3.01 dB
    assert ch.sinr_db(20.0, 90.0, -95.0, 10 ** (-9.5)) == pytest.approx(25.0 - 3.0103, abs=1e-4)


def test_shannon_rate_by_hand():
    assert ch.shannon_rate_bps(10e6, 0.0) == pytest.approx(10e6)  # log2(2)
    assert ch.shannon_rate_bps(10e6, 10 * np.log10(3.0)) == pytest.approx(20e6)  # log2(4)


def test_success_probability_by_hand():
    # theta N / (B tau) = 1e4 * 1 / (1e7 * 1e-3) = 1 -> gamma = 2^1 - 1 = 1; L^2 = 100^2
    assert ch.success_probability(1e4, 1, 1e7, 1e-3, 1e4, 0.0, 100.0) == pytest.approx(
        np.exp(-1.0))
    # N = 2 -> gamma = 2^2 - 1 = 3; d = 60, L0 = 80 -> L^2 = 1e4
    assert ch.success_probability(1e4, 2, 1e7, 1e-3, 1e4, 60.0, 80.0) == pytest.approx(
        np.exp(-3.0))


def test_varpi_linear_by_hand():
    # 20 dBm - (-96 dBm) - 47.86 dB = 68.135 dB -> 6.509e6 m^2
    assert ch.varpi_linear(-96.0, 20.0, 5.9e9, 0.0) == pytest.approx(6.509e6, rel=1e-3)
    # 24 dB of excess loss and 10 dB of antenna gain: -14 dB
    assert ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0, 10.0) == pytest.approx(
        6.509e6 * 10**-1.4, rel=1e-3)


def test_default_calibration_near_certain_close_unlikely_at_range_edge():
    from dynaroute_sumo.config import ChannelConfig

    c = ChannelConfig()
    varpi = ch.varpi_linear(c.varpi_dbm, c.tx_power_dbm, c.carrier_hz, c.eta_los_db)
    p = ch.success_probability(c.beacon_bits, 1, c.bandwidth_hz, c.slot_s, varpi,
                               np.array([10.0, 50.0, c.v2v_range_m]), c.l0_v2v_m)
    assert p[0] > 0.975 and p[1] > 0.96
    assert p[2] < 0.2


def test_multi_slot_by_hand():
    assert ch.multi_slot_success([0.9, 0.8, 0.5]) == pytest.approx(0.36)
    assert ch.multi_slot_success([[0.5, 0.5], [1.0, 0.2]]) == pytest.approx([0.25, 0.2])


def test_gilbert_elliott_stationary_by_hand():
    # pi_B = 0.05 / 0.55 = 1/11: 10/11 * 0.01 + 1/11 * 0.8 = 0.9 / 11
    assert ch.gilbert_elliott_stationary_loss(0.05, 0.5, 0.01, 0.8) == pytest.approx(0.9 / 11)
    assert ch.gilbert_elliott_stationary_loss(0.0, 0.0, 0.02, 0.9) == pytest.approx(0.02)


@pytest.mark.parametrize(("p_gb", "p_bg", "loss_good", "loss_bad"),
                         [(0.05, 0.5, 0.01, 0.8), (0.15, 0.3, 0.05, 0.9), (0.3, 0.7, 0.0, 1.0)])
def test_gilbert_elliott_long_run_loss_matches_stationary(p_gb, p_bg, loss_good, loss_bad):
    ge = ch.GilbertElliott((200,), p_gb, p_bg, loss_good, loss_bad, np.random.default_rng(1))
    lost = np.mean([ge.step().mean() for _ in range(5000)])
    assert lost == pytest.approx(ge.stationary_loss, abs=0.01)


def test_gilbert_elliott_bursts_when_states_persist():
    """Bad states last 1 / p_bg steps on average: losses come in bursts."""
    ge = ch.GilbertElliott((1,), 0.02, 0.1, 0.0, 1.0, np.random.default_rng(2))
    lost = np.array([ge.step()[0] for _ in range(50000)])
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]]))))[::2]
    assert runs.mean() == pytest.approx(1 / 0.1, rel=0.15)


def test_gilbert_elliott_is_seeded():
    a = ch.GilbertElliott((5, 5), 0.1, 0.3, 0.05, 0.9, np.random.default_rng(7))
    b = ch.GilbertElliott((5, 5), 0.1, 0.3, 0.05, 0.9, np.random.default_rng(7))
    assert all(np.array_equal(a.step(), b.step()) for _ in range(50))


distances = st.floats(0.0, 5000.0)


@given(distances, distances)
def test_path_loss_increases_with_distance(d1, d2):
    lo, hi = sorted((d1, d2))
    assert ch.path_loss_db(lo, 5.9e9, 5.0) <= ch.path_loss_db(hi, 5.9e9, 5.0)


@given(st.floats(1.0, 1e5), st.integers(1, 20), distances, distances)
def test_success_is_a_probability_falling_with_distance(theta, n, d1, d2):
    lo, hi = sorted((d1, d2))
    p_lo = ch.success_probability(theta, n, 10e6, 1e-3, 2e4, lo, 50.0)
    p_hi = ch.success_probability(theta, n, 10e6, 1e-3, 2e4, hi, 50.0)
    assert 0.0 <= p_hi <= p_lo <= 1.0


@given(st.floats(1.0, 1e5), st.integers(1, 19), distances)
def test_success_falls_with_load_and_size(theta, n, d):
    p = ch.success_probability(theta, n, 10e6, 1e-3, 2e4, d, 50.0)
    assert ch.success_probability(theta, n + 1, 10e6, 1e-3, 2e4, d, 50.0) <= p
    assert ch.success_probability(2 * theta, n, 10e6, 1e-3, 2e4, d, 50.0) <= p


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_multi_slot_never_exceeds_any_single_slot(probs):
    assert ch.multi_slot_success(probs) <= min(probs) + 1e-12


def test_default_eq17_and_eq11_fall_alike_with_distance():
    """With the 3-D distance (L_0 = the antenna-height difference: 0 between vehicles),
    eq. 17's mean SNR varpi / L^2 and eq. 11's SNR differ by one constant at every
    distance: varpi's offset from the noise floor (the fitted margin), not by a 50 m
    offset that makes two vehicles 10 m apart look 51 m apart."""
    from dynaroute_sumo.config import ChannelConfig

    c = ChannelConfig()
    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    varpi = ch.varpi_linear(c.varpi_dbm, c.tx_power_dbm, c.carrier_hz, c.eta_los_db)
    d = np.array([10.0, 50.0, 100.0, 400.0])
    snr_11 = ch.sinr_db(c.tx_power_dbm, ch.path_loss_db(d, c.carrier_hz, c.eta_los_db), noise)
    snr_17 = 10 * np.log10(varpi / (d**2 + c.l0_v2v_m**2))
    assert np.allclose(snr_11 - snr_17, c.varpi_dbm - noise)
    # V2I: the RSU mast adds 5 m in quadrature: under 0.1 dB at 100 m
    varpi_i = ch.varpi_linear(c.varpi_dbm, c.tx_power_dbm, c.carrier_hz, c.eta_los_db,
                              c.rsu_antenna_gain_dbi)
    snr_11_i = ch.sinr_db(c.tx_power_dbm + c.rsu_antenna_gain_dbi,
                          ch.path_loss_db(100.0, c.carrier_hz, c.eta_los_db), noise)
    snr_17_i = 10 * np.log10(varpi_i / (100.0**2 + c.l0_v2i_m**2))
    assert abs((snr_11_i - snr_17_i) - (c.varpi_dbm - noise)) < 0.1


def test_table1_preset_adds_the_vertical_offsets():
    """The paper's parameter set keeps L_0 = 50 m and L_V2I,0 = 200 m: 10 m apart, eq. 17
    sees 51 m."""
    from ..conftest import table1_channel

    c = table1_channel()
    assert (c.l0_v2v_m, c.l0_v2i_m, c.varpi_dbm) == (50.0, 200.0, -96.0)
    assert np.hypot(10.0, c.l0_v2v_m) == pytest.approx(50.99, abs=0.01)


# -- 802.11p's MCS table and the SINR rule -------------------------------------------


def test_mcs_thresholds_from_the_standard_sensitivities():
    # IEEE 802.11-2016 Table 17-18 at 10 MHz: -85 ... -68 dBm; over -94 dBm (10 dB NF),
    # less the 5 dB implementation margin
    assert ch.MCS_SINR_THRESHOLD_DB.tolist() == [4, 5, 7, 9, 12, 16, 20, 21]
    assert ch.mcs_index(6e6) == 2 and ch.mcs_index([3e6, 27e6]).tolist() == [0, 7]
    with pytest.raises(ValueError, match="802.11p"):
        ch.mcs_index(5e6)


def test_fading_success_by_hand():
    # threshold = SINR: exp(-1); 3 dB of headroom: exp(-1/2) (10^-0.3 = 0.501)
    assert ch.fading_success(10.0, 10.0) == pytest.approx(np.exp(-1.0))
    assert ch.fading_success(13.0, 10.0) == pytest.approx(np.exp(-10 ** -0.3))
    # the sensitivity binds when the signal is within it by less than the SINR headroom
    assert ch.fading_success(30.0, 10.0, -80.0, -80.0) == pytest.approx(np.exp(-1.0))


def test_rate_follows_the_sinr_and_sets_the_slots():
    slot = 1e-3
    assert ch.mcs_slots(8000, [3e6, 6e6, 9e6, 27e6], slot).tolist() == [3, 2, 1, 1]
    # a strong link gets a rate that fits 8000 bit into one slot; at 0 dB the sender
    # falls back to a slow rate, K >= 2, and the packet still almost always fails
    p_hi, k_hi = ch.sinr_rule_success(8000, 30.0, slot, -96.0)
    p_lo, k_lo = ch.sinr_rule_success(8000, 0.0, slot, -96.0)
    assert k_hi == 1 and p_hi > 0.9
    assert k_lo >= 2 and p_lo < 0.01
    m_lo = ch.best_mcs(0.0, 8000, slot, -96.0)
    assert ch.MCS_RATES_BPS[m_lo] <= 4.5e6 < ch.MCS_RATES_BPS[ch.best_mcs(30.0, 8000, slot,
                                                                          -96.0)]


@given(st.floats(-10, 50), st.floats(0.5, 10))
def test_sinr_rule_goodput_is_monotone_in_sinr(sinr, more):
    # P itself may drop where the sender moves to a faster MCS; the goodput it maximises
    # (bits per slot occupied, times P) never does
    p, k = ch.sinr_rule_success(8000, sinr, 1e-3, -96.0)
    q, k2 = ch.sinr_rule_success(8000, sinr + more, 1e-3, -96.0)
    assert 0.0 <= p <= 1.0 and 0.0 <= q <= 1.0
    assert p / k <= q / k2 + 1e-12


@pytest.mark.parametrize(("field", "value", "expected"), [
    ("beacon_rate_mbps", "5.0", "3, 4.5, 6, 9"), ("backend", "'omnet'", "abstract, ns3")])
def test_bad_channel_fields_are_config_errors(straight_road, tmp_path, field, value, expected):
    from dynaroute_sumo.config import ConfigError, load_scenario

    override = tmp_path / "bad.toml"
    override.write_text(f"[channel]\n{field} = {value}\n")
    with pytest.raises(ConfigError) as err:
        load_scenario(straight_road, override=override)
    assert err.value.field_name == f"channel.{field}" and expected in str(err.value)


def test_the_configs_beacon_rates_are_the_mcs_table():
    from dynaroute_sumo.config import BEACON_RATES_MBPS

    assert np.array(BEACON_RATES_MBPS) * 1e6 == pytest.approx(ch.MCS_RATES_BPS)


def test_received_power_by_hand():
    # P_TX + G - PL at the 3-D distance: 30 m on the ground, L_0 = 40 m -> 50 m;
    # 20 + 3 - (47.86 + 20 log10 50 = 33.98) = -58.84 dBm; the RSU-less link has G = 0
    assert ch.received_power_dbm(20.0, 30.0, 40.0, 5.9e9, 0.0, 1.0, 3.0) == pytest.approx(
        -58.8446, abs=1e-3)
    got = ch.received_power_dbm(20.0, np.array([30.0, 100.0]), np.array([40.0, 0.0]),
                                5.9e9, 2.0, 1.0, np.array([3.0, 0.0]))
    assert got == pytest.approx([-60.8446, 20.0 - FSPL_1M_5_9GHZ - 40.0 - 2.0], abs=1e-3)


def test_received_power_on_arrays_equals_the_scalar_formula_bit_for_bit():
    """The array form replaces a per-node scalar loop: every element is what the scalar
    formula gives (the packet network's results depend on these exact values)."""
    rng = np.random.default_rng(3)
    d, l0 = rng.uniform(0.0, 3000.0, 300), rng.choice([1.5, 50.0, 200.0], 300)
    gain = rng.choice([0.0, 5.0], 300)
    got = ch.received_power_dbm(23.0, d, l0, 5.9e9, 2.5, 1.0, gain)
    scalar = [23.0 + g - float(ch.path_loss_db(np.hypot(float(x), h), 5.9e9, 2.5, 1.0))
              for x, h, g in zip(d, l0, gain, strict=True)]
    assert got.tolist() == scalar


def test_slot_success_by_hand_and_equal_to_the_array_rule_bit_for_bit():
    """channel.slot_success (one slot on plain floats) is fading_success at sinr_db's SINR,
    bit for bit, on random links; by hand: -70 dBm over a -96 dBm floor is 26 dB of SINR,
    3 dB over a 23 dB threshold: exp(-10^-0.3); the sensitivity binds when it is closer."""
    noise_mw = float(ch.dbm_to_mw(-96.0))
    assert ch.slot_success(-70.0, 0.0, noise_mw, 23.0, -90.0) == pytest.approx(
        np.exp(-10 ** -0.3), rel=1e-12)
    assert ch.slot_success(-70.0, 0.0, noise_mw, 10.0, -70.0) == pytest.approx(np.exp(-1.0))
    rng = np.random.default_rng(3)
    n = 20_000
    signal = rng.uniform(-110.0, -40.0, n)
    interference = np.where(rng.random(n) < 0.3, 0.0, 10.0 ** rng.uniform(-14.0, -6.0, n))
    mcs = rng.integers(0, len(ch.MCS_RATES_BPS), n)
    threshold = ch.MCS_SINR_THRESHOLD_DB[mcs] + 5.0
    sensitivity = ch.MCS_SENSITIVITY_DBM[mcs]
    arrays = ch.fading_success(ch.sinr_db(signal, 0.0, -96.0, interference), threshold,
                               signal, sensitivity)
    plain = [ch.slot_success(s, i, noise_mw, t, e) for s, i, t, e in
             zip(signal.tolist(), interference.tolist(), threshold.tolist(),
                 sensitivity.tolist(), strict=True)]
    assert plain == arrays.tolist()
