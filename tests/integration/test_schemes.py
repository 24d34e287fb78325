"""The routing-control schemes in real SUMO (short runs)."""

import pandas as pd
import pytest

from .conftest import load, run_cli


@pytest.mark.parametrize("scheme", ["joint", "sequential", "route-only", "control-only"])
def test_scheme_runs_without_collision(straight_road, tmp_path, scheme):
    run_dir = run_cli(straight_road, tmp_path, "--scheme", scheme, "--duration", "3",
                      "--no-plots")
    _, summary = load(run_dir)
    assert summary["scheme"] == scheme and summary["collisions"] == 0
    assert summary["cbf_violations"] == 0 and summary["packets_unaccounted"] == 0
    # every scheme decides at the same steps through the same optimiser
    records = pd.read_parquet(run_dir / "scheme.parquet")
    assert len(records) > 0 and summary["scheme_steps"] == len(records)
    assert (records["solve_ms"] > 0).all()
    assert summary["joint_steps_with_offsets"] == records["with_offsets"].sum()
    assert summary["joint_steps_non_greedy"] == records["non_greedy"].sum()
    offsets = records.filter(regex="^(p|v|a)_star_")
    if scheme == "route-only":
        assert (offsets == 0).all().all()
    if scheme == "control-only":
        assert not records["non_greedy"].any()
    # the executed point satisfies the selection rule: J within the budget of J_0
    assert (records["J"] <= 1.1 * records["J_0"] + 1e-9).all()


def test_joint_writes_a_pareto_front_and_figure(straight_road, tmp_path):
    run_dir = run_cli(straight_road, tmp_path, "--scheme", "joint", "--duration", "3")
    front = pd.read_parquet(run_dir / "pareto.parquet")
    assert front["chosen"].sum() == 1 and len(front) >= 1
    assert (run_dir / "figures" / "pareto.png").stat().st_size > 10_000


def test_joint_is_deterministic(straight_road, tmp_path):
    a = run_cli(straight_road, tmp_path, "--scheme", "joint", "--duration", "2", "--no-plots",
                run_id="a")
    b = run_cli(straight_road, tmp_path, "--scheme", "joint", "--duration", "2", "--no-plots",
                run_id="b")
    for name in ("timeseries.parquet", "packets.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(a / name), pd.read_parquet(b / name))
    ra, rb = (pd.read_parquet(r / "scheme.parquet").drop(columns="solve_ms") for r in (a, b))
    for frame in (ra, rb):  # the fronts are lists per step
        for column in ("front_Y", "front_J"):
            frame[column] = frame[column].map(tuple)
    pd.testing.assert_frame_equal(ra, rb)


def test_joint_needs_dmpc(straight_road, tmp_path):
    from dynaroute_sumo.cli import main

    assert main(["run", str(straight_road), "--scheme", "joint", "--controller", "cacc",
                 "--out", str(tmp_path / "o")]) == 2


def test_sequential_executes_its_schedule_in_time(straight_road, tmp_path):
    """Eq. 24's activations run in the packet network, never before a packet exists."""
    override = tmp_path / "multihop.toml"
    # multi-hop on the Table-1 channel's 161 m V2V links
    preset = (straight_road.parent / "presets" / "channel_paper_table1.toml").read_text()
    override.write_text("case = 2\n"
                        + preset.replace("[channel]\n", "[channel]\nrsu_range_m = 400.0\n")
                        + "\n[rsu]\npositions_m = [[1500.0, 15.0]]\n[data]\nload_pps = 20.0\n")
    run_dir = run_cli(straight_road, tmp_path, "--scheme", "sequential", "--duration", "1",
                      "--no-plots", "--override", str(override))
    _, summary = load(run_dir)
    routing = summary["routing"]
    assert routing["ip_executed"] > 0 and routing["ip_succeeded"] > 0
    assert routing["ip_executed"] == routing["ip_succeeded"] + routing.get("ip_failed", 0)
    packets = pd.read_parquet(run_dir / "packets.parquet")
    delivered = packets[packets["outcome"] == "delivered"]
    assert len(delivered) and (delivered["e2e_delay_s"] > 0).all()
    assert summary["packets_unaccounted"] == 0


def test_schemes_without_the_dmpc_keep_offsets_at_zero(straight_road, tmp_path):
    """Only the DMPC tracks offsets: with CACC the schemes decide routing alone."""
    run_dir = run_cli(straight_road, tmp_path, "--scheme", "control-only", "--controller",
                      "cacc", "--duration", "1", "--no-plots")
    records = pd.read_parquet(run_dir / "scheme.parquet")
    assert len(records) and not records["with_offsets"].any()
    assert (records.filter(regex="^(p|v|a)_star_") == 0).all().all()


def test_held_offsets_move_the_followers_as_one(straight_road, tmp_path, monkeypatch):
    """Real SUMO, the DMPC with p* = 1 m held for the three followers of platoon p0 from
    2 s on (p1's none): the first follower closes its gap by 1 m and the others keep theirs (each
    neighbour term moves by the follower's offset less the neighbour's own; adding p* to
    the whole target moved the second and third followers 0.5 and 0.25 m more, and
    offset_spacing_error reads the gaps this way)."""
    from dynaroute_sumo.control.dmpc import DmpcController

    step = DmpcController.step

    def held(self, states, *args, **kwargs):
        if states.t >= 2.0:
            self.offsets[:] = 0.0
            self.offsets[1:4, 0] = 1.0  # p0.1-p0.3 (p0.0 leads; p1 is vehicles 4-7)
        return step(self, states, *args, **kwargs)

    monkeypatch.setattr(DmpcController, "step", held)
    run_dir = run_cli(straight_road, tmp_path, "--controller", "dmpc", "--duration", "20",
                      "--no-plots")
    ts, summary = load(run_dir)
    late = ts[(ts["t"] >= 6.0) & (ts["role"] == "follower")]
    error = late.groupby(["platoon", "index"])["spacing_error_m"]
    assert error.mean().to_dict() == pytest.approx(
        {("p0", 1): -1.0, ("p0", 2): 0.0, ("p0", 3): 0.0, ("p1", 1): 0.0, ("p1", 2): 0.0,
         ("p1", 3): 0.0}, abs=0.05)
    assert error.apply(lambda e: e.abs().max()).loc[[("p0", 2), ("p0", 3)]].max() < 0.05
    assert summary["collisions"] == 0
