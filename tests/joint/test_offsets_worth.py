"""scripts/joint_offsets_worth.py: what the executed offsets buy themselves."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.joint.optimizer import PacketChoices, evaluate

from .test_optimizer import REACH, T, _edge_case, _follower, _instance, _x

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import joint_offsets_worth as worth  # noqa: E402


def test_an_offset_that_brings_the_better_relay_in_reach_buys_y():
    """The relay-in-reach case: relay A (worth twice B) is 0.8 m out of reach at zero
    offsets; held a few steps behind a 3 m offset it is in reach. Zeroing the offset (A
    and the hold kept) loses all of Y."""
    inst = _edge_case()
    ys = [evaluate(inst, _x(inst, [0], [k], [0], [3.0, 0, 0]))["Y"][0] for k in range(10)]
    k = int(np.argmax(ys))
    x = _x(inst, [0], [k], [0], [3.0, 0.0, 0.0])[0]
    assert evaluate(inst, worth.zeroed(inst, x)[None])["Y"][0] == 0.0 < ys[k]
    assert worth.classify(inst, x, 1e-3) == "offsets buy Y"
    # against 1 m, the reachable offset nearest zero were the bounds [1, 3] m: A is
    # still out of reach, so the 3 m buy Y there too; against 2.9 m they do not
    assert worth.classify(inst, x, 1e-3, np.array([[1.0, 0.0, 0.0]])) == "offsets buy Y"
    assert worth.classify(inst, x, 1e-3, np.array([[2.9, 0.0, 0.0]])) == "ride along"
    # the same X without the offset has nothing to zero: it buys nothing
    assert worth.classify(inst, worth.zeroed(inst, x), 1e-3) == "ride along"


def test_an_offset_that_moves_nothing_that_counts_rides_along():
    """Relay B within reach either way: a 1 m offset changes no Y. At the formation's
    targets it costs J_track (zeroing it lowers J): rides along; with a follower whose
    tracking weighs nothing (zero cost) it changes J not at all: rides along too."""
    inst = _edge_case()
    x = _x(inst, [1], [0], [0], [1.0, 0.0, 0.0])[0]
    ev = evaluate(inst, np.stack([x, worth.zeroed(inst, x)]), blocks=(1,))
    assert ev["Y"][0] == ev["Y"][1] and ev["J_track"][0] > ev["J_track"][1]
    kind, j, j_zero = worth.compare(inst, x, 1e-3)
    assert kind == "ride along" and j > j_zero  # the J they add: the J-raise column
    free = _edge_case()
    free.followers = [dataclasses.replace(_follower(), wp=0.0, wv=0.0, h=2.0 * np.eye(T),
                                          h_inv=0.5 * np.eye(T))]
    ev = evaluate(free, np.stack([x, worth.zeroed(free, x)]), blocks=(1,))
    assert ev["J_track"][0] == ev["J_track"][1] == 0.0
    assert worth.classify(free, x, 1e-3) == "ride along"


def test_a_y_gain_within_the_tie_does_not_count_and_a_j_gain_does():
    """A gain below y_tie x |Y_greedy| is no gain; a zeroed X of higher J is 'lower J'."""
    inst = _edge_case()  # greedy: B first, so that Y_greedy = 0.9 (A is out of reach)
    inst.packets = [PacketChoices(1, np.array([3, 2]), np.array([1.0, 2.0]),
                                  np.array([False, False]))]
    ys = [evaluate(inst, _x(inst, [1], [k], [0], [3.0, 0, 0]))["Y"][0] for k in range(10)]
    x = _x(inst, [1], [int(np.argmax(ys))], [0], [3.0, 0.0, 0.0])[0]
    assert worth.classify(inst, x, 1e-3) == "offsets buy Y"
    assert worth.classify(inst, x, 10.0) == "ride along"  # 10 x Y_greedy (0.9): a tie
    # J_comm by the beacon's distance (eq. 17 on the gap): an offset that closes the gap
    # to the leader raises the beacon's success; with a stale predecessor plan this
    # costly, that outweighs its J_track, so zeroing it raises J
    near = _instance([PacketChoices(0, np.array([2]), np.array([1.0]), np.array([False]))],
                     [[0.0, 0.0], [-10.0, 0.0], [REACH / 2, 0.0]], stale=1e5,
                     beacon=lambda d, n: np.exp(-np.asarray(d) / 5.0) * np.ones_like(d))
    near.rule = "paper"
    x = _x(near, [0], [0], [0], [2.0, 0.0, 0.0])[0]
    ev = evaluate(near, np.stack([x, worth.zeroed(near, x)]), blocks=(1,))
    assert ev["Y"][0] == ev["Y"][1]
    assert ev["J_track"][0] + ev["J_comm"][0] < ev["J_track"][1] + ev["J_comm"][1]
    assert worth.classify(near, x, 1e-3) == "offsets lower J only"


@pytest.mark.parametrize("args", [["x"], ["0"], ["1", "nan"], ["1", "1", "nowhere"],
                                  ["1", "1", "multihop", "extra"]])
def test_bad_arguments_are_one_line_and_exit_2(args):
    proc = subprocess.run([sys.executable, str(SCRIPTS / "joint_offsets_worth.py"), *args],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.startswith("joint_offsets_worth: error:")
    assert proc.stderr.count("\n") == 1 and proc.stdout == ""


def test_the_probe_changes_nothing_the_run_does(tmp_path):
    """Real SUMO: a short joint multi-hop run with the probe classifying its steps keeps
    every executed record of the same run without it (solve time apart)."""
    import joint_condition
    import pandas as pd

    from dynaroute_sumo.sim.runner import execute

    # a large J budget and no Y tie, so that some steps execute offsets
    config = joint_condition.config("test", "multihop", 0, 2.0, {
        "joint": {"scheme": "joint", "j_budget": 100.0, "y_tie": 0.0},
        "data": {"enabled": True, "router": "dynaroute"}})
    probe = worth._Probe(config.joint.y_tie)
    with joint_condition.decide_wrapped(probe):
        _, probed = execute(config, tmp_path / "probed", "worth", plots=False)
    _, plain = execute(config, tmp_path / "plain", "worth", plots=False)
    a, b = (pd.read_parquet(f / "scheme.parquet").drop(columns="solve_ms")
            for f in (probed, plain))
    assert probe.steps == len(a) > 0 and sum(probe.counts.values()) >= 1  # it classified
    assert probe.without == sum(probe.counts.values())
    assert probe.executed == a["with_offsets"].sum()  # the run's own
    assert probe.changed >= 1  # the twins change some decision here
    pd.testing.assert_frame_equal(a, b, check_exact=True)
