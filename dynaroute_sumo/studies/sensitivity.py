"""Loss-sensitivity study: how DMPC platoons degrade as beacons are lost, per leader mode.

``dynaroute experiment sensitivity`` (``make sensitivity``) runs the straight road with
DMPC for every leader mode (``profile``, ``stochastic``, ``traffic``; vehicles/leader.py)
and every beacon loss level, 5 seeds each, with the automotive radar of
vehicles/sensors.py (150 m, sigma 0.1 m and 0.1 m/s, 10 Hz) and single-hop beacons
(``relay = none``). A loss level L is i.i.d.: every beacon is lost with probability L
(``channel.loss_model = "markov"`` with the Gilbert-Elliott chain held in its good state
and ``loss_good = loss_bad = L``), so 0 is a perfect channel and 1 means no beacon after
t = 0. It writes

- ``runs.csv``: one row per run (the summary metrics below);
- ``table.csv`` and ``table.md``: per leader mode and loss, the mean over the seeds with
  the half-width of its 95% confidence interval (Student t with seeds - 1 degrees of
  freedom: mean +- t s / sqrt(n)), the worst run, and the collisions and CBF violations
  summed over the seeds;
- ``figures/sensitivity.png``: max |spacing error|, max follower |accel| and min gap vs
  loss, one line per leader mode with its 95% confidence band of the mean, and the
  collisions + CBF violations summed over the seeds.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats

from dynaroute_sumo.config import deep_merge
from dynaroute_sumo.studies.experiment import _execute, _pool_rows, _reused, scenario_title
from dynaroute_sumo.vehicles.sensors import AUTOMOTIVE_RADAR

LEADER_MODES = ("profile", "stochastic", "traffic")
LOSS_LEVELS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99, 1.0)
METRICS = ("max_abs_spacing_error_m", "max_abs_accel_follower_mps2", "min_gap_m",
           "accel_ratio_max")
COUNTS = ("collisions", "cbf_violations", "steps_barrier_safe", "solver_failures")
WORST = {"max_abs_spacing_error_m": "max", "max_abs_accel_follower_mps2": "max",
         "min_gap_m": "min", "accel_ratio_max": "max"}


def loss_fragment(loss: float) -> dict:
    """The override that makes every beacon lost with probability ``loss`` (i.i.d.)."""
    return {"channel": {"loss_model": "markov", "markov": {
        "p_gb": 0.0, "p_bg": 1.0, "loss_good": loss, "loss_bad": loss}}}


def point_override(mode: str, loss: float, seed: int) -> dict:
    return deep_merge(loss_fragment(loss), {
        "leader": {"mode": mode}, "sensors": dict(AUTOMOTIVE_RADAR),
        "controller": {"name": "dmpc"}, "simulation": {"seed": seed}})


def run_id(mode: str, loss: float, seed: int) -> str:
    return f"{mode}-loss{loss:g}-seed{seed}"


def _point(scenario: str, mode: str, loss: float, seed: int, duration: float | None,
           runs_dir: str, override: str | None = None) -> dict:
    summary = _execute(scenario, point_override(mode, loss, seed), duration, runs_dir,
                       run_id(mode, loss, seed), override)
    return _row(mode, loss, seed, summary)


def _row(mode: str, loss: float, seed: int, summary: dict) -> dict:
    return {"leader": mode, "loss": loss, "seed": seed,
            **{k: summary.get(k) for k in METRICS + COUNTS},
            "beacon_delivery_ratio": summary.get("beacon_delivery_ratio")}


def confidence_halfwidth(values: np.ndarray, level: float = 0.95) -> float:
    """Half-width of the Student-t confidence interval of the mean of ``values``."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.5 + level / 2, n - 1) * values.std(ddof=1) / np.sqrt(n))


def aggregate(runs: pd.DataFrame) -> pd.DataFrame:
    """Per leader mode and loss: mean, 95% CI half-width and worst of each metric; sums of
    the counts."""
    out = []
    for (mode, loss), part in runs.groupby(["leader", "loss"], sort=False):
        row = {"leader": mode, "loss": loss, "seeds": len(part)}
        for key in METRICS:
            values = pd.to_numeric(part[key], errors="coerce").dropna().to_numpy()
            row[f"{key}_mean"] = float(values.mean()) if len(values) else np.nan
            row[f"{key}_ci95"] = confidence_halfwidth(values)
            row[f"{key}_worst"] = (float(getattr(values, WORST[key])()) if len(values)
                                   else np.nan)
        for key in COUNTS:
            row[key] = int(pd.to_numeric(part[key], errors="coerce").fillna(0).sum())
        row["beacon_delivery_ratio"] = float(part["beacon_delivery_ratio"].mean())
        out.append(row)
    return pd.DataFrame(out)


