"""The benchmark's parts on short runs."""

import sys
from pathlib import Path

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.studies import bench
from dynaroute_sumo.studies.bench import dmpc_solvers
from dynaroute_sumo.sumo import build_network


def test_dmpc_solver_comparison_survives_a_lane_merge(lane_merge):
    """The merging leader becomes a follower at t = 1 s: the QP batch changes size
    (6 -> 7 followers); the comparison times one size and says how many steps it left out."""
    config = load_scenario(lane_merge)
    report = dmpc_solvers(config, build_network(config.directory, config.network), steps=30)
    assert report["followers"] == 7 and report["steps_other_follower_count"] > 0
    assert report["steps"] + report["steps_other_follower_count"] == 31
    assert report["osqp_per_follower_max_du0"] < 1e-3


def test_size_point_runs_in_a_fresh_process_and_reports_its_peak_memory(tmp_path):
    import dynaroute_sumo.studies.bench as bench
    from dynaroute_sumo.studies.bench import SCALE_SCENARIO, size_scaling, size_table_markdown

    saved = dict(bench.SIZE_DURATION_S)
    bench.SIZE_DURATION_S[8] = 0.5
    try:
        points = size_scaling(SCALE_SCENARIO, sizes=(8,))
    finally:
        bench.SIZE_DURATION_S.clear()
        bench.SIZE_DURATION_S.update(saved)
    assert [(p["vehicles"], p["data_flows"]) for p in points] == [(8, False), (8, True)]
    assert all(p["platoon_vehicles"] == 5 and p["background_vehicles"] == 3 for p in points)
    assert points[0]["packets"] == 0 < points[1]["packets"]
    assert all(100 < p["peak_rss_mb"] < 2000 and p["real_time_factor"] > 0 for p in points)
    table = size_table_markdown(points)
    assert table.count("\n| 8 | 5 |") == 2


def test_bare_loop_is_cheaper_than_ours(straight_road):
    from dynaroute_sumo.studies.bench import bare_loop_overhead

    config = load_scenario(straight_road, extra={"simulation": {"duration_s": 2.0}})
    report = bare_loop_overhead(config, build_network(config.directory, config.network), 1)
    assert report["vehicles"] == 8 and report["steps"] == 20
    assert report["ratio"]["median"] > 2  # our blocks cost more than SUMO stepping alone


def test_a_size_point_keeps_the_medians_of_its_runs_and_the_largest_memory():
    from dynaroute_sumo.studies.bench import _median_point

    def run(rtf, step, comm, mb):
        return {"vehicles": 8, "data_flows": False, "real_time_factor": rtf, "step_ms": step,
                "per_step_ms": {"comm": comm, "control": 1.0}, "peak_rss_mb": mb}

    point = _median_point([run(10.0, 9.0, 3.0, 250.0), run(30.0, 2.0, 1.0, 280.0),
                           run(20.0, 4.0, 2.0, 260.0)])
    assert point["runs"] == 3 and point["vehicles"] == 8
    assert point["real_time_factor"] == 20.0 and point["step_ms"] == 4.0
    assert point["per_step_ms"] == {"comm": 2.0, "control": 1.0}
    assert point["peak_rss_mb"] == 280.0


def test_the_compiled_comparison_runs_both_ways_and_finds_them_identical(straight_road):
    """One short run each way after the warm-ups: each way's statistics, the DMPC step from
    both, and the records bit-identical (the field changes no result)."""
    import pytest

    pytest.importorskip("numba")
    from dynaroute_sumo.studies.bench import compiled_runs

    config = load_scenario(straight_road, extra={"simulation": {"duration_s": 1.0}})
    report = compiled_runs(config, build_network(config.directory, config.network), 1)
    assert report["bit_identical"] is True
    for mode in ("numpy", "compiled"):
        assert report[mode]["dmpc_step_ms"]["median"] > 0
        assert report[mode]["real_time_factor"]["median"] > 0


def test_a_childs_peak_memory_is_its_own_not_its_parents():
    """A child started from a parent holding 300 MB more reports its own peak (VmHWM),
    not the parent's size at the fork (ru_maxrss on Linux keeps that as a floor)."""
    import subprocess
    import sys

    import numpy as np
    import pytest

    from dynaroute_sumo.studies.bench import peak_rss_mb

    if not Path("/proc/self/status").is_file():
        pytest.skip("no /proc (not Linux)")
    ballast = np.ones(300 * 2**20 // 8)  # 300 MB resident in this process
    child = float(subprocess.run(
        [sys.executable, "-c", "from dynaroute_sumo.studies.bench import peak_rss_mb; "
         "print(peak_rss_mb())"], capture_output=True, text=True, check=True).stdout)
    assert peak_rss_mb() > child + 250 and ballast.sum() > 0


def test_the_bench_leaves_out_the_compiled_rows_when_numba_does_not_import(
        straight_road, monkeypatch):
    config = load_scenario(straight_road)
    assert bench.compiled_config(config).controller.dmpc.compiled
    assert not bench.compiled_config(config, False).controller.dmpc.compiled
    assert bench.numba_available()  # make .venv installs the extra
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba: ImportError
    assert not bench.numba_available()
