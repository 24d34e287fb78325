"""ns-3 in the loop: the straight road's beacons over an ns-3 802.11p network.

Runs only where the optional ns3 extra is installed (``pip install -e '.[ns3]'``;
the wheel is GPL-2.0-only and not part of the default install):

    .venv/bin/python -m pytest tests/integration/test_ns3_backend.py -m slow
"""

import pytest

from dynaroute_sumo.cli import main

from .conftest import load, run_cli


@pytest.mark.slow
def test_ns3_backend_runs_the_straight_road_like_the_abstract_channel(straight_road,
                                                                       tmp_path):
    pytest.importorskip("ns", reason="the optional ns3 extra is not installed")
    ns3 = tmp_path / "ns3.toml"
    ns3.write_text("[channel]\nbackend = 'ns3'\n")
    runs = {}
    for name, extra in (("abstract", ()), ("ns3", ("--override", str(ns3)))):
        run_dir = run_cli(straight_road, tmp_path, "--duration", "5", "--no-plots", *extra,
                          run_id=name)
        runs[name] = load(run_dir)[1]
    assert runs["ns3"]["collisions"] == 0 and runs["abstract"]["collisions"] == 0
    assert 0.5 < runs["ns3"]["beacon_delivery_ratio"] <= 1.0
    assert runs["ns3"]["beacon_delivery_ratio"] == pytest.approx(
        runs["abstract"]["beacon_delivery_ratio"], abs=0.1)


def test_ns3_backend_without_the_extra_is_a_one_line_config_error(straight_road, tmp_path,
                                                                 monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ns" else real(name, *a))
    override = tmp_path / "ns3.toml"
    override.write_text("[channel]\nbackend = 'ns3'\n")
    code = main(["run", str(straight_road), "--out", str(tmp_path), "--override",
                 str(override), "--duration", "1", "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "channel.backend" in err[0] and "pip install -e '.[ns3]'" in err[0]
