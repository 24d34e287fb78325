from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "sumo_scenarios"


@pytest.fixture
def straight_road() -> Path:
    return SCENARIOS / "straight_road"


@pytest.fixture
def lane_merge() -> Path:
    return SCENARIOS / "lane_merge"


@pytest.fixture
def scenario_copy(tmp_path, straight_road):
    """A writable copy of the straight-road scenario, to corrupt in tests."""
    import shutil

    dst = tmp_path / "scenario"
    shutil.copytree(straight_road, dst, ignore=shutil.ignore_patterns("build"))
    return dst
