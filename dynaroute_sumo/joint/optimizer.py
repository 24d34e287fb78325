"""Joint routing-control optimisation (paper eq. 25, section 5.1, Steps 1-3).

Decision per step (one individual of the population):

- per packet g (head-of-line at the platoon sources, up to ``max_packets``): the
  candidate next hop c_g (the best ``joint.candidates`` by eq. 19's path value),
  the hold k_g in steps (0 = send in this step's window; k > 0 = keep the packet
  and decide again next step, receding horizon) and the slot code s_g = frame *
  C + channel of its first hop in the window: the time-indexed y^{gk}_l of eq. 24
  with its activation Z (frames of K slots, one hop's airtime);
- per platoon: the desired offsets (p*, v*, a*) that its followers' DMPC tracks
  (delta = p* + v* t + a* t^2 / 2 ahead of where the formation puts them: each
  neighbour term of a follower's targets moves by its delta less the neighbour's,
  so the first follower's gap shrinks by p* and the others keep theirs; the model
  takes each follower's targets as moving by FollowerCost's gains times
  the deltas, as the DMPC moves them), within Table 1's bounds and within a rate
  limit of the previous step's executed offsets (``JointInstance.bounds``, set by
  the scheme). Leaders follow their profile: an offset moves followers only.

Objectives (all minimised):

1. -Y. Y = sum_g discount^k_g * base_gc * P_g: base_gc is the candidate's path
   value per unit of the success probability the router valued it with, P_g is
   eq. 18 at the distance the sender and the next hop have *at the slot* the
   decision sends in, on the positions the candidate control predicts (followers:
   their plan shifted by the offsets' response, from the QP surrogate below;
   everyone else at constant velocity), with the V2I model (varpi with the RSU
   gain, L_0 = l0_v2i) for RSU hops, zero beyond the link's reach (xi_0 for V2V,
   the RSU range for V2I), outside the packet's lifetime, or when an earlier
   packet of the individual already uses the sender or receiver in that frame
   (one radio); N of eq. 17 counts the individual's other packets in the same
   frame and channel whose sender is within interference reach of the receiver.
   So packets couple through links, slots and channels and Y is not separable.
2. J_track: the followers' DMPC cost under the offsets with fresh information
   (exact for the unconstrained QP: for a follower with QP min 1/2 U'HU + g'U + c,
   shifting its targets by delta changes g linearly; U*(delta) = -H^-1 g(delta),
   costed against the formation's own targets).
3. J_comm: the expected extra cost of stale information, sum_f (1 - P_fresh_f)
   S_f (:func:`expected_cost`): P_fresh_f is the probability that follower f
   receives its predecessor's beacon, eq. 17 at the beacon distance over the
   horizon at the candidate positions, with N = 2 where one of this step's data
   activations (first hops sent now and the relays' next hops) falls in the
   beacon's slot and channel within interference reach (probability K / (S C)
   each); S_f is what a predecessor acceleration of ``stale_accel`` costs over
   the horizon when the follower drives on the radar's constant-speed picture.

J = J_track + J_comm. NSGA-III (pymoo) with the paper's 55 reference points (the
Das-Dennis lattice for three objectives, 9 divisions) runs through ask-and-tell,
``generations`` per step, warm-started with the last step's population;
``joint.algorithm = "nsga2"`` runs NSGA-II on the same problem for comparison.

Selection (:func:`select`): the plain point is DynaRoute's greedy decision (each
packet on its best candidate, sent now in the earliest free frame) with zero
offsets (or the reachable offsets nearest zero); J_0 its J. The executed point
is the point of the front and the plain point with the largest Y among those
with J <= (1 + j_budget) J_0, Y within y_tie (relative to the greedy Y) of it
counting as a tie, ties to the smaller J. Before it selects, every front point
whose offsets are not the plain ones is evaluated once more with the plain offsets
(its routing, holds and slots kept) and the front taken again: where the offsets
only ride along, the twin has the same Y and a smaller J and is executed instead.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.routing import metrics as m


@dataclass
class FollowerCost:
    """One follower's DMPC QP pieces, from the controller's last step."""

    h: np.ndarray  # (T, T) Hessian of the follower's QP
    h_inv: np.ndarray
    r_p: np.ndarray  # free response minus target, positions (T,)
    r_v: np.ndarray  # same for speeds
    wp: float
    wv: float
    gp: np.ndarray  # Gamma_p (T, T)
    gv: np.ndarray
    platoon: int
    node: int = -1  # its node index in the instance's positions
    predecessor: int = -1  # node index of the vehicle whose beacon it needs
    stale_cost: float = 0.0  # S_f: the extra DMPC cost of a stale predecessor plan
    # How far its targets move per unit of a platoon's offset delta (positions, speeds):
    # of its own platoon's, and of each other platoon (index, p, v) whose offsets move
    # one of its neighbours (negative: the neighbour's move is taken out), the DMPC's
    # _offset_shift; the scheme sets them from the controller. The default, the whole
    # delta, serves the hand-made followers of the tests.
    gain: tuple[float, float] = (1.0, 1.0)
    cross_gains: tuple[tuple[int, float, float], ...] = ()


@dataclass
class PacketChoices:
    """One packet's candidate next hops."""

    sender: int  # node index
    hops: np.ndarray  # next-hop node per candidate
    base: np.ndarray  # path value per unit success probability (eq. 19 / its eq. 18)
    v2i: np.ndarray  # bool per candidate: the next hop is an RSU
    lifetime_s: float = np.inf  # time the packet has left [s]
    release_s: float = 0.0  # created this long after the step's start [s]


