"""Figures ready for a paper: vector formats, the background traffic SUMO logs (fcd),
the spacing error in centimetres, drops on a log scale."""

from __future__ import annotations

import pandas as pd

from dynaroute_sumo.cli import main
from dynaroute_sumo.sim.plots import platoon_dynamics, read_fcd

from .conftest import load, run_cli


def test_plot_writes_pdf_and_the_traffic_of_case_2(straight_road, tmp_path, capsys):
    run = run_cli(straight_road, tmp_path, "--case", "2", "--router", "dynaroute",
                  "--duration", "3", "--no-plots")
    fcd = read_fcd(run / "fcd.xml")
    ts, summary = load(run)
    background = fcd[~fcd["vehicle"].isin(set(ts["vehicle"]))]
    # every background vehicle is logged at the 1 s stride, with its position and speed
    assert background["vehicle"].nunique() == summary["background_vehicles"]
    assert sorted(fcd["t"].unique()) == [0.0, 1.0, 2.0, 3.0]
    assert (background["speed"] > 0).all()
    assert main(["plot", str(run), "--format", "png,pdf"]) == 0
    for name in ("platoon_dynamics", "channel", "packets", "traffic"):
        pdf = run / "figures" / f"{name}.pdf"
        assert pdf.read_bytes().startswith(b"%PDF")
        assert (run / "figures" / f"{name}.png").is_file()
    capsys.readouterr()
    assert main(["plot", str(run), "--format", "gif"]) == 2
    assert "--format" in capsys.readouterr().err


def test_spacing_error_panel_is_in_centimetres(straight_road, tmp_path):
    ts = pd.DataFrame({"t": [0.0, 0.1] * 2, "vehicle": ["a.0"] * 2 + ["a.1"] * 2,
                       "platoon": "a", "role": ["leader"] * 2 + ["follower"] * 2,
                       "gap_m": [float("nan")] * 2 + [10.02, 10.03],
                       "speed_mps": 20.0, "accel_mps2": 0.0,
                       "spacing_error_m": [float("nan")] * 2 + [0.02, 0.03]})
    ax = platoon_dynamics(ts, "t").axes[3]
    assert "[cm]" in ax.get_ylabel()
    (line,) = ax.get_lines()[:1]
    assert list(line.get_ydata()) == [2.0, 3.0]
