"""Writing a run's result files (into the temporary folder of ``sim.folders.RunFolder``).

Layout of ``<out>/<run-id>/``: ``config.toml`` (resolved config),
``timeseries.parquet``, ``beacons.parquet``, ``summary.json``, ``routes.rou.xml`` and ``sumo.log``
(SUMO's own inputs and log, to replay the run in sumo-gui), ``figures/``.
"""

from __future__ import annotations

import json
import math
import platform
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w

from dynaroute_sumo.comm.beacons import BEACON_COLUMNS
from dynaroute_sumo.comm.channel import gilbert_elliott_stationary_loss
from dynaroute_sumo.config import to_toml_dict
from dynaroute_sumo.control.dmpc import BARRIER_RULES
from dynaroute_sumo.control.safety import MODE_NAMES
from dynaroute_sumo.routing.network import DROP_REASONS, PACKET_COLUMNS
from dynaroute_sumo.sim.cosim import RunData
from dynaroute_sumo.sim.metrics import (
    barrier_decrease_violations,
    offset_spacing_error,
    platoon_metrics,
)
from dynaroute_sumo.vehicles.platoon import NO_VEHICLE

# Counted by controllers with a barrier (DMPC); null for the others.
BARRIER_STAT_KEYS = tuple(f"steps_barrier_{name}" for name in BARRIER_RULES) + (
    "barrier_corrections", "barrier_rows_dropped", "plans_contradicted")

SUMMARY_KEYS = (
    "scenario", "controller", "seed", "duration_s", "steps", "collisions", "min_gap_m",
    "max_abs_spacing_error_m", "rms_spacing_error_m", "max_abs_accel_follower_mps2",
    "spacing_error_ratio_max", "accel_ratio_max", "wall_time_s", "real_time_factor",
    "median_step_time_ms", "versions", "beacon_delivery_ratio", "mean_link_sinr_db",
    "cbf_violations", "solver_failures", "packets_created", "packets_delivered",
    "packets_dropped", "pdr", "throughput_bps", "mean_e2e_delay_s", "p95_e2e_delay_s",
    "packets_unaccounted",
)


def timeseries_frame(data: RunData) -> pd.DataFrame:
    """One row per vehicle per step (columns documented in the README)."""
    rec, roster = data.recorder, data.roster
    steps, n = rec.columns["s"].shape
    ids = np.array(roster.ids + ("",), dtype=object)
    c = rec.columns
    return pd.DataFrame({
        "t": np.repeat(rec.t, n),
        "vehicle": np.tile(np.array(roster.ids, dtype=object), steps),
        "platoon": np.tile(roster.platoon.astype(object), steps),
        "role": np.tile(roster.role.astype(object), steps),
        "index": np.tile(roster.index, steps),
        "lane": c["lane"].ravel(),
        "x_m": c["x"].ravel(), "y_m": c["y"].ravel(), "s_m": c["s"].ravel(),
        "speed_mps": c["speed"].ravel(), "accel_mps2": c["accel"].ravel(),
        "accel_cmd_mps2": c["accel_cmd"].ravel(),
        "predecessor": ids[np.where(c["predecessor"] == NO_VEHICLE, n, c["predecessor"])].ravel(),
        "gap_m": c["gap"].ravel(), "lane_gap_m": c["lane_gap"].ravel(),
        "desired_gap_m": c["desired_gap"].ravel(),
        "spacing_error_m": c["spacing_error"].ravel(),
        "cbf_mode": np.array(MODE_NAMES, dtype=object)[c["cbf_mode"].ravel()],
        "cbf_h_m2": c["cbf_h"].ravel(),
        "barrier_rule": np.array(("",) + BARRIER_RULES, dtype=object)[
            c["barrier_rule"].ravel() + 1],
        "safe_action": c["safe_action"].ravel(),
    })


