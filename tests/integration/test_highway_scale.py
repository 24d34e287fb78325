"""The scale scenario: one field sets the number of vehicles; what does not fit stops."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dynaroute_sumo.cli import main
from dynaroute_sumo.config import ConfigError, load_scenario, scale_layout
from dynaroute_sumo.vehicles.platoon import Roster

from .conftest import load, run_cli

SCENARIO = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "highway_scale"


def _config(vehicles: int, **extra):
    return load_scenario(SCENARIO, extra={"traffic": {"vehicles": vehicles}, **extra})


@pytest.mark.parametrize("vehicles", [100, 400, 1000])
def test_a_tenth_of_the_vehicles_drive_in_platoons_of_five(vehicles):
    config = _config(vehicles)
    layout = scale_layout(config)
    roster = Roster.from_config(config)
    assert len(roster.ids) + len(layout.background) == vehicles
    assert len(config.platoons) == vehicles // 50  # 10% in platoons of 1 + 4
    assert all(p.n_followers == 4 for p in config.platoons.values())
    # every lane used, nobody overlapping anybody in its lane
    lanes = np.concatenate([roster.depart_lane, [lane for lane, _ in layout.background]])
    fronts = np.concatenate([roster.depart_pos, [x for _, x in layout.background]])
    assert set(lanes) == {0, 1, 2}
    for lane in range(3):
        x = np.sort(fronts[lanes == lane])
        assert np.all(np.diff(x) >= config.vehicle.length_m + 10.0 - 1e-9)


def test_density_is_the_same_at_every_size():
    spans = {n: scale_layout(_config(n)) for n in (200, 1000)}
    per_metre = {n: n / (lay.front_m - lay.rear_m) for n, lay in spans.items()}
    assert per_metre[200] == pytest.approx(per_metre[1000], rel=0.05)


def test_too_many_vehicles_stop_before_the_run_with_how_many_do_not_fit(tmp_path):
    with pytest.raises(ConfigError, match=r"(\d+) of 1200 vehicles do not fit \(at most "
                       r"(\d+)\)") as err:
        _config(1200)
    missing, fits = map(int, re.search(r"(\d+) of 1200 vehicles do not fit \(at most (\d+)",
                                       str(err.value)).groups())
    assert missing + fits == 1200
    assert scale_layout(_config(fits)).rear_m >= 0  # the largest count that fits
    config = _config(fits)
    assert scale_layout(config, fits + 1).rear_m < 0
    # a shorter run keeps less road free ahead: more fit
    with pytest.raises(ConfigError, match="do not fit"):
        _config(fits + 20)
    _config(fits + 20, simulation={"duration_s": 10.0})
    override = tmp_path / "many.toml"
    override.write_text("[traffic]\nvehicles = 1200\n")
    code = main(["run", str(SCENARIO), "--override", str(override), "--out", str(tmp_path / "o")])
    assert code == 2
    assert not (tmp_path / "o").exists()


def test_scale_run_in_sumo_inserts_every_vehicle_and_sends_data(tmp_path):
    override = tmp_path / "n.toml"
    override.write_text("[traffic]\nvehicles = 100\n")
    run = run_cli(SCENARIO, tmp_path, "--duration", "2", "--override", str(override),
                  "--no-plots")
    frame, summary = load(run)
    assert summary["collisions"] == 0
    assert summary["background_not_inserted"] == 0
    assert summary["background_vehicles"] == 90
    assert frame["vehicle"].nunique() == 10
    packets = pd.read_parquet(run / "packets.parquet")
    assert packets["source"].nunique() == 10  # data from every platoon vehicle
