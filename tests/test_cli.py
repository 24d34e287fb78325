"""Bad input: one clear line on stderr naming file and field, exit 2, nothing written."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dynaroute_sumo.cli import main


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dynaroute_sumo.cli", *args],
                          capture_output=True, text=True, timeout=120)


def _assert_rejected(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0]


def test_help_explains_options_with_units():
    proc = _run("run", "--help")
    assert proc.returncode == 0
    for text in ("--controller", "--seed", "--duration", "[s]", "--override", "--out", "--gui"):
        assert text in proc.stdout


def test_unknown_scenario_folder(tmp_path):
    proc = _run("run", str(tmp_path / "nope"), "--out", str(tmp_path / "out"))
    _assert_rejected(proc, "nope", "scenario folder not found")
    assert not (tmp_path / "out").exists()


def test_unknown_controller(straight_road, tmp_path):
    proc = _run("run", str(straight_road), "--controller", "magic", "--out",
                str(tmp_path / "out"))
    _assert_rejected(proc, "scenario.toml", "controller.name", "magic", "cacc")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("duration", ["0", "-5"])
def test_bad_duration(straight_road, tmp_path, duration):
    proc = _run("run", str(straight_road), "--duration", duration, "--out",
                str(tmp_path / "out"))
    _assert_rejected(proc, "simulation.duration_s", "positive")
    assert not (tmp_path / "out").exists()


def test_malformed_override(straight_road, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\n")
    proc = _run("run", str(straight_road), "--override", str(bad), "--out", str(tmp_path / "o"))
    _assert_rejected(proc, "bad.toml", "malformed TOML")
    assert not (tmp_path / "o").exists()


def test_mistyped_field_in_override(straight_road, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[platoons.p0]\nspacing_m = 'ten'\n")
    proc = _run("run", str(straight_road), "--override", str(bad), "--out", str(tmp_path / "o"))
    _assert_rejected(proc, "bad.toml", "platoons.p0.spacing_m", "number")


def test_existing_run_folder_is_not_overwritten(straight_road, tmp_path):
    (tmp_path / "out" / "keep").mkdir(parents=True)
    (tmp_path / "out" / "keep" / "summary.json").write_text("{}")
    code = main(["run", str(straight_road), "--out", str(tmp_path / "out"), "--run-id", "keep",
                 "--duration", "1"])
    assert code == 1
    assert (tmp_path / "out" / "keep" / "summary.json").read_text() == "{}"


def test_failed_run_leaves_no_folder(straight_road, tmp_path):
    # 100 s at 19+ m/s from 700 m runs off the 2500 m road: the run fails cleanly.
    code = main(["run", str(straight_road), "--out", str(tmp_path / "out"), "--duration", "100",
                 "--no-plots"])
    assert code == 1
    assert list((tmp_path / "out").iterdir()) == []


def test_plot_rejects_a_folder_that_is_not_a_run(tmp_path):
    proc = _run("plot", str(tmp_path))
    _assert_rejected(proc, "not a run folder")


def test_plot_redraws_figures(straight_road, tmp_path):
    assert main(["run", str(straight_road), "--out", str(tmp_path), "--run-id", "r",
                 "--duration", "2", "--no-plots"]) == 0
    assert not (tmp_path / "r" / "figures").exists()
    assert main(["plot", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "figures" / "platoon_dynamics.png").stat().st_size > 10_000


def test_console_script_is_installed():
    exe = Path(sys.executable).parent / "dynaroute"
    assert exe.exists()


# -- hardening (issue 17) ----------------------------------------------------------------


def _one_line_error(capsys, code: int, *fragments: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    for fragment in fragments:
        assert fragment in err[0]
    return err[0]


@pytest.mark.parametrize("run_id", ["../../escaped", "ABSOLUTE", "a/b", ".."])
def test_run_id_cannot_leave_out(straight_road, tmp_path, monkeypatch, capsys, run_id):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    run_id = str(tmp_path / "absolute") if run_id == "ABSOLUTE" else run_id
    code = main(["run", str(straight_road), "--out", "runs/a", "--run-id", run_id,
                 "--duration", "1", "--no-plots"])
    _one_line_error(capsys, code, "command line", "--run-id", "expected a name")
    assert list(tmp_path.iterdir()) == [work] and list(work.iterdir()) == []


def test_scenario_name_with_dots_cannot_leave_results(scenario_copy, tmp_path, monkeypatch,
                                                      capsys):
    toml = scenario_copy / "scenario.toml"
    toml.write_text(toml.read_text().replace('name = "straight_road"', 'name = "../../x"'))
    monkeypatch.chdir(tmp_path)
    code = main(["run", str(scenario_copy), "--duration", "1", "--no-plots"])
    _one_line_error(capsys, code, "scenario.toml", "'name'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario"]


@pytest.mark.parametrize(("args", "fragments"), [
    (["--duration", "inf"], ("command line", "simulation.duration_s", "finite")),
    (["--duration", "nan"], ("command line", "simulation.duration_s", "finite")),
    (["--seed", "2147483648"], ("command line", "simulation.seed", "32-bit")),
])
def test_bad_numbers_on_the_command_line(straight_road, tmp_path, capsys, args, fragments):
    code = main(["run", str(straight_road), "--out", str(tmp_path / "o"), *args])
    _one_line_error(capsys, code, *fragments)
    assert not (tmp_path / "o").exists()


def test_out_that_is_a_file(straight_road, tmp_path, capsys):
    (tmp_path / "f").write_text("keep")
    code = main(["run", str(straight_road), "--out", str(tmp_path / "f"), "--duration", "1",
                 "--no-plots"])
    _one_line_error(capsys, code, "--out", "got a file")
    assert (tmp_path / "f").read_text() == "keep"


def test_network_cache_that_cannot_be_written(scenario_copy, tmp_path, capsys):
    (scenario_copy / "build").write_text("")  # a file where the cache folder would go
    code = main(["run", str(scenario_copy), "--out", str(tmp_path / "o"), "--duration", "1"])
    _one_line_error(capsys, code, "build", "network cache")
    assert not (tmp_path / "o").exists()


def test_gui_without_display_says_how_to_run_headless(straight_road, tmp_path, monkeypatch,
                                                       capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code = main(["run", str(straight_road), "--gui", "--out", str(tmp_path / "o")])
    _one_line_error(capsys, code, "--gui", "DISPLAY", "without --gui")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("args", "fragments"), [
    (["platoon", "--workers", "-1"], ("--workers", "positive")),
    (["platoon", "--seeds", "0"], ("--seeds", "positive")),
    (["network", "--seeds", "0"], ("--seeds", "positive")),
    (["joint", "--workers", "0"], ("--workers", "positive")),
    (["platoon", "--routers", "gpsr"], ("--routers", "not an option of experiment platoon")),
    (["network", "--controllers", "acc"], ("--controllers", "network")),
    (["joint", "--scenario", "sumo_scenarios/lane_merge"], ("--scenario", "joint")),
    (["platoon", "--duration", "inf"], ("--duration", "finite")),
])
def test_experiment_refuses_bad_or_ignored_options(tmp_path, capsys, args, fragments):
    code = main(["experiment", *args, "--out", str(tmp_path / "e")])
    _one_line_error(capsys, code, *fragments)
    assert not (tmp_path / "e").exists()


def test_sweep_collect_refuses_options_it_ignores(tmp_path, capsys):
    (tmp_path / "s" / "runs").mkdir(parents=True)
    code = main(["sweep", "--collect", str(tmp_path / "s"), "--workers", "2"])
    _one_line_error(capsys, code, "--collect", "--workers")


def test_bench_out_that_is_a_folder(lane_merge, tmp_path, capsys):
    code = main(["bench", str(lane_merge), "--repeat", "1", "--out", str(tmp_path)])
    _one_line_error(capsys, code, "--out", "JSON file")


def _slow_run(straight_road, tmp_path, out: Path, run_id: str,
              duration_s: int = 30) -> list[str]:
    """A run that takes seconds of wall time (data flows at one packet per slot)."""
    load = tmp_path / "load.toml"
    load.write_text('[data]\nenabled = true\nrouter = "gpsr"\nload_pps = 1000.0\n')
    return [sys.executable, "-m", "dynaroute_sumo.cli", "run", str(straight_road), "--out",
            str(out), "--run-id", run_id, "--override", str(load), "--duration", str(duration_s),
            "--no-plots"]


@contextlib.contextmanager
def _killed_at_exit(proc: subprocess.Popen):
    """A child still running when the test ends (a timeout, a failed assert) is killed, not
    left behind."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigterm_cleans_up_and_exits_143(straight_road, tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen(_slow_run(straight_road, tmp_path, out, "r"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with _killed_at_exit(proc):
        deadline = time.time() + 60
        while not list(out.glob(".tmp-r-*/routes.rou.xml")) and time.time() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated" in err and "Traceback" not in err
    assert list(out.iterdir()) == []