@dataclass
class JointInstance:
    """One step's eq. 25 instance; not changed once evaluated (its interference geometry
    is cached on it)."""

    packets: list[PacketChoices]
    position: np.ndarray  # (nodes, 2) now [m]
    velocity: np.ndarray  # (nodes, 2) [m/s]
    followers: list[FollowerCost]
    n_platoons: int
    horizon_t: np.ndarray  # (T,) times t_k [s]
    spacing: float  # d [m]
    safe_gap: float  # 2W + margin [m]
    bounds: np.ndarray  # (P, 3, 2): p*, v*, a* allowed this step per platoon
    success: callable  # eq. 18: (distance, n_contending, v2i) -> probability
    beacon_success: callable  # eq. 17 for a beacon: (distance, n_contending) -> probability
    reach_v2v: float = np.inf  # a V2V link exists up to this distance [m]
    reach_v2i: float = np.inf
    interference_m: float = np.inf  # a same-channel sender this close to a receiver counts
    frames: int = 1  # frames of the window
    channels: int = 1
    frame_s: float = 0.002  # one hop's airtime, K slots [s]
    step_s: float = 0.1
    hold_steps: int = 1  # k in [0, hold_steps)
    discount: float = 1.0  # per step held
    collide: float = 0.0  # K / (S C): a data activation hits a given beacon
    plain_offsets: np.ndarray | None = None  # (P, 3): the reachable offsets nearest zero
    heading: np.ndarray = field(default=None)  # (nodes, 2) unit vectors
    # The channel the network executes (channel.loss_model): "sinr" values data hops and
    # beacons with the SINR rule (metrics.sinr_hop_success) on the decision's own
    # same-slot activations and this step's beacon slots; otherwise ``success`` and
    # ``beacon_success`` (eq. 17-18) with N and ``collide``.
    rule: str = "paper"
    channel: object = None  # ChannelConfig (the SINR rule's parameters)
    packet_bits: int = 8000
    beacon_bits: int = 2400
    beacon_mcs: int = 2  # index of the beacons' fixed rate in channel.MCS_RATES_BPS
    frame_slots: int = 1  # K: slots of one frame
    step_slots: int = 100  # S: slots of one step
    beacon_access: np.ndarray | None = None  # this step's beacon code slot * C + channel
    # Relayed control messages (beacons.relay): per follower row, the copies' paths from
    # its predecessor to it (node lists); each hop's interference-free success from
    # ``control_success(distance, v2i)``, tried up to ``control_attempts`` times.
    control_paths: list = field(default_factory=list)
    control_success: callable = None
    control_attempts: int = 1
    n_vehicles: int = 10**9  # nodes from this index on are RSUs
    products: str = "einsum"  # joint.products: "blas" multiplies the follower model by matmul

    def __post_init__(self) -> None:
        if self.heading is None:
            speed = np.hypot(*self.velocity.T)
            self.heading = np.where(speed[:, None] > 0.1,
                                    self.velocity / np.maximum(speed, 1e-9)[:, None],
                                    np.array([1.0, 0.0]))
        if self.plain_offsets is None:
            self.plain_offsets = np.zeros((self.n_platoons, 3))
        self.row = np.full(len(self.position), -1)
        for r, f in enumerate(self.followers):
            if f.node >= 0:
                self.row[f.node] = r

    @property
    def n_packets(self) -> int:
        return len(self.packets)


def offsets_shift(offsets: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(delta_p, delta_v) (..., T) of offsets (..., 3) = (p*, v*, a*) at times t."""
    p, v, a = offsets[..., 0:1], offsets[..., 1:2], offsets[..., 2:3]
    return p + v * t + 0.5 * a * t * t, v + a * t


def _stacked(inst: JointInstance) -> dict:
    """The followers' QP pieces stacked over followers (F, ...), once per instance."""
    cached = inst.__dict__.get("_stacked")
    if cached is None:
        fs = inst.followers
        cached = {k: np.stack([getattr(f, k) for f in fs])
                  for k in ("h", "h_inv", "r_p", "r_v", "gp", "gv")}
        cached["wp"] = np.array([f.wp for f in fs])[:, None]
        cached["wv"] = np.array([f.wv for f in fs])[:, None]
        cached["platoon"] = np.array([f.platoon for f in fs], dtype=int)
        cached["gain"] = np.array([f.gain for f in fs]).T[:, :, None]  # (2, F, 1)
        # the other platoons whose offsets move some follower's neighbour: (platoon,
        # (2, F, 1) gains, 0 for the followers they do not move)
        cross: dict[int, np.ndarray] = {}
        for k, f in enumerate(fs):
            for q, cp, cv in f.cross_gains:
                cross.setdefault(q, np.zeros((2, len(fs), 1)))[:, k, 0] += (cp, cv)
        cached["cross_gains"] = sorted(cross.items())
        st = cached
        st["g0"] = 2.0 * (st["wp"] * np.einsum("ft,fts->fs", st["r_p"], st["gp"])
                          + st["wv"] * np.einsum("ft,fts->fs", st["r_v"], st["gv"]))
        st["c0"] = (st["wp"][:, 0] * np.sum(st["r_p"] ** 2, axis=1)
                    + st["wv"][:, 0] * np.sum(st["r_v"] ** 2, axis=1))
        st["u0"] = np.einsum("ft,fts->fs", st["g0"], st["h_inv"])  # -U*(0)
        # one Gamma_p and Gamma_v for all followers (the controller's): the products with
        # them take the faster layout of _by_shared (same bits)
        st["shared"] = all((f.gp is fs[0].gp or f.gp.tobytes() == fs[0].gp.tobytes())
                           and (f.gv is fs[0].gv or f.gv.tobytes() == fs[0].gv.tobytes())
                           for f in fs)  # the controller's own arrays: no copies to compare
        inst.__dict__["_stacked"] = cached
    return cached


def follower_response(inst: JointInstance, offsets: np.ndarray,
                      shift: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(J_track (n,), displacement (n, followers, T+1)) for offsets (n, platoons, 3).

    The followers' DMPC inputs U*(delta) are optimal for the targets shifted by
    the offsets; J_track is their DMPC cost against the formation's own
    (unshifted) targets, so it is smallest at zero offsets; the displacement is
    how far the predicted positions move, Gamma_p (U*(delta) - U*(0)), with 0 at t = 0.
    All followers at once (their QP pieces stacked, :func:`_stacked`). ``shift``: the
    platoons' :func:`offsets_shift` at the horizon's times when the caller has it.
    """
    n = offsets.shape[0]
    moved = np.zeros((n, len(inst.followers), len(inst.horizon_t) + 1))
    if not inst.followers:
        return np.zeros(n), moved
    st = _stacked(inst)
    if shift is None:
        shift = offsets_shift(offsets, inst.horizon_t)
    if _by_shared_layout(inst, st, shift):
        # the same values as below, in the layout (T, n, F): see _by_shared
        dp, dv = (_target_shift(st, lambda rows, s=s: s.transpose(2, 0, 1)[:, :, rows], k,
                                lambda c: c[:, 0]) for k, s in enumerate(shift))
        rp = st["r_p"].T[:, None] - dp  # (T, n, F)
        rv = st["r_v"].T[:, None] - dv
        gp, gv = st["gp"][0], st["gv"][0]
        g = 2.0 * (st["wp"][:, 0] * _by_shared(rp, gp) + st["wv"][:, 0] * _by_shared(rv, gv))
        # (n, F, T) in the general path's memory layout (F, n, T)
        g = np.ascontiguousarray(g.transpose(2, 1, 0)).transpose(1, 0, 2)
    else:
        dp, dv = (_target_shift(st, lambda rows, s=s: s[:, rows], k, lambda c: c)
                  for k, s in enumerate(shift))  # (n, F, T)
        rp, rv = st["r_p"][None] - dp, st["r_v"][None] - dv  # targets move by +delta
        if inst.products == "blas":
            return _follower_response_blas(st, rp, rv, moved)
        g = 2.0 * (st["wp"] * np.einsum("nft,fts->nfs", rp, st["gp"])
                   + st["wv"] * np.einsum("nft,fts->nfs", rv, st["gv"]))
    U = -np.einsum("nft,fts->nfs", g, st["h_inv"])  # H symmetric
    hu = np.einsum("fts,nfs->nft", st["h"], U)
    total = (0.5 * np.sum(U * hu, axis=2) + np.einsum("nft,ft->nf", U, st["g0"])
             + st["c0"]).sum(axis=1)
    if st["shared"]:  # = einsum("nft,fst->nfs", ..., gp) with every gp the same
        T = U.shape[2]
        moved[:, :, 1:] = np.einsum("mt,st->ms", (U + st["u0"]).reshape(-1, T),
                                    st["gp"][0]).reshape(U.shape)
    else:
        moved[:, :, 1:] = np.einsum("nft,fst->nfs", U + st["u0"], st["gp"])
    return total, moved


def _target_shift(st: dict, take, k: int, column) -> np.ndarray:
    """How far the followers' position (k = 0) or speed (k = 1) targets move under the
    platoons' shifts: each platoon's shift times the follower's gain on it (its own
    platoon's, and the other platoons' that move a neighbour). ``take(rows)`` gives the
    shifts of the platoons ``rows`` (one per follower, an advanced index, so every term
    keeps the layout :func:`_by_shared_layout` relies on), ``column`` the (F, 1) gains
    shaped to broadcast against it."""
    rows = st["platoon"]
    out = take(rows) * column(st["gain"][k])
    for q, gain in st["cross_gains"]:
        out = out + take(np.full(len(rows), q)) * column(gain[k])
    return out


def _by_shared_layout(inst: JointInstance, st: dict, shift: tuple[np.ndarray, np.ndarray]
                      ) -> bool:
    """Whether :func:`follower_response` takes :func:`_by_shared`'s products and lays g
    out as (F, n, T) in memory. That is the layout of the general path's g: the follower
    rows ``shift[:, platoon]`` are an advanced index, which numpy puts outermost in
    memory, ahead of shift's own (n, T) order, and with T innermost in shift (as
    :func:`offsets_shift` gives it) the subtraction and the einsums keep that order. The
    sums over the followers and the horizon below round by it (the followers' sum is
    pairwise from 8 terms when contiguous, in order when not). An axis of length 1 has
    no stride to order by: such shapes keep the general path."""
    n, _, T = shift[0].shape
    return (inst.products != "blas" and st["shared"] and min(n, len(inst.followers), T) > 1
            and all(s.strides[-1] == s.itemsize for s in shift))


def _by_shared(a: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """einsum("nft,fts->nfs") with one gamma (T, T) for every follower, for a in the
    layout (T, n, F) and the result in (T, n, F): the sum over t is taken term by term in
    t's order with the n F products of a term in numpy's inner loop (einsum's loop in the
    (n, F, T) layout takes the same terms in the same order, 20 at a time, so the bits
    are the same: ``tests/joint/test_products.py``'s
    ``test_one_gamma_for_all_followers_keeps_the_general_products_bits``), and faster."""
    T = a.shape[0]
    return np.einsum("tm,ts->sm", a.reshape(T, -1), gamma).reshape(a.shape)


def _follower_response_blas(st: dict, rp: np.ndarray, rv: np.ndarray, moved: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`follower_response`'s products by matmul (``joint.products = "blas"``), one
    (n, T) x (T, T) product per follower, in the layout (followers, n, T)."""
    wp, wv = st["wp"][:, :, None], st["wv"][:, :, None]  # (F, 1, 1)
    g = 2.0 * (wp * (rp.transpose(1, 0, 2) @ st["gp"]) + wv * (rv.transpose(1, 0, 2) @ st["gv"]))
    U = -(g @ st["h_inv"])  # (F, n, T); H symmetric
    hu = U @ st["h"].transpose(0, 2, 1)
    total = (0.5 * np.sum(U * hu, axis=2) + (U @ st["g0"][:, :, None])[..., 0]
             + st["c0"][:, None]).sum(axis=0)
    moved[:, :, 1:] = ((U + st["u0"][:, None]) @ st["gp"].transpose(0, 2, 1)).transpose(1, 0, 2)
    return total, moved