def markdown_table(table: pd.DataFrame, seeds: int, duration_s: float,
                   title: str = "straight_road") -> str:
    lines = [f"Scenario {title}, DMPC, automotive radar, i.i.d. beacon loss, {seeds} seeds of "
             f"{duration_s:g} s per row: mean +- 95% CI half-width (Student t) over the seeds, "
             "worst run in brackets; collisions and CBF violations summed.", "",
             "| leader | loss | max abs spacing error [m] | max follower abs accel [m/s^2] | "
             "min gap [m] | accel ratio max | collisions | CBF violations | "
             "safe-mode steps | beacons delivered |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for _, r in table.iterrows():
        cells = [r["leader"], f"{100 * r['loss']:g}%"]
        for key in METRICS:
            cells.append(f"{r[key + '_mean']:.3f} +- {r[key + '_ci95']:.3f} "
                         f"({r[key + '_worst']:.3f})")
        cells += [str(r["collisions"]), str(r["cbf_violations"]),
                  str(r["steps_barrier_safe"]), f"{r['beacon_delivery_ratio']:.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def sensitivity_figure(table: pd.DataFrame, scenario: str = "straight_road") -> Figure:
    """Three metrics vs loss with 95% confidence bands of the mean, and the counts."""
    fig = Figure(figsize=(15, 4.2), layout="constrained")
    axes = fig.subplots(1, 4)
    panels = (("max_abs_spacing_error_m", "max |spacing error| [m]"),
              ("max_abs_accel_follower_mps2", "max follower |accel| [m/s^2]"),
              ("min_gap_m", "min gap [m]"))
    for ax, (key, label) in zip(axes[:3], panels, strict=True):
        for mode, part in table.groupby("leader", sort=False):
            part = part.sort_values("loss")
            x = 100 * part["loss"].to_numpy()
            mean, ci = part[f"{key}_mean"].to_numpy(), part[f"{key}_ci95"].to_numpy()
            (line,) = ax.plot(x, mean, marker="o", label=mode)
            low = mean - ci
            if key == "max_abs_spacing_error_m":  # metres to centimetres: log scale
                low = np.maximum(low, 0.5 * np.nanmin(mean))
            ax.fill_between(x, low, mean + ci, color=line.get_color(), alpha=0.2)
        if key == "max_abs_spacing_error_m":
            ax.set_yscale("log")
        ax.set(xlabel="beacon loss [%]", ylabel=label, title=label.split(" [")[0])
        ax.grid(alpha=0.3)
    axes[0].legend(title="leader (band: 95% CI of the mean)", fontsize=8)
    ax = axes[3]
    modes = list(dict.fromkeys(table["leader"]))
    width = 0.8 / max(len(modes), 1)
    losses = sorted(table["loss"].unique())
    for m, mode in enumerate(modes):
        part = table[table["leader"] == mode].set_index("loss").reindex(losses)
        ax.bar(np.arange(len(losses)) + m * width,
               (part["collisions"] + part["cbf_violations"]).to_numpy(), width, label=mode)
    ax.set_xticks(np.arange(len(losses)) + 0.4 - width / 2,
                  [f"{100 * v:g}" for v in losses])
    total = int((table["collisions"] + table["cbf_violations"]).sum())
    ax.set(xlabel="beacon loss [%]", ylabel="collisions + CBF violations (sum over seeds)",
           title=f"safety: {total} in all runs")
    ax.set_ylim(bottom=0, top=max(1.0, ax.get_ylim()[1]))
    ax.grid(alpha=0.3)
    fig.suptitle(f"Loss sensitivity: DMPC with CBF on {scenario}, automotive radar")
    return fig


def sensitivity_experiment(scenario: Path, out: Path, seeds: int, modes: tuple[str, ...],
                           losses: tuple[float, ...], duration: float | None,
                           workers: int | None, override: Path | None = None) -> pd.DataFrame:
    """Run every point (reusing run folders made from the same config and code, as the
    other experiments do), write runs, table and figure. ``override``: a TOML file merged
    into every run's scenario."""
    start = time.perf_counter()
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    override = None if override is None else str(override)
    rows, todo = [], []
    for mode in modes:
        for loss in losses:
            for seed in range(seeds):
                summary = _reused(runs, run_id(mode, loss, seed), str(scenario),
                                  point_override(mode, loss, seed), duration, override)
                if summary is not None:
                    rows.append(_row(mode, loss, seed, summary))
                else:
                    todo.append((str(scenario), mode, loss, seed, duration, str(runs),
                                 override))
    rows += _pool_rows(_point, todo, "experiment sensitivity", workers, len(rows))
    frame = pd.DataFrame(rows)
    frame["leader"] = pd.Categorical(frame["leader"], categories=list(modes), ordered=True)
    frame = frame.sort_values(["leader", "loss", "seed"]).reset_index(drop=True)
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
