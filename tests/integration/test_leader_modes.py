"""The leader modes and the automotive radar in real SUMO (issue 14)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from dynaroute_sumo.vehicles.profile import leader_speed

from .conftest import load, run_cli

RADAR = """
[sensors]
radar_range_m = 150.0
gap_noise_std_m = 0.1
speed_noise_std_mps = 0.1
update_rate_hz = 10.0
accel_filter_s = 0.5
"""
NO_BEACONS = """
[channel]
loss_model = "markov"
[channel.markov]
p_gb = 0.0
p_bg = 1.0
loss_good = 1.0
loss_bad = 1.0
"""


def _run(straight_road, tmp_path, text, *args, run_id="run"):
    override = tmp_path / f"{run_id}.toml"
    override.write_text(text)
    return run_cli(straight_road, tmp_path, "--override", str(override), "--no-plots", *args,
                   run_id=run_id)


def test_stochastic_leader_in_sumo_is_seeded(straight_road, tmp_path):
    text = '[leader]\nmode = "stochastic"\n' + RADAR
    a = _run(straight_road, tmp_path, text, "--duration", "6", run_id="a")
    b = _run(straight_road, tmp_path, text, "--duration", "6", run_id="b")
    c = _run(straight_road, tmp_path, text, "--duration", "6", "--seed", "1", run_id="c")
    ts_a, summary = load(a)
    pd.testing.assert_frame_equal(ts_a, load(b)[0])
    assert not ts_a["speed_mps"].equals(load(c)[0]["speed_mps"])
    leader = ts_a[ts_a["vehicle"] == "p0.0"]
    profile = leader_speed(leader["t"].to_numpy(), 20.0, ())  # the profile is 0 until 3.5 s
    assert np.max(np.abs(leader["speed_mps"].to_numpy() - profile)) > 0.2
    assert summary["collisions"] == 0 and summary["cbf_violations"] == 0


def test_traffic_leader_follows_braking_traffic(straight_road, tmp_path):
    """SUMO drives the leader behind three vehicles whose front one brakes at random
    times: the leader slows down with it, and the platoon follows without contact."""
    run = _run(straight_road, tmp_path, '[leader]\nmode = "traffic"\n' + RADAR,
               "--duration", "12", "--seed", "1")  # seed 1: the fronts brake at 5.2, 5.4 s
    ts, summary = load(run)
    again = _run(straight_road, tmp_path, '[leader]\nmode = "traffic"\n' + RADAR,
                 "--duration", "12", "--seed", "1", run_id="again")
    pd.testing.assert_frame_equal(ts, load(again)[0])  # seeded: the same run again
    assert summary["background_vehicles"] == 6
    leaders = ts[ts["role"] == "leader"]
    assert leaders["speed_mps"].min() < 19.0  # it braked behind the traffic
    assert leaders["accel_mps2"].min() < -0.5
    assert summary["collisions"] == 0 and summary["cbf_violations"] == 0


def test_no_beacons_noisy_radar_every_leader_mode_is_safe(straight_road, tmp_path):
    """No beacon after t = 0, the automotive radar: the followers drive on the radar and
    nothing collides, whatever drives the leaders."""
    for mode in ("stochastic", "traffic"):
        run = _run(straight_road, tmp_path, f'[leader]\nmode = "{mode}"\n' + RADAR
                   + NO_BEACONS, "--duration", "10", "--seed", "1", run_id=mode)
        ts, summary = load(run)
        assert summary["beacon_delivery_ratio"] == 0.0
        assert summary["collisions"] == 0, mode
        assert summary["cbf_violations"] == 0, mode
        assert summary["steps_barrier_radar"] + summary["steps_barrier_safe"] > 0


def test_lane_merge_with_the_automotive_radar(tmp_path):
    """The merge checks each change on the noisy radar (lowered by its error bounds) and
    still completes without contact."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "lane_merge"
    override = tmp_path / "radar.toml"
    override.write_text(RADAR)
    ts, summary = load(run_cli(root, tmp_path, "--override", str(override), "--no-plots"))
    assert summary["merge_completed_s"] is not None
    assert summary["collisions"] == 0 and summary["cbf_violations"] == 0
    assert set(summary["final_lanes"].values()) == {0}


def test_relayed_control_messages_in_sumo_are_seeded_and_matter(straight_road, tmp_path):
    """Stochastic leader, 50% i.i.d. loss on every transmission: relaying along the platoon
    and through the RSUs refreshes the followers' plans (inbox updates the beacons could not
    make) and changes how they drive; the same seed gives the same run."""
    loss = NO_BEACONS.replace("1.0\nloss_bad = 1.0", "0.5\nloss_bad = 0.5")
    text = '[leader]\nmode = "stochastic"\n[controller]\nname = "dmpc"\n' + RADAR + loss
    relay = text + '[beacons]\nrelay = "platoon+rsu"\n'
    a = _run(straight_road, tmp_path, relay, "--duration", "5", run_id="relay_a")
    b = _run(straight_road, tmp_path, relay, "--duration", "5", run_id="relay_b")
    none = _run(straight_road, tmp_path, text, "--duration", "5", run_id="none")
    ts_a, summary = load(a)
    pd.testing.assert_frame_equal(ts_a, load(b)[0])
    control = summary["routing"]["control"]
    assert control["inbox_updates"] > 0 and control["hops_delivered"] > control["sent"]
    assert not ts_a["accel_mps2"].equals(load(none)[0]["accel_mps2"])
    assert summary["collisions"] == 0 and summary["cbf_violations"] == 0


def test_beacon_period_apart_from_the_control_step(straight_road, tmp_path):
    """beacons.period_s = 0.3: beacons (and relay rounds) every third 0.1 s step only; the
    followers' plans then age up to 0.3 s between rounds and the run stays safe."""
    text = '[controller]\nname = "dmpc"\n[beacons]\nperiod_s = 0.3\nrelay = "platoon"\n'
    run = _run(straight_road, tmp_path, text, "--duration", "3", run_id="period")
    beacons = pd.read_parquet(run / "beacons.parquet")
    steps = np.unique(np.rint(beacons["t"].to_numpy() / 0.1).astype(int))
    assert steps.tolist() == list(range(0, 31, 3))
    summary = load(run)[1]
    assert summary["routing"]["control"]["sent"] == 11 * 6  # 6 copies per round
    assert summary["collisions"] == 0


def test_sinusoidal_leader_in_sumo_and_its_string_stability_figure(straight_road, tmp_path):
    from dynaroute_sumo.sim.plots import plot_run

    run = _run(straight_road, tmp_path, '[leader]\nmode = "sinusoid"\n', "--controller", "dmpc",
               "--duration", "8", run_id="sin")
    ts, summary = load(run)
    leader = ts[ts["vehicle"] == "p0.0"]
    np.testing.assert_allclose(leader["speed_mps"], 20 + np.sin(2 * np.pi * 0.2 * leader["t"]),
                               atol=1e-9)
    assert summary["collisions"] == 0
    # the followers oscillate too: the leader's disturbance reaches them
    last = ts[ts["vehicle"] == "p0.3"]["speed_mps"]
    assert last.max() - last.min() > 1.0
    assert (run / "figures" / "string_stability.png") in plot_run(run)
