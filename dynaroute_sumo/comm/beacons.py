"""Control messages (beacons) over the lossy channel, and what each vehicle last received.

Every step every vehicle, background traffic included, broadcasts one beacon
in a random slot of the step on a random one of the C channels. Whether
platoon vehicle i receives platoon vehicle j's beacon, the paper's
delta_ij(k), is drawn per ``channel.loss_model``:

- ``sinr`` (the default): the SINR rule of ``comm/channel.py``, the same for
  beacons and data. The beacon arrives if i is not itself sending in that slot
  (half-duplex: one radio, any channel) and eq. 11's SINR at i, with the power
  of every other transmission in the same slot and channel (beacons and data,
  at their mean received power) added to the noise and eq. 17's Rayleigh
  fading draw on the wanted signal, clears the threshold of the beacon's MCS
  (``channel.beacon_rate_mbps``, 6 Mbit/s as ns-3's reference) and the faded
  power that MCS's receiver sensitivity; and the link's
  Gilbert-Elliott state lets it through;
- ``paper``: eq. 17 with N = 1 + the other senders in the same slot and
  channel within range of i, and the link's Gilbert-Elliott state: both must
  let the beacon through (the paper's equations as printed: no half-duplex);
- ``markov``: the Gilbert-Elliott process alone (i.i.d. Bernoulli loss when
  p_gb + p_bg = 1), to pin the loss rate when comparing with other simulators;
- ``perfect``: every beacon within range arrives.

Beacons only travel over V2V links of the step's link graph (within range).
A beacon is assumed to arrive within the step it is sent in (1 ms slots in
a 100 ms step). Under ``sinr`` with ``channel.carrier_sense_range_m`` > 0 a
sender that hears another beacon sender within that range on its drawn slot and
channel defers to the next slot free around it (``draw_access``).

With ``beacons.relay`` on, copies of the beacons also travel as packets of the
packet network (routing/control_relay.py); each of their hops is decided by the
same :func:`reception` rule (:class:`RelayLoss`), and :meth:`Inbox.receive_copies`
keeps the freshest copy of each sender from any path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.comm.linkgraph import LinkGraph
from dynaroute_sumo.config import ChannelConfig
from dynaroute_sumo.vehicles.states import VehicleStates

BEACON_COLUMNS = ("t", "sender", "receiver", "distance_m", "sinr_db", "n_contending",
                  "success")


def constant_acceleration_plans(states: VehicleStates, horizon: int, dt: float) -> np.ndarray:
    """Plans (n, T+1, 3) that extrapolate each vehicle's current state (speed >= 0)."""
    k = np.arange(horizon + 1) * dt
    a = states.accel[:, None]
    v = np.maximum(states.speed[:, None] + a * k, 0.0)
    s = states.s[:, None] + 0.5 * (states.speed[:, None] + v) * k
    return np.stack([s, v, np.where(v > 0, a, 0.0)], axis=-1)


def shift_plans(plans: np.ndarray, steps, dt: float, length: int | None = None,
                rows: np.ndarray | None = None) -> np.ndarray:
    """Plans advanced by ``steps`` (>= 0) each, padded at constant speed (Algorithm 1's
    "prearrange" of a trajectory that did not arrive: shift the last one held).

    ``plans``: (..., H+1, 3) [m, m/s, m/s^2]; ``steps``: broadcastable to
    plans.shape[:-2]; ``length``: keep only the first length + 1 points (default H);
    ``rows``: shift only ``plans[rows]`` (gathered in the same pass). A scalar step count
    (the DMPC's own plans, one step on) writes the padded accelerations as 0.0; per-plan
    counts multiply them by 0 (-0.0 after a negative one: equal values, other bits).
    """
    horizon = plans.shape[-2] - 1
    length = horizon if length is None else length
    if np.isscalar(steps) and 0 < steps <= horizon and length == horizon:
        at = (Ellipsis,) if rows is None else (rows,)
        head = plans[(*at, slice(steps, None), slice(None))]
        last = plans[(*at, -1, slice(None))][..., None, :]  # (..., 1, 3)
        out = np.empty((*head.shape[:-2], horizon + 1, 3))
        out[..., :horizon + 1 - steps, :] = head
        out[..., horizon + 1 - steps:, 0] = last[..., 0] + np.arange(1, steps + 1) * dt \
            * last[..., 1]
        out[..., horizon + 1 - steps:, 1] = last[..., 1]
        out[..., horizon + 1 - steps:, 2] = 0.0
        return out
    if rows is not None:
        plans = plans[rows]
    flat = plans.reshape(-1, horizon + 1, 3)
    steps = np.asarray(steps, dtype=np.int64)
    steps = np.broadcast_to(steps, plans.shape[:-2]).reshape(-1)
    k = np.arange(length + 1)
    ahead = k[None, :] + steps[:, None]
    src = np.minimum(ahead, horizon)
    shifted = flat[np.arange(len(flat))[:, None], src]
    beyond = np.maximum(ahead - horizon, 0)
    if beyond.any():
        shifted[:, :, 0] += beyond * dt * flat[:, horizon, 1][:, None]
        shifted[:, :, 2] *= beyond == 0
    return shifted.reshape(*plans.shape[:-2], length + 1, 3)