def dmpc_cost(inst: JointInstance, offsets: np.ndarray) -> np.ndarray:
    """J_track for a population: offsets (n, platoons, 3) -> (n,)."""
    return follower_response(inst, offsets)[0]


def expected_cost(stale_cost: np.ndarray, p_fresh: np.ndarray) -> np.ndarray:
    """J_comm (n,): sum_f (1 - P_fresh_f) S_f, for per-follower fresh-information
    probabilities ``p_fresh`` (n, followers) and stale costs S_f (followers,).

    The interface through which any delivery model enters J: today P_fresh comes
    from the predecessor's beacon (:func:`fresh_probability`); a relayed control
    route gives its end-to-end delivery probability here instead.
    """
    return (1.0 - np.asarray(p_fresh)) @ np.asarray(stale_cost, dtype=float)


def stale_cost(wp: float, wv: float, t: np.ndarray, accel: float) -> float:
    """S_f: the DMPC cost of the predecessor doing ``accel`` [m/s^2] over the horizon
    times t [s] while the follower assumes constant speed (what a stale plan misses)."""
    return float(wp * np.sum((0.5 * accel * t * t) ** 2) + wv * np.sum((accel * t) ** 2))


def _displace(inst: JointInstance, moved: np.ndarray, nodes: np.ndarray, t: np.ndarray
              ) -> np.ndarray:
    """Positions (n, k, 2) of ``nodes`` (n, k) at times t (n, k) after the step's start:
    constant velocity plus, for followers, the offsets' displacement."""
    return _moved(moved, *_anchor(inst, nodes, t))


def _anchor(inst: JointInstance, nodes: np.ndarray, t: np.ndarray) -> tuple:
    """:func:`_displace`'s part that does not read the displacement, for ``nodes`` and t
    of shape (n, k) or, the same for every individual, (k,): the constant-velocity
    positions and, when a follower is among the nodes, where its displacement is read
    (row and horizon step of ``moved``, flat within an individual) and the weights of the
    linear interpolation between that step and the next."""
    pos = inst.position[nodes] + inst.velocity[nodes] * t[..., None]
    row = inst.row[nodes]
    is_f = row >= 0
    if not is_f.any():
        return pos, None
    width = len(inst.horizon_t) + 1  # moved's last axis
    u = np.minimum(np.maximum(t / inst.step_s, 0.0), width - 1 - 1e-9)
    lo = np.floor(u).astype(int)
    w = u - lo
    return pos, (is_f, np.where(is_f, row, 0) * width + lo, 1 - w, w, inst.heading[nodes])


