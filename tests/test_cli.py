"""Bad input: one clear line on stderr naming file and field, exit 2, nothing written."""

import subprocess
import sys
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
