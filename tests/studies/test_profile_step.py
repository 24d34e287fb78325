"""scripts/profile_step.py: where a step's time goes, from a real profiled run."""
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "profile_step.py"


def _profile(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                          text=True, timeout=300)


def test_a_short_run_names_the_dmpc_and_sums_the_rest(tmp_path):
    out = tmp_path / "docs" / "profile.md"
    done = _profile("straight", "--duration", "0.5", "--top", "3", "--out", str(out))
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "4 steps" in text  # steps 1..4 of 5: not the first, not the record-only last
    module_table = text.split("| module |")[1].split("| function |")[0]
    rows = [line for line in module_table.splitlines() if line.startswith("| ")][1:]
    assert len(rows) == 4 and rows[-1].split("|")[1].strip().endswith("more")
    assert "control/dmpc.py" in module_table  # the DMPC's Python is in every step
    shares = [float(row.split("|")[3].strip().rstrip("%")) for row in rows]
    assert abs(sum(shares) - 100.0) < 0.5  # the rows account for the whole profiled step
    assert not list(out.parent.glob("*.partial"))


def test_bad_arguments_are_one_line_errors(tmp_path):
    for args, field in ((("nope",), "setup"), (("straight", "--top", "0"), "--top"),
                        (("straight", "--duration", "0.1"), "--duration")):
        done = _profile(*args, "--out", str(tmp_path / "p.md"))
        assert done.returncode == 2
        assert field in done.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "p.md").exists()
