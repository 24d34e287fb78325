"""Straight road under packet loss (case 1) and overload (case 2), in real SUMO."""

import pandas as pd
import pytest

from .conftest import load, run_cli


@pytest.fixture(scope="module", params=[1, 2])
def case_run(request, tmp_path_factory, ) -> tuple[int, object]:
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = tmp_path_factory.mktemp(f"case{request.param}")
    return request.param, run_cli(root / "sumo_scenarios" / "straight_road", out, "--case",
                                  str(request.param), "--no-plots")


def test_collision_free_while_beacons_are_lost(case_run):
    case, run_dir = case_run
    ts, summary = load(run_dir)
    beacons = pd.read_parquet(run_dir / "beacons.parquet")
    assert summary["case"] == case
    assert summary["collisions"] == 0
    assert summary["min_gap_m"] > 0
    assert (~beacons["success"]).sum() > 0
    assert summary["beacons_lost"] == (~beacons["success"]).sum()
    assert summary["beacon_delivery_ratio"] == pytest.approx(beacons["success"].mean())
    assert summary["mean_link_sinr_db"] == pytest.approx(beacons["sinr_db"].mean())
    assert list(beacons.columns) == ["t", "sender", "receiver", "distance_m", "sinr_db",
                                     "n_contending", "success"]
    assert set(beacons["sender"]) <= set(ts["vehicle"])


def test_case_2_is_the_harder_channel(case_run, tmp_path_factory):
    case, run_dir = case_run
    _, summary = load(run_dir)
    beacons = pd.read_parquet(run_dir / "beacons.parquet")
    if case == 1:
        assert summary["background_vehicles"] == 0
        assert summary["beacon_delivery_ratio"] > 0.8
        assert beacons["n_contending"].max() <= 2
    else:
        assert summary["background_vehicles"] == 76  # 2 lanes x (18 behind + 20 ahead)
        assert summary["beacon_delivery_ratio"] < 0.75
        assert beacons["n_contending"].max() >= 2


def test_perfect_channel_delivers_everything(straight_road, tmp_path):
    override = tmp_path / "perfect.toml"
    override.write_text("[channel]\nloss_model = 'perfect'\n")
    run_dir = run_cli(straight_road, tmp_path, "--override", str(override), "--duration", "3",
                      "--no-plots")
    _, summary = load(run_dir)
    assert summary["beacon_delivery_ratio"] == 1.0 and summary["beacons_lost"] == 0


def test_channel_figure_is_drawn(straight_road, tmp_path):
    run_dir = run_cli(straight_road, tmp_path, "--duration", "2")
    assert (run_dir / "figures" / "channel.png").stat().st_size > 10_000
