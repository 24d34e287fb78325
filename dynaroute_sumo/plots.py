"""Figures drawn from a written run folder only, so any figure can be redrawn later.

Uses matplotlib's object API (``Figure``), never pyplot's global state.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

PANELS = (
    ("gap_m", "gap to predecessor [m]", "Inter-vehicle distance"),
    ("speed_mps", "speed [m/s]", "Velocity"),
    ("accel_mps2", "acceleration [m/s$^2$]", "Acceleration"),
)


STYLES = ("-", "--", ":", "-.")


def _lines(ax, ts: pd.DataFrame, column: str) -> None:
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
        _lines(ax, ts, column)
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


def plot_run(run_dir: str | Path) -> list[Path]:
    """Write ``figures/*.png`` of a run folder; return the files written."""
    run_dir = Path(run_dir)
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    meta = json.loads((run_dir / "summary.json").read_text())
    title = f"{meta['scenario']}: {meta['controller']}, seed {meta['seed']}"
    out = run_dir / "figures"
    out.mkdir(exist_ok=True)
    written = []
    for name, fig in (("platoon_dynamics", platoon_dynamics(ts, title)),
                      ("lanes", lanes(ts, f"Lanes: {title}"))):
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        written.append(path)
    return written