def beacons_frame(data: RunData) -> pd.DataFrame:
    """One row per beacon between two platoon vehicles within range, per step."""
    b = data.beacons
    ids = np.array(data.roster.ids, dtype=object)
    frame = pd.DataFrame({"t": b["t"], "sender": ids[b["sender"]],
                          "receiver": ids[b["receiver"]], "distance_m": b["distance_m"],
                          "sinr_db": b["sinr_db"],
                          "n_contending": b["n_contending"].astype(np.int64),
                          "success": b["success"].astype(bool)})
    return frame[list(BEACON_COLUMNS)]


def packets_frame(data: RunData) -> pd.DataFrame:
    """One row per data packet (columns in network.PACKET_COLUMNS)."""
    rows = [{"id": p.id, "flow": p.flow, "source": p.source, "destination": p.destination,
             "size_bits": p.size_bits, "created_s": p.created_s, "finished_s": p.finished_s,
             "outcome": p.outcome, "reason": p.reason, "hops": max(len(p.path) - 1, 0),
             "path": " ".join(p.path),
             "e2e_delay_s": p.finished_s - p.created_s if p.outcome == "delivered"
             else float("nan")} for p in data.packets]
    return pd.DataFrame(rows, columns=list(PACKET_COLUMNS)).astype(
        {"id": "int64", "size_bits": "int64", "hops": "int64", "created_s": "float64",
         "finished_s": "float64", "e2e_delay_s": "float64"})


def network_metrics(packets: pd.DataFrame, duration_s: float,
                    source_drops: dict[str, int] | None = None) -> dict:
    """Throughput, delivery ratio, delay and the drop reasons; every packet accounted for.

    ``source_drops``: packets refused by their source's full queues, counted per
    source instead of kept as rows (reason ``queue_full``).
    """
    at_source = sum((source_drops or {}).values())
    created = len(packets) + at_source
    outcome = packets["outcome"]
    delivered = packets[outcome == "delivered"]
    dropped = packets[outcome == "dropped"]
    in_flight = int((outcome == "in_flight").sum())
    delay = delivered["e2e_delay_s"]
    reasons = {reason: int((dropped["reason"] == reason).sum()) for reason in DROP_REASONS}
    reasons["queue_full"] += at_source
    return {
        "packets_created": created,
        "packets_delivered": len(delivered),
        "packets_dropped": reasons,
        "packets_dropped_at_source": at_source,
        "packets_in_flight": in_flight,
        "packets_unaccounted": created - len(delivered) - len(dropped) - at_source - in_flight,
        "pdr": len(delivered) / created if created else None,
        "throughput_bps": float(delivered["size_bits"].sum()) / duration_s,
        "mean_e2e_delay_s": float(delay.mean()) if len(delay) else None,
        "p95_e2e_delay_s": float(delay.quantile(0.95)) if len(delay) else None,
        "mean_hops": float(delivered["hops"].mean()) if len(delivered) else None,
    }


def scheme_metrics(records: list[dict]) -> dict:
    """Per-step figures of the joint optimiser or the transmission IP."""
    if not records:
        return {"scheme_steps": 0}
    frame = pd.DataFrame(records)
    out = {"scheme_steps": len(frame),
           "scheme_solve_ms_median": float(frame["solve_ms"].median()),
           "scheme_solve_ms_p99": float(frame["solve_ms"].quantile(0.99)),
           "pareto_front_size_median": float(frame["front_size"].median())}
    if "with_offsets" in frame:  # the routing-control schemes (joint/scheme.py)
        out["joint_steps_with_offsets"] = int(frame["with_offsets"].sum())
        out["joint_steps_non_greedy"] = int(frame["non_greedy"].sum())
        out["joint_steps_held"] = int((frame["held"] > 0).sum())
    if "ip_status" in frame and (frame["ip_status"] != "").any():
        out["ip_status"] = {k: int(v) for k, v in frame["ip_status"].value_counts().items()
                            if k}
    return out


def versions(sumo_version: str) -> dict[str, str]:
    return {"python": platform.python_version(), "sumo": sumo_version,
            "dynaroute_sumo": metadata.version("dynaroute-sumo")}


