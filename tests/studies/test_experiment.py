"""Experiments reuse a run only if it was made from the same config and code."""

import json
from pathlib import Path

from dynaroute_sumo.cli import main
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS, joint_experiment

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
    assert len(made) == len(SCHEME_CONDITIONS)
    (out / "runs" / "control-only-multihop-seed0").rename(tmp_path / "lost")  # interrupted
    again = joint_experiment(ROOT / "sumo_scenarios", out, 1, ("control-only",), 1.0, 2)
    now = {p.parent.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*/summary.json")}
    assert set(now) == set(made)
    assert all(now[k] == made[k] for k in made if k != "control-only-multihop-seed0")
    timing = ["step_ms", "optimiser_ms"]
    assert first.drop(columns=timing).equals(again.drop(columns=timing))
