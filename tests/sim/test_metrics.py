import numpy as np
import pandas as pd
import pytest

from dynaroute_sumo.sim.metrics import (
    offset_spacing_error,
    platoon_metrics,
    spacing_error,
    string_stability,
    successive_ratios,
)


def test_spacing_error_sign():
    assert spacing_error(np.array([12.0, 9.5]), 10.0) == pytest.approx([2.0, -0.5])


def test_successive_ratios_by_hand():
    r = successive_ratios(np.array([2.0, 1.0, 1.5, 0.0, 3.0]))
    assert r[:3] == pytest.approx([0.5, 1.5, 0.0])
    assert np.isnan(r[3])


def _frame(series: dict[tuple[str, int], tuple[list[float], list[float]]]) -> pd.DataFrame:
    """Hand-made time series: {(platoon, index): (spacing errors, accelerations)}."""
    rows = []
    for (platoon, index), (errors, accels) in series.items():
        for k, (e, a) in enumerate(zip(errors, accels, strict=True)):
            rows.append({"t": 0.1 * k, "vehicle": f"{platoon}.{index}", "platoon": platoon,
                         "index": index, "role": "leader" if index == 0 else "follower",
                         "spacing_error_m": np.nan if index == 0 else e, "accel_mps2": a,
                         "lane_gap_m": 10.0 + (np.nan if index == 0 else e)})
    return pd.DataFrame(rows)


def test_string_stability_on_hand_made_series():
    ts = _frame({
        ("a", 0): ([0, 0, 0], [1.0, -1.0, 0.0]),
        ("a", 1): ([0.0, 0.4, -0.2], [0.8, 0.0, 0.0]),     # max|e| 0.4, max|a| 0.8
        ("a", 2): ([0.0, -0.6, 0.1], [0.0, -1.2, 0.0]),    # max|e| 0.6, max|a| 1.2
        ("b", 0): ([0, 0, 0], [2.0, 0.0, 0.0]),
        ("b", 1): ([0.0, 0.5, 0.0], [1.0, 0.0, 0.0]),      # max|e| 0.5, max|a| 1.0
        ("b", 2): ([0.0, 0.25, 0.0], [0.0, 0.5, 0.0]),     # max|e| 0.25, max|a| 0.5
    })
    s = string_stability(ts)
    # spacing: a: 0.6/0.4 = 1.5; b: 0.25/0.5 = 0.5.  accel: a: 0.8/1, 1.2/0.8 = 1.5; b: 0.5, 0.5
    assert s["spacing_error_ratio_max"] == pytest.approx(1.5)
    assert s["accel_ratio_max"] == pytest.approx(1.5)


def test_platoon_metrics_on_hand_made_series():
    ts = _frame({
        ("a", 0): ([0, 0], [1.0, 0.0]),
        ("a", 1): ([0.3, -0.4], [0.5, -0.7]),
    })
    m = platoon_metrics(ts)
    assert m["min_gap_m"] == pytest.approx(9.6)
    assert m["max_abs_spacing_error_m"] == pytest.approx(0.4)
    assert m["rms_spacing_error_m"] == pytest.approx(np.sqrt((0.09 + 0.16) / 2))
    assert m["max_abs_accel_follower_mps2"] == pytest.approx(0.7)
    assert m["accel_ratio_max"] == pytest.approx(0.7)


def test_successive_ratios_with_a_resolution():
    # 3 mm -> 6 mm is below 1 cm on both sides: no measurable ratio
    r = successive_ratios(np.array([0.081, 0.003, 0.006]), 0.01)
    assert r[0] == pytest.approx(0.003 / 0.081)
    assert np.isnan(r[1])
    # 5 mm -> 3 cm: measured against the 1 cm resolution, 3x
    assert successive_ratios(np.array([0.005, 0.03]), 0.01)[0] == pytest.approx(3.0)


def test_spacing_error_against_the_offset_shifted_gap_by_hand():
    """p* in force from its deciding step on (0 before); a follower's desired gap shrinks
    by its platoon's p* less its predecessor's (0 for a leader, the other platoon's after a
    merge): e' = e + p*_i - p*_pred."""
    rows = []
    errors = {"F1": (0.1, 0.2, -0.3), "F2": (0.0, 0.05, 0.05), "G1": (0.2, 0.4, 0.1)}
    for k, t in enumerate((0.0, 0.1, 0.2)):
        rows.append({"t": t, "vehicle": "L", "platoon": "p0", "role": "leader",
                     "predecessor": "", "spacing_error_m": np.nan})
        for vehicle, platoon, pred in (("F1", "p0", "L"), ("F2", "p0", "F1"),
                                       ("G1", "p1", "F2")):
            rows.append({"t": t, "vehicle": vehicle, "platoon": platoon, "role": "follower",
                         "predecessor": pred, "spacing_error_m": errors[vehicle][k]})
    ts = pd.DataFrame(rows)
    records = [{"t": 0.1, "p_star_p0": 0.5, "p_star_p1": -0.2},
               {"t": 0.2, "p_star_p0": 0.5, "p_star_p1": -0.2}]
    got = offset_spacing_error(ts, records)
    # t = 0: no offsets yet; t = 0.1, 0.2: F1 + 0.5, F2 + 0.5 - 0.5, G1 - 0.2 - 0.5
    shifted = [0.1, 0.0, 0.2, 0.2 + 0.5, 0.05, 0.4 - 0.7, -0.3 + 0.5, 0.05, 0.1 - 0.7]
    assert got["max_abs_spacing_error_offset_m"] == pytest.approx(0.7)  # F1 at 0.1
    assert got["rms_spacing_error_offset_m"] == pytest.approx(
        np.sqrt(np.mean(np.square(shifted))))
    # zero offsets: the nominal error; no offset columns (other schemes): no keys
    zero = [{"t": 0.1, "p_star_p0": 0.0, "p_star_p1": 0.0}]
    assert offset_spacing_error(ts, zero)["max_abs_spacing_error_offset_m"] == \
        pytest.approx(0.4)
    assert offset_spacing_error(ts, [{"t": 0.1, "solve_ms": 1.0}]) == {}
