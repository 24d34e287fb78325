"""Experiments reuse a run only if it was made from the same config and code."""

import json
from pathlib import Path

import numpy as np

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
    # the spacing error against the offset-shifted desired gap is in every condition's row
    assert np.isfinite(first["max_err_offset_m"]).all()


def test_override_and_a_conditions_file_reach_every_run_and_change_the_key(tmp_path, capsys):
    """--override FILE applies to every run (so a run made without it is not reused);
    --conditions FILE.toml adds the user's own condition; the table names the scenario."""
    override = tmp_path / "wide.toml"
    override.write_text("[platoons.p1]\nspacing_m = 15.0\n")
    mine = tmp_path / "mine.toml"
    mine.write_text('[lossy]\ncase = 1\n[lossy.channel]\nloss_model = "markov"\n'
                    "[lossy.channel.markov]\np_gb = 0.5\np_bg = 0.5\nloss_good = 0.0\n"
                    "loss_bad = 1.0\n")
    out = tmp_path / "exp"

    def platoon(*extra: str) -> int:
        return main(["experiment", "platoon", "--scenario", str(ROOT / "sumo_scenarios" /
                     "lane_merge"), "--seeds", "1", "--duration", "1", "--controllers", "acc",
                     "--conditions", f"case1,{mine}", "--workers", "1", "--out", str(out),
                     *extra])

    assert platoon() == 0
    runs = out / "runs"
    assert {p.name for p in runs.iterdir()} == {"acc-case1-seed0", "acc-lossy-seed0"}
    lossy = json.loads((runs / "acc-lossy-seed0" / "summary.json").read_text())
    plain = json.loads((runs / "acc-case1-seed0" / "summary.json").read_text())
    assert lossy["beacon_delivery_ratio"] < plain["beacon_delivery_ratio"]
    table = (out / "table.md").read_text()
    assert table.startswith("Scenario lane_merge, 1 seeds") and "| acc | lossy |" in table
    assert platoon("--override", str(override)) == 0
    assert (out / "stale" / "acc-case1-seed0").is_dir()  # the override changed the key
    config = (runs / "acc-case1-seed0" / "config.toml").read_text()
    assert "spacing_m = 15.0" in config
    assert (out / "table.md").read_text().startswith("Scenario lane_merge with wide.toml")


def test_a_bad_conditions_file_names_the_file_and_the_field(tmp_path, capsys):
    mine = tmp_path / "mine.toml"
    mine.write_text("[bad.simulation]\nstep_s = -1.0\n")
    code = main(["experiment", "platoon", "--conditions", str(mine), "--out",
                 str(tmp_path / "e")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert str(mine) in err and "bad.simulation.step_s" in err
    assert not (tmp_path / "e").exists()


def test_sensitivity_takes_an_override_and_reuses_by_run_key(tmp_path):
    override = tmp_path / "slow.toml"
    override.write_text("[platoons.p0]\ninitial_speed_mps = 15.0\n")
    out = tmp_path / "sens"
    args = ["experiment", "sensitivity", "--seeds", "2", "--duration", "1", "--leaders",
            "profile", "--losses", "0", "--workers", "1", "--out", str(out)]
    assert main(args) == 0
    assert main([*args, "--override", str(override)]) == 0
    assert (out / "stale" / "profile-loss0-seed0").is_dir()
    assert "with slow.toml" in (out / "table.md").read_text()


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


def test_planned_table_sums_the_seeds_by_hand():
    import pandas as pd

    from dynaroute_sumo.studies.experiment import planned_table

    rows = [{"scheme": "joint", "condition": "c", "seed": s, "ip_executed": e,
             "ip_succeeded": k, "control_past_held": h}
            for s, (e, k, h) in enumerate(((10, 4, 1), (30, 6, 0), (0, 0, 5)))]
    rows.append({"scheme": "sequential", "condition": "c", "seed": 0, "ip_executed": 0,
                 "ip_succeeded": 0, "control_past_held": 0})
    lines = planned_table(pd.DataFrame(rows)).splitlines()[2:]
    assert lines == ["| c | joint | 3 | 40 | 10 | 0.250 | 6 |",
                     "| c | sequential | 1 | 0 | 0 | - | 0 |"]


def test_scheme_joint_without_dmpc_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["experiment", "platoon", "--scheme", "joint", "--controllers", "cacc",
                 "--out", str(tmp_path / "e")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--scheme" in err
    assert not (tmp_path / "e").exists()
