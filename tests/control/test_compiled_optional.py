"""numba is the optional extra ``compiled``: only ``[controller.dmpc] compiled = true``
needs it. Without numba a default run works, and a run with the field on stops with one
line naming the field (exit 2, as for any bad config) and leaves no run folder behind.
numba is made unimportable in a subprocess (``sys.modules['numba'] = None``)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ROAD = ROOT / "sumo_scenarios" / "straight_road"
WITHOUT_NUMBA = ("import sys\nsys.modules['numba'] = None\n"
                 "from dynaroute_sumo.cli import main\nsys.exit(main(sys.argv[1:]))\n")


def _run_without_numba(tmp_path, *args):
    out = tmp_path / "out"
    return out, subprocess.run(
        [sys.executable, "-c", WITHOUT_NUMBA, "run", str(ROAD), "--duration", "1",
         "--no-plots", "--out", str(out), "--run-id", "r", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("value", ["true", "false"])
def test_without_numba_only_the_compiled_field_fails_in_one_line(tmp_path, value):
    override = tmp_path / "compiled.toml"
    override.write_text(f"[controller.dmpc]\ncompiled = {value}\n")
    out, done = _run_without_numba(tmp_path, "--override", str(override))
    _only_the_field_fails(done, value, out, override)


def test_a_numba_that_is_found_but_does_not_import_is_the_same_one_line(tmp_path):
    """A broken install (the package is there, its import fails): the same line, naming
    the file that set the field, from the configuration's check before any run."""
    fake = tmp_path / "fake" / "numba"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('broken numba')\n")
    override = tmp_path / "compiled.toml"
    override.write_text("[controller.dmpc]\ncompiled = true\n")
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-c", f"import sys\nsys.path.insert(0, {str(fake.parent)!r})\n"
         "from dynaroute_sumo.cli import main\nsys.exit(main(sys.argv[1:]))\n", "run",
         str(ROAD), "--duration", "1", "--no-plots", "--out", str(out), "--run-id", "r",
         "--override", str(override)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    _only_the_field_fails(done, "true", out, override)
    assert "broken numba" in done.stderr


def _only_the_field_fails(done, value, out, override):
    if value == "false":
        assert done.returncode == 0, done.stderr
        assert (out / "r" / "summary.json").is_file()
        return
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "field 'controller.dmpc.compiled'" in lines[0] and ".[compiled]" in lines[0]
    assert "numba" in lines[0] and str(override) in lines[0]  # the file that set it
    assert not out.exists() or not any(out.iterdir())  # nothing half-written


def test_numba_is_the_optional_extra_that_make_installs():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {req.split("==")[0] for req in project["dependencies"]}
    assert not names & {"numba", "llvmlite"}
    assert {req.split("==")[0] for req in project["optional-dependencies"]["compiled"]} == {
        "numba", "llvmlite"}
    assert "-e '.[dev,compiled]'" in (ROOT / "Makefile").read_text()


def test_bench_compiled_without_numba_is_one_line_before_any_run():
    script = ROOT / "scripts" / "bench_compiled.py"
    done = subprocess.run(
        [sys.executable, "-c", "import runpy, sys\nsys.modules['numba'] = None\n"
         f"sys.argv = [{str(script)!r}, '1']\nrunpy.run_path(sys.argv[0], run_name='__main__')"],
        cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "controller.dmpc.compiled" in lines[0] and not done.stdout  # no run was timed
