"""Per-follower amplification of the sinusoidal leader's oscillation, one line per run.

    .venv/bin/python scripts/string_stability.py RUN_DIR [RUN_DIR ...]

For each run folder (made with ``[leader] mode = "sinusoid"``): the speed ratio of each
follower of platoon p0 against its predecessor after the first period, and the largest
spacing-error amplitude (``sim.metrics.oscillation_ratios``, the figures'
``string_stability.png``).
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import pandas as pd

from dynaroute_sumo.sim.metrics import oscillation_ratios


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    for run in map(Path, argv):
        try:
            ts = pd.read_parquet(run / "timeseries.parquet")
            config = json.loads((run / "summary.json").read_text())
            sin = tomllib.loads((run / "config.toml").read_text()).get("leader", {}).get(
                "sinusoid", {})
        except (OSError, ValueError) as exc:
            print(f"{run}: not a finished run folder ({exc})", file=sys.stderr)
            return 2
        # after the first period, as the figure
        ratios = oscillation_ratios(ts, sin.get("start_s", 0.0)
                                    + 1.0 / sin.get("frequency_hz", 0.2))
        p0 = ratios[(ratios["platoon"] == "p0") & (ratios["index"] > 0)]
        speed = ", ".join(f"{r:.2f}" for r in p0["speed_ratio"])
        print(f"{run.name}: controller {config.get('controller')}, speed ratios of p0's "
              f"followers {speed}; largest spacing-error amplitude "
              f"{p0['spacing_error_amplitude_m'].max():.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
