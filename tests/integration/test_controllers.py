"""Every controller in both cases in real SUMO (short runs), and DMPC's determinism."""

import pandas as pd
import pytest

from .conftest import load, run_cli


@pytest.mark.parametrize("case", ["1", "2"])
@pytest.mark.parametrize("controller", ["dmpc", "cacc", "ploeg", "acc"])
def test_controller_runs_both_cases_without_collision(straight_road, tmp_path, controller, case):
    run_dir = run_cli(straight_road, tmp_path, "--controller", controller, "--case", case,
                      "--duration", "12", "--no-plots")
    ts, summary = load(run_dir)
    assert summary["controller"] == controller
    assert summary["collisions"] == 0 and summary["min_gap_m"] > 0
    assert {"cbf_mode", "cbf_h_m2", "desired_gap_m"} <= set(ts.columns)
    if controller == "dmpc":
        assert summary["cbf_violations"] == 0
        assert summary["solver_failures"] == 0
        assert summary["min_gap_m"] > 9.0
        assert summary["dmpc_solve_ms_median"] > 0
    else:
        assert summary["dmpc_solve_ms_median"] is None


def test_dmpc_is_deterministic(straight_road, tmp_path):
    a = run_cli(straight_road, tmp_path, "--case", "2", "--duration", "6", "--no-plots",
                run_id="a")
    b = run_cli(straight_road, tmp_path, "--case", "2", "--duration", "6", "--no-plots",
                run_id="b")
    pd.testing.assert_frame_equal(pd.read_parquet(a / "timeseries.parquet"),
                                  pd.read_parquet(b / "timeseries.parquet"), check_exact=True)
    pd.testing.assert_frame_equal(pd.read_parquet(a / "beacons.parquet"),
                                  pd.read_parquet(b / "beacons.parquet"), check_exact=True)


def test_experiment_command_writes_table_and_figures(tmp_path):
    from pathlib import Path

    from dynaroute_sumo.cli import main

    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "exp"
    code = main(["experiment", "platoon", "--scenario", str(root / "sumo_scenarios" /
                                                              "straight_road"),
                 "--seeds", "1", "--duration", "3", "--controllers", "dmpc,acc",
                 "--conditions", "case1,case2", "--workers", "2", "--out", str(out)])
    assert code == 0
    table = pd.read_csv(out / "table.csv")
    assert len(table) == 4 and set(table["controller"]) == {"dmpc", "acc"}
    assert "| dmpc | case2 |" in (out / "table.md").read_text()
    assert (out / "figures" / "platoon_dmpc.png").stat().st_size > 10_000
    # rerunning reuses the finished runs
    before = sorted(p.stat().st_mtime for p in (out / "runs").glob("*/summary.json"))
    assert main(["experiment", "platoon", "--scenario", str(root / "sumo_scenarios" /
                                                              "straight_road"),
                 "--seeds", "1", "--duration", "3", "--controllers", "dmpc,acc",
                 "--conditions", "case1,case2", "--out", str(out)]) == 0
    after = sorted(p.stat().st_mtime for p in (out / "runs").glob("*/summary.json"))
    assert before == after


def test_experiment_rejects_unknown_controller(tmp_path):
    from dynaroute_sumo.cli import main

    assert main(["experiment", "platoon", "--controllers", "magic", "--out",
                 str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_each_platoon_runs_its_own_controller(straight_road, tmp_path):
    """[platoons.p1] controller = "ploeg" next to the scenario's DMPC: p0 drives exactly as
    in the all-DMPC run, p1 exactly as in the all-Ploeg run (the channel's draws are the
    same; a controller sees only its own platoon's followers)."""
    override = tmp_path / "mixed.toml"
    override.write_text('[platoons.p1]\ncontroller = "ploeg"\n')
    mixed = load(run_cli(straight_road, tmp_path, "--override", str(override), "--duration",
                         "12", "--no-plots", run_id="mixed"))[0]
    columns = ["t", "vehicle", "speed_mps", "gap_m", "accel_cmd_mps2"]
    for controller, platoon in (("dmpc", "p0"), ("ploeg", "p1")):
        alone = load(run_cli(straight_road, tmp_path, "--controller", controller, "--duration",
                             "12", "--no-plots", run_id=controller))[0]
        pd.testing.assert_frame_equal(
            mixed[mixed["platoon"] == platoon][columns].reset_index(drop=True),
            alone[alone["platoon"] == platoon][columns].reset_index(drop=True))
    # the barrier rule is recorded for DMPC's followers only
    followers = mixed[mixed["role"] == "follower"]
    rules = followers.groupby("platoon")["barrier_rule"].unique()
    assert set(rules["p1"]) == {""} and "plan" in set(rules["p0"])


def test_the_joint_scheme_refuses_a_platoon_without_dmpc(straight_road, tmp_path, capsys):
    from dynaroute_sumo.cli import main

    override = tmp_path / "mixed.toml"
    override.write_text('[platoons.p1]\ncontroller = "acc"\n')
    code = main(["run", str(straight_road), "--scheme", "joint", "--override", str(override),
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "platoons.p1.controller" in err and "needs dmpc on every platoon" in err


def test_a_heterogeneous_platoon_in_sumo(straight_road, tmp_path):
    """p1 of 8 m vehicles with a 0.2 s lag and limits [-2, 1] m/s^2 next to p0 of the
    [vehicle] model: SUMO inserts them with their own vType, gaps start at d_i with each
    vehicle's length, commands stay within each one's limits, no collision."""
    override = tmp_path / "het.toml"
    override.write_text("[platoons.p1.vehicle]\nlength_m = 8.0\nactuator_lag_s = 0.2\n"
                        "a_min_mps2 = -2.0\na_max_mps2 = 1.0\n")
    run = run_cli(straight_road, tmp_path, "--controller", "dmpc", "--override", str(override),
                  "--duration", "12", "--no-plots")
    ts, summary = load(run)
    assert 'id="cav.p1" length="8.0"' in (run / "routes.rou.xml").read_text()
    assert summary["collisions"] == 0 and summary["cbf_violations"] == 0
    followers = ts[ts["role"] == "follower"]
    start = followers[followers["t"] == 0]
    assert (abs(start["gap_m"] - 10.0) < 1e-6).all()
    p1 = followers[followers["platoon"] == "p1"]["accel_cmd_mps2"]
    assert p1.min() >= -2.0 - 1e-9 and p1.max() <= 1.0 + 1e-9
    assert abs(followers["spacing_error_m"]).max() < 0.2


def test_leader_profile_beyond_a_platoons_limits_is_refused(straight_road):
    from dynaroute_sumo.config import ConfigError, load_scenario

    with pytest.raises(ConfigError, match="platoons.p1.vehicle.*leader.profile"):
        load_scenario(straight_road, extra={"platoons": {"p1": {"vehicle": {
            "a_max_mps2": 0.8}}}})
