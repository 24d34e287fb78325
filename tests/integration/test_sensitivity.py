"""``dynaroute experiment sensitivity`` in small: table, figure, bands, reuse."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dynaroute_sumo.cli import main
from dynaroute_sumo.studies.sensitivity import confidence_halfwidth, loss_fragment

ROOT = Path(__file__).resolve().parents[2]


def test_confidence_halfwidth_is_students_t():
    values = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])  # s = sqrt(2.5 / 4)
    assert confidence_halfwidth(values) == pytest.approx(
        2.7764 * np.sqrt(2.5 / 4) / np.sqrt(5), rel=1e-4)  # t_{0.975, 4} = 2.7764


def test_loss_level_is_iid_everywhere():
    m = loss_fragment(0.3)["channel"]["markov"]
    assert m["loss_good"] == m["loss_bad"] == 0.3 and m["p_gb"] == 0.0


def test_sensitivity_command_in_small(tmp_path):
    out = tmp_path / "sens"
    args = ["experiment", "sensitivity", "--scenario", str(ROOT / "sumo_scenarios" /
                                                           "straight_road"),
            "--seeds", "2", "--duration", "3", "--leaders", "stochastic",
            "--losses", "0,1", "--workers", "2", "--out", str(out)]
    assert main(args) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 8  # with and without relays
    table = pd.read_csv(out / "table.csv")
    assert len(table) == 4 and (table["seeds"] == 2).all()
    assert sorted(table["relay"].unique()) == ["none", "platoon+rsu"]
    full_loss = runs[runs["loss"] == 1.0]
    assert (full_loss["beacon_delivery_ratio"] == 0.0).all()
    assert (runs[runs["loss"] == 0.0]["beacon_delivery_ratio"] == 1.0).all()
    assert "| stochastic | platoon+rsu | 100% |" in (out / "table.md").read_text()
    relayed = runs[(runs["relay"] == "platoon+rsu") & (runs["loss"] == 0.0)]
    assert (relayed["relay_inbox_updates"] == 0).all()  # nothing lost, nothing to refresh
    assert (out / "figures" / "sensitivity.png").stat().st_size > 10_000
    before = sorted(p.stat().st_mtime for p in (out / "runs").glob("*/summary.json"))
    assert main(args) == 0  # reuses the finished runs
    assert before == sorted(p.stat().st_mtime for p in (out / "runs").glob("*/summary.json"))
    assert main(args[:-2] + ["--losses", "2", "--out", str(tmp_path / "bad")]) == 2
    assert main(args[:-2] + ["--relays", "flood", "--out", str(tmp_path / "bad")]) == 2
