"""Loss-sensitivity study: how DMPC platoons degrade as beacons are lost, per leader mode.

``dynaroute experiment sensitivity`` (``make sensitivity``) runs the straight road with
DMPC for every leader mode (``profile``, ``stochastic``, ``traffic``; vehicles/leader.py)
and every beacon loss level, 5 seeds each, with the automotive radar of
vehicles/sensors.py (150 m, sigma 0.1 m and 0.1 m/s, 10 Hz), once with single-hop beacons
only (``beacons.relay = "none"``) and once with the beacons also relayed along the
platoon and through the RSUs (``"platoon+rsu"``, routing/control_relay.py). A loss level
L is i.i.d. per transmission: every beacon, and every hop and retry of a relayed copy, is
lost with probability L (``channel.loss_model = "markov"`` with the Gilbert-Elliott
chain held in its good state and ``loss_good = loss_bad = L``; comm.beacons.RelayLoss
applies it to relayed hops), so 0 is a perfect channel and 1 means no control message
after t = 0. It writes

- ``runs.csv``: one row per run (the summary metrics below);
- ``table.csv`` and ``table.md``: per leader mode, relay mode and loss, the mean over the seeds with
  the half-width of its 95% confidence interval (Student t with seeds - 1 degrees of
  freedom: mean +- t s / sqrt(n)), the worst run, and the collisions and CBF violations
  summed over the seeds;
- ``figures/sensitivity.png``: max |spacing error|, max follower |accel| and min gap vs
  loss, one line per leader mode (solid: no relay; dashed: platoon+rsu) with its 95%
  confidence band of the mean, and the collisions + CBF violations summed over the seeds.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats

from dynaroute_sumo.config import deep_merge
from dynaroute_sumo.studies.experiment import (
    _execute,
    _pool_rows,
    _reused,
    loss_fragment,
    scenario_title,
)
from dynaroute_sumo.vehicles.sensors import AUTOMOTIVE_RADAR

LEADER_MODES = ("profile", "stochastic", "traffic")
LOSS_LEVELS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99, 1.0)
RELAYS = ("none", "platoon+rsu")
METRICS = ("max_abs_spacing_error_m", "max_abs_accel_follower_mps2", "min_gap_m",
           "accel_ratio_max")
COUNTS = ("collisions", "cbf_violations", "steps_barrier_safe", "solver_failures")
WORST = {"max_abs_spacing_error_m": "max", "max_abs_accel_follower_mps2": "max",
         "min_gap_m": "min", "accel_ratio_max": "max"}


def point_override(mode: str, loss: float, seed: int, relay: str = "none") -> dict:
    extra = deep_merge(loss_fragment(loss), {
        "leader": {"mode": mode}, "sensors": dict(AUTOMOTIVE_RADAR),
        "controller": {"name": "dmpc"}, "simulation": {"seed": seed}})
    return extra if relay == "none" else deep_merge(extra, {"beacons": {"relay": relay}})


def run_id(mode: str, loss: float, seed: int, relay: str = "none") -> str:
    tag = "" if relay == "none" else f"-{relay.replace('+', '_')}"
    return f"{mode}{tag}-loss{loss:g}-seed{seed}"


def _point(scenario: str, mode: str, loss: float, seed: int, duration: float | None,
           runs_dir: str, relay: str = "none", override: str | None = None) -> dict:
    summary = _execute(scenario, point_override(mode, loss, seed, relay), duration, runs_dir,
                       run_id(mode, loss, seed, relay), override)
    return _row(mode, loss, seed, summary, relay)


def _row(mode: str, loss: float, seed: int, summary: dict, relay: str = "none") -> dict:
    control = (summary.get("routing") or {}).get("control", {})
    return {"leader": mode, "relay": relay, "loss": loss, "seed": seed,
            **{k: summary.get(k) for k in METRICS + COUNTS},
            "beacon_delivery_ratio": summary.get("beacon_delivery_ratio"),
            "relay_inbox_updates": control.get("inbox_updates", 0)}


def confidence_halfwidth(values: np.ndarray, level: float = 0.95) -> float:
    """Half-width of the Student-t confidence interval of the mean of ``values``."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.5 + level / 2, n - 1) * values.std(ddof=1) / np.sqrt(n))


