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

import numpy as np

from dynaroute_sumo.routing.routers import RoutingView, _follow_route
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


def best_rsu(view: RoutingView, origin: int, follower: int, size_bits: int) -> int | None:
    """The RSU linked to both vehicles with the best eq. 18 product of the two hops."""
    links, nv = view.links, view.links.nodes.n_vehicles
    up = view.out_edges(origin)
    up = up[links.dst[up] >= nv]
    best, value = None, 0.0
    for e in up:
        r = int(links.dst[e])
        down = view.out_edges(r)
        down = down[links.dst[down] == follower]
        if not len(down):
            continue
        p = float(view.success(size_bits, links.distance_m[e], True)) * float(
            view.success(size_bits, links.distance_m[down[0]], True))
        if p > value:
            best, value = r, p
    return best


def control_routes(view: RoutingView, topology: Topology, relay: str, size_bits: int
                   ) -> list[tuple[int, list[int]]]:
    """(origin, route as graph node indices, origin first) of every copy to send this
    beacon round. Platoon vehicles are the graph's first nodes, in roster order."""
    if relay == "none":
        return []
    pairs = tracked_pairs(topology)
    routes: list[tuple[int, list[int]]] = []
    for origin in dict.fromkeys(o for _, o in pairs):
        trackers = [f for f, o in pairs if o == origin]
        chains = [c for c in (platoon_chain(topology, origin, f) for f in trackers) if c]
        if chains:
            routes.append((origin, max(chains, key=len)))
    if relay == "platoon+rsu":
        for f, origin in pairs:
            r = best_rsu(view, origin, f, size_bits)
            if r is not None:
                routes.append((origin, [origin, r, f]))
    return routes


def control_next_hop(view: RoutingView, i: int, packet) -> int | None:
    """The next node of a control copy held at node ``i``: the one after i on its route
    if still i's neighbour, else None (the copy waits, then expires)."""
    return _follow_route(view, i, packet.route)
