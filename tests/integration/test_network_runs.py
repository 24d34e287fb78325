"""Data flows in real SUMO: packets accounted for, shared channel, experiment 1 in small."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dynaroute_sumo.cli import main
from dynaroute_sumo.routing.network import PACKET_COLUMNS

from .conftest import load, run_cli

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("router", ["dynaroute", "erp", "dmpc_routing", "gpsr"])
def test_run_with_data_accounts_for_every_packet(straight_road, tmp_path, router):
    run_dir = run_cli(straight_road, tmp_path, "--router", router, "--case", "2",
                      "--duration", "4", "--no-plots")
    ts, summary = load(run_dir)
    packets = pd.read_parquet(run_dir / "packets.parquet")
    assert list(packets.columns) == list(PACKET_COLUMNS)
    assert summary["router"] == router
    at_source = summary["packets_dropped_at_source"]
    assert summary["packets_created"] == len(packets) + at_source and len(packets) > 0
    assert summary["packets_unaccounted"] == 0
    dropped = sum(summary["packets_dropped"].values())
    assert summary["packets_delivered"] + dropped + summary["packets_in_flight"] == \
        len(packets) + at_source
    delivered = packets[packets["outcome"] == "delivered"]
    assert (delivered["e2e_delay_s"] > 0).all()
    assert summary["throughput_bps"] == pytest.approx(delivered["size_bits"].sum() / 4.0)
    assert summary["collisions"] == 0


def test_overload_keeps_records_of_packets_that_entered_only(straight_road, tmp_path):
    """One packet per slot per source: most are refused by full queues at the source;
    they are counted in the summary, not written as rows."""
    override = tmp_path / "load.toml"
    override.write_text("[data]\nload_pps = 1000.0\n")
    run_dir = run_cli(straight_road, tmp_path, "--router", "gpsr", "--override", str(override),
                      "--duration", "2", "--no-plots")
    _, summary = load(run_dir)
    packets = pd.read_parquet(run_dir / "packets.parquet")
    at_source = summary["packets_dropped_at_source"]
    assert at_source > len(packets) and summary["packets_unaccounted"] == 0
    assert summary["packets_created"] == len(packets) + at_source
    assert summary["packets_dropped"]["queue_full"] >= at_source
    assert summary["pdr"] == summary["packets_delivered"] / summary["packets_created"]


def test_packets_figure_is_drawn(straight_road, tmp_path):
    run_dir = run_cli(straight_road, tmp_path, "--router", "gpsr", "--duration", "2")
    assert (run_dir / "figures" / "packets.png").stat().st_size > 10_000


def test_data_load_costs_beacons(straight_road, tmp_path):
    quiet = run_cli(straight_road, tmp_path, "--case", "2", "--duration", "5", "--no-plots",
                    run_id="quiet")
    busy_override = tmp_path / "busy.toml"
    busy_override.write_text("[data]\nenabled = true\nload_pps = 200.0\n")
    busy = run_cli(straight_road, tmp_path, "--case", "2", "--duration", "5", "--no-plots",
                   "--override", str(busy_override), run_id="busy")
    assert load(busy)[1]["beacon_delivery_ratio"] < load(quiet)[1]["beacon_delivery_ratio"]


def test_network_experiment_in_small(tmp_path):
    out = tmp_path / "net"
    code = main(["experiment", "network", "--scenario", str(ROOT / "sumo_scenarios" /
                                                          "straight_road"),
                 "--seeds", "2", "--duration", "2", "--loads", "0.5,1", "--intervals", "1",
                 "--saturation-loads", "5,20", "--saturation-seeds", "1",
                 "--workers", "2", "--out", str(out)])
    assert code == 0
    table = pd.read_csv(out / "table.csv")
    assert set(table["method"]) == {"DynaRoute", "DynaRoute + queue term (opt-in)", "ERP",
                                    "DMPC-based routing", "GPSR (extra baseline)",
                                    "DynaRoute, Table-1 channel", "ERP, Table-1 channel"}
    assert len(table) == 7 * 3 and (table["unaccounted"] == 0).all()
    # the Table-1 condition is compared within itself
    assert "DynaRoute, Table-1 channel / ERP, Table-1 channel" in (out / "verdict.md").read_text()
    assert {"pdr_ci", "throughput_mbps_ci", "p95_delay_ms", "drop_queue_full"} <= set(table)
    sat = pd.read_csv(out / "saturation.csv")
    assert (sat["l_sat_pps"] > 0).all()
    # the grid is relative to each method's own L_sat
    load = table[table["axis"] == "load"]
    ratio = load["value"] / (load["relative"] * load["l_sat_pps"])
    assert np.allclose(ratio, 1.0)
    ablation = pd.read_csv(out / "ablation.csv")
    assert len(ablation) == 6 and 0 <= ablation["share_changed_direction_ratio"].max() <= 1
    for name in ("ablation.md", "verdict.md", "saturation.md"):
        assert (out / name).stat().st_size > 100
    for name in ("fig1_throughput_vs_load", "fig2_delay_vs_load",
                 "fig3_throughput_vs_interval", "fig4_delay_vs_interval"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000


def test_bad_router_is_rejected(straight_road, tmp_path):
    assert main(["run", str(straight_road), "--router", "magic", "--out",
                 str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_background_accelerations_come_from_sumo(straight_road, tmp_path):
    """Defect 4 of issue 12: background vehicles' accelerations are SUMO's (one
    subscription), so ERP's hazard flag can see a braking relay."""
    from dynaroute_sumo.config import load_scenario
    from dynaroute_sumo.sumo import build_network
    from dynaroute_sumo.sumo.routes import write_routes
    from dynaroute_sumo.sumo.session import SumoSession
    from dynaroute_sumo.vehicles.platoon import Roster

    config = load_scenario(straight_road, extra={"case": 2})
    roster = Roster.from_config(config)
    net = build_network(config.directory, config.network)
    routes = write_routes(tmp_path / "routes.rou.xml", config, roster)
    seen = []
    with SumoSession(config, roster, net, routes) as sumo:
        for _ in range(40):
            sumo.step()
            sumo.read_states()
            seen.append(sumo.read_background().accel)
    accel = np.concatenate(seen)
    assert len(accel) > 0 and np.abs(accel).max() > 0.1
