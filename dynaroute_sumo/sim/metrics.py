"""Platoon performance metrics, computed from a run's time series only."""

from __future__ import annotations

import numpy as np
import pandas as pd


def spacing_error(gap: np.ndarray, spacing: np.ndarray | float) -> np.ndarray:
    """e_i = gap_i - d_i [m]: positive when a follower is farther back than desired."""
    return np.asarray(gap, dtype=float) - spacing


SPACING_RESOLUTION_M = 0.01  # below this, spacing errors are not told apart


def successive_ratios(maxima: np.ndarray, resolution: float = 0.0) -> np.ndarray:
    """m[k+1] / max(m[k], resolution) along a platoon.

    NaN where both maxima are at or below ``resolution`` (no measurable
    amplification: 3 mm growing to 6 mm is not string instability) or where
    the denominator is 0.
    """
    m = np.asarray(maxima, dtype=float)
    below = (m[:-1] <= resolution) & (m[1:] <= resolution)
    den = np.maximum(m[:-1], resolution)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(~below & (den > 0), m[1:] / den, np.nan)


def _max_ratio(ratios: list[np.ndarray]) -> float:
    values = np.concatenate(ratios) if ratios else np.array([])
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else float("nan")


def string_stability(ts: pd.DataFrame) -> dict[str, float]:
    """Largest growth of max |spacing error| and of max |accel| down each platoon.

    ``spacing_error_ratio_max``: max over k of max|e_{k+1}| / max|e_k| over the
    followers k = 1..n-1 of each platoon, with a 1 cm resolution
    (:func:`successive_ratios`). ``accel_ratio_max``: max over
    followers of max|a_i| / max|a_{i-1}|, the leader included as i-1 = 0.
    Values above 1 mean a disturbance grows towards the tail.
    """
    spacing, accel = [], []
    for _, platoon in ts.groupby("platoon", sort=True):
        by_index = platoon.groupby("index")
        max_err = by_index["spacing_error_m"].apply(lambda e: e.abs().max()).sort_index()
        max_acc = by_index["accel_mps2"].apply(lambda a: a.abs().max()).sort_index()
        spacing.append(successive_ratios(max_err[max_err.index >= 1].to_numpy(),
                                         SPACING_RESOLUTION_M))
        accel.append(successive_ratios(max_acc.to_numpy()))
    return {"spacing_error_ratio_max": _max_ratio(spacing), "accel_ratio_max": _max_ratio(accel)}


def platoon_metrics(ts: pd.DataFrame) -> dict[str, float]:
    """Safety, tracking and string-stability figures of merit of a run."""
    followers = ts[ts["role"] == "follower"]
    err = followers["spacing_error_m"].to_numpy()
    return {
        "min_gap_m": float(np.nanmin(ts["lane_gap_m"].to_numpy())),
        "max_abs_spacing_error_m": float(np.nanmax(np.abs(err))),
        "rms_spacing_error_m": float(np.sqrt(np.nanmean(err**2))),
        "max_abs_accel_follower_mps2": float(np.nanmax(np.abs(followers["accel_mps2"]))),
        **string_stability(ts),
    }


def offset_spacing_error(ts: pd.DataFrame, records: list[dict]) -> dict[str, float]:
    """The spacing error against the desired gap the joint scheme's executed offsets shift
    (issue 15 asks for both): each follower of a platoon tracks its platoon's p* ahead of
    its unshifted position, so its desired gap is d_i - (p*_i - p*_pred), p* of the
    offsets in force at the row's time (the last deciding step's, 0 before the first) and
    0 for leaders; e' = gap - (d_i - (p*_i - p*_pred)) = e + p*_i - p*_pred. Only with
    the routing-control schemes' records (their ``p_star_<platoon>`` columns), else {}."""
    frame = pd.DataFrame(records)
    columns = [c for c in frame.columns if c.startswith("p_star_")]
    followers = ts[ts["role"] == "follower"]
    if not columns or followers.empty:
        return {}
    executed = frame[["t", *columns]].sort_values("t", kind="stable")
    at = np.searchsorted(executed["t"].to_numpy(), followers["t"].to_numpy(),
                         side="right") - 1  # the record in force at each row's time
    p_star = np.where(at[:, None] >= 0, executed[columns].to_numpy()[np.maximum(at, 0)], 0.0)
    column = {c.removeprefix("p_star_"): k for k, c in enumerate(columns)}
    # a vehicle's role and platoon are the roster's, the same at every time
    info = ts.drop_duplicates("vehicle").set_index("vehicle")[["role", "platoon"]]

    def offset(vehicles: pd.Series) -> np.ndarray:
        """p* of each row's vehicle at the row's time: its platoon's if it is a follower."""
        of = info.reindex(vehicles.to_numpy())
        k = of["platoon"].map(column).to_numpy(dtype=float)
        moved = (of["role"] == "follower").to_numpy() & ~np.isnan(k)
        out = np.zeros(len(vehicles))
        rows = np.flatnonzero(moved)
        out[rows] = p_star[rows, k[rows].astype(int)]
        return out

    shift = offset(followers["vehicle"]) - offset(followers["predecessor"])
    err = followers["spacing_error_m"].to_numpy() + shift
    return {"max_abs_spacing_error_offset_m": float(np.nanmax(np.abs(err))),
            "rms_spacing_error_offset_m": float(np.sqrt(np.nanmean(err**2)))}


