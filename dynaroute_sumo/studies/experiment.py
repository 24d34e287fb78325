"""Experiment 2 of the paper: platoon dynamics under packet loss, every controller.

``dynaroute experiment platoon`` runs the straight road for each controller
under each channel condition and seed, on a process pool, then writes

- ``table.csv`` and ``table.md``: the summary metrics per controller and
  condition, aggregated over the seeds (worst case where a bound matters);
- ``figures/platoon_<controller>.png``: gap, speed and acceleration of the 8
  vehicles, one row per case (the paper's figures 5-7 and 9-11), seed 0;
- ``runs/<controller>-<condition>-seed<k>/``: every run folder.

Conditions: ``case1`` and ``case2`` are the scenario's cases (the paper's
channel; overload); ``iid30`` and ``bursty30`` pin the loss at 30% with the
Gilbert-Elliott process alone, i.i.d. (p_gb + p_bg = 1) and bursty (mean bad
spell 4.3 steps); ``iid99`` and ``loss100``: communication failing. All of these
with the paper's prearranged leader profile and the ideal radar.

Where communication matters (issue 14): the ``stoch_*`` conditions drive the leaders
by the profile plus an Ornstein-Uhlenbeck acceleration (sigma 0.5 m/s^2, tau 2 s) and
the ``traffic_*`` ones by SUMO's car-following behind traffic whose front vehicle
brakes at random times (vehicles/leader.py); in both the leader broadcasts its own
prediction over the horizon only, and every follower has the automotive radar of
vehicles/sensors.py. ``stoch_case2data`` is case 2 with data flows on (every platoon
vehicle sends 10 packets/s to the nearest RSU, routed by DynaRoute), so the overload
includes data traffic; ``stoch_ideal_iid30`` is ``stoch_iid30`` with the ideal radar,
to tell the radar's noise from the leader's unpredictability. Beacons are single-hop
(``relay = none``) in all of these.

Where routing can help control: ``stoch_case1data``, ``stoch_case2data``,
``stoch_iid50data``, ``traffic_case1data`` and ``traffic_iid50data`` have data flows on
(as ``stoch_case2data``) and single-hop beacons; the same with ``_relay`` appended relay
the leader's and the predecessor's beacons along the platoon and through the RSUs
(``beacons.relay = "platoon+rsu"``), as packets that share queues, slots and contention
with the data. ``iid50`` is the loss level of the sensitivity study (:func:`loss_fragment`:
every transmission, each relayed hop and retry included, lost with probability 0.5),
whereas ``iid30`` and the other Gilbert-Elliott conditions hold a link's state for the
step (a retry on the same link within the step fares as the first attempt did);
``stoch_ge50`` and ``stoch_ge50_relay`` (no data flows) are 50% loss of that kind.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from tqdm import tqdm

from dynaroute_sumo.config import deep_merge, load_scenario
from dynaroute_sumo.sim.folders import (
    FolderLock,
    ensure_folder,
    move_aside,
    remove_stale_tmp,
    reusable,
    run_key,
)
from dynaroute_sumo.studies.pool import run_pool

PRESETS = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "presets"
# The paper's Table-1 channel (161 m V2V links), the preset's [channel] table.
TABLE1_CHANNEL = tomllib.loads((PRESETS / "channel_paper_table1.toml").read_text())["channel"]

CONTROLLERS = ("dmpc", "cacc", "ploeg", "acc")


def _markov(p_gb: float, p_bg: float) -> dict:
    return {"channel": {"loss_model": "markov",
                        "markov": {"p_gb": p_gb, "p_bg": p_bg, "loss_good": 0.0,
                                   "loss_bad": 1.0}}}


CONDITIONS: dict[str, dict] = {
    "case1": {"case": 1},
    "case2": {"case": 2},
    "iid30": {"case": 1, **_markov(0.3, 0.7)},
    "bursty30": {"case": 1, **_markov(0.1, 0.7 / 3.0)},
    # communication failing: 99% i.i.d. loss, and no beacon at all after t = 0
    "iid99": {"case": 1, **_markov(0.99, 0.01)},
    "loss100": {"case": 1, "channel": {"loss_model": "markov", "markov": {
        "p_gb": 1.0, "p_bg": 0.0, "loss_good": 1.0, "loss_bad": 1.0}}},
    # the paper's Table-1 channel instead of the ns-3 calibration
    "table1": {"case": 1, "channel": TABLE1_CHANNEL},
}


def loss_fragment(loss: float) -> dict:
    """The override that loses every transmission of a control message, beacon or relayed
    hop, with probability ``loss``, independently (the loss level of the sensitivity study
    and of the ``iid50`` conditions)."""
    return {"channel": {"loss_model": "markov", "markov": {
        "p_gb": 0.0, "p_bg": 1.0, "loss_good": loss, "loss_bad": loss}}}


def _leader(mode: str) -> dict:
    """An unforeseeable leader and the automotive radar (module docstring)."""
    from dynaroute_sumo.vehicles.sensors import AUTOMOTIVE_RADAR

    return {"leader": {"mode": mode}, "sensors": dict(AUTOMOTIVE_RADAR)}


# Where communication matters: unforeseeable leaders, noisy radar (issue 14).
LEADER_CONDITIONS: dict[str, dict] = {
    f"{prefix}_{name}": deep_merge(CONDITIONS[name], _leader(mode))
    for prefix, mode, names in (
        ("stoch", "stochastic", ("case1", "case2", "iid30", "bursty30", "iid99", "loss100")),
        ("traffic", "traffic", ("case1", "iid30", "iid99", "loss100")))
    for name in names}
LEADER_CONDITIONS["stoch_case2data"] = deep_merge(
    LEADER_CONDITIONS["stoch_case2"], {"data": {"enabled": True, "router": "dynaroute"}})
# The same stochastic leader with the ideal radar: what the radar's noise costs.
LEADER_CONDITIONS["stoch_ideal_iid30"] = deep_merge(CONDITIONS["iid30"],
                                                   {"leader": {"mode": "stochastic"}})
CONDITIONS.update(LEADER_CONDITIONS)

# Where routing can help control: data flows on, beacons single-hop or also relayed.
DATA_FLOWS = {"data": {"enabled": True, "router": "dynaroute"}}
RELAYED = {"beacons": {"relay": "platoon+rsu"}}
RELAY_CONDITIONS: dict[str, dict] = {}
for _name, _base in (
        ("stoch_case1data", LEADER_CONDITIONS["stoch_case1"]),
        ("stoch_case2data", LEADER_CONDITIONS["stoch_case2"]),
        ("stoch_iid50data", deep_merge({"case": 1, **loss_fragment(0.5)},
                                       _leader("stochastic"))),
        ("traffic_case1data", LEADER_CONDITIONS["traffic_case1"]),
        ("traffic_iid50data", deep_merge({"case": 1, **loss_fragment(0.5)},
                                         _leader("traffic")))):
    RELAY_CONDITIONS[_name] = deep_merge(_base, DATA_FLOWS)
    RELAY_CONDITIONS[f"{_name}_relay"] = deep_merge(RELAY_CONDITIONS[_name], RELAYED)
# The same 50% as a Gilbert-Elliott state held for the step (as iid30): relaying then
# helps only over other links, not by retrying the lost one.
RELAY_CONDITIONS["stoch_ge50"] = deep_merge({"case": 1, **_markov(0.5, 0.5)},
                                           _leader("stochastic"))
RELAY_CONDITIONS["stoch_ge50_relay"] = deep_merge(RELAY_CONDITIONS["stoch_ge50"], RELAYED)
CONDITIONS.update(RELAY_CONDITIONS)

# (summary key, how seeds are combined)
TABLE_COLUMNS = (
    ("collisions", "sum"), ("min_gap_m", "min"), ("max_abs_spacing_error_m", "max"),
    ("rms_spacing_error_m", "mean"), ("max_abs_accel_follower_mps2", "max"),
    ("spacing_error_ratio_max", "max"), ("accel_ratio_max", "max"),
    ("cbf_violations", "sum"), ("cbf_decrease_violations", "sum"),
    ("steps_barrier_radar", "sum"), ("steps_barrier_safe", "sum"),
    ("solver_failures", "sum"), ("dmpc_solve_ms_median", "median"),
    ("dmpc_solve_ms_p99", "max"), ("beacon_delivery_ratio", "mean"),
)


def _run_point(scenario: str, controller: str, condition: str, seed: int,
               duration: float | None, runs_dir: str, fragment: dict | None = None,
               override: str | None = None) -> dict:
    """One run, in a worker process; returns its summary with the point's labels.
    ``fragment``: the condition's TOML fragment (default: ``CONDITIONS[condition]``)."""
    summary = _execute(scenario, _platoon_point_extra(controller, condition, seed, fragment),
                       duration, runs_dir, f"{controller}-{condition}-seed{seed}", override)
    return {**summary, "controller": controller, "condition": condition, "seed": seed}


