#!/usr/bin/env python3
"""Experiment 1's set-up, one run per router and channel: do the routers deliver?

    .venv/bin/python scripts/network_channel_check.py [--seeds 2] [--duration 5]
        [--load 20] [--out /tmp/network_channel_check]

Runs the straight road with ``NETWORK_SETUP`` of ``studies/experiment.py`` (case 2's
traffic, one RSU at x = 1500 m) for every router on three channels: the calibrated
default (the SINR rule), the same calibrated values with the paper rule
(``loss_model = "paper"``: the defaults before the SINR rule) and the paper's Table-1
channel; prints PDR and mean hops per seed as a markdown table.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from dynaroute_sumo.config import ROUTERS, deep_merge
from dynaroute_sumo.studies.experiment import NETWORK_SETUP, TABLE1_CHANNEL, _execute

CHANNELS = {"calibrated, paper rule": {"loss_model": "paper"},
            "calibrated, SINR rule": {},
            "Table 1, paper rule": TABLE1_CHANNEL}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--load", type=float, default=20.0, help="packets/s per vehicle")
    parser.add_argument("--out", type=Path, default=Path("/tmp/network_channel_check"))
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds: expected at least 1, got {args.seeds}")
    for option, value in (("--duration", args.duration), ("--load", args.load)):
        if not 0 < value < math.inf:
            parser.error(f"{option}: expected a positive finite number, got {value}")
    scenario = str(Path(__file__).resolve().parents[1] / "sumo_scenarios" / "straight_road")
    lines = ["| channel | " + " | ".join(ROUTERS) + " |", "|" + " --- |" * (1 + len(ROUTERS))]
    for name, channel in CHANNELS.items():
        cells = []
        for router in ROUTERS:
            runs = []
            for seed in range(args.seeds):
                extra = deep_merge(NETWORK_SETUP, {
                    "channel": channel, "simulation": {"seed": seed},
                    "data": {"router": router, "load_pps": args.load}})
                run_id = f"{name.replace(', ', '-').replace(' ', '_')}-{router}-seed{seed}"
                summary = _execute(scenario, extra, args.duration, str(args.out), run_id)
                runs.append(summary)
                print(run_id, summary["pdr"], summary.get("mean_hops"),
                      summary.get("routing", {}), file=sys.stderr)
            pdr = ", ".join(f"{s['pdr']:.2f}" for s in runs)
            hops = sorted({f"{s['mean_hops']:.1f}" for s in runs if s.get("mean_hops")})
            cells.append(f"{pdr} ({'-'.join(hops) or '-'} hops)")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
