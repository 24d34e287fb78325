import json
from pathlib import Path

import pandas as pd
import pytest

from dynaroute_sumo.cli import main


def run_cli(scenario: Path, out: Path, *args: str, run_id: str = "run") -> Path:
    """Run ``dynaroute run`` in-process (real SUMO via libsumo); return the run folder."""
    code = main(["run", str(scenario), "--out", str(out), "--run-id", run_id, *args])
    assert code == 0
    return out / run_id


def load(run_dir: Path) -> tuple[pd.DataFrame, dict]:
    return (pd.read_parquet(run_dir / "timeseries.parquet"),
            json.loads((run_dir / "summary.json").read_text()))


@pytest.fixture(scope="session")
def straight_run(tmp_path_factory) -> Path:
    """The full 30 s straight-road run, shared by the tests that read it."""
    root = Path(__file__).resolve().parents[2]
    return run_cli(root / "sumo_scenarios" / "straight_road", tmp_path_factory.mktemp("sr"))


@pytest.fixture(scope="session")
def merge_run(tmp_path_factory) -> Path:
    root = Path(__file__).resolve().parents[2]
    return run_cli(root / "sumo_scenarios" / "lane_merge", tmp_path_factory.mktemp("lm"))