def _moved(moved: np.ndarray, pos: np.ndarray, anchor: tuple | None) -> np.ndarray:
    """The positions (n, k, 2) of an :func:`_anchor` under the displacement ``moved``."""
    n, rows, width = moved.shape
    if anchor is None:
        return np.broadcast_to(pos, (n,) + pos.shape[-2:])
    is_f, at, w_lo, w_hi, heading = anchor
    at = np.arange(n)[:, None] * (rows * width) + at  # moved[individual, row, lo], flat
    flat = moved.reshape(-1)
    shift = flat.take(at) * w_lo + flat.take(at + 1) * w_hi
    return pos + np.where(is_f, shift, 0.0)[..., None] * heading


def _packet_tables(inst: JointInstance) -> dict:
    """The packets' candidates as arrays (G, C_max), padded with each packet's last
    candidate, and the per-packet and per-follower constants, once per instance."""
    cached = inst.__dict__.get("_packets")
    if cached is None:
        G = inst.n_packets
        width = max((len(p.hops) for p in inst.packets), default=1)
        cached = {"n_cand": np.array([len(p.hops) for p in inst.packets]),
                  "sender": np.array([p.sender for p in inst.packets], dtype=int),
                  "lifetime": np.array([p.lifetime_s for p in inst.packets]),
                  "release": np.array([p.release_s for p in inst.packets]),
                  "stale": np.array([f.stale_cost for f in inst.followers]),
                  "g": np.arange(G)}
        for key, dtype in (("hops", int), ("v2i", bool), ("base", float)):
            table = np.zeros((G, width), dtype=dtype)
            for g, p in enumerate(inst.packets):
                values = getattr(p, key)
                table[g, :len(values)] = values
                table[g, len(values):] = values[-1]
            cached[key] = table
        inst.__dict__["_packets"] = cached
    return cached


