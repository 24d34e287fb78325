"""Routes of the relayed control messages (``beacons.relay``, issue 14).

Besides its single-hop beacon, every platoon vehicle whose state and plan a
follower tracks (its predecessor, its leader: ``Topology``) sends copies of that
beacon as packets of the packet network, each along a route fixed when it is
sent:

- ``platoon``: down the platoon, vehicle by vehicle (V2V), from the origin to
  the farthest vehicle that tracks it; every vehicle on the way keeps the copy
  (the leader's message reaches the third follower over the first and the
  second);
- ``platoon+rsu``: also, for every follower that tracks the origin, origin ->
  RSU -> follower (V2I, then I2V), through the RSU that gives the two hops the
  best product of eq. 18 success probabilities.

A copy follows its route hop by hop (:func:`control_next_hop`); each hop is a
transmission of the packet network, with its queues, slots, contention and
retries, and crosses the link with the beacons' loss rule
(``comm.beacons.RelayLoss``). The routes are chosen here only: a scheme that
decides how control messages travel replaces :func:`control_routes` (the whole
choice) or :func:`control_next_hop` (the per-hop one).
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from dynaroute_sumo.routing.routers import RoutingView, follow_route
from dynaroute_sumo.vehicles.platoon import NO_VEHICLE, Topology


def tracked_pairs(topology: Topology) -> list[tuple[int, int]]:
    """(follower, origin) for every origin whose messages a follower uses: its
    predecessor and its leader (once if they are the same vehicle)."""
    pairs = []
    for f in np.flatnonzero(topology.predecessor != NO_VEHICLE):
        for origin in dict.fromkeys((int(topology.predecessor[f]), int(topology.leader[f]))):
            if origin != NO_VEHICLE:
                pairs.append((int(f), origin))
    return pairs


def platoon_chain(topology: Topology, origin: int, last: int) -> list[int] | None:
    """The vehicles from ``origin`` back to ``last`` through predecessor links, origin
    first; None when ``last`` is not behind ``origin``."""
    chain = [last]
    seen = {last}
    while chain[-1] != origin:
        ahead = int(topology.predecessor[chain[-1]])
        if ahead == NO_VEHICLE or ahead in seen:
            return None
        chain.append(ahead)
        seen.add(ahead)
    return chain[::-1]


def rsu_success(view: RoutingView, n_platoon: int, size_bits: int) -> list[list[float]]:
    """Eq. 18 success of one control message between each platoon vehicle (the graph's
    first ``n_platoon`` nodes) and each RSU, 0 where there is no link, as rows of plain
    floats (vehicle, RSU); up- and downlink share distance and model."""
    links, nv = view.links, view.links.nodes.n_vehicles
    rows = [[0.0] * (len(links.nodes.names) - nv) for _ in range(n_platoon)]
    edges = np.flatnonzero((links.src < n_platoon) & (links.dst >= nv))
    if len(edges):
        # the step radio's P of just these links (the same values as all of them)
        every = view.link_success(size_bits, edges) if view.link_success is not None else None
        p = every if every is not None else view.success(size_bits, links.distance_m[edges],
                                                         True)
        for v, r, x in zip(links.src[edges].tolist(), (links.dst[edges] - nv).tolist(),
                           p.tolist(), strict=True):
            rows[v][r] = x
    return rows


def best_rsus(rows, pairs: list[tuple[int, int]], n_vehicles: int) -> list[int | None]:
    """Per (follower, origin) pair, the RSU (graph index) with the best product of the two
    hops origin -> RSU -> follower (the first of equal ones), None when no RSU links both;
    ``rows``: :func:`rsu_success`'s rows. On plain floats: with a platoon's few RSUs
    numpy's per-call cost would be most of the work."""
    if not pairs or not rows or not rows[0]:
        return [None] * len(pairs)
    best: list[int | None] = []
    for f, origin in pairs:
        p = [a * b for a, b in zip(rows[origin], rows[f], strict=True)]
        top = max(p)
        best.append(n_vehicles + p.index(top) if top > 0 else None)
    return best


def control_routes(view: RoutingView, topology: Topology, relay: str, size_bits: int
                   ) -> list[tuple[int, list[int]]]:
    """(origin, route as graph node indices, origin first) of every copy to send this
    beacon round. Platoon vehicles are the graph's first nodes, in roster order."""
    if relay == "none":
        return []
    pairs, chains = _topology_routes(topology.predecessor.tobytes(), topology.leader.tobytes(),
                                     topology.predecessor.dtype.str, topology.leader.dtype.str)
    routes = [(origin, list(chain)) for origin, chain in chains]
    if relay == "platoon+rsu":
        success = rsu_success(view, len(topology.predecessor), size_bits)
        for (f, origin), r in zip(pairs, best_rsus(success, pairs, view.links.nodes.n_vehicles),
                                  strict=True):
            if r is not None:
                routes.append((origin, [origin, r, f]))
    return routes


@lru_cache(maxsize=64)
def _topology_routes(predecessor: bytes, leader: bytes, predecessor_dtype: str,
                     leader_dtype: str) -> tuple[tuple, tuple]:
    """(tracked pairs, (origin, chain down the platoon) per origin) of one topology, given
    by its arrays' bytes: these change only when the topology does (a merge), so the
    beacon rounds in between reuse them (:func:`tracked_pairs`, :func:`platoon_chain`)."""
    topology = SimpleNamespace(predecessor=np.frombuffer(predecessor, predecessor_dtype),
                               leader=np.frombuffer(leader, leader_dtype))
    pairs = tracked_pairs(topology)
    routes = []
    for origin in dict.fromkeys(o for _, o in pairs):
        trackers = [f for f, o in pairs if o == origin]
        chains = [c for c in (platoon_chain(topology, origin, f) for f in trackers) if c]
        if chains:
            routes.append((origin, tuple(max(chains, key=len))))
    return tuple(pairs), tuple(routes)


def control_next_hop(view: RoutingView, i: int, packet) -> int | None:
    """The next node of a control copy held at node ``i``: the one after i on its route
    if still i's neighbour, else None (the copy waits, then expires). Kept per (node,
    copy) on the step's view: the route, the names and the links do not change within
    a step, and a copy is retried from the same node (``RoutingView.route_hops``)."""
    key = (i, packet)  # the copy itself (kept alive by the key), not its id
    hops = view.route_hops
    if key not in hops:
        hops[key] = follow_route(view, i, packet.route)
    return hops[key]