def _config(scenario: str, extra: dict, duration: float | None, override: str | None = None):
    """The point's config: the scenario, the user's ``--override`` file applied to every
    run, then the point's own settings (which win)."""
    if duration is not None:
        extra = deep_merge(extra, {"simulation": {"duration_s": duration}})
    return load_scenario(scenario, override, extra=extra)


def _execute(scenario: str, extra: dict, duration: float | None, runs_dir: str,
             run_id: str, override: str | None = None) -> dict:
    from dynaroute_sumo.sim.runner import execute

    summary, _ = execute(_config(scenario, extra, duration, override), Path(runs_dir), run_id,
                         plots=False)
    return summary


def _reused(runs: Path, run_id: str, scenario: str, extra: dict, duration: float | None,
            override: str | None = None) -> dict | None:
    """The summary of ``runs/run_id`` if it was made from this very config and code.

    A folder of the same name made otherwise (another duration, an edited
    scenario, another override or code) is moved into ``stale/`` beside ``runs/``,
    never reused.
    """
    folder = runs / run_id
    if reusable(folder, run_key(_config(scenario, extra, duration, override))):
        return _load_summary(folder / "summary.json")
    if folder.is_dir() and any(folder.iterdir()):
        move_aside(folder, runs.parent / "stale")
    return None


def _prepare(out: Path) -> Path:
    runs = ensure_folder(out / "runs")
    remove_stale_tmp(runs)
    return runs


def _pool_rows(fn, jobs: list[tuple], desc: str, workers: int | None, done: int = 0
               ) -> list[dict]:
    """Run ``fn(*job)`` for every job on the process pool with a progress bar."""
    rows: list[dict] = []
    with tqdm(total=len(jobs) + done, initial=done, desc=desc, unit="run",
              disable=None) as bar:
        for row in run_pool(fn, jobs, workers):
            rows.append(row)
            bar.update(1)
    return rows


def platoon_experiment(scenario: Path, out: Path, seeds: int, controllers: tuple[str, ...],
                       conditions: tuple[str, ...], duration: float | None,
                       workers: int | None, user_conditions: dict[str, dict] | None = None,
                       override: Path | None = None) -> pd.DataFrame:
    """Run every point (reusing run folders made from the same config and code), write
    table and figures. One experiment per ``out`` at a time. ``user_conditions``: name ->
    TOML fragment, conditions of the user's conditions file; ``override``: a TOML file
    merged into the scenario for every run (each point's settings still win)."""
    with FolderLock(out, "experiment"):
        return _platoon_experiment(scenario, out, seeds, controllers, conditions, duration,
                                   workers, user_conditions or {},
                                   None if override is None else str(override))


# Extra rows with ``--scheme joint``: the DMPC under the joint routing-control scheme
# (data flows on, routed by DynaRoute through joint/scheme.py).
SCHEME_ROWS = {"dmpc_joint": ("dmpc", "joint")}


def _platoon_point_extra(controller: str, condition: str, seed: int,
                         fragment: dict | None = None) -> dict:
    fragment = CONDITIONS[condition] if fragment is None else fragment
    name, scheme = SCHEME_ROWS.get(controller, (controller, None))
    extra = deep_merge(fragment, {"controller": {"name": name},
                                  "simulation": {"seed": seed}})
    if scheme is not None:
        extra = deep_merge(extra, {"joint": {"scheme": scheme},
                                   "data": {"enabled": True, "router": "dynaroute"}})
    return extra


