"""scripts/compare_runs.py --exact: the check later refactorings rely on."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_runs.py"


def _run_folder(path: Path, gap: float = 10.0, solve_ms: float = 1.0, seed: int = 0) -> Path:
    path.mkdir()
    pd.DataFrame({"t": [0.0, 0.1], "gap_m": [gap, 10.0]}).to_parquet(path / "timeseries.parquet")
    pd.DataFrame({"t": [0.0], "Y": [1.5], "solve_ms": [solve_ms]}).to_parquet(
        path / "scheme.parquet")
    summary = {"seed": seed, "collisions": 0, "wall_time_s": 3.0 * solve_ms,
               "dmpc_solve_ms_median": solve_ms, "step_time_ms": {"comm": solve_ms}}
    (path / "summary.json").write_text(json.dumps(summary))
    return path


def _exact(a: Path, b: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), "--exact", str(a), str(b)],
                          capture_output=True, text=True)


def test_identical_apart_from_timing(tmp_path):
    a = _run_folder(tmp_path / "a")
    b = _run_folder(tmp_path / "b", solve_ms=7.0)
    proc = _exact(a, b)
    assert proc.returncode == 0, proc.stdout
    assert "scheme.parquet: equal apart from timing columns" in proc.stdout


def test_a_parquet_difference_fails(tmp_path):
    proc = _exact(_run_folder(tmp_path / "a"), _run_folder(tmp_path / "b", gap=10.0 + 1e-12))
    assert proc.returncode == 1
    assert "timeseries.parquet: contents differ" in proc.stdout


def test_a_summary_difference_fails(tmp_path):
    proc = _exact(_run_folder(tmp_path / "a"), _run_folder(tmp_path / "b", seed=1))
    assert proc.returncode == 1
    assert "summary.json seed: 0 != 1" in proc.stdout


def test_not_a_run_folder(tmp_path):
    proc = _exact(tmp_path, _run_folder(tmp_path / "b"))
    assert proc.returncode == 2
    assert "summary.json not found" in proc.stderr


def test_readme_tables_are_filled_from_their_files(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("readme_tables",
                                                  SCRIPT.parent / "readme_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "t.md").write_text("Title\n\n| a | b |\n| --- | --- |\n| 1 | 2 |\n")
    readme = "intro\n<!-- table: docs/t.md -->\n| old |\n<!-- /table -->\nend\n"
    assert module.fill(readme, tmp_path) == (
        "intro\n<!-- table: docs/t.md -->\n| a | b |\n| --- | --- |\n| 1 | 2 |\n"
        "<!-- /table -->\nend\n")


def test_the_readme_tables_match_their_files():
    """Every table block of README.md holds exactly its generated file's table."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("readme_tables",
                                                  SCRIPT.parent / "readme_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    readme = (SCRIPT.parents[1] / "README.md").read_text()
    assert module.fill(readme, SCRIPT.parents[1]) == readme


def test_the_identity_run_set_overrides_load_and_a_bad_group_is_one_line(tmp_path):
    """Every override of scripts/identity_runs.sh loads over the scenario it is run on (so
    the run set does not rot as fields change); an unknown group is one line and exit 2
    before any run."""
    import subprocess

    from dynaroute_sumo.config import load_scenario

    root = Path(__file__).resolve().parents[1]
    script = (root / "scripts" / "identity_runs.sh").read_text()
    runs_of = re.findall(r"\$S/(\w+)[^&;\n]*?\$V/([\w.]+\.toml)", script)
    for toml in sorted((root / "scripts" / "identity").glob("*.toml")):
        folders = {folder for folder, name in runs_of if name == toml.name}
        assert folders, toml.name  # every override is run
        for folder in folders:  # over the scenario each run names
            load_scenario(root / "sumo_scenarios" / folder, override=toml)
    runs = tmp_path / "runs"
    done = subprocess.run([str(root / "scripts" / "identity_runs.sh"), str(runs), "nope"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert not runs.exists()  # nothing made before the arguments were checked
    script = root / "scripts" / "identity_runs.sh"
    (tmp_path / "a_file").write_text("")
    (tmp_path / "empty").mkdir()
    for args in ([str(tmp_path / "a_file"), "scale"], ["--compare", "/nope", str(tmp_path)],
                 ["--compare", str(tmp_path / "empty"), str(tmp_path / "empty")]):
        done = subprocess.run([str(script), *args], capture_output=True, text=True)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, args


def test_readme_tables_with_an_argument_is_usage_and_leaves_the_readme_alone():
    readme = SCRIPT.parents[1] / "README.md"
    before = readme.stat().st_mtime_ns
    done = subprocess.run([sys.executable, str(SCRIPT.parent / "readme_tables.py"), "--help"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "usage" in done.stderr
    assert readme.stat().st_mtime_ns == before


def test_broken_run_folders_are_one_line_and_exit_2(tmp_path):
    """A summary that is not JSON or not an object, or an empty parquet file: one line
    naming the file, exit 2 (they tracebacked), with --exact and without."""
    good = _run_folder(tmp_path / "good")
    cases = {"text": lambda p: (p / "summary.json").write_text("not json"),
             "list": lambda p: (p / "summary.json").write_text("[1, 2]"),
             "empty": lambda p: (p / "scheme.parquet").write_bytes(b"")}
    for name, spoil in cases.items():
        bad = _run_folder(tmp_path / name, solve_ms=2.0)
        spoil(bad)
        for args in (["--exact", str(good), str(bad)], [str(bad)]):
            if name == "empty" and args[0] != "--exact":
                continue  # the table reads summaries only
            done = subprocess.run([sys.executable, str(SCRIPT), *args],
                                  capture_output=True, text=True)
            lines = done.stderr.strip().splitlines()
            assert done.returncode == 2 and len(lines) == 1, (name, done.stderr)
            assert lines[0].startswith("compare_runs: error:") and str(bad) in lines[0]