def decode(inst: JointInstance, X: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(choice, hold, slot code, offsets) of a real-coded population X (n, 3G + 3P)."""
    G = inst.n_packets
    n_cand = _packet_tables(inst)["n_cand"]
    choice = np.clip(np.rint(X[:, :G]), 0, n_cand - 1).astype(int)
    hold = np.clip(np.rint(X[:, G:2 * G]), 0, inst.hold_steps - 1).astype(int)
    code = np.clip(np.rint(X[:, 2 * G:3 * G]), 0, inst.frames * inst.channels - 1).astype(int)
    return choice, hold, code, X[:, 3 * G:].reshape(len(X), inst.n_platoons, 3)


def evaluate(inst: JointInstance, X: np.ndarray, blocks: tuple[int, ...] = ()
             ) -> dict[str, np.ndarray]:
    """Objectives of a population: Y, J_track, J_comm (n,), per-packet success P (n, G),
    P_fresh (n, followers) and the gap constraint G (n,) (:func:`_gap`).

    ``blocks``: row indices where a new population starts. With the default einsum
    products every objective of a row is computed from that row alone, except J_comm's
    product over the followers (a BLAS matrix-vector product), which may round a row
    differently with other rows beside it (seen with 2 followers and more); each block's
    is taken on its own rows, so stacking populations into one call gives each row the
    bits it has when its population is evaluated alone. With ``products = "blas"`` the
    follower model's matmul also rounds a row by the rows beside it, so there a row's
    J_track, displacement and what depends on them can change with the stack."""
    choice, hold, code, offsets = decode(inst, X)
    n, G = choice.shape
    shift = offsets_shift(offsets, inst.horizon_t)  # (n, P, T): followers' and the gap's
    j_track, moved = follower_response(inst, offsets, shift)
    frame, channel = code // inst.channels, code % inst.channels
    tab = _packet_tables(inst)
    sender = tab["sender"]
    hop, v2i, base = (tab[k][tab["g"], choice] for k in ("hops", "v2i", "base"))
    t = hold * inst.step_s + frame * inst.frame_s  # (n, G) start of the first hop
    snd = np.repeat(sender[None, :], n, axis=0)  # (n, G)
    ends = _displace(inst, moved, np.concatenate([snd, hop], axis=1),
                     np.concatenate([t, t], axis=1))  # the first hops' senders, receivers
    p_s, p_r = ends[:, :G], ends[:, G:]
    d = np.hypot(*(p_r - p_s).transpose(2, 0, 1))
    ok = (t + inst.frame_s <= tab["lifetime"] + 1e-9) & (t >= tab["release"] - 1e-9)
    ok &= d <= np.where(v2i, inst.reach_v2i, inst.reach_v2v)
    # Coupling: one radio per node and frame; same frame and channel interfere (N of eq.
    # 17, which the SINR rule does not use). Packet g against the earlier packets h < g.
    n_cont = np.ones((n, G))
    for g in range(1, G):
        same = (hold[:, g, None] == hold[:, :g]) & (frame[:, g, None] == frame[:, :g]) \
            & ok[:, :g]
        radio = (snd[:, g, None] == snd[:, :g]) | (snd[:, g, None] == hop[:, :g]) \
            | (hop[:, g, None] == snd[:, :g]) | (hop[:, g, None] == hop[:, :g])
        ok[:, g] &= ~np.any(same & radio, axis=1)
        if inst.rule != "sinr":
            cochannel = same & (channel[:, g, None] == channel[:, :g]) & ~radio
            near_g = np.hypot(*(p_s[:, :g] - p_r[:, g, None]).transpose(2, 0, 1)) \
                <= inst.interference_m
            near_h = np.hypot(*(p_s[:, g, None] - p_r[:, :g]).transpose(2, 0, 1)) \
                <= inst.interference_m
            n_cont[:, g] += np.sum(cochannel & near_g, axis=1)
            n_cont[:, :g] += cochannel & near_h
    if not G:  # no packet: nothing to value
        p = np.zeros((n, 0))
    elif inst.rule == "sinr":
        p = np.where(ok, _sinr_data_success(inst, hold, frame, channel, choice, v2i, d, ok),
                     0.0)
    else:
        p = np.where(ok, inst.success(d, n_cont, v2i), 0.0)
    y = np.sum(inst.discount ** hold * base * p, axis=1)
    p_fresh = fresh_probability(inst, moved, hold, frame, snd, hop, v2i, channel, ok)
    edges = (0, *blocks, n)
    j_comm = np.concatenate([expected_cost(tab["stale"], p_fresh[a:b])
                             for a, b in zip(edges, edges[1:], strict=False)])
    return {"Y": y, "J_track": j_track, "J_comm": j_comm, "P": p, "p_fresh": p_fresh,
            "G": _gap(inst, shift[0])}


def _sinr_tables(inst: JointInstance) -> dict:
    """The step's interference geometry, computed once per instance (it does not depend
    on the individual): per packet g and candidate c, the power [mW] of each packet's
    sender at that candidate's receiver (G, C_max, G), the summed power of the beacons of
    each access code there (G, C_max, S C; the packet's own sender's beacon left out)
    and the receiver's beacon slot (-1: none, or an RSU); per follower, the power of
    the other beacons on its predecessor's code, and of each packet's sender, at it.
    Interferers are taken at their positions at the step's start (offsets move them by
    centimetres within a step)."""
    cached = inst.__dict__.get("_sinr")
    if cached is not None:
        return cached
    c, pos = inst.channel, inst.position
    # the candidates' receivers as _packet_tables pads them, with each packet's last
    # candidate: the padded columns are never read (decode clips a choice to the packet's
    # candidates)
    tab = _packet_tables(inst)
    hops, v2i, snd = tab["hops"], tab["v2i"], tab["sender"]

    def power(src, rx, rx_v2i):
        d = np.hypot(*(pos[src] - pos[rx]).transpose(-1, *range(np.ndim(rx) + 0)))
        return m.received_power_mw(d, rx_v2i, c)

    access = inst.beacon_access
    B = 0 if access is None else len(access)
    codes = inst.step_slots * inst.channels
    # every sender a vehicle with a beacon: the senders' powers are among the beacons'
    # (the same elementwise operations on the same distances, so the same values)
    among = bool(B) and bool(np.all(snd < B))
    if not among:
        out = {"data": power(snd[None, None, :], hops[:, :, None], v2i[:, :, None])}
    if B:
        vehicles = np.arange(B)
        pb = power(vehicles[None, None, :], hops[:, :, None], v2i[:, :, None])  # (G, Cm, B)
        if among:
            out = {"data": pb[:, :, snd]}
        pb[(vehicles[None, None] == snd[:, None, None]) | (vehicles == hops[..., None])] = 0.0
        onehot = np.zeros((B, codes))
        # a vehicle that does not beacon this step (code -1: beacons.period_s > step) is no
        # beacon interferer
        onehot[vehicles, np.clip(access, 0, codes - 1)] = (access >= 0) & (access < codes)
        out["beacon"] = pb @ onehot
        out["rx_slot"] = np.where(hops < B, access[np.minimum(hops, B - 1)] // inst.channels,
                                  -1)
    fresh = _fresh_rows(inst)
    if fresh["rows"] and B:
        me, pred = fresh["me"], fresh["pred"]
        code = access[pred]
        others = (access[None, :] == code[:, None]) & (vehicles[None] != pred[:, None]) \
            & (vehicles[None] != me[:, None])
        at_me = power(vehicles[None, :], me[:, None], False)  # (F, B)
        out["beacon_f"] = np.where(others, at_me, 0.0).sum(axis=1)
        out["data_f"] = at_me[:, snd] if among else power(snd[None, :], me[:, None], False)
    inst.__dict__["_sinr"] = out
    return out


def _sinr_data_success(inst: JointInstance, hold, frame, channel, choice, v2i, d, ok
                       ) -> np.ndarray:
    """P (n, G) of each first hop under the SINR rule: interferers are the individual's
    other packets in the same step, frame and channel (all K slots) and, for packets sent
    in this step, the vehicles beaconing in the frame's slots on its channel; a next hop
    that beacons in one of them receives nothing there (half-duplex)."""
    n, G = hold.shape
    K, tab = inst.frame_slots, _sinr_tables(inst)
    same = ((hold[:, :, None] == hold[:, None, :]) & (frame[:, :, None] == frame[:, None, :])
            & (channel[:, :, None] == channel[:, None, :]) & ok[:, None, :]
            & ~np.eye(G, dtype=bool)[None])
    g_idx = np.arange(G)
    data = tab["data"][g_idx[None, :, None], choice[:, :, None], g_idx[None, None, :]]
    interference = np.broadcast_to(np.sum(same * data, axis=2)[..., None], (n, G, K))
    blocked = None
    if "beacon" in tab:
        slot = frame[..., None] * K + np.arange(K)  # (n, G, K) the frame's slots
        code = slot * inst.channels + channel[..., None]
        codes = tab["beacon"].shape[-1]
        now = (hold == 0)[..., None]
        beacons = tab["beacon"][g_idx[None, :, None], choice[..., None],
                                np.minimum(code, codes - 1)]
        interference = interference + np.where(now & (code < codes), beacons, 0.0)
        blocked = (tab["rx_slot"][g_idx[None, :], choice][..., None] == slot) & now
    return m.sinr_hop_success(inst.packet_bits, d, v2i, inst.channel, interference,
                              blocked)[0]


def fresh_probability(inst: JointInstance, moved, hold, frame, snd, hop, v2i, channel=None,
                      ok=None) -> np.ndarray:
    """P_fresh (n, followers): the probability that follower f gets its predecessor's
    message in the step, by at least one path: the single-hop beacon or, with relayed
    control messages, one of the copies' paths (``inst.control_paths``),
    1 - (1 - P_beacon) prod_paths (1 - P_path).

    P_beacon: ``rule = "sinr"``: this step's beacon at its slot and channel
    (``beacon_access``) by the SINR rule at the beacon rate, with the other beacons of
    the code and the decision's data first hops in that slot and channel as interference,
    0 when the follower sends data in that slot (half-duplex); otherwise eq. 17 averaged
    over the horizon at the candidate positions, N = 2 with the probability that one of
    this step's data activations (first hops sent now, plus the relay's next hop) within
    interference reach of the follower shares the beacon's slot and channel.

    P_path: the product over its hops of 1 - (1 - p q)^attempts: p the hop's
    interference-free success, q the probability that no data activation of the step
    spoils it: the copy's slot is not known ahead (the MAC sends it), so an activation
    whose sender is within interference reach of the hop's receiver hits it with
    probability K / (S C) (``collide``), and one the receiver itself sends blocks it with
    probability K / S (half-duplex, one radio).
    """
    n = moved.shape[0]
    fresh = _fresh_rows(inst)
    rows = fresh["rows"]
    out = np.ones((n, len(inst.followers)))
    if not rows:
        return out
    me, pred = fresh["me"], fresh["pred"]
    now = hold == 0
    pos = inst.position
    activations = ((snd, now), (hop, now & ~v2i))  # the relay forwards in the step
    if inst.rule == "sinr":
        direct = _sinr_beacon(inst, moved, hold, frame, channel, ok)
    else:
        direct = _paper_beacon(inst, moved, rows, me, pred, activations)
    if inst.control_paths:
        miss = 1.0 - direct
        hit_receiver = min(1.0, inst.frame_slots / max(inst.step_slots, 1))
        for k, r in enumerate(rows):
            for path in inst.control_paths[r] if r < len(inst.control_paths) else ():
                p_path = np.ones(n)
                for a, b in zip(path, path[1:], strict=False):
                    dist = float(np.hypot(*(pos[b] - pos[a])))
                    link_v2i = max(a, b) >= inst.n_vehicles
                    p = float(inst.control_success(dist, link_v2i))
                    q = np.ones(n)
                    for senders, active in activations:
                        near = np.hypot(*(pos[senders] - pos[b]).transpose(2, 0, 1)) \
                            <= inst.interference_m
                        q *= np.prod(np.where(active & (senders == b), 1.0 - hit_receiver,
                                              np.where(active & near & (senders != a),
                                                       1.0 - inst.collide, 1.0)), axis=1)
                    p_path *= 1.0 - (1.0 - p * q) ** inst.control_attempts
                miss[:, k] *= 1.0 - p_path
        direct = 1.0 - miss
    if inst.beacon_access is not None and len(inst.beacon_access):
        # a step without beacons (beacons.period_s > step: code -1) brings nothing fresh:
        # the co-simulation sends neither the beacon nor relayed copies then
        direct = np.where(inst.beacon_access[pred][None, :] < 0, 0.0, direct)
    out[:, rows] = direct
    return out


def _paper_beacon(inst: JointInstance, moved, rows, me, pred, activations) -> np.ndarray:
    """Eq. 17's beacon freshness (n, F) over the horizon (see :func:`fresh_probability`)."""
    n = moved.shape[0]
    # at the horizon's steps the displacement is moved[..., k] itself: no interpolation
    t = inst.horizon_t[:, None]
    a0 = inst.position[me][:, None] + inst.velocity[me][:, None] * t  # (F, T, 2)
    b0 = inst.position[pred][:, None] + inst.velocity[pred][:, None] * t
    shift_a = moved[:, np.array(rows), 1:]  # (n, F, T)
    pred_row = inst.row[pred]
    shift_b = np.where(pred_row[None, :, None] >= 0,
                       moved[:, np.maximum(pred_row, 0), 1:], 0.0)
    a = a0[None] + shift_a[..., None] * inst.heading[me][None, :, None]
    b = b0[None] + shift_b[..., None] * inst.heading[pred][None, :, None]
    d = np.hypot(*(a - b).transpose(3, 0, 1, 2))
    p1 = inst.beacon_success(d, 1.0).mean(axis=2)
    p2 = inst.beacon_success(d, 2.0).mean(axis=2)
    pos = inst.position
    clear = np.ones((n, len(rows)))
    for senders, active in activations:
        near = np.hypot(*(pos[senders][:, :, None, :] - pos[me][None, None]).transpose(
            3, 0, 1, 2)) <= inst.interference_m  # (n, G, followers)
        own = senders[:, :, None] == pred[None, None]  # its own beacon's sender: one radio
        hit = active[:, :, None] & near & ~own
        clear *= np.prod(np.where(hit, 1.0 - inst.collide, 1.0), axis=1)
    return p1 * clear + p2 * (1.0 - clear)


