"""``dynaroute validate channel``: the abstract channel against the ns-3 802.11p reference.

Our beacon exchange (``comm/beacons.py``: the scenario's reception rule, the SINR
rule by default, eq. 17 with ``loss_model = "paper"``) runs on
the geometry of ``scripts/ns3_reference.py``: a static two-lane road, vehicles evenly
spaced at 0.02, 0.06 and 0.12 vehicles per metre, one 200-byte beacon per vehicle
every 100 ms in a random slot, on one channel (802.11p's control channel: C = 1). The
Gilbert-Elliott layer is switched off: it stands for losses beyond the PHY and MAC,
which the ns-3 reference does not model. PDR is binned exactly as the reference bins
it, and compared bin by bin with the committed reference
(``validation/ns3_pdr_vs_distance.csv``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dynaroute_sumo.comm.beacons import BeaconExchange
from dynaroute_sumo.comm.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.config import ChannelConfig, MarkovConfig
from dynaroute_sumo.sim.folders import ensure_folder

ROAD_M = 2000.0
LANE_OFFSET_M = 4.0
MARGIN_M = 700.0
DENSITIES_VPM = (0.02, 0.06, 0.12)
BIN_M = 10.0
MAX_DISTANCE_M = 600.0
BEACON_BITS = 200 * 8
PERIOD_S = 0.1
DURATION_S = 10.0
# The target of the calibration: |PDR_abstract - PDR_ns3| in every bin of this range.
FIT_RANGE_M = (50.0, 500.0)
REFERENCE = Path(__file__).resolve().parents[2] / "validation" / "ns3_pdr_vs_distance.csv"


def road_positions(density_vpm: float, road_m: float = ROAD_M) -> np.ndarray:
    """(n, 2) positions: two lanes 4 m apart, each with spacing 2 / density, the second
    lane shifted by half a spacing (the reference's geometry)."""
    spacing = 2.0 / density_vpm
    lane = np.arange(spacing / 2, road_m, spacing)
    x = np.concatenate([lane, lane + spacing / 2])
    y = np.concatenate([np.zeros(len(lane)), np.full(len(lane), LANE_OFFSET_M)])
    keep = x < road_m
    return np.column_stack([x[keep], y[keep]])


def bin_by_distance(position: np.ndarray, received: np.ndarray, sent: np.ndarray,
                    delay_sum: np.ndarray | None = None) -> pd.DataFrame:
    """PDR per 10 m bin from ``received[receiver, sender]`` and beacons ``sent`` per
    sender, over the receivers at least MARGIN_M from both road ends; with
    ``delay_sum`` (summed one-hop latency per pair [s]) also the mean latency [ms]."""
    x = position[:, 0]
    rx = np.flatnonzero((x >= MARGIN_M) & (x <= ROAD_M - MARGIN_M))
    d = np.hypot(*(position[rx][:, None, :] - position[None, :, :]).transpose(2, 0, 1))
    ok = (rx[:, None] != np.arange(len(position))[None, :]) & (d < MAX_DISTANCE_M)
    b = np.floor(d / BIN_M).astype(int)
    n_bins = int(MAX_DISTANCE_M / BIN_M)
    attempts = np.bincount(b[ok], weights=np.broadcast_to(sent, d.shape)[ok], minlength=n_bins)
    got = np.bincount(b[ok], weights=received[rx][ok], minlength=n_bins)
    out = pd.DataFrame({"distance_m": (np.arange(n_bins) + 0.5) * BIN_M,
                        "attempts": attempts.astype(int), "received": got.astype(int)})
    with np.errstate(invalid="ignore", divide="ignore"):
        out["pdr"] = got / attempts
        if delay_sum is not None:
            delay = np.bincount(b[ok], weights=delay_sum[rx][ok], minlength=n_bins)
            out["latency_ms"] = 1e3 * delay / got
    return out[out["attempts"] > 0].reset_index(drop=True)


def validation_channel(channel: ChannelConfig) -> ChannelConfig:
    """The scenario's channel as the reference runs it: one channel, 200-byte beacons at
    6 Mbit/s, its reception rule (``sinr`` or ``paper``; ``markov`` and ``perfect`` model
    no PHY and run as ``sinr``) without the Gilbert-Elliott layer."""
    quiet = MarkovConfig(p_gb=0.0, p_bg=1.0, loss_good=0.0, loss_bad=0.0)
    rule = channel.loss_model if channel.loss_model in ("sinr", "paper") else "sinr"
    return dataclasses.replace(channel, channels=1, beacon_bits=BEACON_BITS, markov=quiet,
                               loss_model=rule, beacon_rate_mbps=6.0)


def abstract_pdr(channel: ChannelConfig, density_vpm: float, seed: int = 0,
                 duration_s: float = DURATION_S) -> pd.DataFrame:
    """Our channel's PDR vs distance on the reference geometry."""
    position = road_positions(density_vpm)
    n = len(position)
    nodes = Nodes(names=tuple(f"v{i}" for i in range(n)), position=position,
                  velocity=np.zeros((n, 2)), lane=(position[:, 1] > 0).astype(int),
                  platoon=np.full(n, "p"), queue=np.zeros(n, dtype=int), n_vehicles=n)
    links = build_link_graph(nodes, channel, horizon_s=1.0)
    exchange = BeaconExchange(channel, n, PERIOD_S, seed)
    steps = int(round(duration_s / PERIOD_S))
    received = np.zeros((n, n))
    for k in range(steps):
        delivered, _ = exchange.step(k * PERIOD_S, links)
        received += delivered
    frame = bin_by_distance(position, received, np.full(n, float(steps)))
    return frame.assign(source="abstract", propagation="abstract", density_vpm=density_vpm)


def load_reference(path: Path = REFERENCE) -> pd.DataFrame:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the ns-3 reference is missing; make it with "
                                "scripts/ns3_reference.py")
    return pd.read_csv(path)


