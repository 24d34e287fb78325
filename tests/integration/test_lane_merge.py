"""The lane-merge scenario in real SUMO: two lanes narrow to one."""

from .conftest import load


def test_everyone_ends_in_the_continuing_lane_without_collision(merge_run):
    ts, summary = load(merge_run)
    assert summary["collisions"] == 0
    assert summary["merge_completed_s"] is not None
    assert set(summary["final_lanes"].values()) == {0}
    last = ts[ts["t"] == ts["t"].max()]
    assert (last["lane"] == 0).all()


def test_physical_gaps_stay_positive(merge_run):
    ts, summary = load(merge_run)
    assert summary["min_gap_m"] > 0
    assert (ts["lane_gap_m"].dropna() > 0).all()


def test_merging_platoon_joins_behind_the_other(merge_run):
    ts, _ = load(merge_run)
    last = ts[ts["t"] == ts["t"].max()].sort_values("s_m", ascending=False)
    assert list(last["vehicle"]) == ["p0.0", "p0.1", "p0.2", "p0.3",
                                     "p1.0", "p1.1", "p1.2", "p1.3"]
    # p1.0 now follows p0.3 at the desired spacing
    head = last[last["vehicle"] == "p1.0"].iloc[0]
    assert head["predecessor"] == "p0.3"
    assert abs(head["spacing_error_m"]) < 1.0


def test_lane_changes_happen_one_at_a_time_front_to_back(merge_run):
    ts, _ = load(merge_run)
    p1 = ts[ts["platoon"] == "p1"]
    first_in_lane0 = p1[p1["lane"] == 0].groupby("vehicle")["t"].min()
    order = list(first_in_lane0.sort_values().index)
    assert order == ["p1.0", "p1.1", "p1.2", "p1.3"]
    assert first_in_lane0.is_unique