def _fresh_rows(inst: JointInstance) -> dict:
    """The followers whose predecessor's message :func:`fresh_probability` values (their
    rows, nodes and predecessors' nodes) and, under the SINR rule, what of their beacons
    does not depend on the individual (:func:`_sinr_beacon`: the ends at the beacons'
    slot; with ``beacon_access`` the slot and channel), once per instance."""
    cached = inst.__dict__.get("_fresh")
    if cached is not None:
        return cached
    rows = [r for r, f in enumerate(inst.followers) if f.node >= 0 and f.predecessor >= 0]
    cached = {"rows": rows}
    if rows:
        me = np.array([inst.followers[r].node for r in rows])
        pred = np.array([inst.followers[r].predecessor for r in rows])
        cached.update(me=me, pred=pred)
    if rows and inst.rule == "sinr":
        t = np.zeros(len(me))
        access = inst.beacon_access
        if access is not None and len(access):
            slot = access[pred] // inst.channels
            t = slot * inst.channel.slot_s
            sender = _packet_tables(inst)["sender"]
            cached.update(slot=slot[None, :, None], channel=(access[pred] % inst.channels)[
                None, :, None], blocked=access[me] // inst.channels == slot,
                sends=sender[None, :] == me[:, None], other=sender[None, :] != pred[:, None])
        # the beacon's ends (the follower, its predecessor) at its slot
        cached["ends"] = _anchor(inst, np.concatenate([me, pred]), np.concatenate([t, t]))
    inst.__dict__["_fresh"] = cached
    return cached


def _sinr_beacon(inst: JointInstance, moved, hold, frame, channel, ok) -> np.ndarray:
    """This step's beacon pred -> me (n, F) by the SINR rule (see :func:`fresh_probability`;
    the first hops' senders are the packets' senders)."""
    geo = _fresh_rows(inst)
    n, F = moved.shape[0], len(geo["me"])
    ends = _moved(moved, *geo["ends"])  # (n, 2F, 2)
    d = np.hypot(*(ends[:, :F] - ends[:, F:]).transpose(2, 0, 1))
    if "slot" not in geo:  # no slot known: the interference-free beacon
        return m.sinr_hop_success(inst.beacon_bits, d, False, inst.channel,
                                  mcs=inst.beacon_mcs)[0]
    tab, K, slot = _sinr_tables(inst), inst.frame_slots, geo["slot"]
    if hold.shape[1]:  # the decision's first hops sent now in the beacon's slot
        start = frame[:, None, :] * K
        on = ((hold == 0) & ok)[:, None, :] & (start <= slot) & (slot < start + K)  # (n, F, G)
        blocked = geo["blocked"] | np.any(on & geo["sends"], axis=2)
        on &= (channel[:, None, :] == geo["channel"]) & geo["other"]
        interference = tab["beacon_f"] + np.sum(on * tab["data_f"][None], axis=2)
    else:
        interference = np.broadcast_to(tab["beacon_f"], (n, F))
        blocked = np.broadcast_to(geo["blocked"], (n, F))
    return m.sinr_hop_success(inst.beacon_bits, d, False, inst.channel, interference[..., None],
                              blocked[..., None], mcs=inst.beacon_mcs)[0]


def _gap(inst: JointInstance, dp: np.ndarray) -> np.ndarray:
    """G (n,) <= 0: the platoons' position shifts dp (n, P, T) leave the first follower
    2W + margin from its leader."""
    return (inst.safe_gap - (inst.spacing - dp.max(axis=-1))).max(axis=1)


def greedy_point(inst: JointInstance) -> np.ndarray:
    """DynaRoute's greedy decision as a vector: each packet on its best candidate (0),
    sent now in the earliest frame (from its release) where neither its sender nor its
    next hop is busy, on the first channel free there; the plain offsets."""
    G, C = inst.n_packets, inst.channels
    x = np.zeros(3 * G + 3 * inst.n_platoons)
    busy: dict[int, set[int]] = {}
    used: dict[int, set[int]] = {}
    for g, p in enumerate(inst.packets):
        nodes = {p.sender, int(p.hops[0])}
        f0 = int(np.ceil(p.release_s / inst.frame_s - 1e-9))
        for f in range(f0, inst.frames):
            free = [m for m in range(C) if m not in used.get(f, set())]
            if not busy.get(f, set()) & nodes and free:
                busy.setdefault(f, set()).update(nodes)
                used.setdefault(f, set()).add(free[0])
                x[2 * G + g] = f * C + free[0]
                break
    x[3 * G:] = inst.plain_offsets.ravel()
    return x


