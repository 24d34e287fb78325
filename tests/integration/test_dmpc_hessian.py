"""The DMPC's H is rebuilt whenever a follower's weights change, w_v alone included."""

import numpy as np

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.control import dmpc
from dynaroute_sumo.sim.runner import execute


def test_h_follows_the_speed_weight_when_the_position_weight_cannot_change(
        straight_road, tmp_path, monkeypatch):
    """With g_position_weight = 0, w_p is the same every step while a stale plan still
    changes w_v; every step's H must be 2 (R I + w_p Gp'Gp + w_v Gv'Gv) of this step."""
    solve, steps, stale = dmpc.DmpcController._solve, [0], [0]

    def checked(self, f, *args, **kwargs):
        out = solve(self, f, *args, **kwargs)
        qp, T = self.last_qp, self.horizon
        _, _, _, _, gp2, gv2 = self._model(f)
        h = 2.0 * (self.cfg.r_weight * np.eye(T)[None] + qp["wp"][:, None, None] * gp2
                   + qp["wv"][:, None, None] * gv2)
        steps[0] += 1
        stale[0] += int(not np.array_equal(h, self.solvers[len(f)].inputs["h"]))
        return out

    monkeypatch.setattr(dmpc.DmpcController, "_solve", checked)
    config = load_scenario(straight_road, extra={
        "simulation": {"duration_s": 4.0}, "controller": {"dmpc": {"g_position_weight": 0.0}}})
    execute(config, tmp_path, "h", plots=False)
    assert steps[0] > 30 and stale[0] == 0
