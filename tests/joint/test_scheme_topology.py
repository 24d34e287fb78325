"""The joint scheme models the topology in force: after the lane merge a follower's
J_comm is about its new predecessor, not the roster's."""

from types import SimpleNamespace

import numpy as np

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.joint.scheme import SchemeRunner
from dynaroute_sumo.vehicles.platoon import Roster


def test_followers_take_the_predecessor_of_the_topology_in_force(lane_merge):
    config = load_scenario(lane_merge)
    roster = Roster.from_config(config)
    head, tail = 4, 3  # the merge makes p1.0 follow p0.3
    T = 20
    qp = {"f": np.array([head]), "h": np.eye(T)[None], "r_p": np.zeros((1, T)),
          "r_v": np.zeros((1, T)), "wp": np.ones(1), "wv": np.ones(1)}
    controller = SimpleNamespace(last_qp=qp, gp=np.eye(T), gv=np.eye(T))
    runner = SchemeRunner(config, roster, controller)
    view = SimpleNamespace(accel=np.zeros(len(roster.ids)))
    before = runner._followers(view, T, config.simulation.step_s)
    assert before[0].predecessor == -1  # p1.0 leads its own platoon in the roster
    runner.topology = roster.topology.with_predecessor(head, tail, 0)
    after = runner._followers(view, T, config.simulation.step_s)
    assert after[0].node == head and after[0].predecessor == tail
