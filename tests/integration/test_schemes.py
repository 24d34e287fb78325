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
    if scheme in ("joint", "sequential"):
        records = pd.read_parquet(run_dir / "scheme.parquet")
        assert len(records) > 0 and summary["scheme_steps"] == len(records)
        assert (records["solve_ms"] > 0).all()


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
    pd.testing.assert_frame_equal(ra, rb)


def test_joint_needs_dmpc(straight_road, tmp_path):
    from dynaroute_sumo.cli import main

    assert main(["run", str(straight_road), "--scheme", "joint", "--controller", "cacc",
                 "--out", str(tmp_path / "o")]) == 2
