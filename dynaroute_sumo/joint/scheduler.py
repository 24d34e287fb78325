"""Transmission scheduling integer program (paper eq. 24), solved with HiGHS.

Time-indexed, as eq. 24's y^{gk}_l is: the window of ``slots`` slots is cut
into frames of ``slots_per_hop`` slots (K of eq. 18, one hop's airtime).
Binary y[g, c]: packet g takes its candidate path c; binary x[g, c, h, m, f]:
hop h of that path is sent on channel m in frame f. Maximise
sum y[g, c] * Delta_path[g, c] subject to

- each packet on at most one path:        sum_c y[g, c] <= 1;
- every hop of a chosen path scheduled once: sum_{m, f} x[g, c, h, m, f] = y[g, c];
- hop order in time: hop h + 1 in a later frame than hop h;
- deadlines and releases: no frame ending after the packet's remaining
  lifetime, none starting before the packet exists;
- one radio per link sender: a link is active at most once per frame, over
  all channels; links sharing a node (``node_conflicts``) never share a
  frame, on any channel;
- one independent set per frame and channel: links in ``conflicts`` (one's
  sender within interference reach of the other's receiver) not together.

The activations Z[e, m, k] of the paper are the x summed over the hops that
use link e. HiGHS (``scipy.optimize.milp``) runs with a time and node limit;
on a limit the best incumbent is used and the MIP gap reported, unless the
greedy schedule (:func:`greedy_schedule`, same constraints) is better or there
is no incumbent, in which case the greedy schedule is used (``greedy``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Instance:
    """Candidate paths (tuples of link indices, in hop order) per packet, their values,
    link conflicts, and the window."""

    paths: tuple[tuple[tuple[int, ...], ...], ...]  # paths[g][c] = links of that path
    values: tuple[tuple[float, ...], ...]  # Delta_path[g][c]
    n_links: int
    conflicts: tuple[tuple[int, int], ...]  # pairs of links that cannot share slot+channel
    slots: int  # the window [slots]
    channels: int
    slots_per_hop: int = 1  # K: one hop's airtime [slots]
    node_conflicts: tuple[tuple[int, int], ...] = ()  # links sharing a node: never together
    deadlines: tuple[int, ...] | None = None  # per packet: last slot it may occupy + 1
    releases: tuple[int, ...] | None = None  # per packet: first slot it may occupy (created)

    @property
    def frames(self) -> int:
        return max(0, self.slots // self.slots_per_hop)

    def first_frame(self, g: int) -> int:
        """The first frame packet g may use: none before it exists."""
        if self.releases is None:
            return 0
        return -(-self.releases[g] // self.slots_per_hop)

    def last_frame(self, g: int) -> int:
        """Frames available to packet g (its deadline cut to the window)."""
        if self.deadlines is None:
            return self.frames
        return min(self.frames, self.deadlines[g] // self.slots_per_hop)


@dataclass(frozen=True)
class Schedule:
    choice: tuple[int, ...]  # per packet: the path index taken, -1 for none
    value: float
    activations: dict[tuple[int, int, int], bool]  # (link, channel, start slot) -> active
    status: str  # "optimal", "limit" (node or time limit: best incumbent), "greedy"
    mip_gap: float | None
    solve_s: float
    plans: tuple[tuple[tuple[int, int, int], ...], ...] = ()  # per packet: (link, m, slot)


def solve(instance: Instance, time_limit_s: float = 0.05, node_limit: int | None = None
          ) -> Schedule:
    """The time-indexed IP of eq. 24; greedy fallback when HiGHS returns no feasible point.

    ``node_limit`` stops branch-and-bound after that many nodes: unlike the
    wall-clock ``time_limit_s`` it gives the same schedule on a busy machine.
    """
    import time

    t0 = time.perf_counter()
    M, K = instance.channels, instance.slots_per_hop
    pairs = [(g, c) for g, paths in enumerate(instance.paths) for c in range(len(paths))]
    ny = len(pairs)
    # x variables: (pair index, hop, link, channel, frame)
    xs: list[tuple[int, int, int, int, int]] = []
    for p, (g, c) in enumerate(pairs):
        for h, e in enumerate(instance.paths[g][c]):
            for f in range(instance.first_frame(g), instance.last_frame(g)):
                for m in range(M):
                    xs.append((p, h, e, m, f))
    n = ny + len(xs)
    if n == 0:
        return Schedule(tuple(-1 for _ in instance.paths), 0.0, {}, "optimal", None,
                        time.perf_counter() - t0, tuple(() for _ in instance.paths))
    cost = np.concatenate([-np.array([instance.values[g][c] for g, c in pairs], dtype=float),
                           # earlier frames break ties: a packet sent sooner waits less
                           1e-6 * (1 + np.array([x[4] for x in xs], dtype=float))])
    rows, cols, vals, lo, hi = [], [], [], [], []
    r = 0

    def row(entries, low, high):
        nonlocal r
        for col, val in entries:
            rows.append(r), cols.append(col), vals.append(val)
        lo.append(low), hi.append(high)
        r += 1

    for g in range(len(instance.paths)):  # at most one path per packet
        row([(p, 1.0) for p, (gg, _) in enumerate(pairs) if gg == g], -np.inf, 1.0)
    by_hop: dict[tuple[int, int], list[int]] = {}
    by_link_frame: dict[tuple[int, int], list[int]] = {}
    by_link_mf: dict[tuple[int, int, int], list[int]] = {}
    for k, (p, h, e, m, f) in enumerate(xs):
        by_hop.setdefault((p, h), []).append(k)
        by_link_frame.setdefault((e, f), []).append(k)
        by_link_mf.setdefault((e, m, f), []).append(k)
    for p, (g, c) in enumerate(pairs):
        hops = len(instance.paths[g][c])
        for h in range(hops):  # each hop once if the path is chosen
            row([(ny + k, 1.0) for k in by_hop.get((p, h), [])] + [(p, -1.0)], 0.0, 0.0)
        for h in range(1, hops):  # hop order: hop h by frame f only if hop h - 1 before f
            # (one row per frame: a far tighter relaxation than one row on the frame sums)
            for f in range(instance.first_frame(g), instance.last_frame(g)):
                row([(ny + k, 1.0) for k in by_hop.get((p, h), []) if xs[k][4] <= f]
                    + [(ny + k, -1.0) for k in by_hop.get((p, h - 1), []) if xs[k][4] < f],
                    -np.inf, 0.0)
    for ks in by_link_frame.values():  # one radio: a link once per frame
        if len(ks) > 1:
            row([(ny + k, 1.0) for k in ks], -np.inf, 1.0)
    frames = range(instance.frames)
    for a, b in instance.node_conflicts:  # a shared node: not in the same frame at all
        for f in frames:
            ks = by_link_frame.get((a, f), []) + by_link_frame.get((b, f), [])
            if len(ks) > 1:
                row([(ny + k, 1.0) for k in ks], -np.inf, 1.0)
    for a, b in instance.conflicts:  # interference: not on the same channel and frame
        for f in frames:
            for m in range(M):
                ks = by_link_mf.get((a, m, f), []) + by_link_mf.get((b, m, f), [])
                if by_link_mf.get((a, m, f)) and by_link_mf.get((b, m, f)):
                    row([(ny + k, 1.0) for k in ks], -np.inf, 1.0)
    from scipy.optimize import Bounds, LinearConstraint, milp  # here: process start-up
    from scipy.sparse import coo_matrix

    A = coo_matrix((vals, (rows, cols)), shape=(r, n)).tocsr()
    result = milp(cost, constraints=LinearConstraint(A, lo, hi) if r else (),
                  integrality=np.ones(n), bounds=Bounds(0, 1),
                  options={"time_limit": time_limit_s, "disp": False,
                           **({"node_limit": node_limit} if node_limit is not None else {})})
    if result.x is None:
        greedy = greedy_schedule(instance)
        return _with(greedy, "greedy", None, time.perf_counter() - t0)
    x = np.round(result.x).astype(int)
    choice = [-1] * len(instance.paths)
    for p, (g, c) in enumerate(pairs):
        if x[p]:
            choice[g] = c
    plans: list[list[tuple[int, int, int, int]]] = [[] for _ in instance.paths]
    for k, (p, h, e, m, f) in enumerate(xs):
        g, c = pairs[p]
        if x[ny + k] and choice[g] == c:
            plans[g].append((h, e, m, f * K))
    plan_t = tuple(tuple((e, m, s) for _, e, m, s in sorted(pl)) for pl in plans)
    activations = {step: True for pl in plan_t for step in pl}
    value = float(sum(instance.values[g][c] for g, c in enumerate(choice) if c >= 0))
    status = "optimal" if result.status == 0 else "limit"  # node or time limit reached
    if status == "limit":  # an early incumbent can be worse than the greedy schedule
        greedy = greedy_schedule(instance)
        if greedy.value > value:
            return _with(greedy, "greedy", getattr(result, "mip_gap", None),
                         time.perf_counter() - t0)
    return Schedule(tuple(choice), value, activations, status,
                    getattr(result, "mip_gap", None), time.perf_counter() - t0, plan_t)


def _with(s: Schedule, status: str, gap, solve_s: float) -> Schedule:
    return Schedule(s.choice, s.value, s.activations, status, gap, solve_s, s.plans)


def greedy_schedule(instance: Instance) -> Schedule:
    """Packets in decreasing path value, each on its best path whose hops all find, in
    order, the earliest free (frame, channel) within the packet's deadline that no
    conflicting link uses."""
    M, K = instance.channels, instance.slots_per_hop
    conflict: dict[int, set[int]] = {}
    for a, b in instance.conflicts:
        conflict.setdefault(a, set()).add(b)
        conflict.setdefault(b, set()).add(a)
    shared: dict[int, set[int]] = {}
    for a, b in instance.node_conflicts:
        shared.setdefault(a, set()).add(b)
        shared.setdefault(b, set()).add(a)
    used: dict[tuple[int, int], set[int]] = {}  # (channel, frame) -> active links
    in_frame: dict[int, set[int]] = {}  # frame -> active links on any channel
    choice = [-1] * len(instance.paths)
    plans: list[tuple[tuple[int, int, int], ...]] = [() for _ in instance.paths]
    order = sorted(((v, g, c) for g, vals in enumerate(instance.values)
                    for c, v in enumerate(vals)), reverse=True)
    for value, g, c in order:
        if choice[g] >= 0 or value <= 0:
            continue
        tentative: list[tuple[int, int, int]] = []  # (link, channel, frame)
        frame = instance.first_frame(g)
        for e in instance.paths[g][c]:
            spot = None
            for f in range(frame, instance.last_frame(g)):
                here = in_frame.get(f, set()) | {t[0] for t in tentative if t[2] == f}
                if e in here or shared.get(e, set()) & here:
                    continue
                for m in range(M):
                    on = used.get((m, f), set()) | {t[0] for t in tentative
                                                    if t[1:] == (m, f)}
                    if not conflict.get(e, set()) & on:
                        spot = (m, f)
                        break
                if spot is not None:
                    break
            if spot is None:
                break
            tentative.append((e, *spot))
            frame = spot[1] + 1
        else:
            choice[g] = c
            for e, m, f in tentative:
                used.setdefault((m, f), set()).add(e)
                in_frame.setdefault(f, set()).add(e)
            plans[g] = tuple((e, m, f * K) for e, m, f in tentative)
    activations = {step: True for pl in plans for step in pl}
    value = float(sum(instance.values[g][c] for g, c in enumerate(choice) if c >= 0))
    return Schedule(tuple(choice), value, activations, "greedy", None, 0.0, tuple(plans))
