"""The relay part of ``make bench`` alone: the 30 s straight road (case 1, DMPC) per
``beacons.relay`` mode, timed in turn within each repetition.

    .venv/bin/python scripts/bench_relays.py [REPEAT]     (default 5)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from dynaroute_sumo.studies.bench import _print_relays, load_text, relay_runs

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    try:
        repeat = int(argv[0]) if argv else 5
    except ValueError:
        print(f"bench_relays.py: REPEAT: expected a whole number, got {argv[0]!r}",
              file=sys.stderr)
        return 2
    if repeat < 1:
        print(f"bench_relays.py: REPEAT: expected at least 1, got {repeat}", file=sys.stderr)
        return 2
    report = {"relays": relay_runs(ROOT / "sumo_scenarios" / "straight_road", repeat)}
    _print_relays(report)
    load = load_text()
    print(f"{repeat} repetitions, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"load average {load}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
