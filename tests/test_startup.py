"""Process start-up: a command imports only the libraries it uses (README, Benchmark).

Each case runs in a fresh interpreter, since this one has imported everything already.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "pandas", "pyarrow", "scipy", "networkx", "pymoo", "libsumo", "tqdm")


def loaded_after(code: str) -> set[str]:
    """The top-level packages of HEAVY that are in sys.modules after ``code`` runs."""
    probe = (f"import sys\n{code}\nimport json\n"
             f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}}"
             f" & set({list(HEAVY)!r}))))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_help_imports_none_of_the_heavy_libraries():
    code = ("from dynaroute_sumo.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert loaded_after(code) == set()


def test_a_run_without_plots_imports_neither_matplotlib_nor_the_joint_solvers(tmp_path):
    code = ("from dynaroute_sumo.cli import main\n"
            f"assert main(['run', 'sumo_scenarios/straight_road', '--duration', '0.2', "
            f"'--no-plots', '--out', {str(tmp_path)!r}]) == 0")
    loaded = loaded_after(code)
    # what a run needs: SUMO, and pandas / pyarrow for the results files
    assert {"libsumo", "pandas", "pyarrow"} <= loaded
    # the 8-vehicle road builds its link graph densely and schedules nothing
    assert not loaded & {"matplotlib", "scipy", "networkx", "pymoo"}


def test_a_run_with_plots_still_draws_them(tmp_path):
    code = ("from dynaroute_sumo.cli import main\n"
            f"assert main(['run', 'sumo_scenarios/straight_road', '--duration', '0.2', "
            f"'--out', {str(tmp_path)!r}, '--run-id', 'r']) == 0")
    assert "matplotlib" in loaded_after(code)
    assert list((tmp_path / "r" / "figures").glob("*.png"))