def _platoon_experiment(scenario: Path, out: Path, seeds: int, controllers: tuple[str, ...],
                        conditions: tuple[str, ...], duration: float | None,
                        workers: int | None, user_conditions: dict[str, dict],
                        override: str | None) -> pd.DataFrame:
    runs = _prepare(out)
    fragments = {cond: user_conditions.get(cond, CONDITIONS.get(cond)) for cond in conditions}
    points = [(c, cond, s) for c in controllers for cond in conditions for s in range(seeds)]
    rows, todo = [], []
    for c, cond, s in points:
        summary = _reused(runs, f"{c}-{cond}-seed{s}", str(scenario),
                          _platoon_point_extra(c, cond, s, fragments[cond]), duration, override)
        if summary is not None:
            # the labels last: a dmpc_joint row's summary says controller "dmpc"
            rows.append({**summary, "controller": c, "condition": cond, "seed": s})
        else:
            todo.append((c, cond, s))
    rows += _pool_rows(_run_point, [(str(scenario), c, cond, s, duration, str(runs),
                                     fragments[cond], override)
                                    for c, cond, s in todo], "experiment platoon", workers,
                       len(rows))
    table = aggregate(pd.DataFrame(rows), controllers, conditions)
    table.to_csv(out / "table.csv", index=False)
    (out / "table.md").write_text(markdown_table(
        table, seeds, scenario_title(scenario, override)))
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    for controller in controllers:
        for suffix, wanted in (("", ("case1", "case2")),
                               ("_leaders", ("stoch_iid30", "traffic_iid30")),
                               ("_relays", ("stoch_case2data", "stoch_case2data_relay"))):
            cases = [cond for cond in wanted if cond in conditions]
            if cases:
                fig = platoon_cases_figure(runs, controller, cases)
                fig.savefig(figures / f"platoon_{controller}{suffix}.png", dpi=110)
    return table


def _load_summary(path: Path) -> dict:
    import json

    return json.loads(path.read_text())


def aggregate(runs: pd.DataFrame, controllers, conditions) -> pd.DataFrame:
    """One row per controller and condition: each metric combined over the seeds."""
    out = []
    for controller in controllers:
        for condition in conditions:
            part = runs[(runs["controller"] == controller) & (runs["condition"] == condition)]
            row = {"controller": controller, "condition": condition, "seeds": len(part)}
            for key, how in TABLE_COLUMNS:
                values = pd.to_numeric(part[key], errors="coerce").dropna()
                row[key] = getattr(values, how)() if len(values) else np.nan
            out.append(row)
    return pd.DataFrame(out)


def scenario_title(scenario: Path | str, override: str | Path | None = None) -> str:
    """How a table names the scenario actually run: its ``name``, and the override."""
    name = load_scenario(scenario, override).name
    return name + (f" with {Path(override).name}" if override is not None else "")


def markdown_table(table: pd.DataFrame, seeds: int, title: str = "straight_road") -> str:
    """The table as Markdown, with the way each column combines the seeds."""
    how = dict(TABLE_COLUMNS)
    header = ["controller", "condition"] + [f"{k} ({how[k]})" for k, _ in TABLE_COLUMNS]
    lines = [f"Scenario {title}, {seeds} seeds per row.", "",
             "| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for _, r in table.iterrows():
        cells = [r["controller"], r["condition"]]
        for key, _ in TABLE_COLUMNS:
            v = r[key]
            if pd.isna(v):
                cells.append("-")
            elif how[key] == "sum":  # counts
                cells.append(str(int(v)))
            else:
                cells.append(f"{v:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def platoon_cases_figure(runs: Path, controller: str, cases: list[str]) -> Figure:
    """Gap, speed, acceleration of every vehicle, one row per case (seed 0)."""
    from dynaroute_sumo.sim.plots import PANELS, vehicle_lines

    fig = Figure(figsize=(15, 3.8 * len(cases)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(cases), 3))
    for row, case in zip(axes, cases, strict=True):
        ts = pd.read_parquet(runs / f"{controller}-{case}-seed0" / "timeseries.parquet")
        for ax, (column, label, name) in zip(row, PANELS, strict=True):
            vehicle_lines(ax, ts, column)
            ax.set(xlabel="time [s]", ylabel=label, title=f"{name}, {case}")
            ax.grid(alpha=0.3)
        row[-1].legend(ncol=2, fontsize=7, loc="lower left")
    from dynaroute_sumo.sim.plots import CONTROLLER_NAMES

    fig.suptitle(f"Experiment 2, {CONTROLLER_NAMES.get(controller, controller)}: platoon "
                 "dynamics under packet loss (seed 0)")
    return fig


# ---------------------------------------------------------------------------
# Experiment 1: throughput and end-to-end delay vs network load and packet interval

ROUTER_NAMES = ("dynaroute", "erp", "dmpc_routing", "gpsr")
# The methods by the paper's names; GPSR is an extra baseline, not in the paper.
PAPER_NAMES = {"dynaroute": "DynaRoute", "dynaroute_qa": "DynaRoute + queue term (opt-in)",
               "erp": "ERP", "dmpc_routing": "DMPC-based routing",
               "gpsr": "GPSR (extra baseline)",
               "dynaroute_joint": "DynaRoute, joint scheme (eq. 25)",
               "dynaroute_table1": "DynaRoute, Table-1 channel",
               "erp_table1": "ERP, Table-1 channel"}
# Variants: a router plus [data] settings. dynaroute_qa is the opt-in data.queue_aware.
VARIANTS = {"dynaroute": {"router": "dynaroute"},
            "dynaroute_qa": {"router": "dynaroute", "queue_aware": True},
            "erp": {"router": "erp"}, "dmpc_routing": {"router": "dmpc_routing"},
            "gpsr": {"router": "gpsr"},
            # with --scheme joint only; "scheme" goes to [joint], not [data] (_network_extra)
            "dynaroute_joint": {"router": "dynaroute", "scheme": "joint"},
            # the paper's Table-1 channel (eq. 17, 161 m V2V links) as one extra condition
            "dynaroute_table1": {"router": "dynaroute", "channel": TABLE1_CHANNEL},
            "erp_table1": {"router": "erp", "channel": TABLE1_CHANNEL}}
# The DynaRoute variant each ERP is compared with in verdict.md.
VERDICT_PAIRS = {"dynaroute": "erp", "dynaroute_qa": "erp", "dynaroute_table1": "erp_table1"}
SATURATION_LOADS_PPS = (5.0, 10.0, 20.0, 40.0, 80.0)
SATURATION_SHARE = 0.95  # L_sat: the load at which throughput reaches 95% of its peak
RELATIVE_LOADS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)  # x L_sat, Poisson
RELATIVE_INTERVALS = (0.5, 2.0)  # periodic at 1 / (x L_sat)
ABLATION_AT = 1.0  # x DynaRoute's L_sat
# Multi-hop on the straight road: case 2's background traffic relays for the
# platoons, towards a single RSU 400 m to 1000 m ahead of them, on the calibrated
# default channel (the SINR rule: V2V links reach 700 m, succeeding less the longer
# they are; the rate of each hop from its SINR). The ``*_table1`` variants run the
# paper's Table-1 channel (eq. 17, 161 m links) as one extra condition.
NETWORK_SETUP = {"case": 2, "rsu": {"positions_m": [[1500.0, 15.0]]},
                 "channel": {"rsu_range_m": 400.0}, "data": {"enabled": True}}


NETWORK_KEYS = ("throughput_bps", "mean_e2e_delay_s", "p95_e2e_delay_s", "pdr",
                "packets_created", "packets_delivered", "packets_unaccounted", "mean_hops",
                "collisions")
# (per-run key, column of the aggregated tables, scale)
METRICS = (("pdr", "pdr", 1.0), ("throughput_bps", "throughput_mbps", 1e-6),
           ("mean_e2e_delay_s", "delay_ms", 1e3), ("p95_e2e_delay_s", "p95_delay_ms", 1e3),
           ("mean_hops", "hops", 1.0))


def _network_point(scenario: str, run_id: str, data: dict, seed: int,
                   duration: float | None, runs_dir: str, override: str | None = None) -> dict:
    summary = _execute(scenario, _network_extra(data, seed), duration, runs_dir, run_id,
                       override)
    return _network_row(run_id, summary)


def _network_extra(data: dict, seed: int) -> dict:
    """A network point's config overrides: NETWORK_SETUP, the variant's [data] settings,
    its channel (Table-1 variants) and its "scheme" (to joint.scheme)."""
    data = dict(data)
    channel = data.pop("channel", {})
    scheme = data.pop("scheme", None)
    extra = deep_merge(NETWORK_SETUP, {"data": data, "channel": channel,
                                       "simulation": {"seed": seed}})
    return deep_merge(extra, {"joint": {"scheme": scheme}}) if scheme else extra


def _network_row(run_id: str, summary: dict) -> dict:
    """The per-run row: metrics, drops by reason, DynaRoute's decision counts."""
    row = {"run_id": run_id, **{k: summary.get(k) for k in NETWORK_KEYS}}
    for reason, n in summary.get("packets_dropped", {}).items():
        row[f"drop_{reason}"] = n
    routing = summary.get("routing") or {}
    row["decisions"] = routing.get("decisions", 0)
    for key in ("staying_below_clamp", "status_zero"):
        row[key] = routing.get(key, 0)
    for factor, n in (routing.get("changed") or {}).items():
        row[f"changed_{factor}"] = n
    for key in ("ip_planned", "ip_executed", "ip_succeeded", "ip_failed", "ip_missed",
                "ip_cancelled"):
        row[key] = routing.get(key, 0)
    return row


def _run_points(scenario: Path, runs: Path, points: list[tuple[str, dict, int, dict]],
                duration: float | None, workers: int | None, desc: str,
                override: str | None = None) -> pd.DataFrame:
    """points: (run id, [data] settings, seed, labels); finished runs are reused."""
    rows, todo = [], []
    for run_id, data, seed, labels in points:
        summary = _reused(runs, run_id, str(scenario), _network_extra(data, seed), duration,
                          override)
        if summary is not None:
            rows.append({**labels, "seed": seed, **_network_row(run_id, summary)})
        else:
            todo.append((run_id, data, seed, labels))
    fresh = _pool_rows(_network_point, [(str(scenario), r, d, s, duration, str(runs), override)
                                        for r, d, s, _ in todo], desc, workers, len(rows))
    by_id = {r["run_id"]: r for r in fresh}
    rows += [{**labels, "seed": seed, **by_id[run_id]} for run_id, _, seed, labels in todo]
    return pd.DataFrame(rows)


def t_interval(values) -> tuple[float, float, int]:
    """(mean, half-width of the 95% Student-t interval, n) over the seeds."""
    from scipy import stats

    x = pd.to_numeric(pd.Series(values), errors="coerce").dropna().to_numpy(float)
    n = len(x)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(x[0]), float("nan"), 1
    half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / np.sqrt(n))
    return float(x.mean()), half, n