@dataclass
class Inbox:
    """The newest beacon each vehicle holds from each other: ``[receiver, sender]``.

    A beacon carries the sender's plan: its state and predicted trajectory
    over the horizon, ``(T+1, 3)`` rows of (s, speed, accel), and the time it
    was made. Starts from every vehicle's plan at t = 0 (the platoon is formed
    with full information); afterwards only delivered beacons update it.
    """

    t: np.ndarray  # (n, n) time the held plan was made [s]
    plans: np.ndarray  # (n, n, T+1, 3)

    @classmethod
    def from_plans(cls, plans: np.ndarray, t: float) -> Inbox:
        n = plans.shape[0]
        return cls(np.full((n, n), t), np.broadcast_to(plans, (n, *plans.shape)).copy())

    @classmethod
    def from_states(cls, states: VehicleStates, horizon: int = 0, dt: float = 0.1) -> Inbox:
        """An inbox holding constant-acceleration plans of ``states`` from every vehicle."""
        return cls.from_plans(constant_acceleration_plans(states, horizon, dt), states.t)

    @property
    def s(self) -> np.ndarray:
        """Sender position when the held plan was made [m]."""
        return self.plans[:, :, 0, 0]

    @property
    def speed(self) -> np.ndarray:
        return self.plans[:, :, 0, 1]

    @property
    def accel(self) -> np.ndarray:
        return self.plans[:, :, 0, 2]

    def receive(self, delivered: np.ndarray, plans: np.ndarray, plan_time: np.ndarray) -> None:
        """Store every beacon delivered this step (``delivered[receiver, sender]``)."""
        rows, cols = np.nonzero(delivered)
        self.t[rows, cols] = plan_time[cols]
        self.plans[rows, cols] = plans[cols]

    def receive_copies(self, receiver, sender, plan_time, plans) -> int:
        """Store relayed copies (one per row: receiver, sender, plan time [s], plan) that
        are newer than what is held, in row order; return how many were: the freshest copy
        from any path is kept, with its age. Rows as sequences of plain values (or arrays):
        a round's few copies cost less row by row than gathered into arrays first."""
        updated = 0
        for r, s_, t, plan in zip(receiver, sender, plan_time, plans, strict=True):
            if t > self.t[r, s_] + 1e-9:
                self.t[r, s_] = t
                self.plans[r, s_] = plan
                updated += 1
        return updated

    def age(self, now: float) -> np.ndarray:
        """Age of each held plan [s]."""
        return now - self.t

    def assumed_and_age(self, receiver: np.ndarray, sender: np.ndarray, now: float,
                        dt: float, length: int | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """(What ``receiver`` assumes ``sender`` does from now on, (m, length+1, 3) plans;
        the held plans' ages [steps]): :func:`shift_plans` of the held
        plans by their ages, the plans gathered once at their shifted indices (the same
        values as gathering them and then shifting)."""
        steps = np.rint((now - self.t[receiver, sender]) / dt).astype(np.int64)
        horizon = self.plans.shape[2] - 1
        length = horizon if length is None else length
        ahead = steps[:, None] + np.arange(length + 1)
        shifted = self.plans[receiver[:, None], sender[:, None], np.minimum(ahead, horizon)]
        beyond = np.maximum(ahead - horizon, 0)
        if beyond.any():
            shifted[:, :, 0] += beyond * dt * self.plans[receiver, sender, horizon, 1][:, None]
            shifted[:, :, 2] *= beyond == 0
        return shifted, steps


def reception(loss_model: str, fading_ok, markov_ok):
    """Whether a control message gets through one hop, single-hop beacon and relayed copy
    alike, per ``channel.loss_model``: sinr = the SINR rule's fading draw and the link's
    Gilbert-Elliott state, paper = eq. 17's draw and that state, markov = the
    Gilbert-Elliott state alone, perfect = always (within range)."""
    if type(fading_ok) is bool and type(markov_ok) is bool:  # one hop on plain bools
        if loss_model in ("sinr", "paper"):
            return fading_ok and markov_ok
        return markov_ok if loss_model == "markov" else True
    if loss_model in ("sinr", "paper"):
        return np.logical_and(fading_ok, markov_ok)
    if loss_model == "markov":
        return np.asarray(markov_ok, dtype=bool)
    return np.ones(np.shape(markov_ok), dtype=bool)


def same_channel_within(position: np.ndarray, channel: np.ndarray, reach_m: float,
                        band_from: int = 64) -> list[list[int]]:
    """For each sender (rows of ``position``, (n, 2) [m]), the senders on its ``channel``
    within ``reach_m`` of it (itself included), ascending: the pairs with
    hypot(dx, dy) <= reach_m. Below ``band_from`` senders every pair is measured (the
    n x n matrix is cheapest); from it on only pairs whose x lie within reach (and a
    rounding margin) of each other: a pair farther apart in x is farther apart in the
    plane, so both give the same lists."""
    a, b = _rival_pairs(position, channel, reach_m, band_from)
    flat, ends = b.tolist(), np.cumsum(np.bincount(a, minlength=len(position))).tolist()
    return [flat[start:end] for start, end in zip([0, *ends[:-1]], ends, strict=True)]


def _rival_pairs(position: np.ndarray, channel: np.ndarray, reach_m: float,
                 band_from: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """:func:`same_channel_within` as the pairs (a, b), sorted by a then b."""
    if len(position) < band_from:
        d = np.hypot(*(position[:, None, :] - position[None, :, :]).transpose(2, 0, 1))
        return np.nonzero((d <= reach_m) & (channel[:, None] == channel[None, :]))
    return _band_pairs(position, channel, reach_m)


def _band_pairs(position: np.ndarray, channel: np.ndarray, reach_m: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`same_channel_within`'s pairs (a, b), ascending, from the x-sorted band."""
    n = len(position)
    x, y = position[:, 0], position[:, 1]
    order = np.argsort(x, kind="stable")
    x_sorted = x[order]
    margin = reach_m * (1.0 + 1e-9) + 1e-6
    lo = np.searchsorted(x_sorted, x_sorted - margin, side="left")
    hi = np.searchsorted(x_sorted, x_sorted + margin, side="right")
    counts = hi - lo
    rows = np.repeat(np.arange(n), counts)
    cols = lo[rows] + np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
    a, b = order[rows], order[cols]
    same = channel[a] == channel[b]
    a, b = a[same], b[same]
    near = np.hypot(x[a] - x[b], y[a] - y[b]) <= reach_m
    # (a, b) ascending: the pairs' unique keys a * n + b, sorted.
    return np.divmod(np.sort(a[near] * n + b[near]), n)


def _count_of(keys: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """How often each of ``queries`` occurs in ``keys`` (integer arrays)."""
    uniq, counts = np.unique(keys, return_counts=True)
    at = np.minimum(np.searchsorted(uniq, queries), len(uniq) - 1)
    return np.where(uniq[at] == queries, counts[at], 0)


# The SINR rule sums each receiver's power per slot and channel from every transmission
# up to this many (platoon vehicles x transmissions), and only for the slots and
# channels it receives a beacon on above it (0.19 against 0.24 ms at 10 x 112 in a
# highway_scale run of 100 vehicles, 10.5 against 1.2 ms at 100 x 1,202 of 1,000).
SPARSE_FROM = 2500


class BeaconExchange:
    """Draws which beacons arrive each step; keeps the Gilbert-Elliott link states."""

    def __init__(self, channel: ChannelConfig, n_platoon: int, step_s: float, seed: int):
        self.channel = channel
        self.n = n_platoon
        self.slots_per_step = max(1, int(round(step_s / channel.slot_s)))
        seeds = np.random.SeedSequence([seed, 3]).spawn(2)
        self.rng_access = np.random.default_rng(seeds[0])
        m = channel.markov
        self.markov = ch.GilbertElliott((n_platoon, n_platoon), m.p_gb, m.p_bg, m.loss_good,
                                        m.loss_bad, np.random.default_rng(seeds[1]))
        self.varpi = ch.varpi_linear(channel.varpi_dbm, channel.tx_power_dbm, channel.carrier_hz,
                                     channel.eta_los_db)
        self.noise_dbm = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
        beacon_mcs = ch.mcs_index(channel.beacon_rate_mbps * 1e6)
        self.beacon_threshold_db = float(ch.MCS_SINR_THRESHOLD_DB[beacon_mcs]
                                         + channel.implementation_margin_db)
        self.beacon_sensitivity_dbm = float(ch.MCS_SENSITIVITY_DBM[beacon_mcs])
        self.lost_markov: np.ndarray | None = None  # this step's, once advance_links ran

    def links_lost(self) -> np.ndarray:
        """This step's Gilbert-Elliott losses of the links (from ``advance_links`` when it
        ran this step, else drawn now); used once per step."""
        lost = self.lost_markov if self.lost_markov is not None else self.markov.step()
        self.lost_markov = None
        return lost

    def advance_links(self) -> None:
        """Advance the links' Gilbert-Elliott states to this step (``step`` does it when this
        was not called): relayed copies crossing a link this step see the same state as the
        step's beacon on it. The chain has its own generator, so calling this earlier in the
        step draws exactly what ``step`` would have drawn."""
        self.lost_markov = self.markov.step()

    def close(self) -> None:
        """Nothing to release (the ns-3 backend's exchange frees its network here)."""

    def draw_access(self, senders: int, position: np.ndarray | None = None) -> np.ndarray:
        """Each vehicle's beacon slot and channel this step, as slot * C + channel.

        ``position`` ((senders, 2) [m]): under the SINR rule with
        ``channel.carrier_sense_range_m`` > 0, the senders, in a random order, each
        take the first slot from their drawn one on (cyclically) that no sender
        already placed within the range uses on their channel; one that finds every
        slot busy keeps its drawn slot.
        """
        c = self.channel
        slot = self.rng_access.integers(self.slots_per_step, size=senders)
        channel = self.rng_access.integers(c.channels, size=senders)
        if (c.loss_model == "sinr" and c.carrier_sense_range_m > 0 and position is not None
                and senders > 1):
            slot = self._sense(slot, channel, np.asarray(position, dtype=float))
        return slot * c.channels + channel

    def _sense(self, slot: np.ndarray, channel: np.ndarray, position: np.ndarray
               ) -> np.ndarray:
        """Carrier sense (see :meth:`draw_access`): slots deferred past busy ones."""
        reach = self.channel.carrier_sense_range_m
        slots = self.slots_per_step
        a, b = _rival_pairs(position, channel, reach)
        flat = b.tolist()
        ends = np.cumsum(np.bincount(a, minlength=len(slot))).tolist()
        starts = [0, *ends[:-1]]
        # Only a sender that shares its drawn slot with a rival, or has a rival that
        # deferred before it, can find its drawn slot busy: the others keep it unread.
        check = np.zeros(len(slot), dtype=bool)
        check[a[(slot[a] == slot[b]) & (a != b)]] = True
        check = check.tolist()
        drawn = slot.tolist()
        out = [-1] * len(drawn)  # -1 until placed: no slot, so never busy
        for s in self.rng_access.permutation(len(drawn)).tolist():
            start = drawn[s]
            if check[s]:
                rivals = flat[starts[s]:ends[s]]
                busy = {out[k] for k in rivals}
                if start in busy:
                    for j in range(1, slots):
                        if (start + j) % slots not in busy:
                            out[s] = (start + j) % slots
                            for k in rivals:  # they now may find their drawn slot busy
                                check[k] = True
                            break
            if out[s] < 0:
                out[s] = start
        return np.asarray(out, dtype=slot.dtype)

    def step(self, t: float, links: LinkGraph, access: np.ndarray | None = None,
             data: list[tuple[int, int]] = ()) -> tuple[np.ndarray, dict]:
        """(delivered[receiver, sender] for platoon vehicles, this step's beacon records).

        ``access``: from :meth:`draw_access` (drawn here when None); ``data``: the
        data transmissions of the step as (access code, sender), which contend
        with the beacons on the same slot and channel.
        """
        c, n = self.channel, self.n
        pos = links.nodes.position[: links.nodes.n_vehicles]
        senders = len(pos)
        if access is None:
            access = self.draw_access(senders, pos)
        column_node = np.arange(senders)
        if data:
            codes, nodes = (np.array(col) for col in zip(*data, strict=True))
            access = np.concatenate([access, codes])
            pos = np.vstack([pos, links.nodes.position[nodes]])  # RSUs relay control (I2V)
            column_node = np.concatenate([column_node, nodes])
        lost_markov = self.links_lost()

        j, i, d = links.platoon_links(n)
        if c.loss_model == "sinr":
            sinr, n_contending, p = self._sinr_rule(access, column_node,
                                                    links.nodes.position, j, i, d)
        else:
            sinr, n_contending, p = self._paper_rule(access, column_node, pos, j, i, d)
        fading_ok = self.rng_access.random(len(j)) < p
        markov_ok = ~lost_markov[j, i]
        success = reception(c.loss_model, fading_ok, markov_ok)
        delivered = np.zeros((n, n), dtype=bool)
        delivered[i[success], j[success]] = True
        records = {"t": np.full(len(j), t), "sender": j, "receiver": i, "distance_m": d,
                   "sinr_db": sinr, "n_contending": n_contending, "success": success}
        return delivered, records

    def _paper_rule(self, access, column_node, pos, j, i, d):
        """(SINR [dB], N, eq. 17's success) of each beacon j -> i: N counts the other
        transmissions on j's slot and channel within range of i (their power enters the
        logged SINR, eq. 11)."""
        c = self.channel
        same = access[None, :] == access[j][:, None]
        # Neither the sender's nor the receiver's own transmissions count against it.
        same &= (column_node[None, :] != j[:, None]) & (column_node[None, :] != i[:, None])
        d_ki = np.hypot(*(pos[None, :, :] - pos[i][:, None, :]).transpose(2, 0, 1))
        concurrent = same & (d_ki <= c.v2v_range_m)
        rx_mw = ch.dbm_to_mw(c.tx_power_dbm - ch.path_loss_db(d_ki, c.carrier_hz, c.eta_los_db,
                                                               c.min_distance_m))
        interference = np.where(concurrent, rx_mw, 0.0).sum(axis=1)
        loss = ch.path_loss_db(d, c.carrier_hz, c.eta_los_db, c.min_distance_m)
        sinr = ch.sinr_db(c.tx_power_dbm, loss, self.noise_dbm, interference)
        n_contending = 1 + concurrent.sum(axis=1)
        p = ch.success_probability(c.beacon_bits, n_contending, c.bandwidth_hz, c.slot_s,
                                   self.varpi, d, c.l0_v2v_m)
        return sinr, n_contending, p

    def _sinr_rule(self, access, column_node, node_pos, j, i, d):
        """(SINR [dB], N, success probability) of each beacon j -> i under the SINR rule.

        ``access``/``column_node``: every transmission of the step (beacons, then data
        slots) and its sender; ``node_pos``: (nodes, 2) [m], the link graph's vehicles
        then its RSUs (an RSU relaying a control copy interferes as a vehicle would).
        Every transmission of another node on j's slot and channel interferes at its mean
        received power (no range cut; eq. 10 at the 3-D distance); a receiver sending in
        that slot on any channel receives nothing (half-duplex). N (logged only) counts the
        transmissions on j's slot and channel within R_v of i, j's included.

        Up to ``SPARSE_FROM`` (platoon vehicles x transmissions) every receiver's power
        from every transmission is summed per slot and channel (:meth:`_sinr_rule_dense`);
        above it only the slots and channels some beacon is received on
        (:meth:`_sinr_rule_sparse`). Both sum the same terms in the same order: the same
        bits.
        """
        if self.n * len(access) <= SPARSE_FROM:
            return self._sinr_rule_dense(access, column_node, node_pos, j, i, d)
        return self._sinr_rule_sparse(access, column_node, node_pos, j, i, d)

    def _mean_mw(self, distance_m):
        """Mean received power of a vehicle's transmission at ground distance
        ``distance_m`` (eq. 10 at the 3-D distance) [mW]."""
        c = self.channel
        return ch.dbm_to_mw(c.tx_power_dbm - ch.path_loss_db(
            np.hypot(distance_m, c.l0_v2v_m), c.carrier_hz, c.eta_los_db, c.min_distance_m))

    def _sinr_rule_sparse(self, access, column_node, node_pos, j, i, d):
        """:meth:`_sinr_rule` from the (receiver, slot and channel) pairs the beacons are
        received on: per pair the power of the transmissions on that slot and channel,
        summed by ``np.bincount`` in the order of the columns as the dense rule sums them."""
        c = self.channel
        codes = self.slots_per_step * c.channels
        code_j = access[j]
        need, pair_of = np.unique(i * codes + code_j, return_inverse=True)
        rx, code = need // codes, need % codes
        # The columns of each pair's code, in column order (a stable sort by code).
        by_code = np.argsort(access, kind="stable")
        start = np.searchsorted(access[by_code], np.arange(codes + 1))
        count = start[code + 1] - start[code]
        row = np.repeat(np.arange(len(need)), count)
        col = by_code[np.repeat(start[code] - (np.cumsum(count) - count), count)
                      + np.arange(len(row))]
        x, y = node_pos[:, 0], node_pos[:, 1]
        at, k = rx[row], column_node[col]
        dist = np.hypot(x[at] - x[k], y[at] - y[k])
        power = np.bincount(row, weights=self._mean_mw(dist), minlength=len(need))
        near = np.bincount(row, weights=(dist <= c.v2v_range_m).astype(float),
                           minlength=len(need))
        # How often j and i transmit on j's code (a node's own columns do not interfere
        # with it), and whether i sends in that slot (half-duplex).
        sent = column_node * codes + access
        per_j, per_i = _count_of(sent, j * codes + code_j), _count_of(sent, i * codes + code_j)
        sending = _count_of(column_node * self.slots_per_step + access // c.channels,
                            i * self.slots_per_step + code_j // c.channels) > 0
        interference = np.maximum(
            power[pair_of] - per_j * self._mean_mw(np.hypot(x[i] - x[j], y[i] - y[j]))
            - per_i * self._mean_mw(np.hypot(x[i] - x[i], y[i] - y[i])), 0.0)
        signal = c.tx_power_dbm - ch.path_loss_db(np.hypot(d, c.l0_v2v_m), c.carrier_hz,
                                                  c.eta_los_db, c.min_distance_m)
        sinr = ch.sinr_db(signal, 0.0, self.noise_dbm, interference)
        n_contending = 1 + near[pair_of] - per_j - per_i
        p = np.where(sending, 0.0, ch.fading_success(sinr, self.beacon_threshold_db, signal,
                                                     self.beacon_sensitivity_dbm))
        return sinr, n_contending.astype(int), p

    def _sinr_rule_dense(self, access, column_node, node_pos, j, i, d):
        """:meth:`_sinr_rule` from every receiver's power from every node."""
        c = self.channel
        nodes, codes = len(node_pos), self.slots_per_step * c.channels
        rx = np.flatnonzero(np.bincount(i, minlength=nodes))  # np.unique(i), cheaper
        row = np.full(nodes, -1)
        row[rx] = np.arange(len(rx))
        # Mean power at each receiver from each node, and per receiver and access code the
        # summed power and the count of transmissions within R_v.
        dist = np.hypot(*(node_pos[rx][:, None, :] - node_pos[None, :, :])
                        .transpose(2, 0, 1))
        node_mw = self._mean_mw(dist)
        flat = np.arange(len(rx))[:, None] * codes + access[None, :]
        power = np.bincount(flat.ravel(), weights=node_mw[:, column_node].ravel(),
                            minlength=len(rx) * codes).reshape(len(rx), codes)
        near = np.bincount(flat.ravel(), weights=(dist[:, column_node] <= c.v2v_range_m)
                           .ravel().astype(float), minlength=len(rx) * codes
                           ).reshape(len(rx), codes)
        # How often each node transmits on each code (a node's own columns do not
        # interfere with it), and which nodes send in each slot (half-duplex).
        per_node = np.bincount(column_node * codes + access, minlength=nodes * codes
                               ).reshape(nodes, codes)
        slot_of = access // c.channels
        sending = np.bincount(column_node * self.slots_per_step + slot_of,
                              minlength=nodes * self.slots_per_step
                              ).reshape(nodes, self.slots_per_step) > 0
        code = access[j]
        r = row[i]
        interference = np.maximum(power[r, code] - per_node[j, code] * node_mw[r, j]
                                  - per_node[i, code] * node_mw[r, i], 0.0)
        signal = c.tx_power_dbm - ch.path_loss_db(np.hypot(d, c.l0_v2v_m), c.carrier_hz,
                                                  c.eta_los_db, c.min_distance_m)
        sinr = ch.sinr_db(signal, 0.0, self.noise_dbm, interference)
        n_contending = 1 + near[r, code] - per_node[j, code] - per_node[i, code]
        p = np.where(sending[i, code // c.channels], 0.0,
                     ch.fading_success(sinr, self.beacon_threshold_db, signal,
                                       self.beacon_sensitivity_dbm))
        return sinr, n_contending.astype(int), p


UNIFORM_BATCH = 256  # RelayLoss's loss draws made at once (even: two per hop)


class RelayLoss:
    """Loss of one hop of a relayed control message (``beacons.relay``), by the beacons' rule.

    A hop between two platoon vehicles sees the Gilbert-Elliott state of that link in
    this step, the one the step's beacon on it sees (``BeaconExchange.advance_links``);
    a hop to or from an RSU has a chain of its own per (vehicle, RSU, up / down), with the
    same ``channel.markov`` parameters. Each hop draws its own loss from its link's state
    (``loss_good`` or ``loss_bad``) and, for the paper model, its own eq. 17 / 18 draw
    from the packet network's success probability; :func:`reception` combines them. So
    an i.i.d. loss level L (``loss_good = loss_bad = L``) loses every transmission,
    each hop of a relayed message and each retry included, with probability L.
    """

    def __init__(self, channel: ChannelConfig, exchange: BeaconExchange, n_rsu: int,
                 seed: int):
        self.channel = channel
        self.exchange = exchange
        seeds = np.random.SeedSequence([seed, 14]).spawn(2)
        self.rng = np.random.default_rng(seeds[0])
        m = channel.markov
        self.rsu_links = ch.GilbertElliott((exchange.n, n_rsu, 2), m.p_gb, m.p_bg, m.loss_good,
                                           m.loss_bad, np.random.default_rng(seeds[1]))
        self._draws: list[list[float]] = []  # drawn ahead from rng, next pair last
        # read once per hop: the loss levels as plain floats, and :func:`reception`'s answer
        # for each (fading passed, link state passed) pair of the configured rule
        self._loss_good, self._loss_bad = float(m.loss_good), float(m.loss_bad)
        self._rule = {(f, k): bool(reception(channel.loss_model, f, k))
                      for f in (False, True) for k in (False, True)}

    def _draw_pair(self) -> list[float]:
        """The rng's next two uniform draws; drawn UNIFORM_BATCH at a time, which is the
        same stream as one at a time (nothing else draws from this rng)."""
        if not self._draws:
            self._draws = self.rng.random(UNIFORM_BATCH).reshape(-1, 2).tolist()[::-1]
        return self._draws.pop()

    def advance(self) -> None:
        """Advance the RSU links' states one step (their own loss draws are not used)."""
        self.rsu_links.step()

    def passes(self, sender: int, receiver: int, p_fading: float, n_vehicles: int) -> bool:
        """One hop from graph node ``sender`` to ``receiver`` (platoon vehicles first, RSUs
        from ``n_vehicles`` on); ``p_fading``: the packet network's success probability."""
        n = self.exchange.n
        if sender < n and receiver < n:
            bad = self.exchange.markov.bad[sender, receiver]
        elif sender < n <= n_vehicles <= receiver:
            bad = self.rsu_links.bad[sender, receiver - n_vehicles, 0]
        elif receiver < n <= n_vehicles <= sender:
            bad = self.rsu_links.bad[receiver, sender - n_vehicles, 1]
        else:  # control messages travel between platoon vehicles and RSUs only
            return False
        draws = self._draws
        u_markov, u_fading = draws.pop() if draws else self._draw_pair()  # in this order
        return self._rule[(u_fading < p_fading,
                           u_markov >= (self._loss_bad if bad else self._loss_good))]
