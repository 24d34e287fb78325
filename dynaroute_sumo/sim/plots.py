"""Figures drawn from a written run folder only, so any figure can be redrawn later.

Uses matplotlib's object API (``Figure``), never pyplot's global state.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.config import ChannelConfig, parse_section

PANELS = (
    ("gap_m", "gap to predecessor [m]", "Inter-vehicle distance"),
    ("speed_mps", "speed [m/s]", "Velocity"),
    ("accel_mps2", "acceleration [m/s$^2$]", "Acceleration"),
)


STYLES = ("-", "--", ":", "-.")


def vehicle_lines(ax, ts: pd.DataFrame, column: str) -> None:
    """One line per vehicle: a colour each, a line style per platoon, leaders thicker."""
    platoons = list(dict.fromkeys(ts["platoon"]))
    for n, (vid, v) in enumerate(ts.groupby("vehicle", sort=False)):
        style = STYLES[platoons.index(v["platoon"].iat[0]) % len(STYLES)]
        width = 2.0 if v["role"].iat[0] == "leader" else 1.2
        ax.plot(v["t"], v[column], style, color=f"C{n % 10}", lw=width, label=vid)


def platoon_dynamics(ts: pd.DataFrame, title: str) -> Figure:
    """Gap, speed and acceleration of every vehicle vs time (the paper's figs. 5-7)."""
    fig = Figure(figsize=(15, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, (column, label, name) in zip(axes, PANELS, strict=True):
        vehicle_lines(ax, ts, column)
        ax.set(xlabel="time [s]", ylabel=label, title=name)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[-1].legend(ncol=2, fontsize=7, loc="lower left")
    fig.suptitle(title)
    return fig


def lanes(ts: pd.DataFrame, title: str) -> Figure:
    """Lateral position of every vehicle vs distance along the road (lane changes)."""
    fig = Figure(figsize=(10, 3.5), layout="constrained")
    ax = fig.subplots()
    for vid, v in ts.groupby("vehicle", sort=False):
        ax.plot(v["s_m"], v["y_m"], lw=1.2, label=vid)
    ax.set(xlabel="distance along the road [m]", ylabel="y [m]", title=title)
    ax.grid(alpha=0.3)
    ax.legend(ncol=4, fontsize=7)
    return fig


def channel_curves(channel: ChannelConfig, distance_m: np.ndarray) -> dict[str, np.ndarray]:
    """One beacon in one slot vs distance: under the SINR rule V2V alone and against one
    same-slot interferer twice as far, and V2I; under the paper rule eq. 17, V2V (N = 1,
    2, 4) and V2I (N = 1)."""
    if channel.loss_model == "sinr":
        from dynaroute_sumo.routing.metrics import link_sinr_db

        mcs = ch.mcs_index(channel.beacon_rate_mbps * 1e6)
        noise = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
        threshold = ch.MCS_SINR_THRESHOLD_DB[mcs] + channel.implementation_margin_db

        def rule(sinr, signal):
            return ch.fading_success(sinr, threshold, signal, ch.MCS_SENSITIVITY_DBM[mcs])

        v2v = link_sinr_db(distance_m, False, channel)
        far = link_sinr_db(2 * np.maximum(distance_m, 0.5), False, channel)
        with_one = v2v - 10 * np.log10(1 + 10 ** (far / 10))
        v2i = link_sinr_db(distance_m, True, channel)
        return {"V2V, alone": rule(v2v, v2v + noise),
                "V2V, one interferer at 2 d": rule(with_one, v2v + noise),
                "V2I, alone": rule(v2i, v2i + noise)}

    def prob(n, gain, l0):
        varpi = ch.varpi_linear(channel.varpi_dbm, channel.tx_power_dbm, channel.carrier_hz,
                                channel.eta_los_db, gain)
        return ch.success_probability(channel.beacon_bits, n, channel.bandwidth_hz,
                                      channel.slot_s, varpi, distance_m, l0)

    curves = {f"V2V, N = {n}": prob(n, 0.0, channel.l0_v2v_m) for n in (1, 2, 4)}
    curves["V2I, N = 1"] = prob(1, channel.rsu_antenna_gain_dbi, channel.l0_v2i_m)
    return curves


def channel_figure(channel: ChannelConfig, beacons: pd.DataFrame, title: str) -> Figure:
    """Success probability vs distance (model and measured) and beacon delivery vs time."""
    fig = Figure(figsize=(15, 4.2), layout="constrained")
    ax_p, ax_s, ax_t = fig.subplots(1, 3)
    reach = max(channel.v2v_range_m, channel.rsu_range_m)
    d = np.linspace(0.0, reach, 400)
    for label, p in channel_curves(channel, d).items():
        ax_p.plot(d, p, "--" if label.startswith("V2I") else "-", label=label)
    ax_p.axvline(channel.v2v_range_m, color="grey", lw=0.8, ls=":")
    if len(beacons):
        bins = np.linspace(0.0, channel.v2v_range_m, 51)
        grouped = beacons.groupby(pd.cut(beacons["distance_m"], bins), observed=True)["success"]
        centres = np.array([iv.mid for iv in grouped.mean().index])
        ax_p.plot(centres, grouped.mean().to_numpy(), "ko", ms=4,
                  label=f"beacons delivered ({channel.loss_model})")
    ax_p.set(xlabel="distance [m]", ylabel="success probability [-]",
             title=("SINR rule" if channel.loss_model == "sinr" else "Eq. 17")
             + ", one beacon in one slot", ylim=(-0.02, 1.02))
    ax_p.legend(fontsize=8)
    loss = ch.path_loss_db(d, channel.carrier_hz, channel.eta_los_db, channel.min_distance_m)
    noise = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
    ax_s.plot(d, ch.sinr_db(channel.tx_power_dbm, loss, noise),
              label="V2V (eq. 11, no interference)")
    ax_s.plot(d, ch.sinr_db(channel.tx_power_dbm + channel.rsu_antenna_gain_dbi, loss, noise),
              "--", label="V2I")
    ax_s.axhline(channel.sinr_threshold_db, color="grey", lw=0.8, ls=":", label="xi_0")
    ax_s.set(xlabel="distance [m]", ylabel="SINR [dB]", title="Link budget")
    ax_s.legend(fontsize=8)
    if len(beacons):
        per_step = beacons.groupby("t")["success"].mean()
        ax_t.plot(per_step.index, per_step.to_numpy(), lw=0.8, color="0.6", label="per step")
        ax_t.plot(per_step.index, per_step.rolling(10, min_periods=1).mean().to_numpy(),
                  lw=1.5, label="1 s mean")
    ax_t.set(xlabel="time [s]", ylabel="beacons delivered [-]", ylim=(-0.02, 1.02),
             title="Platoon beacons delivered")
    ax_t.legend(fontsize=8)
    for ax in (ax_p, ax_s, ax_t):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def pareto_figure(front: pd.DataFrame, title: str) -> Figure:
    """The joint optimiser's Pareto front (Y against J) at the recorded step."""
    fig = Figure(figsize=(6.0, 4.4), layout="constrained")
    ax = fig.subplots()
    ax.plot(front["J"], front["Y"], "o", label="Pareto front")
    chosen = front[front["chosen"]]
    ax.plot(chosen["J"], chosen["Y"], "r*", ms=14, label="executed: max normalised Y - J")
    ax.set(xlabel="J, DMPC cost under the offsets", ylabel="Y, transmission value",
           title=f"{title}, t = {front['t'].iat[0]:.1f} s")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def packets_figure(packets: pd.DataFrame, title: str) -> Figure:
    """Where the data packets ended (by outcome and drop reason) and the delay CDF."""
    fig = Figure(figsize=(11, 4.0), layout="constrained")
    ax_o, ax_d = fig.subplots(1, 2)
    labels = np.where(packets["outcome"] == "dropped", "dropped: " + packets["reason"],
                      packets["outcome"])
    counts = pd.Series(labels).value_counts()
    ax_o.barh(counts.index, counts.to_numpy())
    ax_o.set(xlabel="packets", title=f"Outcomes of {len(packets)} packets")
    delay = np.sort(packets.loc[packets["outcome"] == "delivered", "e2e_delay_s"].to_numpy())
    if len(delay):
        ax_d.plot(1e3 * delay, np.arange(1, len(delay) + 1) / len(delay))
    ax_d.set(xlabel="end-to-end delay [ms]", ylabel="fraction of delivered packets",
             title="Delay of delivered packets", ylim=(0, 1.02))
    for ax in (ax_o, ax_d):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def plot_run(run_dir: str | Path) -> list[Path]:
    """Write ``figures/*.png`` of a run folder; return the files written."""
    run_dir = Path(run_dir)
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    meta = json.loads((run_dir / "summary.json").read_text())
    title = (f"{meta['scenario']} case {meta.get('case', 1)}: {meta['controller']}, "
             f"seed {meta['seed']}")
    out = run_dir / "figures"
    out.mkdir(exist_ok=True)
    written = []
    config_path = run_dir / "config.toml"
    channel = parse_section(ChannelConfig, tomllib.loads(config_path.read_text())["channel"],
                            "channel", str(config_path))
    beacons = pd.read_parquet(run_dir / "beacons.parquet")
    figures = [("platoon_dynamics", platoon_dynamics(ts, title)),
               ("lanes", lanes(ts, f"Lanes: {title}")),
               ("channel", channel_figure(channel, beacons, f"Channel: {title}"))]
    packets_path = run_dir / "packets.parquet"
    if packets_path.is_file():
        packets = pd.read_parquet(packets_path)
        if len(packets):
            figures.append(("packets", packets_figure(packets, f"Data: {title}")))
    if (run_dir / "pareto.parquet").is_file():
        figures.append(("pareto", pareto_figure(pd.read_parquet(run_dir / "pareto.parquet"),
                                                "Joint optimiser")))
    for name, fig in figures:
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        written.append(path)
    return written
