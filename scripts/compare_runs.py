#!/usr/bin/env python3
"""Print the key summary metrics of several run folders side by side.

    python scripts/compare_runs.py results/straight_road/*/
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

COLUMNS = ("scenario", "controller", "seed", "collisions", "min_gap_m",
           "max_abs_spacing_error_m", "rms_spacing_error_m", "max_abs_accel_follower_mps2",
           "spacing_error_ratio_max", "accel_ratio_max", "real_time_factor")


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    rows = {}
    for arg in argv:
        path = Path(arg) / "summary.json"
        if not path.is_file():
            print(f"compare_runs: error: {path} not found (not a run folder)", file=sys.stderr)
            return 2
        summary = json.loads(path.read_text())
        rows[Path(arg).name] = {key: summary.get(key) for key in COLUMNS}
    with pd.option_context("display.width", 200, "display.max_columns", None):
        print(pd.DataFrame.from_dict(rows, orient="index").T.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
