"""A scenario on the user's own SUMO network (``[network] net_file``): a network built
with netconvert from a multi-edge, multi-lane definition (a straight, a left bend, an
on-ramp and a road back), the user's demand from a route file, platoons on a named route
under DMPC in real SUMO."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.config import ConfigError, load_scenario
from dynaroute_sumo.sumo.binaries import sumo_binary, sumo_environment

from .conftest import load, run_cli

EXAMPLE = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "own_network"


@pytest.fixture(scope="module")
def own_network(tmp_path_factory) -> Path:
    """The example folder with its network rebuilt here by netconvert from source/."""
    folder = tmp_path_factory.mktemp("own") / "own_network"
    shutil.copytree(EXAMPLE, folder)
    net = folder / "ramp_curve.net.xml"
    net.unlink()
    subprocess.run([str(sumo_binary("netconvert")), "--node-files",
                    str(folder / "source" / "ramp_curve.nod.xml"), "--edge-files",
                    str(folder / "source" / "ramp_curve.edg.xml"), "--output-file", str(net),
                    "--no-turnarounds", "true", "--offset.disable-normalization", "true"],
                   check=True, capture_output=True, env=sumo_environment())
    return folder


def test_platoons_follow_a_curved_multi_edge_route_under_dmpc(own_network, tmp_path):
    config = load_scenario(own_network)
    assert config.network.route == ("main", "curve")  # from route_id in demand.rou.xml
    run = run_cli(own_network, tmp_path, "--controller", "dmpc", "--no-plots")
    ts, summary = load(run)
    assert summary["collisions"] == 0 and summary["cbf_violations"] == 0
    # every vehicle crossed the junction into the bend: the road turned under them
    last = ts[ts["t"] == ts["t"].max()]
    assert (last["s_m"] > 770.0 + 35.0).all() and (last["y_m"] > 20.0).all()
    heading = ts[ts["vehicle"] == "p1.0"]
    assert heading["y_m"].iloc[-1] - heading["y_m"].iloc[0] > 80.0
    # the gaps stay at d_i through the junction and the bend
    followers = ts[ts["role"] == "follower"]
    assert np.abs(followers["spacing_error_m"]).max() < 0.2
    # the user's demand ran as background traffic
    assert summary["background_vehicles"] > 0


def test_a_sumocfg_names_the_network_and_the_demand(own_network, tmp_path):
    folder = tmp_path / "cfg"
    shutil.copytree(own_network, folder)
    (folder / "run.sumocfg").write_text(
        '<configuration><input><net-file value="ramp_curve.net.xml"/>'
        '<route-files value="demand.rou.xml"/></input></configuration>\n')
    text = (folder / "scenario.toml").read_text()
    text = text.replace('net_file = "ramp_curve.net.xml"', 'sumocfg = "run.sumocfg"')
    text = text.replace('route_files = ["demand.rou.xml"]', "")
    (folder / "scenario.toml").write_text(text)
    config = load_scenario(folder)
    assert config.network.net_file == "ramp_curve.net.xml"
    assert config.network.route_files == ("demand.rou.xml",)
    _, summary = load(run_cli(folder, tmp_path, "--duration", "3", "--no-plots"))
    assert summary["collisions"] == 0


@pytest.mark.parametrize("extra, field, fragment", [
    ({"network": {"route_id": "nowhere"}}, "network.route_id", "expected the id of a <route>"),
    ({"network": {"route_id": "", "route": ["main", "bend"]}}, "network.route[1]",
     "expected an edge id of ramp_curve.net.xml"),
    ({"network": {"nodes": "x.nod.xml"}}, "network.net_file", "not both"),
    ({"network": {"lanes": 3}}, "network.lanes", "at most the 2 lanes of edge 'main'"),
    ({"platoons": {"p0": {"leader_position_m": 900.0}}}, "platoons.p0.leader_position_m",
     "fit on edge 'main'"),
])
def test_bad_network_fields_are_named(own_network, extra, field, fragment):
    with pytest.raises(ConfigError, match=fragment) as err:
        load_scenario(own_network, extra=extra)
    assert err.value.field_name == field


def test_gap_along_the_route_is_sumos_leader_gap_through_the_junction_and_bend(own_network,
                                                                              tmp_path):
    """s = departPos + SUMO's odometer: the gap from it equals SUMO's own leader gap
    (getLeader + minGap) at every step, on the straight, in the junction and in the bend."""
    from dynaroute_sumo.sumo import SumoSession, build_network
    from dynaroute_sumo.sumo.routes import write_routes
    from dynaroute_sumo.vehicles.platoon import Roster, gap_to_predecessor

    config = load_scenario(own_network, extra={"platoons": {"p0": {"leader_position_m": 740.0},
                                                            "p1": {"leader_position_m": 740.0}}})
    roster = Roster.from_config(config)
    routes = write_routes(tmp_path / "r.rou.xml", config, roster)
    worst, on_curve = 0.0, 0
    speeds = roster.depart_speed - 0.5 * roster.index  # the gaps open slowly
    with SumoSession(config, roster, build_network(config.directory, config.network),
                     routes) as sumo:
        for _ in range(150):
            states = sumo.read_states()
            ours = gap_to_predecessor(states.s, roster.topology.predecessor,
                                      config.vehicle.length_m)
            for i, vid in enumerate(roster.ids):
                if roster.index[i] == 0:
                    continue
                _, dist = sumo.api.vehicle.getLeader(vid, 200.0)
                worst = max(worst, abs(dist + config.vehicle.min_gap_m - ours[i]))
                on_curve += sumo.api.vehicle.getRoadID(vid) == "curve"
            sumo.apply(speeds, {})
            sumo.step()
    assert on_curve > 100  # the check covered the bend
    print(f"largest |our gap - SUMO leader gap| {worst:.2e} m")
    assert worst < 1e-6, worst