def barrier_decrease_violations(ts: pd.DataFrame, alpha: float) -> dict[str, int]:
    """Follower-steps where the measured h of eq. 9 broke the discrete CBF condition
    h(k+1) >= (1 - alpha) h(k) (same predecessor and behaviour at k and k+1; h(k) and
    h(k+1) known), apart from those where the step k applied the safe action (maximum
    braking after a failed QP), which are counted on their own."""
    followers = ts[ts["role"] == "follower"].sort_values(["vehicle", "t"], kind="stable")
    same = followers["vehicle"].to_numpy()
    h = followers["cbf_h_m2"].to_numpy()
    pred = followers["predecessor"].to_numpy()
    mode = followers["cbf_mode"].to_numpy()
    pair = ((same[1:] == same[:-1]) & (pred[1:] == pred[:-1]) & (mode[1:] == mode[:-1])
            & np.isfinite(h[1:]) & np.isfinite(h[:-1]))
    broken = pair & (h[1:] < (1.0 - alpha) * h[:-1] - 1e-9)
    safe = (followers["safe_action"].to_numpy()[:-1].astype(bool)
            if "safe_action" in followers else np.zeros(len(broken), dtype=bool))
    return {"cbf_decrease_violations": int(np.sum(broken & ~safe)),
            "cbf_decrease_violations_safe_action": int(np.sum(broken & safe))}


def oscillation_ratios(ts: pd.DataFrame, t_from: float) -> pd.DataFrame:
    """Per-vehicle amplification of a periodic disturbance (the sinusoidal leader's test).

    Over t >= ``t_from`` (after the transient), the amplitude of a vehicle's speed is
    half its peak-to-peak range, A_i = (max v_i - min v_i) / 2 [m/s]; the speed ratio is
    A_i / A_{i-1} (vehicle i against its predecessor in the platoon, the leader being
    i - 1 = 0). The same for the spacing error e_i from follower 2 on, with the 1 cm
    resolution of :func:`successive_ratios` (NaN when both are below it). A ratio above 1
    means the oscillation grows down the platoon (string instability).
    One row per vehicle: platoon, index, vehicle, speed_amplitude_mps, speed_ratio,
    spacing_error_amplitude_m, spacing_error_ratio.
    """
    rows = []
    late = ts[ts["t"] >= t_from - 1e-9]
    for pid, platoon in late.groupby("platoon", sort=True):
        by = platoon.groupby("index", sort=True)
        v_amp = by["speed_mps"].agg(lambda v: (v.max() - v.min()) / 2)
        e_amp = by["spacing_error_m"].agg(lambda e: (e.max() - e.min()) / 2)
        names = by["vehicle"].first()
        for i in v_amp.index:
            prev = i - 1
            rows.append({
                "platoon": pid, "index": int(i), "vehicle": names[i],
                "speed_amplitude_mps": float(v_amp[i]),
                "speed_ratio": float(v_amp[i] / v_amp[prev]) if prev in v_amp.index
                and v_amp[prev] > 0 else np.nan,
                "spacing_error_amplitude_m": float(e_amp[i]) if i >= 1 else np.nan,
                "spacing_error_ratio": float(successive_ratios(
                    e_amp[[prev, i]].to_numpy(), SPACING_RESOLUTION_M)[0]) if i >= 2
                else np.nan})
    return pd.DataFrame(rows)
