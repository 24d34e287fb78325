"""Experiments reuse a run only if it was made from the same config and code."""

import json
from pathlib import Path

from dynaroute_sumo.cli import main
from dynaroute_sumo.studies.experiment import joint_experiment

ROOT = Path(__file__).resolve().parents[2]


def _platoon(out: Path, duration: str) -> int:
    return main(["experiment", "platoon", "--seeds", "1", "--duration", duration,
                 "--controllers", "acc", "--conditions", "case1", "--workers", "1",
                 "--out", str(out)])


def test_rerun_with_another_duration_reruns_and_keeps_the_old_run_aside(tmp_path):
    out = tmp_path / "exp"
    assert _platoon(out, "1") == 0
    run = out / "runs" / "acc-case1-seed0"
    assert json.loads((run / "summary.json").read_text())["duration_s"] == 1.0
    assert _platoon(out, "2") == 0
    assert json.loads((run / "summary.json").read_text())["duration_s"] == 2.0
    stale = out / "stale" / "acc-case1-seed0"
    assert json.loads((stale / "summary.json").read_text())["duration_s"] == 1.0
    before = (run / "summary.json").stat().st_mtime_ns
    assert _platoon(out, "2") == 0  # same inputs: reused
    assert (run / "summary.json").stat().st_mtime_ns == before


def test_joint_experiment_into_an_existing_folder_resumes(tmp_path):
    out = tmp_path / "joint"
    first = joint_experiment(ROOT / "sumo_scenarios", out, 1, ("control-only",), 1.0, 2)
    made = {p.parent.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*/summary.json")}
    assert len(made) == 4
    (out / "runs" / "control-only-multihop-seed0").rename(tmp_path / "lost")  # interrupted
    again = joint_experiment(ROOT / "sumo_scenarios", out, 1, ("control-only",), 1.0, 2)
    now = {p.parent.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*/summary.json")}
    assert set(now) == set(made)
    assert all(now[k] == made[k] for k in made if k != "control-only-multihop-seed0")
    timing = ["step_ms", "optimiser_ms"]
    assert first.drop(columns=timing).equals(again.drop(columns=timing))


def test_scheme_rows_put_the_joint_scheme_in_the_config():
    from dynaroute_sumo.studies.experiment import (
        VARIANTS,
        _network_extra,
        _platoon_point_extra,
    )

    extra = _platoon_point_extra("dmpc_joint", "case1", 3)
    assert extra["controller"]["name"] == "dmpc" and extra["joint"]["scheme"] == "joint"
    assert extra["data"] == {"enabled": True, "router": "dynaroute"}
    assert "joint" not in _platoon_point_extra("dmpc", "case1", 3)
    net = _network_extra(VARIANTS["dynaroute_joint"], 1)
    assert net["joint"] == {"scheme": "joint"} and "scheme" not in net["data"]
    assert "joint" not in _network_extra(VARIANTS["dynaroute"], 1)


def test_paired_table_by_hand():
    import pandas as pd

    from dynaroute_sumo.studies.experiment import paired_table

    rows = []
    for seed, (pj, ps) in enumerate(((0.6, 0.5), (0.7, 0.5), (0.8, 0.5))):
        for scheme, pdr in (("joint", pj), ("sequential", ps)):
            rows.append({"scheme": scheme, "condition": "c", "seed": seed, "pdr": pdr,
                         "max_abs_accel_follower_mps2": 1.0, "min_gap_m": 9.0,
                         "scheme_steps": 10, "joint_steps_with_offsets": seed,
                         "joint_steps_non_greedy": 1, "joint_steps_held": 0})
    line = [x for x in paired_table(pd.DataFrame(rows)).splitlines() if x.startswith("| c ")]
    # differences 0.1, 0.2, 0.3: mean 0.2, sd 0.1, t(0.975, 2) = 4.303 -> +-0.2484
    assert line == ["| c | sequential | 3 | +0.2000 [-0.0484, +0.4484] | +0.0000 [+0.0000, "
                    "+0.0000] | +0.0000 [+0.0000, +0.0000] | 0.100 | 0.100 | 0.000 |"]
