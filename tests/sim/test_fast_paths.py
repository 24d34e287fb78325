"""The loop's shortcuts give what the general functions give."""

import numpy as np

from dynaroute_sumo.comm.beacons import Inbox
from dynaroute_sumo.sim.cosim import _min_assumed_accel


def test_min_assumed_accel_equals_the_shifted_plans_minimum():
    rng = np.random.default_rng(1)
    n, horizon, dt = 6, 30, 0.1
    plans = rng.normal(0.0, 1.0, (n, horizon + 1, 3))
    inbox = Inbox.from_plans(plans, 0.0)
    # plans held for 0 to 40 steps: some run out within the 20-step look-ahead, some
    # entirely
    inbox.t[:] = -dt * rng.integers(0, 41, (n, n))
    receiver, sender = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)
    for length in (20, 30):
        expected = inbox.assumed_and_age(receiver, sender, 0.0, dt, length)[0][:, :, 2].min(axis=1)
        got = _min_assumed_accel(inbox, receiver, sender, 0.0, dt, length)
        np.testing.assert_array_equal(got, expected)
    # and a case where the minimum comes from the zeros past the end
    assert np.any(_min_assumed_accel(inbox, receiver, sender, 0.0, dt, 20) == 0.0)