def select(Y: np.ndarray, J: np.ndarray, j0: float, j_budget: float, y_tie: float = 0.0
           ) -> int:
    """The executed point: the largest Y among points with J <= (1 + j_budget) J_0, Y
    within ``y_tie`` of it counting as a tie, ties to the smaller J; the point of
    smallest J when none is within the budget."""
    within = J <= (1.0 + j_budget) * j0 + 1e-12 * max(abs(j0), 1.0)
    if not within.any():
        return int(np.argmin(J))
    idx = np.flatnonzero(within)
    tied = idx[Y[idx] >= Y[idx].max() - y_tie]
    return int(tied[np.argmin(J[tied])])


def front_of(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """Indices of the feasible non-dominated points (all points if none is feasible)."""
    ok = np.flatnonzero(CV <= 0) if np.any(CV <= 0) else np.arange(len(F))
    Fk = np.round(F[ok], 9)  # equal up to rounding is equal: no point dominated by 1e-12
    # pairwise comparisons, one objective at a time (cheaper than reducing a short axis)
    ge = np.ones((len(ok), len(ok)), dtype=bool)
    gt = np.zeros_like(ge)
    for k in range(Fk.shape[1]):
        a, b = Fk[:, None, k], Fk[None, :, k]
        ge &= a >= b
        gt |= a > b
    # one of each distinct point, its first occurrence; then the non-dominated ones
    first = ~np.any(ge & ge.T & _below(len(ok)), axis=1)
    dominated = np.any((ge & gt)[first][:, first], axis=1)
    return ok[first][~dominated]


@functools.cache
def _below(n: int) -> np.ndarray:
    """(n, n) True strictly below the diagonal (``np.tril(..., -1)``'s mask), read-only."""
    mask = np.tri(n, n, -1, dtype=bool)
    mask.flags.writeable = False
    return mask


@functools.cache
def _reference_directions() -> np.ndarray:
    """Step 2's 55 reference points: the Das-Dennis lattice, 3 objectives, 9 divisions."""
    from pymoo.util.ref_dirs import get_reference_directions

    return get_reference_directions("das-dennis", 3, n_partitions=9)


@dataclass
class Decision:
    """What :meth:`JointOptimizer.solve` returns for one step."""

    x: np.ndarray  # the executed vector
    choice: np.ndarray  # per packet: candidate index
    hold: np.ndarray  # per packet: steps held (0 = now)
    code: np.ndarray  # per packet: frame * C + channel of the first hop
    offsets: np.ndarray  # (P, 3)
    Y: float
    J: float
    j0: float
    y0: float
    front: dict  # "Y", "J", "J_track", "J_comm" arrays over the front, "chosen" bool
    non_greedy: bool
    solve_ms: float


class JointOptimizer:
    """NSGA-III (or NSGA-II) over routing, slots, holds and offsets, ask-and-tell,
    warm-started each step. ``free``: which parts of the decision it may change."""

    # the [joint] fields the optimiser reads
    FIELDS = ("max_packets", "generations", "population", "algorithm", "j_budget", "y_tie")

    def __init__(self, config: ScenarioConfig, seed: int, **fields):
        """The optimiser as ``config.joint`` sets it up; ``fields``: any of :attr:`FIELDS`
        in place of its value there (studies and tests)."""
        unknown = sorted(set(fields) - set(self.FIELDS))
        if unknown:
            raise TypeError(f"JointOptimizer: unknown fields {unknown}, expected some of "
                            f"{', '.join(self.FIELDS)}")
        for k, value in ({k: getattr(config.joint, k) for k in self.FIELDS} | fields).items():
            setattr(self, k, value)
        self.seed = seed
        # whether the selection values the front's zero-offset twins (the design; False
        # only for scripts/joint_offsets_worth.py, to see what they change)
        self.value_twins = True
        self.carried: dict[tuple, np.ndarray] = {}
        self.calls = 0
        self._array_nsga3 = None
        v = config.vehicle
        self.bounds = np.array([[-3.0, 3.0], [-6.0, 6.0], [v.a_min_mps2, v.a_max_mps2]])

    def prepare(self) -> None:
        """Import and build what a first solve would (pymoo's algorithm modules and compiled
        functions, the reference directions: about half a second), so that a run pays for
        it at its set-up, not inside its first step's timing. Changes no result."""
        from pymoo.core.problem import Problem  # noqa: F401

        if self.algorithm == "nsga2":
            from pymoo.algorithms.moo.nsga2 import NSGA2  # noqa: F401
        else:
            from dynaroute_sumo.joint.evolve import prepare

            self._nsga3()
            prepare()

    def solve(self, inst: JointInstance, free_routing: bool = True, free_offsets: bool = True,
              fixed: np.ndarray | None = None) -> Decision:
        """The executed decision; variables not free keep their value in ``fixed``
        (default: the greedy point)."""
        from pymoo.core.problem import Problem

        t0 = time.perf_counter()
        self.calls += 1
        G = inst.n_packets
        plain = greedy_point(inst)
        x_fixed = plain.copy() if fixed is None else fixed.astype(float).copy()
        n_cand = _packet_tables(inst)["n_cand"].astype(float)
        xl = np.concatenate([np.zeros(3 * G), inst.bounds[:, :, 0].ravel()])
        xu = np.concatenate([n_cand - 1, np.full(G, inst.hold_steps - 1.0),
                             np.full(G, inst.frames * inst.channels - 1.0),
                             inst.bounds[:, :, 1].ravel()])
        mask = np.zeros(len(xl), bool)
        mask[:3 * G] = free_routing
        mask[3 * G:] = free_offsets
        mask &= xu > xl
        free = np.flatnonzero(mask)
        integer = free < 3 * G

        def full(Xf: np.ndarray) -> np.ndarray:
            X = np.tile(x_fixed, (len(Xf), 1))
            X[:, free] = Xf
            return X

        def objectives(X: np.ndarray, blocks: tuple[int, ...] = ()
                       ) -> tuple[np.ndarray, np.ndarray]:
            ev = evaluate(inst, X, blocks)
            F = np.column_stack([-ev["Y"], ev["J_track"], ev["J_comm"]])
            return F, ev["G"]

        def repair(Xf: np.ndarray) -> np.ndarray:
            Xf[:, integer] = np.rint(Xf[:, integer])
            return Xf

        def evaluate_free(Xf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            F, g = objectives(full(Xf))
            return F, g[:, None]

        # The plain point as far as the free variables go (the fixed ones stay fixed)
        near_plain = x_fixed.copy()
        near_plain[free] = plain[free]
        X = np.stack([x_fixed, near_plain, plain])
        key = (free_routing, free_offsets)
        array_nsga3 = len(free) and self.algorithm != "nsga2"
        if array_nsga3:
            # pymoo's initialisation repairs the sample and evaluates it: in one call with
            # the three points above, as two populations (``evaluate``'s blocks), so that
            # with einsum products each row gets the bits of a call of its own (with blas,
            # not: see ``evaluate``)
            sample = repair(np.array(self._sampling(key, xl, xu, free, x_fixed, plain, 3 * G),
                                     dtype=float))
            F, G_raw = objectives(np.vstack([X, full(sample)]), blocks=(len(X),))
            sample_fg = F[len(X):], G_raw[len(X):, None]
            F, G_raw = F[:len(X)], G_raw[:len(X)]
        else:
            F, G_raw = objectives(X)
        F0 = F[2]  # J_0, the budget's reference: the greedy point
        X, F, CV = X[:2], F[:2], np.maximum(G_raw[:2], 0.0)
        if len(free):
            # pymoo's first generation is the initial population (the carried one):
            # ``generations`` counts the offspring generations after it
            if array_nsga3:  # pymoo's NSGA-III on arrays, bit for bit its ask-and-tell
                problem = Problem(n_var=len(free), n_obj=3, n_ieq_constr=1, xl=xl[free],
                                  xu=xu[free])
                Xp, Fp, Gp = self._nsga3().run(problem, sample, evaluate_free, repair,
                                               self.generations, self.seed + self.calls,
                                               evaluated=sample_fg)
            else:
                Xp, Fp, Gp = self._pymoo_run(
                    self._sampling(key, xl, xu, free, x_fixed, plain, 3 * G), xl[free],
                    xu[free], repair, evaluate_free)
            self.carried[key] = full(Xp)
            X = np.vstack([X, self.carried[key]])
            F = np.vstack([F, Fp])
            CV = np.concatenate([CV, np.maximum(Gp.ravel(), 0.0)])
        Y, J = -F[:, 0], F[:, 1] + F[:, 2]
        front = front_of(np.column_stack([-Y, J]), CV)
        # the front's points with the plain offsets, routing kept (with the routing fixed
        # too, every twin is the near-plain point, already valued)
        twins = (self._twins(X[front], plain, free[free >= 3 * G])
                 if self.value_twins and free_routing else X[:0])
        if len(twins):
            Ft, Gt = objectives(twins)
            X, F = np.vstack([X, twins]), np.vstack([F, Ft])
            CV = np.concatenate([CV, np.maximum(Gt, 0.0)])
            Y, J = -F[:, 0], F[:, 1] + F[:, 2]
            front = front_of(np.column_stack([-Y, J]), CV)
        j0, y0 = float(F0[1] + F0[2]), float(-F0[0])
        candidates = np.union1d(front, [0]) if CV[0] <= 0 else front
        # a Y gain below y_tie of the greedy Y is no gain (offsets move a hop sent within
        # milliseconds by micrometres: such gains are rounding, not transmission)
        best = candidates[select(Y[candidates], J[candidates], j0, self.j_budget,
                                 self.y_tie * max(abs(y0), 1e-9))]
        choice, hold, code, offsets = decode(inst, X[best:best + 1])
        pc, ph, pcode, _ = decode(inst, plain[None])
        non_greedy = bool(np.any(choice != pc) or np.any(hold != ph) or np.any(code != pcode))
        record_front = {"Y": Y[front], "J": J[front], "J_track": F[front, 1],
                        "J_comm": F[front, 2], "chosen": front == best}
        return Decision(X[best], choice[0], hold[0], code[0], offsets[0], float(Y[best]),
                        float(J[best]), j0, y0, record_front, non_greedy,
                        1e3 * (time.perf_counter() - t0))

    @staticmethod
    def _twins(X: np.ndarray, plain: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """The distinct rows of X whose free offsets (columns ``offsets``) are not the plain
        ones, with them set to the plain ones: so the selection can see where a point's
        routing, holds and slots carry it and its offsets only ride along (one generation
        seldom evaluates that twin)."""
        twins = X[np.any(X[:, offsets] != plain[offsets], axis=1)]
        twins[:, offsets] = plain[offsets]  # (a copy: boolean indexing copies)
        return np.unique(twins, axis=0) if len(twins) > 1 else twins

    def _pymoo_run(self, sampling, xl, xu, repair, evaluate_free
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """pymoo's NSGA-II through ask-and-tell: the final population's X, F and G."""
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem
        from pymoo.core.repair import Repair

        class _Problem(Problem):
            def __init__(self):
                super().__init__(n_var=len(xl), n_obj=3, n_ieq_constr=1, xl=xl, xu=xu)

            def _evaluate(self, Xf, out, *args, **kwargs):
                out["F"], out["G"] = evaluate_free(Xf)

        class _Round(Repair):
            def _do(self, problem, Xf, **kwargs):
                return repair(Xf)

        algorithm = NSGA2(pop_size=self.population, sampling=sampling, repair=_Round(),
                          eliminate_duplicates=False)
        problem = _Problem()
        algorithm.setup(problem, termination=("n_gen", self.generations + 1),
                        seed=self.seed + self.calls, verbose=False)
        while algorithm.has_next():
            pop = algorithm.ask()
            algorithm.evaluator.eval(problem, pop)
            algorithm.tell(infills=pop)
        return algorithm.pop.get("X"), algorithm.pop.get("F"), algorithm.pop.get("G")

    def _nsga3(self):
        """The NSGA-III of Step 2: the 55 reference points, population at least 55."""
        from dynaroute_sumo.joint.evolve import ArrayNSGA3

        if self._array_nsga3 is None:
            ref = _reference_directions()
            self._array_nsga3 = ArrayNSGA3(ref, max(self.population, len(ref)))
        return self._array_nsga3

    def _sampling(self, key, xl, xu, free, x_fixed, plain, n_routing: int) -> np.ndarray:
        """Last step's population (offsets clipped to this step's bounds, routing redrawn
        where the packets changed) where its size still fits, else a random one; always
        with the greedy point and the fixed point."""
        size = (max(self.population, 55) if self.algorithm == "nsga3" else self.population)
        rng = np.random.default_rng([self.seed, self.calls])
        X = xl + rng.random((size, len(xl))) * (xu - xl)
        carried = self.carried.get(key)
        if carried is not None and carried.shape == X.shape:
            X = np.clip(carried, xl, xu)
        else:  # a quarter of the first population holds p* at a bound, v* = a* = 0
            lo, hi = xl[n_routing:].reshape(-1, 3), xu[n_routing:].reshape(-1, 3)
            rows = X[2:2 + size // 4, n_routing:].reshape(-1, len(lo), 3)
            rows[:, :, 0] = np.where(rng.random(rows.shape[:2]) < 0.5, lo[:, 0], hi[:, 0])
            rows[:, :, 1:] = np.clip(0.0, lo[:, 1:], hi[:, 1:])
            X[2:2 + size // 4, n_routing:] = rows.reshape(len(rows), -1)
        X[0], X[1] = plain, x_fixed
        return X[:, free]
