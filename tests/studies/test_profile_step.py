"""scripts/profile_step.py: where a step's time goes, from a real profiled run."""
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "profile_step.py"


def _profile(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                          text=True, timeout=300)


def _rows(text: str, first_column: str) -> list[list[str]]:
    table = text.split(f"| {first_column} |")[1].split("\n\n")[0]
    return [[cell.strip() for cell in line.split("|")[1:-1]]
            for line in table.splitlines()[2:] if line.startswith("| ")]


def test_a_short_run_names_the_dmpc_and_sums_the_rest(tmp_path):
    done = _profile("straight", "--duration", "0.5", "--top", "3", "--out-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    detail = (tmp_path / "profile_straight.md").read_text()
    assert "4 steps" in detail  # steps 1..4 of 5: not the first, not the record-only last
    modules = _rows(detail, "module")
    assert len(modules) == 4 and modules[-1][0].endswith("more")
    assert "control/dmpc.py" in [row[0] for row in modules]  # the DMPC's Python, every step
    assert abs(sum(float(row[2].rstrip("%")) for row in modules) - 100.0) < 0.5
    # the summary's areas add up to the profiled sum, and our control code is in it
    summary = _rows((tmp_path / "profile_summary.md").read_text(), "area")
    assert summary[0][0].startswith("when") and "UTC" in summary[0][1]
    profiled = float(summary[2][1])
    areas = {row[0]: float(row[1].split()[0]) for row in summary[3:]}
    assert abs(sum(areas.values()) - profiled) < 0.01 * profiled + 0.005
    assert areas["our control code (control/, vehicles/)"] > 0.1 * profiled
    assert sorted(p.name for p in tmp_path.iterdir()) == ["profile_straight.md",
                                                         "profile_summary.md"]


def test_bad_arguments_are_one_line_errors(tmp_path):
    for args, field in ((("nope",), "SETUP"), (("straight", "--top", "0"), "--top"),
                        (("straight", "--duration", "0.1"), "--duration"),
                        (("straight", "--duration", "inf"), "--duration")):
        done = _profile(*args, "--out-dir", str(tmp_path / "out"))
        assert done.returncode == 2
        assert field in done.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()
    (tmp_path / "a_file").write_text("kept")  # --out-dir names a file: fails before any run
    done = _profile("straight", "--out-dir", str(tmp_path / "a_file"))
    assert done.returncode == 2 and "--out-dir" in done.stderr.strip().splitlines()[-1]
    assert (tmp_path / "a_file").read_text() == "kept"


def test_the_compiled_set_up_without_numba_is_one_line_before_any_run(tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", "import runpy, sys\nsys.modules['numba'] = None\n"
         f"sys.argv = [{str(SCRIPT)!r}, 'straight', 'compiled', '--out-dir', "
         f"{str(tmp_path / 'out')!r}]\nrunpy.run_path(sys.argv[0], run_name='__main__')"],
        capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and "controller.dmpc.compiled" in lines[-1], done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "out").exists()
