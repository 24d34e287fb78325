#!/usr/bin/env python3
"""Compare run folders.

    python scripts/compare_runs.py RUN_DIR...            key metrics side by side
                                                         (platoon and routing)
    python scripts/compare_runs.py --exact RUN_A RUN_B   identical results, or exit 1

``--exact`` compares the SHA-256 of every parquet file in the two folders and every
summary key except those that measure the machine (wall and loop time, real-time
factor, per-block step times, solve-time medians and p99s, software versions, the
scenario folder's path, which differs between two checkouts): what
a refactoring or a rerun with the same seed must leave unchanged. A parquet file with
a timing column (``solve_ms`` in scheme.parquet, wall-clock by nature) whose bytes
differ is compared again without its timing columns, and the line says so. It
prints one line per difference and exits 1 if there is any.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pandas as pd

COLUMNS = ("scenario", "controller", "seed", "collisions", "min_gap_m",
           "max_abs_spacing_error_m", "rms_spacing_error_m", "max_abs_accel_follower_mps2",
           "spacing_error_ratio_max", "accel_ratio_max", "steps_barrier_safe",
           "beacon_delivery_ratio", "router", "scheme", "pdr", "throughput_bps",
           "mean_e2e_delay_s", "p95_e2e_delay_s", "mean_hops", "real_time_factor")

# Summary keys that describe the machine or the checkout, not the simulation.
TIMING_KEYS = {"wall_time_s", "loop_time_s", "real_time_factor", "median_step_time_ms",
               "step_time_ms", "versions", "scenario_dir"}
TIMING_SUFFIXES = ("_ms_median", "_ms_p99")


def is_timing_key(key: str) -> bool:
    return key in TIMING_KEYS or key.endswith(TIMING_SUFFIXES)


class NotARunFolder(Exception):
    """A folder, or a file in it, that is not what a run writes: one line, exit 2."""


def load_summary(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.is_file():
        raise NotARunFolder(f"{path} not found (not a run folder)")
    try:
        summary = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise NotARunFolder(f"{path}: not a run's summary ({err})") from None
    if not isinstance(summary, dict):
        raise NotARunFolder(f"{path}: not a run's summary (expected a JSON object)")
    return summary


def _parquet(path: Path) -> pd.DataFrame:
    try:
        return pd.read_parquet(path)
    except (OSError, ValueError) as err:  # pyarrow's ArrowInvalid is a ValueError
        raise NotARunFolder(f"{path}: not a parquet file ({err})") from None


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def is_timing_column(name: str) -> bool:
    return name.endswith("_ms")


def equal_without_timing(a: Path, b: Path) -> bool:
    """The two parquet files hold the same rows once their timing columns are dropped."""
    fa, fb = _parquet(a), _parquet(b)
    keep = [c for c in fa.columns if not is_timing_column(c)]
    if list(fa.columns) != list(fb.columns) or len(keep) == len(fa.columns):
        return False
    return fa[keep].equals(fb[keep])


def exact_differences(a: Path, b: Path, notes: list[str]) -> list[str]:
    """One line per difference between run folders ``a`` and ``b`` (empty: identical);
    ``notes`` receives what is equal only once timing columns are set aside."""
    out = []
    parquet_a = {p.name for p in a.glob("*.parquet")}
    parquet_b = {p.name for p in b.glob("*.parquet")}
    for name in sorted(parquet_a ^ parquet_b):
        out.append(f"{name}: only in {a if name in parquet_a else b}")
    for name in sorted(parquet_a & parquet_b):
        if sha256(a / name) == sha256(b / name):
            continue
        if equal_without_timing(a / name, b / name):
            notes.append(f"{name}: equal apart from timing columns")
        else:
            out.append(f"{name}: contents differ (SHA-256)")
    sa, sb = load_summary(a), load_summary(b)
    for key in sorted(set(sa) | set(sb)):
        if is_timing_key(key):
            continue
        if key not in sa or key not in sb:
            out.append(f"summary.json {key}: only in {a if key in sa else b}")
        elif sa[key] != sb[key]:
            out.append(f"summary.json {key}: {sa[key]!r} != {sb[key]!r}")
    return out


def main(argv: list[str]) -> int:
    if argv[:1] == ["--exact"]:
        if len(argv) != 3:
            print("compare_runs: error: --exact takes two run folders", file=sys.stderr)
            return 2
        a, b = Path(argv[1]), Path(argv[2])
        try:
            notes: list[str] = []
            differences = exact_differences(a, b, notes)
        except NotARunFolder as err:
            print(f"compare_runs: error: {err}", file=sys.stderr)
            return 2
        for line in notes + differences:
            print(line)
        n_files = len(list(a.glob("*.parquet")))
        print(f"{'identical' if not differences else 'DIFFERENT'}: {a} vs {b} "
              f"({n_files} parquet files, summary without timing keys)")
        return 1 if differences else 0
    if not argv or argv[0].startswith("-"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    rows = {}
    for arg in argv:
        try:
            summary = load_summary(Path(arg))
        except NotARunFolder as err:
            print(f"compare_runs: error: {err}", file=sys.stderr)
            return 2
        rows[Path(arg).name] = {key: summary.get(key) for key in COLUMNS}
    with pd.option_context("display.width", 200, "display.max_columns", None):
        print(pd.DataFrame.from_dict(rows, orient="index").T.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