def bin_errors(abstract: pd.DataFrame, reference: pd.DataFrame,
               propagation: str = "nakagami") -> pd.DataFrame:
    """Per density, the largest |PDR_abstract - PDR_ns3| over the bins of FIT_RANGE_M,
    and the distance where it occurs."""
    ref = reference[reference["propagation"] == propagation]
    both = abstract.merge(ref, on=["density_vpm", "distance_m"], suffixes=("", "_ns3"))
    lo, hi = FIT_RANGE_M
    both = both[(both["distance_m"] >= lo) & (both["distance_m"] <= hi)]
    both = both.assign(error=(both["pdr"] - both["pdr_ns3"]).abs())
    rows = []
    for density, part in both.groupby("density_vpm"):
        worst = part.loc[part["error"].idxmax()]
        rows.append({"density_vpm": density, "max_bin_error": float(worst["error"]),
                     "at_distance_m": float(worst["distance_m"]),
                     "mean_bin_error": float(part["error"].mean())})
    return pd.DataFrame(rows)


def bin_errors_markdown(errors: pd.DataFrame) -> str:
    lo, hi = FIT_RANGE_M
    lines = [f"Abstract channel against ns-3 802.11p (Friis + Nakagami), 10 m bins from "
             f"{lo:.0f} to {hi:.0f} m; target: largest bin error <= 0.1.", "",
             "| density [vehicles/m] | largest bin error | at [m] | mean bin error |",
             "| --- | --- | --- | --- |"]
    lines += [f"| {r.density_vpm} | {r.max_bin_error:.3f} | {r.at_distance_m:.0f} | "
              f"{r.mean_bin_error:.3f} |" for r in errors.itertuples()]
    return "\n".join(lines) + "\n"


def pdr_figure(table: pd.DataFrame, errors: pd.DataFrame) -> Figure:
    """PDR vs distance, abstract against ns-3, one panel per density."""
    densities = sorted(table["density_vpm"].unique())
    fig = Figure(figsize=(4.2 * len(densities), 3.6), layout="constrained")
    axes = fig.subplots(1, len(densities), sharey=True, squeeze=False)[0]
    styles = {("abstract", "abstract"): ("our channel", "C0", "-"),
              ("ns3", "nakagami"): ("ns-3 802.11p, Friis + Nakagami", "C3", "--"),
              ("ns3", "friis"): ("ns-3 802.11p, Friis", "0.5", ":")}
    for ax, density in zip(axes, densities, strict=True):
        part = table[table["density_vpm"] == density]
        for (source, propagation), (label, color, style) in styles.items():
            line = part[(part["source"] == source) & (part["propagation"] == propagation)]
            if len(line):
                ax.plot(line["distance_m"], line["pdr"], style, color=color, label=label)
        err = errors[errors["density_vpm"] == density]
        note = (f", max bin error {err['max_bin_error'].iloc[0]:.2f}" if len(err) else "")
        ax.set_title(f"{density} vehicles/m{note}", fontsize=9)
        ax.set_xlabel("distance [m]")
        ax.axvspan(*FIT_RANGE_M, color="0.93", zorder=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("beacon delivery ratio")
    axes[0].legend(fontsize=8, loc="lower left")
    return fig


def validate_channel(channel: ChannelConfig, out: Path, seed: int = 0,
                     reference: Path = REFERENCE) -> pd.DataFrame:
    """Write ``pdr_vs_distance.csv``, ``bin_errors.csv`` and ``pdr_vs_distance.png`` into
    ``out``; return the bin errors per density."""
    ensure_folder(out)  # before the work: a bad --out is refused at once
    ref = load_reference(reference)
    ours = pd.concat([abstract_pdr(validation_channel(channel), d, seed)
                      for d in DENSITIES_VPM], ignore_index=True)
    columns = ["source", "propagation", "density_vpm", "distance_m", "pdr"]
    table = pd.concat([ours[columns], ref[columns]], ignore_index=True)
    errors = bin_errors(ours, ref)
    table.to_csv(out / "pdr_vs_distance.csv", index=False, float_format="%.6g")
    errors.to_csv(out / "bin_errors.csv", index=False, float_format="%.4g")
    (out / "bin_errors.md").write_text(bin_errors_markdown(errors))
    pdr_figure(table, errors).savefig(out / "pdr_vs_distance.png", dpi=120)
    return errors
