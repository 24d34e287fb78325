"""Joint decisions: the transmission-scheduling IP (eq. 24), the NSGA-III over next hops,
holds, slots and platoon offsets (eq. 25), and the routing-control schemes run each step."""
