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
# The follower controllers by their published names (legends, titles).
CONTROLLER_NAMES = {"dmpc": "DMPC with CBF (DynaRoute)", "cacc": "PATH CACC (Rajamani 2000)",
                    "ploeg": "CACC (Ploeg 2011)", "acc": "ACC (constant time gap)"}


def vehicle_lines(ax, ts: pd.DataFrame, column: str) -> None:
    """One line per vehicle: a colour each, a line style per platoon, leaders thicker."""
    platoons = list(dict.fromkeys(ts["platoon"]))
    for n, (vid, v) in enumerate(ts.groupby("vehicle", sort=False)):
        style = STYLES[platoons.index(v["platoon"].iat[0]) % len(STYLES)]
        width = 2.0 if v["role"].iat[0] == "leader" else 1.2
        ax.plot(v["t"], v[column], style, color=f"C{n % 10}", lw=width, label=vid)


def platoon_dynamics(ts: pd.DataFrame, title: str) -> Figure:
    """Gap, speed and acceleration of every vehicle vs time (the paper's figs. 5-7), and
    the followers' spacing error (gap minus desired gap) in centimetres."""
    fig = Figure(figsize=(20, 4.2), layout="constrained")
    axes = fig.subplots(1, 4)
    for ax, (column, label, name) in zip(axes, PANELS, strict=False):
        vehicle_lines(ax, ts, column)
        ax.set(xlabel="time [s]", ylabel=label, title=name)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[2].legend(ncol=2, fontsize=7, loc="lower left")
    followers = ts[ts["role"] == "follower"]
    vehicle_lines(axes[3], followers.assign(err_cm=100 * followers["spacing_error_m"]),
                  "err_cm")
    axes[3].axhline(0.0, color="k", lw=0.8)
    axes[3].set(xlabel="time [s]", ylabel="spacing error (gap - desired gap) [cm]",
                title="Spacing error of the followers")
    axes[3].grid(alpha=0.3)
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
    ax.plot(chosen["J"], chosen["Y"], "r*", ms=14, label="executed: best Y within the J budget")
    ax.set(xlabel="J, expected DMPC cost (J_track + J_comm)", ylabel="Y, transmission value",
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
    bars = ax_o.barh(counts.index, counts.to_numpy())
    ax_o.bar_label(bars, padding=2, fontsize=8)
    # log scale: a handful of drops next to thousands delivered stays visible
    ax_o.set_xscale("log")
    ax_o.set_xlim(0.8, 3 * max(counts.max(), 1))
    ax_o.set(xlabel="packets (log scale)", title=f"Outcomes of {len(packets)} packets")
    delay = np.sort(packets.loc[packets["outcome"] == "delivered", "e2e_delay_s"].to_numpy())
    if len(delay):
        ax_d.plot(1e3 * delay, np.arange(1, len(delay) + 1) / len(delay))
    ax_d.set(xlabel="end-to-end delay [ms]", ylabel="fraction of delivered packets",
             title="Delay of delivered packets", ylim=(0, 1.02))
    for ax in (ax_o, ax_d):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def string_stability_figure(ts: pd.DataFrame, t_from: float, title: str) -> Figure:
    """Spacing error of every follower vs time, and the per-vehicle amplification ratios
    of :func:`~dynaroute_sumo.sim.metrics.oscillation_ratios` (after ``t_from``)."""
    from dynaroute_sumo.sim.metrics import oscillation_ratios

    fig = Figure(figsize=(13, 4.2), layout="constrained")
    ax_e, ax_r = fig.subplots(1, 2, width_ratios=(1.6, 1))
    followers = ts[ts["role"] == "follower"]
    vehicle_lines(ax_e, followers.assign(err_cm=100 * followers["spacing_error_m"]), "err_cm")
    ax_e.axvline(t_from, color="grey", lw=0.8, ls=":")
    ax_e.set(xlabel="time [s]", ylabel="spacing error (gap - desired gap) [cm]",
             title="Spacing error per follower")
    ax_e.legend(ncol=2, fontsize=7)
    ratios = oscillation_ratios(ts, t_from)
    ratios = ratios[ratios["index"] >= 1]
    x = np.arange(len(ratios))
    for offset, column, label in ((-0.2, "speed_ratio", "speed: A_v,i / A_v,i-1"),
                                  (0.2, "spacing_error_ratio",
                                   "spacing error: A_e,i / A_e,i-1")):
        bars = ax_r.bar(x + offset, ratios[column].fillna(0.0), 0.4, label=label)
        ax_r.bar_label(bars, labels=[f"{v:.2f}" if v == v else "" for v in ratios[column]],
                       fontsize=7, padding=1)
    ax_r.axhline(1.0, color="k", lw=0.8)
    ax_r.set_xticks(x, ratios["vehicle"], rotation=45, fontsize=8)
    ax_r.set(ylabel="amplitude / predecessor's amplitude [-]",
             title=f"Amplification after t = {t_from:g} s\n(half peak-to-peak; "
             "errors < 1 cm: no bar)", xlabel="follower")
    ax_r.set_ylim(0, 1.25 * max(1.0, float(np.nanmax(
        ratios[["speed_ratio", "spacing_error_ratio"]].to_numpy(dtype=float), initial=1.0))))
    ax_r.legend(fontsize=8, loc="lower center")
    for ax in (ax_e, ax_r):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def read_fcd(path: Path) -> pd.DataFrame:
    """SUMO's floating-car data (``fcd.xml``): one row per vehicle and record, columns
    t [s], vehicle, x [m], y [m], speed [m/s], lane."""
    import xml.etree.ElementTree as ET

    rows = [(float(step.get("time")), v.get("id"), float(v.get("x")), float(v.get("y")),
             float(v.get("speed")), v.get("lane"))
            for step in ET.parse(path).getroot().iter("timestep") for v in step.iter("vehicle")]
    return pd.DataFrame(rows, columns=["t", "vehicle", "x", "y", "speed", "lane"])


def traffic_figure(fcd: pd.DataFrame, ts: pd.DataFrame, beacons: pd.DataFrame,
                   packets: pd.DataFrame | None, title: str) -> Figure:
    """The traffic the platoons drive in (SUMO's fcd): the background vehicles' positions
    coloured by speed with the platoons' tracks, and over time the number of background
    vehicles, the share of platoon beacons delivered and (with data flows) the share of
    the packets created in each second that were delivered."""
    fig = Figure(figsize=(15, 4.4), layout="constrained")
    ax_m, ax_t = fig.subplots(1, 2, width_ratios=(1.4, 1))
    background = fcd[~fcd["vehicle"].isin(set(ts["vehicle"]))]
    if len(background):
        points = ax_m.scatter(background["x"], background["y"], c=background["speed"], s=6,
                              cmap="viridis")
        fig.colorbar(points, ax=ax_m, label="background vehicle speed [m/s]")
    for _, v in ts.groupby("vehicle", sort=False):
        ax_m.plot(v["x_m"], v["y_m"], lw=1.0, color="C3")
    ax_m.plot([], [], color="C3", label="platoon vehicles")
    ax_m.set(xlabel="x [m]", ylabel="y [m]", title="Positions (background: one dot per "
             "vehicle and fcd record)")
    ax_m.legend(fontsize=8)
    count = background.groupby("t")["vehicle"].nunique().reindex(
        sorted(fcd["t"].unique()), fill_value=0)
    ax_t.step(count.index, count.to_numpy(), where="post", color="0.3",
              label="background vehicles")
    ax_t.set_ylim(bottom=0, top=max(1, int(count.max()) + 1) * 1.1)
    ax_t.set(xlabel="time [s]", ylabel="background vehicles [-]",
             title="Load on the channel over time")
    ax_r = ax_t.twinx()
    if len(beacons):
        per_second = beacons.groupby(np.floor(beacons["t"]))["success"].mean()
        ax_r.plot(per_second.index + 0.5, per_second.to_numpy(), "o-", ms=3, color="C0",
                  label="platoon beacons delivered")
    if packets is not None and len(packets):
        created = packets.groupby(np.floor(packets["created_s"]))["outcome"]
        ax_r.plot(created.count().index + 0.5,
                  created.apply(lambda o: (o == "delivered").mean()).to_numpy(), "s-", ms=3,
                  color="C1", label="data packets delivered (by creation second)")
    ax_r.set(ylabel="delivery ratio per second [-]", ylim=(-0.02, 1.02))
    lines = ax_t.get_legend_handles_labels()
    more = ax_r.get_legend_handles_labels()
    ax_t.legend(lines[0] + more[0], lines[1] + more[1], fontsize=8, loc="lower left")
    for ax in (ax_m, ax_t):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


FORMATS = ("png", "pdf", "svg")


def plot_run(run_dir: str | Path, formats: tuple[str, ...] = ("png",)) -> list[Path]:
    """Write ``figures/*.<format>`` of a run folder (png, and vector pdf or svg);
    return the files written."""
    run_dir = Path(run_dir)
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    meta = json.loads((run_dir / "summary.json").read_text())
    controller = CONTROLLER_NAMES.get(meta["controller"], meta["controller"])
    title = (f"{meta['scenario']} case {meta.get('case', 1)}: {controller}, "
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
    packets = pd.read_parquet(packets_path) if packets_path.is_file() else None
    if packets is not None and len(packets):
        figures.append(("packets", packets_figure(packets, f"Data: {title}")))
    if (run_dir / "fcd.xml").is_file():
        figures.append(("traffic", traffic_figure(read_fcd(run_dir / "fcd.xml"), ts, beacons,
                                                  packets, f"Traffic: {title}")))
    config = tomllib.loads(config_path.read_text())
    leader = config.get("leader", {})
    if leader.get("mode") == "sinusoid":
        sin = leader["sinusoid"]  # the transient: the first period of the oscillation
        figures.append(("string_stability", string_stability_figure(
            ts, sin["start_s"] + 1.0 / sin["frequency_hz"],
            f"Sinusoidal leader ({sin['amplitude_mps']:g} m/s, {sin['frequency_hz']:g} Hz): "
            f"{title}")))
    if (run_dir / "pareto.parquet").is_file():
        figures.append(("pareto", pareto_figure(pd.read_parquet(run_dir / "pareto.parquet"),
                                                "Joint optimiser")))
    for name, fig in figures:
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            fig.savefig(path, dpi=110)
            written.append(path)
    return written