def test_overlapping_runs_with_one_run_id(straight_road, tmp_path):
    """The second claims the name while the first runs: refused at once, one line, and the
    first completes into it."""
    out = tmp_path / "o"
    # 8 simulated seconds: several times the second's start-up, a third of the 30 s run
    cmd = _slow_run(straight_road, tmp_path, out, "same", duration_s=8)
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with _killed_at_exit(first):
        deadline = time.time() + 60
        while not list(out.glob(".tmp-same-*/routes.rou.xml")) and time.time() < deadline:
            time.sleep(0.05)
        second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert first.poll() is None  # refused while the first was still running
        assert first.wait(timeout=120) == 0, first.stderr.read()
    assert second.returncode == 1
    assert len(second.stderr.strip().splitlines()) == 1 and "already exists" in second.stderr
    assert (out / "same" / "summary.json").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["same"]


def test_leftover_tmp_of_a_killed_run_is_removed_but_a_live_one_kept(straight_road, tmp_path):
    out = tmp_path / "o"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    live = os.getpid()
    for pid in (dead.pid, live):
        tmp = out / f".tmp-x{pid}-{pid}"
        tmp.mkdir(parents=True)
        (tmp / "claim.json").write_text(json.dumps(
            {"run_id": f"x{pid}", "pid": pid, "host": socket.gethostname()}))
        (out / f"x{pid}").mkdir()  # its claim on the final name
    assert main(["run", str(straight_road), "--out", str(out), "--run-id", "new",
                 "--duration", "1", "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["new", f".tmp-x{live}-{live}", f"x{live}"])


def test_background_vehicles_sumo_cannot_insert_are_reported(straight_road, tmp_path):
    override = tmp_path / "bg.toml"
    override.write_text("[traffic]\nbehind = 3\nheadway_m = 7.0\n")  # too close to insert
    proc = _run("run", str(straight_road), "--override", str(override), "--out",
                str(tmp_path / "o"), "--run-id", "r", "--duration", "1", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "o" / "r" / "summary.json").read_text())
    assert summary["background_not_inserted"] > 0
    assert f"could not insert {summary['background_not_inserted']} background" in proc.stderr


@pytest.mark.parametrize(("args", "fragments"), [
    (["run", "SCENARIO", "--gui", "--backend", "libsumo"], ("--backend", "traci")),
    (["sweep", "SPEC", "--dask", "tcp://127.0.0.1:1", "--workers", "2"],
     ("--workers", "remote --dask")),
])
def test_options_that_would_be_ignored_are_refused(straight_road, tmp_path, capsys, args,
                                                   fragments):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenario = "{straight_road}"\n[grid]\n"simulation.seed" = [0]\n')
    args = [str(straight_road) if a == "SCENARIO" else str(spec) if a == "SPEC" else a
            for a in args]
    code = main([*args, "--out", str(tmp_path / "o")])
    _one_line_error(capsys, code, *fragments)
    assert not (tmp_path / "o").exists()


def test_summary_line_names_data_flows_and_the_merge():
    from dynaroute_sumo.cli import summary_line

    base = {"steps": 300, "collisions": 0, "min_gap_m": 9.9, "max_abs_spacing_error_m": 0.08,
            "beacon_delivery_ratio": 0.9, "real_time_factor": 50.0}
    plain = summary_line("straight_road", 1, base)
    assert "PDR" not in plain and "merge" not in plain
    data = summary_line("straight_road", 1, {**base, "router": "dynaroute", "pdr": 0.912,
                                             "throughput_bps": 6.5e5, "mean_e2e_delay_s": 0.0042})
    assert "data PDR 0.912, 0.650 Mbit/s, mean delay 4.2 ms" in data
    merged = summary_line("lane_merge", 1, {**base, "merge_completed_s": 18.8}, merging=True)
    assert "merge complete at 18.8 s" in merged
    assert "merge not complete" in summary_line("lane_merge", 1, base, merging=True)


@pytest.mark.parametrize("args, field", [
    (["validate", "channel", "--seed", "-1"], "--seed"),
    (["experiment", "network", "--saturation-seeds", "0"], "--saturation-seeds"),
])
def test_new_options_refuse_bad_values_in_one_line(args, field, capsys):
    from dynaroute_sumo.cli import main

    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_validate_refuses_an_out_that_is_a_file(tmp_path, capsys):
    from dynaroute_sumo.cli import main

    target = tmp_path / "file"
    target.write_text("keep")
    assert main(["validate", "channel", "--out", str(target)]) == 2
    assert "expected a folder" in capsys.readouterr().err
    assert target.read_text() == "keep"


def test_sweep_table_on_a_folder_that_is_no_sweep(tmp_path):
    script = Path(__file__).resolve().parents[1] / "scripts" / "sweep_table.py"
    proc = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                          text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
