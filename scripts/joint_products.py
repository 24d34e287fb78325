#!/usr/bin/env python3
"""What ``joint.products = "blas"`` changes against the default ``"einsum"``: how often a
decision moves, by how much, and what the optimiser's time gains.

    .venv/bin/python scripts/joint_products.py [SEEDS] [DURATION_S] [CONDITIONS]

defaults: 2 seeds, 10 s, conditions straight_case1,multihop,straight_case2,lane_merge.

- Same states: in the einsum run, every deciding step's instance is solved again by a
  copy of the optimiser (its state before the step) with blas products. Reported: the
  share of decisions whose executed vector differs, the largest relative difference of
  the executed Y and J, and the median ratio of the two solves' CPU time on the same
  instance (robust on a loaded machine: both solves run back to back).
- Whole runs: the same seed run with blas; PDR and the mean executed Y and J of each run
  (the runs part at the first decision that differs).
"""

from __future__ import annotations

import contextlib
import copy
import sys
import tempfile
import time
from pathlib import Path

import joint_condition
import pandas as pd

from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.sim.runner import execute

PROG = "joint_products"
CONDITIONS = ("straight_case1", "multihop", "straight_case2", "lane_merge")


class _BlasProbe:
    """Solves each deciding step's instance a second time with blas products, on a copy
    of the optimiser, and keeps both decisions (the run itself is the einsum one)."""

    def __init__(self):
        self.rows: list[dict] = []

    def __call__(self, original, runner, inst):
        twin = copy.deepcopy(runner.optimizer)
        # copied before the einsum solve fills the instance's caches (its tables), so
        # that the blas solve builds its own and the CPU ratio compares like with like
        fast = copy.copy(inst)
        fast.products = "blas"
        start = time.process_time()
        d = original(runner, inst)
        cpu = time.process_time() - start
        if d is None:
            return d
        keep, runner.optimizer = runner.optimizer, twin
        try:
            start = time.process_time()
            b = original(runner, fast)
            cpu_b = time.process_time() - start
        finally:
            runner.optimizer = keep
        self.rows.append({"same": d.x.tobytes() == b.x.tobytes(),
                          "dY": abs(b.Y - d.Y) / max(abs(d.Y), 1e-12),
                          "dJ": abs(b.J - d.J) / max(abs(d.J), 1e-12),
                          "cpu_ratio": cpu_b / max(cpu, 1e-9)})
        return d


def _config(condition: str, seed: int, duration: float, products: str) -> ScenarioConfig:
    """The condition's joint run with ``products``, or exit 2 with one line."""
    return joint_condition.config(PROG, condition, seed, duration, {
        "joint": {"scheme": "joint", "products": products},
        "data": {"enabled": True, "router": "dynaroute"}})


def _run(condition: str, config: ScenarioConfig, probe: bool) -> dict:
    seed, products = config.simulation.seed, config.joint.products
    with tempfile.TemporaryDirectory() as tmp:
        p = _BlasProbe()
        with (joint_condition.decide_wrapped(p) if probe else contextlib.nullcontext()):
            summary, folder = execute(config, Path(tmp), "products", plots=False)
        records = pd.read_parquet(folder / "scheme.parquet")
    row = {"condition": condition, "seed": seed, "products": products, "pdr": summary["pdr"],
           "Y_mean": records["Y"].mean(), "J_mean": records["J"].mean()}
    if probe:
        same = pd.DataFrame(p.rows)
        row.update(decisions=len(same), differ=int((~same["same"]).sum()),
                   dY_max=same["dY"].max(), dJ_max=same["dJ"].max(),
                   cpu_ratio=same["cpu_ratio"].median())
    return row


def main(argv: list[str]) -> int:
    seeds, duration, conditions, _ = joint_condition.seeds_duration_conditions(
        PROG, argv, 2, CONDITIONS)
    # every run's config before the first line of the table: bad input leaves no table
    configs = {(c, s, p): _config(c, s, duration, p) for c in conditions
               for s in range(seeds) for p in ("einsum", "blas")}
    print("| condition | seed | decisions | differ (same states) | max rel. dY | max rel. dJ "
          "| CPU blas / einsum | PDR einsum | PDR blas | mean Y einsum | mean Y blas |")
    print("|" + " --- |" * 11)
    for c in conditions:
        for s in range(seeds):
            e = _run(c, configs[c, s, "einsum"], probe=True)
            b = _run(c, configs[c, s, "blas"], probe=False)
            print(f"| {c} | {s} | {e['decisions']} | {e['differ']} | {e['dY_max']:.1e} | "
                  f"{e['dJ_max']:.1e} | {e['cpu_ratio']:.2f} | {e['pdr']:.4f} | "
                  f"{b['pdr']:.4f} | {e['Y_mean']:.4f} | {b['Y_mean']:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