def summary(data: RunData, ts: pd.DataFrame, beacons: pd.DataFrame,
            packets: pd.DataFrame) -> dict:
    """The run's summary.json content; NaN becomes null."""
    cfg = data.config
    step_ms = sum(data.timings_ms.values())
    loop_s = float(step_ms.sum()) / 1e3
    simulated = cfg.steps * cfg.simulation.step_s
    out = {
        "scenario": cfg.name,
        "controller": cfg.controller.name,
        "seed": cfg.simulation.seed,
        "duration_s": simulated,
        "steps": cfg.steps,
        "case": cfg.case,
        "loss_model": cfg.channel.loss_model,
        "collisions": len(data.collisions),
        **platoon_metrics(ts),
        "cbf_violations": int(np.sum(np.nanmin(np.where(np.isnan(data.recorder.columns["cbf_h"]),
                                                          np.inf, data.recorder.columns["cbf_h"]),
                                                 axis=1) < 0)),
        **barrier_decrease_violations(ts, cfg.controller.dmpc.cbf_alpha),
        "solver_failures": int(data.controller_stats.get("solver_failures", 0)),
        **{key: data.controller_stats.get(key) for key in BARRIER_STAT_KEYS},
        "self_deviation_relaxed": int(data.controller_stats.get("self_deviation_relaxed", 0)),
        "dmpc_solve_ms_median": data.controller_stats.get("dmpc_solve_ms_median"),
        "dmpc_solve_ms_p99": data.controller_stats.get("dmpc_solve_ms_p99"),
        "beacon_delivery_ratio": float(beacons["success"].mean()) if len(beacons) else None,
        "mean_link_sinr_db": float(beacons["sinr_db"].mean()) if len(beacons) else None,
        "beacons_sent": int(len(beacons)),
        "beacons_lost": int((~beacons["success"]).sum()),
        "markov_stationary_loss": gilbert_elliott_stationary_loss(**vars(cfg.channel.markov)),
        "background_vehicles": data.background_vehicles,
        "background_not_inserted": data.background_not_inserted,
        "router": cfg.data.router if cfg.data.enabled else None,
        "scheme": cfg.joint.scheme,
        **scheme_metrics(data.scheme_records),
        **offset_spacing_error(ts, data.scheme_records),
        **network_metrics(packets, simulated, data.source_drops),
        "routing": data.routing_stats,
        "wall_time_s": data.wall_time_s,
        "loop_time_s": loop_s,
        "real_time_factor": simulated / loop_s,
        "median_step_time_ms": float(np.median(step_ms)),
        "step_time_ms": {name: float(np.median(v)) for name, v in data.timings_ms.items()},
        "backend": data.backend,
        "scenario_dir": cfg.directory,
        "collision_events": [vars(c) for c in data.collisions[:100]],
        "merge_completed_s": data.merge_completed_s,
        "final_lanes": {vid: int(lane) for vid, lane in
                        zip(data.roster.ids, data.recorder.columns["lane"][-1], strict=True)},
        "versions": versions(data.sumo_version),
    }
    return _json_safe(out)


def _json_safe(value):
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def new_run_id(controller: str, seed: int) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{controller}-seed{seed}"


def write_results(folder: Path, data: RunData) -> dict:
    """Write config, time series and summary into ``folder``; return the summary."""
    ts = timeseries_frame(data)
    ts.to_parquet(folder / "timeseries.parquet", index=False)
    beacons = beacons_frame(data)
    beacons.to_parquet(folder / "beacons.parquet", index=False)
    packets = packets_frame(data)
    packets.to_parquet(folder / "packets.parquet", index=False)
    if data.scheme_records:
        pd.DataFrame(data.scheme_records).to_parquet(folder / "scheme.parquet", index=False)
    if data.pareto:
        front = data.pareto[0]
        pd.DataFrame({"t": front["t"], "Y": front["Y"], "J": front["J"],
                      "chosen": front["chosen"]}).to_parquet(folder / "pareto.parquet",
                                                             index=False)
    with open(folder / "config.toml", "wb") as fh:
        resolved = to_toml_dict(data.config)
        resolved.pop("directory")
        tomli_w.dump(resolved, fh)
    result = summary(data, ts, beacons, packets)
    (folder / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    return result
