"""Sweeps: spec checks, local pool = Dask, resume after interruption, failures, collect."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from dynaroute_sumo.cli import main
from dynaroute_sumo.config import ConfigError
from dynaroute_sumo.studies.sweep import collect, load_spec, local_cluster, run_sweep

ROOT = Path(__file__).resolve().parents[2]
TIMING = ("wall_time_s", "loop_time_s", "real_time_factor", "median_step_time_ms",
          "dmpc_solve_ms_median", "dmpc_solve_ms_p99")


def _spec(tmp_path, grid='"platoons.p0.spacing_m" = [10.0, 12.0]', seeds="[0, 1]",
          duration=1.0, extra=""):
    path = tmp_path / "spec.toml"
    path.write_text(f'scenario = "{ROOT / "sumo_scenarios" / "straight_road"}"\n'
                    f"seeds = {seeds}\n"
                    f'metrics = ["min_gap_m"]\n'
                    f"[base]\nsimulation = {{ duration_s = {duration} }}\n"
                    f'controller = {{ name = "cacc" }}\n'
                    f"[grid]\n{grid}\n{extra}")
    return path


def _metrics(table: pd.DataFrame) -> pd.DataFrame:
    keep = [c for c in table.columns if c not in TIMING and not c.startswith("step_time_ms")]
    return table[keep].sort_values("run").reset_index(drop=True)


def test_local_pool_and_dask_give_the_same_table(tmp_path):
    spec = load_spec(_spec(tmp_path))
    local = run_sweep(spec, tmp_path / "local", workers=2)
    dask = run_sweep(spec, tmp_path / "dask", workers=2, dask="local")
    assert local["done"] == dask["done"] == 4
    a = pd.read_parquet(tmp_path / "local" / "sweep.parquet")
    b = pd.read_parquet(tmp_path / "dask" / "sweep.parquet")
    pd.testing.assert_frame_equal(_metrics(a), _metrics(b))
    assert set(a["platoons.p0.spacing_m"]) == {10.0, 12.0} and set(a["seed"]) == {0, 1}


def test_rerun_skips_finished_points(tmp_path):
    spec = load_spec(_spec(tmp_path))
    assert run_sweep(spec, tmp_path / "o", workers=2)["done"] == 4
    again = run_sweep(spec, tmp_path / "o", workers=2)
    assert again["skipped"] == 4 and again["done"] == 0


def test_a_failing_point_is_recorded_and_the_others_complete(tmp_path):
    spec = load_spec(_spec(tmp_path, grid='"platoons.p0.spacing_m" = [10.0, -1.0]',
                           seeds="[0]"))
    counts = run_sweep(spec, tmp_path / "o", workers=2)
    assert counts["done"] == 1 and counts["failed"] == 1
    table = pd.read_parquet(tmp_path / "o" / "sweep.parquet")
    failed = table[table["status"] == "failed"].iloc[0]
    assert failed["platoons.p0.spacing_m"] == -1.0
    assert "platoons.p0.spacing_m" in failed["error"] and "positive" in failed["error"]


def test_collect_rebuilds_the_same_table(tmp_path):
    spec = load_spec(_spec(tmp_path))
    run_sweep(spec, tmp_path / "o", workers=2)
    before = pd.read_parquet(tmp_path / "o" / "sweep.parquet")
    (tmp_path / "o" / "sweep.parquet").unlink()
    assert main(["sweep", "--collect", str(tmp_path / "o")]) == 0
    pd.testing.assert_frame_equal(before, pd.read_parquet(tmp_path / "o" / "sweep.parquet"))
    pd.testing.assert_frame_equal(before, collect(tmp_path / "o"))


@pytest.mark.parametrize(("grid", "field"), [
    ('"simulation.stepp" = [0.1]', "simulation.stepp"),
    ('"platoons.p0.colour" = [1]', "platoons.p0.colour"),
    ('"data.load_pps" = []', "grid.data.load_pps"),
])
def test_malformed_spec_is_rejected(tmp_path, grid, field):
    path = _spec(tmp_path, grid=grid)
    with pytest.raises(ConfigError) as err:
        load_spec(path)
    assert err.value.field_name == field
    proc = subprocess.run([sys.executable, "-m", "dynaroute_sumo.cli", "sweep", str(path),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_empty_grid_is_rejected(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(f'scenario = "{ROOT / "sumo_scenarios" / "straight_road"}"\n[grid]\n')
    with pytest.raises(ConfigError, match="empty"):
        load_spec(path)


def test_interrupted_sweep_resumes_without_loss_or_duplicates(tmp_path):
    """Ctrl-C part-way (SIGINT to the sweep and its workers), then rerun. Twelve points
    of 20 s each, so that the sweep cannot finish all of them before the interrupt lands,
    even when a loaded machine delays this process's polling by a few runs' time (with
    6 s points, faster runs let a loaded machine finish all twelve first)."""
    path = _spec(tmp_path, grid='"platoons.p0.spacing_m" = [10.0, 11.0, 12.0, 13.0]',
                 seeds="[0, 1, 2]", duration=20.0)
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "dynaroute_sumo.cli", "sweep", str(path),
                             "--workers", "1", "--out", str(out)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        done = list((out / "runs").glob("*/summary.json")) if (out / "runs").is_dir() else []
        if len(done) >= 2:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(timeout=60)
    finished = {p.parent.name for p in (out / "runs").glob("*/summary.json")}
    assert 2 <= len(finished) < 12
    assert all((out / "runs" / name / "timeseries.parquet").is_file() for name in finished)
    assert not [p for p in (out / "runs").iterdir() if not (p / "summary.json").is_file()
                and not p.name.startswith(".tmp-")]
    counts = run_sweep(load_spec(path), out, workers=2)
    assert counts["skipped"] == len(finished) and counts["done"] == 12 - len(finished)
    table = pd.read_parquet(out / "sweep.parquet")
    assert len(table) == 12 and table["run"].is_unique and (table["status"] == "done").all()
    assert not list((out / "runs").glob(".tmp-*"))


# -- hardening (issue 17) ----------------------------------------------------------------


def _start_sweep(path: Path, out: Path, workers: int = 2) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dynaroute_sumo.cli", "sweep", str(path),
                             "--workers", str(workers), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for_runs(out: Path, n: int, timeout: float = 120) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        tmp = list((out / "runs").glob(".tmp-*/routes.rou.xml")) if (out / "runs").is_dir() \
            else []
        if len(tmp) >= n:
            return
        time.sleep(0.1)
    raise AssertionError(f"no {n} runs in progress in {out}")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_sweep_leaves_no_workers_and_reruns_each_point_once(tmp_path, sig):
    path = _spec(tmp_path, grid='"platoons.p0.spacing_m" = [10.0, 11.0, 12.0]',
                 seeds="[0, 1]", duration=8.0)
    out = tmp_path / "o"
    proc = _start_sweep(path, out)
    _wait_for_runs(out, 2)
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert len(workers) >= 2
    os.kill(proc.pid, sig)
    proc.wait(timeout=30)
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and "Traceback" not in proc.stderr.read()
    _, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive, f"orphaned workers: {alive}"
    assert not (out / "failures").exists() or not list((out / "failures").iterdir())
    counts = run_sweep(load_spec(path), out, workers=2)
    assert counts["failed"] == 0 and counts["skipped"] + counts["done"] == 6
    table = pd.read_parquet(out / "sweep.parquet")
    assert len(table) == 6 and table["run"].is_unique and (table["status"] == "done").all()
    assert not list((out / "runs").glob(".tmp-*"))


def test_second_sweep_into_the_same_folder_is_refused(tmp_path, capsys):
    path = _spec(tmp_path, seeds="[0]", duration=8.0)
    out = tmp_path / "o"
    first = _start_sweep(path, out, workers=1)
    try:
        _wait_for_runs(out, 1)
        assert main(["sweep", str(path), "--workers", "1", "--out", str(out)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "in use by another sweep" in err[0]
    finally:
        first.terminate()
        first.wait(timeout=60)
    # The kernel released the dead sweep's lock: the next one runs.
    assert run_sweep(load_spec(path), out, workers=2)["points"] == 2


def test_editing_the_scenario_reruns_and_keeps_the_old_runs_aside(tmp_path, scenario_copy):
    spec_path = _spec(tmp_path, seeds="[0]")
    spec_path.write_text(spec_path.read_text().replace(
        str(ROOT / "sumo_scenarios" / "straight_road"), str(scenario_copy)))
    out = tmp_path / "o"
    assert run_sweep(load_spec(spec_path), out, workers=2)["done"] == 2
    old = {p.name for p in (out / "runs").iterdir()}
    toml = scenario_copy / "scenario.toml"
    toml.write_text(toml.read_text().replace("actuator_lag_s = 0.5", "actuator_lag_s = 0.3"))
    counts = run_sweep(load_spec(spec_path), out, workers=2)
    assert counts["skipped"] == 0 and counts["done"] == 2
    assert {p.name for p in (out / "stale").iterdir()} == old  # moved, not deleted
    table = pd.read_parquet(out / "sweep.parquet")
    assert len(table) == 2 and not set(table["run"]) & old


def test_narrower_spec_table_holds_only_its_points(tmp_path):
    out = tmp_path / "o"
    wide = load_spec(_spec(tmp_path, seeds="[0]"))
    assert run_sweep(wide, out, workers=2)["done"] == 2
    narrow = load_spec(_spec(tmp_path, grid='"platoons.p0.spacing_m" = [12.0]', seeds="[0]"))
    counts = run_sweep(narrow, out, workers=2)
    assert counts["points"] == 1 and counts["skipped"] == 1
    table = pd.read_parquet(out / "sweep.parquet")
    assert list(table["platoons.p0.spacing_m"]) == [12.0]
    assert len(list((out / "stale").iterdir())) == 1


def test_local_dask_cluster_listens_on_loopback_only():
    cluster = local_cluster(1)
    try:
        pids = {os.getpid(), *(p.pid for p in psutil.Process().children(recursive=True))}
        listening = [c.laddr for c in psutil.net_connections("inet")
                     if c.status == psutil.CONN_LISTEN and c.pid in pids]
        dashboard = int(cluster.dashboard_link.split(":")[2].split("/")[0])
        assert dashboard in {a.port for a in listening}
        assert listening and all(a.ip == "127.0.0.1" for a in listening), listening
    finally:
        cluster.close()


def test_results_markdown_averages_the_seeds_per_point():
    from dynaroute_sumo.studies.sweep import results_markdown

    table = pd.DataFrame({"data.router": ["gpsr", "gpsr", "erp"], "seed": [0, 1, 0],
                          "status": ["done", "done", "done"], "pdr": [0.5, 0.7, 0.9],
                          "router": ["gpsr", "gpsr", "erp"]})
    text = results_markdown(table, ["data.router"], ("pdr", "router"))
    assert "| data.router | pdr |" in text  # a text column is no metric to average
    assert "| gpsr | 0.6 |" in text and "| erp | 0.9 |" in text


def test_collect_keeps_the_spec_and_redraws_the_figure(tmp_path):
    """--collect alone keeps the spec sweep.json recorded (not null) and redraws sweep.png;
    a categorical x is drawn as points with no line between categories."""
    import json

    from dynaroute_sumo.studies.sweep import axis_label, sweep_figure

    spec = tmp_path / "s.toml"
    spec.write_text(f'scenario = "{ROOT / "sumo_scenarios" / "straight_road"}"\nseeds = [0]\n'
                    'metrics = ["min_gap_m"]\n[base]\nsimulation = { duration_s = 1.0 }\n'
                    '[grid]\n"controller.name" = ["acc", "cacc"]\n'
                    '[figure]\nx = "controller.name"\ny = "min_gap_m"\n')
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--workers", "1", "--out", str(out)]) == 0
    first = json.loads((out / "sweep.json").read_text())
    (out / "sweep.png").unlink()
    assert main(["sweep", "--collect", str(out)]) == 0
    again = json.loads((out / "sweep.json").read_text())
    assert again["spec"] == first["spec"] == str(spec)
    assert again["spec_text"] == spec.read_text()
    assert (out / "sweep.png").is_file()
    fig = sweep_figure(collect(out), {"x": "controller.name", "y": "min_gap_m"})
    ax = fig.axes[0]
    assert all(line.get_linestyle() == "None" for line in ax.get_lines())
    assert [t.get_text() for t in ax.get_xticklabels()] == ["ACC (constant time gap)",
                                                           "PATH CACC (Rajamani 2000)"]
    assert ax.get_ylabel() == "min gap [m]" and "95% CI over 1 seeds" in ax.get_title()
    assert axis_label("data.load_pps") == "data.load_pps [1/s]"
    assert axis_label("platoons.p0.spacing_m") == "platoons.p0.spacing_m [m]"
    assert axis_label("throughput_bps") == "throughput [bit/s]"
