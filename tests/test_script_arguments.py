"""scripts/network_channel_check.py and scripts/calibrate_channel.py: bad arguments are one
line and exit 2 before any run (a negative duration or load tracebacked, no seeds printed
an empty table)."""

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.mark.parametrize("script,args,field", [
    ("network_channel_check.py", ["--seeds", "0"], "--seeds"),
    ("network_channel_check.py", ["--duration", "-1"], "--duration"),
    ("network_channel_check.py", ["--duration", "nan"], "--duration"),
    ("network_channel_check.py", ["--load", "-5"], "--load"),
    ("calibrate_channel.py", ["--duration", "-1"], "--duration"),
    ("calibrate_channel.py", ["--duration", "inf"], "--duration"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, script, args, field):
    done = subprocess.run([sys.executable, str(SCRIPTS / script), *args, "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    last = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 2 and not done.stdout, done.stderr
    assert "error:" in last and field in last and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()
