#!/usr/bin/env python3
"""Fit the abstract channel's free parameters to the ns-3 Nakagami reference.

    .venv/bin/python scripts/calibrate_channel.py [--loss-model sinr|paper] [--out CSV]
        [--duration 10]

eta_LoS is fixed at 0 dB: ns-3's Friis loss at 5.9 GHz is eq. 10 with eta_LoS = 0,
exactly. The SINR rule (``--loss-model sinr``, the default) takes its thresholds and
sensitivities from IEEE 802.11's MCS table; fitted on a grid are the receiver's
implementation margin over an ideal receiver's thresholds (how easily a frame
survives an interferer) and the beacons' carrier-sense range (0 = off). The paper
rule (``--loss-model paper``, eq. 17) fits varpi (which sets how fast the
Rayleigh-faded success falls with distance) at xi_0 = 9 dB and R_v = 700 m. For
every point: the largest |PDR_abstract - PDR_ns3| over the 10 m bins from 50 to 500 m
at each density (the target of ``dynaroute validate channel``), their maximum and
their sum. The defaults are the point with the smallest sum: the target is per
density, and the smallest maximum alone would trade two densities' fit for one's.
The grid and every score go to the CSV, sorted by that sum.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import pandas as pd

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.studies.validate import (
    DENSITIES_VPM,
    abstract_pdr,
    bin_errors,
    load_reference,
    validation_channel,
)

# (an earlier, coarser pass of the paper rule over varpi -76 to -68 dBm, xi_0 6 to
# 12 dB and R_v 500 or 700 m found xi_0 and R_v to matter little once the links reach
# past 500 m, and varpi near -72 dBm)
GRIDS = {
    "sinr": {"implementation_margin_db": (-6.0, -5.0, -4.0, -3.0, -2.0, 0.0, 5.0),
             "carrier_sense_range_m": (0.0, 100.0, 150.0, 200.0, 250.0, 300.0, 500.0)},
    "paper": {"varpi_dbm": (-74.0, -73.0, -72.0, -71.0, -70.0)},
}
FIXED = {"eta_los_db": 0.0, "sinr_threshold_db": 9.0, "v2v_range_m": 700.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="default validation/calibration.csv "
                        "(sinr), validation/calibration_paper.csv (paper)")
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated beaconing per point [s] (default 10, as validate)")
    parser.add_argument("--loss-model", choices=sorted(GRIDS), default="sinr")
    args = parser.parse_args(argv)
    if not 0 < args.duration < math.inf:
        parser.error(f"--duration: expected a positive finite time, got {args.duration}")
    if args.out is None:
        args.out = Path("validation") / {"sinr": "calibration.csv",
                                         "paper": "calibration_paper.csv"}[args.loss_model]
    base = load_scenario(Path(__file__).resolve().parents[1] / "sumo_scenarios"
                         / "straight_road").channel
    reference = load_reference()
    grid = GRIDS[args.loss_model]
    rows = []
    for values in itertools.product(*grid.values()):
        point = dict(zip(grid, values, strict=True))
        channel = dataclasses.replace(validation_channel(base), loss_model=args.loss_model,
                                      **FIXED, **point)
        ours = pd.concat([abstract_pdr(channel, d, seed=0, duration_s=args.duration)
                          for d in DENSITIES_VPM], ignore_index=True)
        errors = bin_errors(ours, reference)
        rows.append({"loss_model": args.loss_model, **FIXED, **point,
                     "sum_of_max_bin_errors": errors["max_bin_error"].sum(),
                     "max_bin_error": errors["max_bin_error"].max(),
                     **{f"max_bin_error_{d}": e for d, e in
                        zip(errors["density_vpm"], errors["max_bin_error"], strict=True)}})
        print(rows[-1], file=sys.stderr)
    table = pd.DataFrame(rows).sort_values("sum_of_max_bin_errors", kind="stable")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False, float_format="%.4g")
    print(table.head(5).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
