"""Cost against size, before and after a change: highway_scale at each size without and
with data flows (``make bench``'s size rows) and the 30 s straight road (8 vehicles,
DMPC + channel), each point a fresh process, run alternately by another checkout's
Python (before) and this one's (after), so both see the same load.

    .venv/bin/python scripts/bench_scale_ab.py BEFORE_PYTHON [REPEAT] [SIZES]

BEFORE_PYTHON: the interpreter of the other checkout (e.g. /work/main/.venv/bin/python);
REPEAT: runs per point and side (default 3); SIZES: comma-separated vehicle counts
(default 100,400,1000). Prints per point the medians of the real-time factor and of the
comm block's ms per step, before and after, and the load average.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from dynaroute_sumo.studies.bench import SIZE_DURATION_S, load_text

ROOT = Path(__file__).resolve().parent.parent
SCALE = ROOT / "sumo_scenarios" / "highway_scale"
ROAD = ROOT / "sumo_scenarios" / "straight_road"

# Both sides run the same code string; only names both checkouts have. bench.one_run is
# public since 823058c: a checkout before it (main's d1e1a8a) names it _one_run.
ONE_RUN = ("from dynaroute_sumo.studies import bench\n"
           "one_run = getattr(bench, 'one_run', None) or bench._one_run\n")
_ROAD = ONE_RUN + """import json, numpy as np
from pathlib import Path
from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.sumo import build_network
config = load_scenario(Path({road!r}))
result = one_run(config, build_network(config.directory, config.network), "libsumo")
step = sum(result.timings_ms.values())
rtf = config.simulation.duration_s / (float(step.sum()) / 1e3)
medians = {{k: float(np.median(v)) for k, v in result.timings_ms.items()}}
print(json.dumps({{"real_time_factor": rtf, "per_step_ms": medians}}))
"""
_SIZE = ("import json; from dynaroute_sumo.studies.bench import _size_point; "
         "print(json.dumps(_size_point({scale!r}, {n}, {data}, {duration!r})))")


class PointError(Exception):
    """A point's process failed or printed no result: one line naming the interpreter."""


def _point(python: str, code: str, label: str = "BEFORE_PYTHON") -> dict:
    """The result ``code`` prints (JSON, its last line) when run by ``python``;
    :class:`PointError` naming ``label`` and ``python`` if it fails or prints none."""
    expected = "expected the Python of a dynaroute checkout (e.g. /work/main/.venv/bin/python)"
    # Run from the interpreter's own folder: ``-c`` puts the working directory first on
    # sys.path, which would import this checkout's package into the other's Python.
    try:
        proc = subprocess.run([python, "-c", code], check=True, capture_output=True,
                              text=True, cwd=Path(python).parent)
    except subprocess.CalledProcessError as e:
        last = (e.stderr.strip().splitlines() or [f"exit status {e.returncode}"])[-1]
        raise PointError(f"{label}: {python} failed ({last}); {expected}") from None
    except OSError as e:
        raise PointError(f"{label}: {python} does not run ({e.strerror}); {expected}") from None
    lines = proc.stdout.strip().splitlines()
    try:
        return json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        raise PointError(f"{label}: {python} printed no result; {expected}") from None


def _alternate(before: str, code: str, repeat: int) -> dict[str, list[dict]]:
    """``repeat`` results of ``code`` per side, run alternately by ``before`` and by this
    checkout's Python (so both see the same load): {"before": [...], "after": [...]}."""
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    for _ in range(repeat):
        runs["before"].append(_point(before, code))
        runs["after"].append(_point(sys.executable, code, "this checkout's Python"))
    return runs


def ab_table(prog: str, before: str, repeat: int, header: str,
             points: list[tuple[str, str]], row: Callable[[str, dict], str]) -> int:
    """Print ``header``, then per (name, code) of ``points`` the line ``row(name, runs)``
    gives for :func:`_alternate`'s runs, then how the medians were taken and the load
    average; 0. A ``before`` that does not import a dynaroute checkout's bench (checked
    first: nothing is printed then) or a point that fails: one line on stderr, 2."""
    try:
        _point(before, "import json, dynaroute_sumo.studies.bench; print(json.dumps(0))")
        start = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        print(header)
        for name, code in points:
            print(row(name, _alternate(before, code, repeat)), flush=True)
    except PointError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    print(f"medians of {repeat} per side, alternating; {start} to "
          f"{time.strftime('%H:%M UTC', time.gmtime())}, load average at the end "
          f"{load_text()}")
    return 0


def paired_row(name: str, runs: dict, keys: tuple[str, ...], after_over_before: bool = False
               ) -> str:
    """``name``, then per result key of ``keys`` the medians of :func:`_alternate`'s runs
    before -> after and their ratio (before / after, or after / before)."""
    cells = []
    for key in keys:
        m = {side: statistics.median(r[key] for r in v) for side, v in runs.items()}
        ratio = m["after"] / m["before"] if after_over_before else m["before"] / m["after"]
        cells.append(f"{m['before']:7.2f} -> {m['after']:6.2f} ({ratio:.2f}x)")
    return f"{name:20s} " + "     ".join(cells)


def repeat_count(text: str) -> int:
    """REPEAT of the A/B scripts' command lines (argparse type)."""
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return int(text)


def ab_arguments(prog: str, doc: str, argv: list[str], repeat: int) -> argparse.Namespace:
    """BEFORE_PYTHON and REPEAT (default ``repeat``) of an A/B script's command line; bad
    input exits 2 with a one-line error."""
    parser = argparse.ArgumentParser(prog=prog, description=doc.strip(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("before", metavar="BEFORE_PYTHON")
    parser.add_argument("repeat", metavar="REPEAT", type=repeat_count, nargs="?",
                        default=repeat)
    return parser.parse_args(argv)


def _row(name: str, runs: dict) -> str:
    rtf = {k: statistics.median(r["real_time_factor"] for r in v) for k, v in runs.items()}
    comm = {k: statistics.median(r["per_step_ms"]["comm"] for r in v) for k, v in runs.items()}
    return (f"{name:32s} {rtf['before']:7.2f}x -> {rtf['after']:6.2f}x      "
            f"{comm['before']:8.3f} -> {comm['after']:8.3f} "
            f"({comm['before'] / comm['after']:.1f}x)")


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    before = argv[0]
    try:
        repeat = int(argv[1]) if len(argv) > 1 else 3
        sizes = [int(s) for s in argv[2].split(",")] if len(argv) > 2 else [100, 400, 1000]
    except ValueError:
        print("bench_scale_ab.py: REPEAT and SIZES: expected whole numbers "
              f"(SIZES comma-separated), got {argv[1:]}", file=sys.stderr)
        return 2
    if repeat < 1:
        print(f"bench_scale_ab.py: REPEAT: expected at least 1, got {repeat}", file=sys.stderr)
        return 2
    unknown = [n for n in sizes if n not in SIZE_DURATION_S]
    if unknown:
        print(f"bench_scale_ab.py: SIZES: expected sizes of {sorted(SIZE_DURATION_S)}, got "
              f"{unknown}", file=sys.stderr)
        return 2
    points = [("straight road, 8 vehicles", _ROAD.format(road=str(ROAD)))]
    points += [(f"highway_scale {n}, data {'yes' if data else 'no'}",
                _SIZE.format(scale=str(SCALE), n=n, data=data, duration=SIZE_DURATION_S[n]))
               for n in sizes for data in (False, True)]
    return ab_table("bench_scale_ab.py", before, repeat, "point                            "
                    "RTF before -> after     comm ms/step before -> after", points, _row)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