def aggregate(runs: pd.DataFrame) -> pd.DataFrame:
    """Per leader mode, relay mode and loss: mean, 95% CI half-width and worst of each
    metric; sums of the counts."""
    out = []
    if "relay" not in runs:
        runs = runs.assign(relay="none")
    for (mode, relay, loss), part in runs.groupby(["leader", "relay", "loss"], sort=False):
        row = {"leader": mode, "relay": relay, "loss": loss, "seeds": len(part)}
        for key in METRICS:
            values = pd.to_numeric(part[key], errors="coerce").dropna().to_numpy()
            row[f"{key}_mean"] = float(values.mean()) if len(values) else np.nan
            row[f"{key}_ci95"] = confidence_halfwidth(values)
            row[f"{key}_worst"] = (float(getattr(values, WORST[key])()) if len(values)
                                   else np.nan)
        for key in COUNTS:
            row[key] = int(pd.to_numeric(part[key], errors="coerce").fillna(0).sum())
        row["beacon_delivery_ratio"] = float(part["beacon_delivery_ratio"].mean())
        if "relay_inbox_updates" in part:
            row["relay_inbox_updates"] = float(part["relay_inbox_updates"].mean())
        out.append(row)
    return pd.DataFrame(out)


def markdown_table(table: pd.DataFrame, seeds: int, duration_s: float,
                   title: str = "straight_road") -> str:
    lines = [f"Scenario {title}, DMPC, automotive radar, i.i.d. beacon loss, {seeds} seeds of "
             f"{duration_s:g} s per row: mean +- 95% CI half-width (Student t) over the seeds, "
             "worst run in brackets; collisions and CBF violations summed.", "",
             "| leader | relay | loss | max abs spacing error [m] | "
             "max follower abs accel [m/s^2] | min gap [m] | accel ratio max | collisions | "
             "CBF violations | safe-mode steps | beacons delivered |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for _, r in table.iterrows():
        cells = [r["leader"], r.get("relay", "none"), f"{100 * r['loss']:g}%"]
        for key in METRICS:
            cells.append(f"{r[key + '_mean']:.3f} +- {r[key + '_ci95']:.3f} "
                         f"({r[key + '_worst']:.3f})")
        cells += [str(r["collisions"]), str(r["cbf_violations"]),
                  str(r["steps_barrier_safe"]), f"{r['beacon_delivery_ratio']:.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def sensitivity_figure(table: pd.DataFrame, scenario: str = "straight_road") -> Figure:
    """Three metrics vs loss with 95% confidence bands of the mean, and the counts."""
    relayed = "relay" in table and table["relay"].nunique() > 1
    fig = Figure(figsize=(19 if relayed else 15, 4.2), layout="constrained")
    axes = fig.subplots(1, 5 if relayed else 4)
    panels = (("max_abs_spacing_error_m", "max |spacing error| [m]"),
              ("max_abs_accel_follower_mps2", "max follower |accel| [m/s^2]"),
              ("min_gap_m", "min gap [m]"))
    if "relay" not in table:
        table = table.assign(relay="none")
    colours = {mode: f"C{k}" for k, mode in enumerate(dict.fromkeys(table["leader"]))}
    for ax, (key, label) in zip(axes[:3], panels, strict=True):
        for (mode, relay), part in table.groupby(["leader", "relay"], sort=False):
            part = part.sort_values("loss")
            x = 100 * part["loss"].to_numpy()
            mean, ci = part[f"{key}_mean"].to_numpy(), part[f"{key}_ci95"].to_numpy()
            (line,) = ax.plot(x, mean, marker="o", color=colours[mode],
                              linestyle="-" if relay == "none" else "--",
                              label=mode if relay == "none" else f"{mode}, {relay}")
            low = mean - ci
            if key == "max_abs_spacing_error_m":  # metres to centimetres: log scale
                low = np.maximum(low, 0.5 * np.nanmin(mean))
            ax.fill_between(x, low, mean + ci, color=line.get_color(), alpha=0.2)
        if key == "max_abs_spacing_error_m":
            ax.set_yscale("log")
        ax.set(xlabel="beacon loss [%]", ylabel=label, title=label.split(" [")[0])
        ax.grid(alpha=0.3)
    axes[0].legend(title="leader, relay (band: 95% CI of the mean)", fontsize=8)
    ax = axes[3]
    groups = list(dict.fromkeys(zip(table["leader"], table["relay"], strict=True)))
    width = 0.8 / max(len(groups), 1)
    losses = sorted(table["loss"].unique())
    for m, (mode, relay) in enumerate(groups):
        part = table[(table["leader"] == mode) & (table["relay"] == relay)]
        part = part.set_index("loss").reindex(losses)
        ax.bar(np.arange(len(losses)) + m * width,
               (part["collisions"] + part["cbf_violations"]).to_numpy(), width,
               color=colours[mode], hatch="" if relay == "none" else "//")
    ax.set_xticks(np.arange(len(losses)) + 0.4 - width / 2,
                  [f"{100 * v:g}" for v in losses])
    total = int((table["collisions"] + table["cbf_violations"]).sum())
    ax.set(xlabel="beacon loss [%]", ylabel="collisions + CBF violations (sum over seeds)",
           title=f"safety: {total} in all runs")
    ax.set_ylim(bottom=0, top=max(1.0, ax.get_ylim()[1]))
    ax.grid(alpha=0.3)
    if relayed:
        relay_gain_panel(axes[4], table, colours)
    fig.suptitle(f"Loss sensitivity: DMPC with CBF on {scenario}, automotive radar")
    return fig


def relay_gain_panel(ax, table: pd.DataFrame, colours: dict) -> None:
    """Mean max |spacing error| with each relay mode over that without, vs loss: below 1
    relaying helps; where the line meets 1 it stops helping."""
    key = "max_abs_spacing_error_m_mean"
    for mode, part in table.groupby("leader", sort=False):
        base = part[part["relay"] == "none"].set_index("loss")[key]
        for relay, other in part[part["relay"] != "none"].groupby("relay", sort=False):
            ratio = (other.set_index("loss")[key] / base).dropna().sort_index()
            ax.plot(100 * ratio.index.to_numpy(), ratio.to_numpy(), marker="o",
                    color=colours[mode], linestyle="--", label=f"{mode}, {relay}")
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.axhline(0.7, color="k", linewidth=0.8, linestyle=":")
    ax.set(xlabel="beacon loss [%]", ylabel="max |spacing error|: relayed / single-hop",
           title="what relaying changes (dotted: -30%)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def sensitivity_experiment(scenario: Path, out: Path, seeds: int, modes: tuple[str, ...],
                           losses: tuple[float, ...], duration: float | None,
                           workers: int | None, relays: tuple[str, ...] = RELAYS,
                           override: Path | None = None) -> pd.DataFrame:
    """Run every point (reusing run folders made from the same config and code, as the
    other experiments do), write runs, table and figure. ``override``: a TOML file merged
    into every run's scenario."""
    start = time.perf_counter()
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    override = None if override is None else str(override)
    rows, todo = [], []
    for mode in modes:
        for relay in relays:
            for loss in losses:
                for seed in range(seeds):
                    summary = _reused(runs, run_id(mode, loss, seed, relay), str(scenario),
                                      point_override(mode, loss, seed, relay), duration,
                                      override)
                    if summary is not None:
                        rows.append(_row(mode, loss, seed, summary, relay))
                    else:
                        todo.append((str(scenario), mode, loss, seed, duration, str(runs),
                                     relay, override))
    rows += _pool_rows(_point, todo, "experiment sensitivity", workers, len(rows))
    frame = pd.DataFrame(rows)
    frame["leader"] = pd.Categorical(frame["leader"], categories=list(modes), ordered=True)
    frame["relay"] = pd.Categorical(frame["relay"], categories=list(relays), ordered=True)
    frame = frame.sort_values(["leader", "relay", "loss", "seed"]).reset_index(drop=True)
    frame["relay"] = frame["relay"].astype(str)
    frame["leader"] = frame["leader"].astype(str)
    frame.to_csv(out / "runs.csv", index=False)
    table = aggregate(frame)
    table.to_csv(out / "table.csv", index=False)
    from dynaroute_sumo.config import load_scenario

    duration_s = duration or load_scenario(scenario, override).simulation.duration_s
    (out / "table.md").write_text(markdown_table(table, seeds, duration_s,
                                                 scenario_title(scenario, override)))
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    sensitivity_figure(table, scenario_title(scenario, override)).savefig(
        figures / "sensitivity.png", dpi=110)
    (out / "timing.txt").write_text(f"{len(todo)} runs in {time.perf_counter() - start:.0f} s "
                                    f"wall ({len(rows) - len(todo)} reused)\n")
    return table
