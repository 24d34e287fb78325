"""scripts/bench_scale_ab.py, bench_router_ab.py and bench_joint_ab.py: bad arguments, and a
BEFORE_PYTHON that is not a dynaroute checkout's interpreter, are one-line errors (exit 2)
before any point is timed."""
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _interpreter(tmp_path: Path, name: str, body: str) -> str:
    """An executable that stands where BEFORE_PYTHON's interpreter should."""
    path = tmp_path / name
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(0o755)
    return str(path)


# (body of the stand-in interpreter, what the error line says of it)
NOT_DYNAROUTE = [
    ("exit 0", "printed no result"),  # runs, prints nothing (/bin/true)
    ("echo not json", "printed no result"),
    ("echo \"ModuleNotFoundError: No module named 'dynaroute_sumo'\" >&2; exit 1",
     "failed (ModuleNotFoundError: No module named 'dynaroute_sumo')"),
    ("exit 3", "failed (exit status 3)"),
]


@pytest.mark.parametrize("script", ["bench_scale_ab.py", "bench_router_ab.py",
                                    "bench_joint_ab.py"])
@pytest.mark.parametrize("body,said", NOT_DYNAROUTE)
def test_a_before_python_that_is_not_dynaroutes_is_one_line(tmp_path, script, body, said):
    before = _interpreter(tmp_path, "python", body)
    done = subprocess.run([sys.executable, str(SCRIPTS / script), before, "1"],
                          capture_output=True, text=True, timeout=60)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith(f"{script}: BEFORE_PYTHON: {before} {said}")
    assert not done.stdout  # stopped before the header and any run


@pytest.mark.parametrize("script,args,field", [
    ("bench_scale_ab.py", ["/no/such/python"], "BEFORE_PYTHON"),
    ("bench_scale_ab.py", [sys.executable, "0"], "REPEAT"),
    ("bench_scale_ab.py", [sys.executable, "x"], "REPEAT"),
    ("bench_scale_ab.py", [sys.executable, "1", "100,7"], "SIZES"),
    ("bench_router_ab.py", ["/no/such/python"], "BEFORE_PYTHON"),
    ("bench_router_ab.py", [sys.executable, "0"], "REPEAT"),
    ("bench_router_ab.py", [sys.executable, "x"], "REPEAT"),
    ("bench_router_ab.py", [sys.executable, "1", "2"], "unrecognized arguments"),
    ("bench_joint_ab.py", ["/no/such/python"], "BEFORE_PYTHON"),
    ("bench_joint_ab.py", [sys.executable, "0"], "REPEAT"),
    ("bench_joint_ab.py", [sys.executable, "1", "2"], "unrecognized arguments"),
])
def test_bad_arguments_are_one_line_errors(script, args, field):
    done = subprocess.run([sys.executable, str(SCRIPTS / script), *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and not done.stdout
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(script) and field in last, done.stderr


@pytest.mark.parametrize("script", ["bench_scale_ab.py", "bench_router_ab.py",
                                    "bench_joint_ab.py"])
def test_no_arguments_print_the_usage(script):
    done = subprocess.run([sys.executable, str(SCRIPTS / script)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and "BEFORE_PYTHON" in done.stderr and not done.stdout
