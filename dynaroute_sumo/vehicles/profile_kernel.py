"""The profile leader's plan as a numba kernel (``controller.dmpc.compiled``): the
operations of ``vehicles.profile.planned_trajectory`` in the same order, written as loops
(no fast-math). Importing this module imports numba; ``cache=True`` keeps the compiled
kernel in ``__pycache__``."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def profile_plan(t, offsets, s_now, v_now, start, end, accel):
    """``vehicles.profile.planned_trajectory`` (m, H+1, 3) for a profile of fewer than 8
    rows, whose sums numpy adds in order (from 0.0, row by row)."""
    H, m, rows = len(offsets) - 1, len(s_now), len(start)
    position, speed, a = np.empty(H + 1), np.empty(H + 1), np.empty(H + 1)
    k = np.empty(H + 1)
    for j in range(H + 1):
        k[j] = t + offsets[j]
        gain_sum, speed_sum, accel_sum = 0.0, 0.0, 0.0
        for r in range(rows):
            duration = end[r] - start[r]
            inside = np.minimum(np.maximum(k[j] - start[r], 0.0), duration)
            after = np.maximum(k[j] - end[r], 0.0)
            gain_sum += accel[r] * (0.5 * (inside * inside) + duration * after)
            speed_sum += inside * accel[r]
            active = k[j] >= start[r] and k[j] < end[r]
            accel_sum += (1.0 if active else 0.0) * accel[r]
        position[j], speed[j], a[j] = gain_sum + 0.0, 0.0 + speed_sum, accel_sum
    out = np.empty((m, H + 1, 3))
    for i in range(m):
        base = v_now[i] - speed[0]
        for j in range(H + 1):
            out[i, j, 0] = s_now[i] + (position[j] - position[0]) + base * (k[j] - t)
            out[i, j, 1] = v_now[i] + (speed[j] - speed[0])
            out[i, j, 2] = a[j]
    return out