def saturation_load(loads, throughput) -> float:
    """L_sat: where the mean throughput curve (linear between the measured loads) first
    reaches ``SATURATION_SHARE`` of its peak [packets/s per vehicle]."""
    loads, tp = np.asarray(loads, float), np.asarray(throughput, float)
    order = np.argsort(loads)
    loads, tp = loads[order], tp[order]
    target = SATURATION_SHARE * tp.max()
    k = int(np.argmax(tp >= target))
    if k == 0:
        return float(loads[0])
    x0, x1, y0, y1 = loads[k - 1], loads[k], tp[k - 1], tp[k]
    return float(x0 + (target - y0) / (y1 - y0) * (x1 - x0)) if y1 > y0 else float(x1)


def _summarise(rows: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Mean and 95% t half-width of every metric, drops as shares of the packets created."""
    out = []
    for labels, part in rows.groupby(keys, sort=False):
        labels = labels if isinstance(labels, tuple) else (labels,)
        row = dict(zip(keys, labels, strict=True))
        row["seeds"] = len(part)
        for key, column, scale in METRICS:
            mean, half, _ = t_interval(part[key])
            row[column], row[f"{column}_ci"] = mean * scale, half * scale
        created = part["packets_created"].sum()
        for reason in ("queue_full", "retries", "deadline", "no_route"):
            column = f"drop_{reason}"
            row[column] = float(part[column].sum() / created) if column in part and created \
                else 0.0
        row["unaccounted"] = int(part["packets_unaccounted"].sum())
        decisions = part["decisions"].sum()
        for key in [c for c in part.columns if c.startswith("changed_")] + [
                "staying_below_clamp", "status_zero"]:
            row[f"share_{key}"] = float(part[key].sum() / decisions) if decisions else np.nan
        out.append(row)
    return pd.DataFrame(out)


def network_experiment(scenario: Path, out: Path, seeds: int, routers: tuple[str, ...],
                       relative_loads: tuple[float, ...],
                       relative_intervals: tuple[float, ...], duration: float | None,
                       workers: int | None, saturation_loads: tuple[float, ...] =
                       SATURATION_LOADS_PPS, saturation_seeds: int = 2,
                       queue_aware: bool = True, ablation: bool = True,
                       override: Path | None = None, scheme: str | None = None
                       ) -> pd.DataFrame:
    """Experiment 1 at operating points relative to each variant's saturation load.

    1. L_sat per variant from a Poisson load sweep (``saturation.csv/md``).
    2. Poisson loads x L_sat and periodic intervals 1 / (x L_sat), ``seeds`` each:
       ``table.csv/md`` (mean with 95% t-interval, drops by reason) and figures 1-4.
    3. The ablation at ``ABLATION_AT`` x DynaRoute's L_sat: each factor of eq. 19
       removed in turn, with the share of relay decisions it changes
       (``ablation.csv/md``); ``verdict.md``: the ratios the README quotes.
    ``override``: a TOML file merged into the scenario for every run (under the set-up).
    """
    with FolderLock(out, "experiment"):
        return _network_experiment(scenario, out, seeds, routers, relative_loads,
                                   relative_intervals, duration, workers, saturation_loads,
                                   saturation_seeds, queue_aware, ablation,
                                   None if override is None else str(override), scheme)


def _network_experiment(scenario, out, seeds, routers, relative_loads, relative_intervals,
                        duration, workers, saturation_loads, saturation_seeds, queue_aware,
                        ablation, override=None, scheme=None) -> pd.DataFrame:
    runs = _prepare(out)
    variants = [v for v in VARIANTS if VARIANTS[v]["router"] in routers
                and (queue_aware or v != "dynaroute_qa")
                and VARIANTS[v].get("scheme") in (None, scheme)]
    sat_points = [(f"sat-{v}-load{x:g}-seed{s}", {**VARIANTS[v], "load_pps": x}, s,
                   {"variant": v, "load_pps": x})
                  for v in variants for x in saturation_loads for s in range(saturation_seeds)]
    sat_rows = _run_points(scenario, runs, sat_points, duration, workers,
                           "experiment network: saturation", override)
    curve = sat_rows.groupby(["variant", "load_pps"], sort=False)["throughput_bps"].mean()
    l_sat = {v: saturation_load(curve[v].index, curve[v].to_numpy()) for v in variants}
    sat = curve.reset_index().assign(l_sat_pps=lambda d: d["variant"].map(l_sat),
                                     method=lambda d: d["variant"].map(PAPER_NAMES))
    sat.to_csv(out / "saturation.csv", index=False)
    (out / "saturation.md").write_text(_saturation_markdown(sat, saturation_seeds))

    points = []
    for v in variants:
        for x in relative_loads:
            load = x * l_sat[v]
            points += [(f"{v}-rel{x:g}-load{load:.4g}-seed{s}",
                        {**VARIANTS[v], "arrival": "poisson", "load_pps": load}, s,
                        {"axis": "load", "variant": v, "relative": x, "value": load})
                       for s in range(seeds)]
        for x in relative_intervals:
            interval = 1.0 / (x * l_sat[v])
            points += [(f"{v}-irel{x:g}-interval{interval:.4g}-seed{s}",
                        {**VARIANTS[v], "arrival": "periodic", "interval_s": interval}, s,
                        {"axis": "interval", "variant": v, "relative": x, "value": interval})
                       for s in range(seeds)]
    factors = ("staying_time", "node_weight", "direction_ratio", "velocity_variance",
               "success_probability")
    full_in_grid = any(np.isclose(x, ABLATION_AT) for x in relative_loads)
    if ablation and "dynaroute" in variants:
        load = ABLATION_AT * l_sat["dynaroute"]
        if not full_in_grid:  # the full model's point is not in the grid: run it here
            points += [(f"ablation-all-load{load:.4g}-seed{s}",
                        {"router": "dynaroute", "load_pps": load}, s,
                        {"axis": "ablation", "variant": "all factors",
                         "relative": ABLATION_AT, "value": load}) for s in range(seeds)]
        for f in factors:
            keep = [g for g in factors if g != f]
            points += [(f"ablation-no_{f}-load{load:.4g}-seed{s}",
                        {"router": "dynaroute", "load_pps": load, "path_factors": keep}, s,
                        {"axis": "ablation", "variant": f"without {f}", "relative": ABLATION_AT,
                         "value": load}) for s in range(seeds)]
    rows = _run_points(scenario, runs, points, duration, workers, "experiment network",
                       override)
    rows.to_csv(out / "runs.csv", index=False)
    main = rows[rows["axis"] != "ablation"]
    table = _summarise(main, ["axis", "variant", "relative", "value"])
    table.insert(2, "method", table["variant"].map(PAPER_NAMES))
    table.insert(3, "l_sat_pps", table["variant"].map(l_sat))
    table.to_csv(out / "table.csv", index=False)
    (out / "table.md").write_text(f"Scenario {scenario_title(scenario, override)}, experiment "
                                  "1's multi-hop set-up. " + _network_markdown(table, seeds))
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    for name, axis, key, label in (
            ("fig1_throughput_vs_load", "load", "throughput_mbps", "throughput [Mbit/s]"),
            ("fig2_delay_vs_load", "load", "delay_ms", "mean end-to-end delay [ms]"),
            ("fig3_throughput_vs_interval", "interval", "throughput_mbps",
             "throughput [Mbit/s]"),
            ("fig4_delay_vs_interval", "interval", "delay_ms", "mean end-to-end delay [ms]")):
        fig = _network_figure(table[table["axis"] == axis], key, label, axis, seeds)
        fig.savefig(figures / f"{name}.png", dpi=110)
    if ablation and "dynaroute" in variants:
        full = main[(main["axis"] == "load") & (main["variant"] == "dynaroute")
                    & np.isclose(main["relative"], ABLATION_AT)].assign(variant="all factors")
        parts = ([full] if full_in_grid else []) + [rows[rows["axis"] == "ablation"]]
        abl = _summarise(pd.concat(parts), ["variant"])
        abl.to_csv(out / "ablation.csv", index=False)
        shares = table[(table["axis"] == "load") & (table["variant"] == "dynaroute")]
        (out / "ablation.md").write_text(_ablation_markdown(abl, factors, l_sat["dynaroute"],
                                                            seeds)
                                         + _shares_markdown(shares, factors))
    (out / "verdict.md").write_text(_verdict(table, l_sat))
    return rows


def _fmt(mean: float, half: float, digits: int) -> str:
    if np.isnan(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} +- {half:.{digits}f}"


def _saturation_markdown(sat: pd.DataFrame, seeds: int) -> str:
    lines = [f"Saturation load L_sat: where the mean throughput ({seeds} seeds, Poisson) "
             f"first reaches {SATURATION_SHARE:.0%} of its peak over the loads swept, "
             "interpolated linearly.", "",
             "| method | L_sat [pkt/s per vehicle] | " + " | ".join(
                 f"{x:g} pkt/s [Mbit/s]" for x in sorted(sat["load_pps"].unique())) + " |",
             "|" + " --- |" * (2 + sat["load_pps"].nunique())]
    for v, part in sat.groupby("variant", sort=False):
        part = part.sort_values("load_pps")
        lines.append(f"| {PAPER_NAMES[v]} | {part['l_sat_pps'].iloc[0]:.1f} | " + " | ".join(
            f"{t / 1e6:.3f}" for t in part["throughput_bps"]) + " |")
    return "\n".join(lines) + "\n"


def _network_markdown(table: pd.DataFrame, seeds: int) -> str:
    lines = [f"Mean with 95% Student-t interval over {seeds} seeds; drops as shares of the "
             "packets created (queue_full / retries / deadline / no_route).", "",
             "| axis | x L_sat | load or interval | method | PDR | throughput [Mbit/s] | "
             "mean delay [ms] | p95 delay [ms] | hops | drops qf / re / dl / nr |",
             "|" + " --- |" * 10]
    for _, r in table.iterrows():
        value = f"{r['value']:.3g} pkt/s" if r["axis"] == "load" else f"{r['value']:.3g} s"
        drops = " / ".join(f"{r[f'drop_{k}']:.3f}" for k in
                           ("queue_full", "retries", "deadline", "no_route"))
        lines.append(
            f"| {r['axis']} | {r['relative']:g} | {value} | {r['method']} | "
            f"{_fmt(r['pdr'], r['pdr_ci'], 3)} | "
            f"{_fmt(r['throughput_mbps'], r['throughput_mbps_ci'], 3)} | "
            f"{_fmt(r['delay_ms'], r['delay_ms_ci'], 1)} | "
            f"{_fmt(r['p95_delay_ms'], r['p95_delay_ms_ci'], 1)} | "
            f"{r['hops']:.2f} | {drops} |")
    return "\n".join(lines) + "\n"


def _ablation_markdown(abl: pd.DataFrame, factors, load: float, seeds: int) -> str:
    full = abl[abl["variant"] == "all factors"].iloc[0]
    lines = [f"DynaRoute at {ABLATION_AT:g} x its L_sat ({load:.1f} packets/s per vehicle), "
             f"{seeds} seeds, mean with 95% t-interval. 'decisions changed': the share of "
             "the full model's relay decisions (at least two candidates with progress) "
             "whose chosen relay differs when that factor is set to 1, counted in the "
             "full-model runs.", "",
             "| eq. 19 | throughput [Mbit/s] | mean delay [ms] | p95 delay [ms] | PDR | "
             "decisions changed |", "|" + " --- |" * 6]
    for _, r in abl.iterrows():
        name = r["variant"]
        factor = name.removeprefix("without ")
        share = "-" if name == "all factors" else f"{full[f'share_changed_{factor}']:.3f}"
        lines.append(f"| {name} | {_fmt(r['throughput_mbps'], r['throughput_mbps_ci'], 3)} | "
                     f"{_fmt(r['delay_ms'], r['delay_ms_ci'], 1)} | "
                     f"{_fmt(r['p95_delay_ms'], r['p95_delay_ms_ci'], 1)} | "
                     f"{_fmt(r['pdr'], r['pdr_ci'], 3)} | {share} |")
    lines += ["", f"In the full-model runs: a candidate's staying time (eq. 14) fell below "
              f"the packet's remaining lifetime in {full['share_staying_below_clamp']:.3f} "
              f"of the relay decisions; a candidate had vehicle status 0 (eq. 20) in "
              f"{full['share_status_zero']:.3f}."]
    return "\n".join(lines) + "\n"


def _shares_markdown(shares: pd.DataFrame, factors) -> str:
    """DynaRoute's relay decisions at every load of the grid: what each term changed."""
    lines = ["", "Shares of DynaRoute's relay decisions, full model, at every load of the "
             "grid (all seeds pooled): changed by removing each factor; with a candidate "
             "whose staying time is below the clamp; with a candidate of status 0.", "",
             "| x L_sat | " + " | ".join(factors) + " | staying < clamp | status 0 |",
             "|" + " --- |" * (len(factors) + 3)]
    for _, r in shares.sort_values("relative").iterrows():
        cells = [f"{r[f'share_changed_{f}']:.3f}" for f in factors]
        cells += [f"{r['share_staying_below_clamp']:.3f}", f"{r['share_status_zero']:.3f}"]
        lines.append(f"| {r['relative']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _verdict(table: pd.DataFrame, l_sat: dict) -> str:
    """The ratios the README quotes, computed from table.csv."""
    lines = ["Ratios computed from table.csv (means over the seeds). 'x L_sat' is each "
             "method's own saturation load; 'CI apart' says whether the two 95% "
             "intervals are disjoint.", "",
             "| axis | x L_sat | compared | throughput ratio | CI apart | mean delay ratio | "
             "CI apart |", "|" + " --- |" * 7]
    base = table.set_index(["axis", "variant", "relative"])
    for (axis, variant, rel), r in base.iterrows():
        partner = VERDICT_PAIRS.get(variant)
        if partner is None or (axis, partner, rel) not in base.index:
            continue
        e = base.loc[(axis, partner, rel)]
        cells = []
        for key in ("throughput_mbps", "delay_ms"):
            apart = abs(r[key] - e[key]) > r[f"{key}_ci"] + e[f"{key}_ci"]
            cells += [f"{r[key] / e[key]:.2f}", "yes" if apart else "no"]
        lines.append(f"| {axis} | {rel:g} | {PAPER_NAMES[variant]} / {PAPER_NAMES[partner]} | "
                     + " | ".join(cells) + " |")
    lines += ["", "| method | L_sat [pkt/s per vehicle] | L_sat / ERP's |", "| --- | --- | --- |"]
    for v, x in l_sat.items():
        lines.append(f"| {PAPER_NAMES[v]} | {x:.1f} | {x / l_sat.get('erp', np.nan):.2f} |")
    return "\n".join(lines) + "\n"


def _network_figure(part: pd.DataFrame, key: str, label: str, axis: str,
                    seeds: int) -> Figure:
    fig = Figure(figsize=(6.8, 4.6), layout="constrained")
    ax = fig.subplots()
    for variant, rows in part.groupby("variant", sort=False):
        rows = rows.sort_values("value")
        ax.errorbar(rows["value"], rows[key], yerr=rows[f"{key}_ci"], marker="o", capsize=3,
                    label=PAPER_NAMES[variant],
                    linestyle=":" if variant.endswith("_table1")
                    else "--" if variant in ("gpsr", "dynaroute_qa") else "-")
    from matplotlib.ticker import FuncFormatter, NullFormatter

    ax.set(xscale="log", xlabel="network load [packets/s per vehicle]" if axis == "load"
           else "packet interval [s]", ylabel=label)
    from matplotlib.ticker import LogLocator

    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_title(f"{label.split(' [')[0]} vs {axis}: mean with 95% t-interval, {seeds} seeds"
                 f"\n(points at {', '.join(f'{x:g}' for x in sorted(part['relative'].unique()))}"
                 " x each method's saturation load)", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


# ---------------------------------------------------------------------------
# The joint scheme against the decoupled ones (issue: eqs. 24-25)

STOCHASTIC = {"leader": {"mode": "stochastic"}}
SCHEME_CONDITIONS = {
    # the straight road as it is (step time on the straight road)
    "straight_case1": ("straight_road", {"case": 1}),
    # the conditions the claim is judged on, fixed before tuning: case 2 overload with
    # data on, the lane merge and experiment 1's multi-hop set-up at 20 packets/s per
    # vehicle, each with the stochastic leader
    "straight_case2": ("straight_road", {"case": 2, **STOCHASTIC}),
    "lane_merge": ("lane_merge", STOCHASTIC),
    "multihop": ("straight_road", {**NETWORK_SETUP, "data": {"load_pps": 20.0},
                                   **STOCHASTIC}),
    # the multi-hop set-up with the beacons also relayed (platoon and RSU): routing decides
    # which followers' control copies data spoils (J_comm over the relayed paths)
    "multihop_relay": ("straight_road", {**NETWORK_SETUP, "data": {"load_pps": 20.0},
                                         "beacons": {"relay": "platoon+rsu"}, **STOCHASTIC}),
    # the same on the paper's Table-1 channel (issue 13's extra condition)
    "multihop_table1": ("straight_road", deep_merge(NETWORK_SETUP, {
        "channel": TABLE1_CHANNEL, "data": {"load_pps": 20.0}, **STOCHASTIC})),
}
JOINT_KEYS = ("throughput_bps", "pdr", "mean_e2e_delay_s", "max_abs_spacing_error_m",
              "max_abs_spacing_error_offset_m",
              "max_abs_accel_follower_mps2", "collisions", "cbf_violations",
              "median_step_time_ms", "scheme_solve_ms_median", "min_gap_m", "scheme_steps",
              "joint_steps_with_offsets", "joint_steps_non_greedy", "joint_steps_held")
# the network's counts of the joint scheme's planned first hops and of control copies sent
# past a held or planned data packet (the runs' ``routing`` block)
PLANNED_KEYS = ("ip_executed", "ip_succeeded", "control_past_held")
PAIRED_KEYS = (("pdr", "PDR"), ("max_abs_accel_follower_mps2", "max |a| [m/s^2]"),
               ("min_gap_m", "min gap [m]"))


def _joint_extra(scenarios: str, scheme: str, condition: str, seed: int,
                 spec: tuple[str, dict] | None = None) -> tuple[str, dict]:
    """(scenario folder, extra) of a point; ``spec`` is the condition's (folder, fragment),
    by default ``SCHEME_CONDITIONS[condition]``; the folder is a name under ``scenarios``
    or a path."""
    from dynaroute_sumo.joint.scheme import SCHEME_ROUTER

    folder, extra = SCHEME_CONDITIONS[condition] if spec is None else spec
    extra = deep_merge(extra, {"joint": {"scheme": scheme}, "simulation": {"seed": seed},
                               "data": {"enabled": True, "router": SCHEME_ROUTER[scheme]}})
    return str(Path(scenarios) / folder), extra


def _joint_row(scheme: str, condition: str, seed: int, summary: dict) -> dict:
    routing = summary.get("routing") or {}
    return {"scheme": scheme, "condition": condition, "seed": seed,
            **{k: summary.get(k) for k in JOINT_KEYS},
            **{k: routing.get(k, 0) for k in PLANNED_KEYS}}


def _joint_point(scenarios: str, scheme: str, condition: str, seed: int,
                 duration: float | None, runs_dir: str, spec: tuple[str, dict] | None = None,
                 override: str | None = None) -> dict:
    scenario, extra = _joint_extra(scenarios, scheme, condition, seed, spec)
    summary = _execute(scenario, extra, duration, runs_dir, f"{scheme}-{condition}-seed{seed}",
                       override)
    return _joint_row(scheme, condition, seed, summary)


def joint_experiment(scenarios: Path, out: Path, seeds: int, schemes: tuple[str, ...],
                     duration: float | None, workers: int | None,
                     conditions: dict[str, tuple[str, dict]] | None = None,
                     override: Path | None = None) -> pd.DataFrame:
    """Every scheme x condition x seed; finished runs of the same config and code are
    reused, so an interrupted experiment resumes. One experiment per ``out``.
    ``conditions``: name -> (scenario folder, fragment), default ``SCHEME_CONDITIONS``;
    ``override``: a TOML file merged into every run's scenario."""
    with FolderLock(out, "experiment"):
        return _joint_experiment(scenarios, out, seeds, schemes, duration, workers,
                                 conditions or SCHEME_CONDITIONS,
                                 None if override is None else str(override))


def _joint_experiment(scenarios: Path, out: Path, seeds: int, schemes: tuple[str, ...],
                      duration: float | None, workers: int | None,
                      conditions: dict[str, tuple[str, dict]] = SCHEME_CONDITIONS,
                      override: str | None = None) -> pd.DataFrame:
    runs = _prepare(out)
    points = [(sc, cond, s) for sc in schemes for cond in conditions
              for s in range(seeds)]
    rows, todo = [], []
    for sc, cond, s in points:
        summary = _reused(runs, f"{sc}-{cond}-seed{s}", *_joint_extra(
            str(scenarios), sc, cond, s, conditions[cond]), duration, override)
        if summary is not None:
            rows.append(_joint_row(sc, cond, s, summary))
        else:
            todo.append((sc, cond, s))
    rows += _pool_rows(_joint_point, [(str(scenarios), sc, cond, s, duration, str(runs),
                                       conditions[cond], override)
                                      for sc, cond, s in todo], "experiment joint", workers,
                       len(rows))
    table = pd.DataFrame(rows).sort_values(["condition", "scheme", "seed"])
    table.to_csv(out / "runs.csv", index=False)
    agg = table.groupby(["condition", "scheme"]).agg(
        throughput_mbps=("throughput_bps", lambda x: x.mean() / 1e6),
        throughput_sd=("throughput_bps", lambda x: x.std(ddof=0) / 1e6),
        pdr=("pdr", "mean"), delay_ms=("mean_e2e_delay_s", lambda x: 1e3 * x.mean()),
        max_err_m=("max_abs_spacing_error_m", "max"),
        max_err_offset_m=("max_abs_spacing_error_offset_m", "max"),
        max_accel=("max_abs_accel_follower_mps2", "max"), min_gap_m=("min_gap_m", "min"),
        collisions=("collisions", "sum"), cbf_violations=("cbf_violations", "sum"),
        step_ms=("median_step_time_ms", "median"),
        optimiser_ms=("scheme_solve_ms_median", "median")).reset_index()
    agg.to_csv(out / "table.csv", index=False)
    lines = ["| condition | scheme | throughput [Mbit/s] | PDR | e2e delay [ms] | max |e| [m] | "
             "max |e'| [m] | max |a| [m/s^2] | min gap [m] | collisions | CBF violations | "
             "step [ms] | optimiser [ms] |", "|" + " --- |" * 13]
    for _, r in agg.iterrows():
        lines.append(f"| {r['condition']} | {r['scheme']} | {r['throughput_mbps']:.3f} +- "
                     f"{r['throughput_sd']:.3f} | {r['pdr']:.3f} | {r['delay_ms']:.1f} | "
                     f"{r['max_err_m']:.3f} | {r['max_err_offset_m']:.3f} | "
                     f"{r['max_accel']:.3f} | {r['min_gap_m']:.2f} | "
                     f"{int(r['collisions'])} | {int(r['cbf_violations'])} | "
                     f"{r['step_ms']:.2f} | {r['optimiser_ms']:.2f} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "paired.md").write_text(paired_table(table))
    (out / "planned.md").write_text(planned_table(table))
    pareto = runs / "joint-multihop-seed0" / "pareto.parquet"
    if pareto.is_file():
        from dynaroute_sumo.sim.plots import pareto_figure

        (out / "figures").mkdir(exist_ok=True)
        pareto_figure(pd.read_parquet(pareto), "Joint optimiser, multi-hop").savefig(
            out / "figures" / "pareto.png", dpi=110)
    return agg


# ---------------------------------------------------------------------------
# The user's own conditions (``--conditions FILE.toml``)


def read_conditions(path: Path, scenario: Path | None, override: Path | None = None
                    ) -> dict[str, dict]:
    """The conditions of a conditions file: each top-level table ``[NAME]`` is a TOML
    fragment merged over the scenario (and the override) for every run of condition NAME.

    Each is loaded once here so that a bad field fails before any run, with the file and
    ``NAME.field`` named. A table may name its own ``scenario`` folder (joint experiment).
    """
    from dynaroute_sumo.config import ConfigError, check_name, read_toml

    data = read_toml(path)
    if not data:
        raise ConfigError(path, "", "expected at least one condition table like [mine]")
    out = {}
    for name, fragment in data.items():
        check_name(name, str(path), name)
        if not isinstance(fragment, dict):
            raise ConfigError(path, name, "expected a table of scenario fields")
        folder = fragment.get("scenario", scenario)
        if not isinstance(folder, str | Path):
            raise ConfigError(path, f"{name}.scenario", "expected a scenario folder")
        try:
            load_scenario(folder, override,
                          extra={k: v for k, v in fragment.items() if k != "scenario"})
        except ConfigError as exc:
            raise ConfigError(path, f"{name}.{exc.field_name}".rstrip("."), exc.expected
                              ) from None
        out[name] = fragment
    return out


def planned_table(table: pd.DataFrame) -> str:
    """Per condition and scheme, summed over seeds: the planned first hops the network
    executed and how many of them succeeded, and the slot offers in which a control copy
    went past a held or planned data packet."""
    lines = ["| condition | scheme | seeds | planned first hops executed | succeeded | share "
             "| control copies past held data |", "|" + " --- |" * 7]
    sums = table.groupby(["condition", "scheme"])[list(PLANNED_KEYS)].sum()
    seeds = table.groupby(["condition", "scheme"])["seed"].nunique()
    for (cond, scheme), r in sums.iterrows():
        executed, succeeded = int(r["ip_executed"]), int(r["ip_succeeded"])
        share = f"{succeeded / executed:.3f}" if executed else "-"
        lines.append(f"| {cond} | {scheme} | {seeds[cond, scheme]} | {executed} | {succeeded} "
                     f"| {share} | {int(r['control_past_held'])} |")
    return "\n".join(lines) + "\n"


def paired_table(table: pd.DataFrame) -> str:
    """Joint minus each other scheme, paired by seed: mean and 95% t-interval; and how
    often the joint scheme executed offsets and non-greedy decisions."""
    from scipy import stats

    lines = ["Joint minus the other scheme, paired by seed (mean [95% t-interval]); the "
             "joint scheme's optimised steps with an executed offset (>= 0.1 m or 0.1 m/s), "
             "with a non-greedy decision, and with a held packet.", "",
             "| condition | vs | seeds | " + " | ".join(label for _, label in PAIRED_KEYS)
             + " | joint: with offsets | non-greedy | held |", "|" + " --- |" * 9]
    for cond, part in table.groupby("condition"):
        joint = part[part["scheme"] == "joint"].set_index("seed")
        if joint.empty:
            continue
        steps = joint["scheme_steps"].sum()
        share = {k: joint[k].sum() / steps if steps else float("nan")
                 for k in ("joint_steps_with_offsets", "joint_steps_non_greedy",
                           "joint_steps_held")}
        for other in sorted(set(part["scheme"]) - {"joint"}):
            base = part[part["scheme"] == other].set_index("seed")
            seeds = joint.index.intersection(base.index)
            cells = []
            for key, _ in PAIRED_KEYS:
                d = (pd.to_numeric(joint.loc[seeds, key])
                     - pd.to_numeric(base.loc[seeds, key])).dropna()
                if len(d) < 2:
                    cells.append(f"{d.mean():+.4f}" if len(d) else "-")
                    continue
                half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
                cells.append(f"{d.mean():+.4f} [{d.mean() - half:+.4f}, {d.mean() + half:+.4f}]")
            lines.append(f"| {cond} | {other} | {len(seeds)} | " + " | ".join(cells)
                         + f" | {share['joint_steps_with_offsets']:.3f} | "
                         f"{share['joint_steps_non_greedy']:.3f} | "
                         f"{share['joint_steps_held']:.3f} |")
    return "\n".join(lines) + "\n"
