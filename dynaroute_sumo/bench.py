"""``dynaroute bench``: time the co-simulation loop, libsumo against traci in one run.

Each backend gets one warm-up run and ``repeat`` timed runs of the same
scenario; medians are reported with min and max, because the machine may be
shared and noisy. Per-step times are split into our control (controllers,
manoeuvre, recording), sending the speed / lane commands, SUMO's step, and
reading the states back (subscriptions).
"""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path

import numpy as np

from .config import load_scenario
from .cosim import RunData, run
from .platoon import Roster
from .results import versions
from .sumo import build_network
from .sumo.routes import write_routes

BACKENDS = ("libsumo", "traci")


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def _one_run(config, net: Path, backend: str) -> RunData:
    with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
        routes = write_routes(Path(tmp) / "routes.rou.xml", config, Roster.from_config(config))
        return run(config, net, routes, backend=backend)


def benchmark(scenario_dir: Path, repeat: int, out: Path) -> dict:
    """Run the benchmark, print a table, write ``out`` (JSON); return the report."""
    config = load_scenario(scenario_dir)
    net = build_network(config.directory, config.network)
    simulated = config.steps * config.simulation.step_s
    report: dict = {"scenario": config.name, "steps": config.steps, "repeat": repeat,
                    "vehicles": len(Roster.from_config(config).ids), "backends": {}}
    for backend in BACKENDS:
        _one_run(config, net, backend)  # warm-up: imports, caches, first SUMO start
        loop_s, parts = [], {"control": [], "commands": [], "sumo_step": [], "read_states": []}
        version = ""
        for _ in range(repeat):
            data = _one_run(config, net, backend)
            version = data.sumo_version
            total = sum(data.timings_ms.values())
            loop_s.append(float(total.sum()) / 1e3)
            for name in parts:
                parts[name].append(float(np.median(data.timings_ms[name])))
        report["backends"][backend] = {
            "loop_wall_s": _stats(loop_s),
            "real_time_factor": _stats([simulated / s for s in loop_s]),
            "per_step_ms": {name: _stats(v) for name, v in parts.items()},
        }
    lib, tra = (report["backends"][b]["loop_wall_s"]["median"] for b in BACKENDS)
    report["traci_over_libsumo"] = tra / lib
    report["versions"] = versions(version)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    _print(report, out)
    return report


def _print(report: dict, out: Path) -> None:
    print(f"{report['scenario']}: {report['steps']} steps, {report['vehicles']} vehicles, "
          f"median of {report['repeat']} runs after a warm-up (min-max)")
    for backend, r in report["backends"].items():
        wall, rtf = r["loop_wall_s"], r["real_time_factor"]
        print(f"  {backend:8s} loop {wall['median'] * 1e3:7.1f} ms "
              f"({wall['min'] * 1e3:.1f}-{wall['max'] * 1e3:.1f}), "
              f"real-time factor {rtf['median']:.0f}x")
        for name, s in r["per_step_ms"].items():
            print(f"           {name:12s} {s['median']:.4f} ms/step "
                  f"({s['min']:.4f}-{s['max']:.4f})")
    print(f"  traci / libsumo loop time: {report['traci_over_libsumo']:.1f}x")
    print(f"report: {out}")
