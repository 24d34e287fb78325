"""pymoo's NSGA-III run on arrays: the joint optimiser's ask-and-tell loop without
pymoo's per-individual objects.

pymoo keeps a population as an array of ``Individual`` objects and reads and writes
every attribute of every individual one by one (``Population.get``/``set``, the
evaluator's bookkeeping, the survival's feasibility split); for the joint scheme's
population of 56 that bookkeeping costs several times the evaluation itself. Here the
population is four arrays (X, F, G, CV) and each step of pymoo's ``NSGA3`` calls the
same pymoo operator it would call, on those arrays, with the same random generator,
so the draws come in the same order and the result is pymoo's to the bit:

- mating: ``TournamentSelection`` with NSGA-III's ``comp_by_cv_then_random`` (as
  :func:`cv_then_random` on arrays, the same draws), then
  the crossover's and the mutation's own array functions (``SBX._do``, ``PM._do``),
  wrapped as ``Crossover.do`` and ``Mutation.do`` wrap them; the repair after each;
- survival: ``ReferenceDirectionSurvival._do``'s steps on the objective array
  (:class:`ArraySurvival`: non-dominated sorting, the hyperplane normalisation it
  keeps across generations, niching, each by the pymoo function ``_do`` calls, the
  niching as :func:`niching`, pymoo's with the same draws); the feasibility split
  around it is ``Survival.do``'s.

``tests/joint/test_evolve.py`` checks the result against pymoo's ``NSGA3`` through
ask-and-tell, bit for bit, on constructed problems with ties, infeasible points and
integer variables (pymoo is pinned in pyproject.toml: a new pymoo may order its
draws differently, which that test would show).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np


def cv_then_random(cv: np.ndarray, P: np.ndarray, random_state=None) -> np.ndarray:
    """NSGA-III's binary tournament (pymoo's ``comp_by_cv_then_random``) on arrays: per
    pair (a, b) of P, a fair coin decides between two feasible points, else the smaller
    violation ``cv`` wins. pymoo draws the coin as ``random_state.choice([a, b])`` pair
    by pair, one ``integers(0, 2)`` each, so one vector of them over the feasible pairs,
    in pair order, is the same stream (``tests/joint/test_evolve.py`` checks it).

    Two infeasible points of equal violation: pymoo's ``compare`` draws that coin from a
    fresh, unseeded generator (it is not handed the algorithm's), so a run that meets
    such a tie is not reproducible there; here the first of the pair wins, without a
    draw, and everything else is as pymoo draws it."""
    a, b = P[:, 0], P[:, 1]
    ca, cb = cv[a], cv[b]
    feasible = ~((ca > 0.0) | (cb > 0.0))
    S = np.where(ca > cb, b, a)  # the smaller violation; ties (and NaN) to the first
    coin = random_state.integers(0, 2, size=int(feasible.sum()))
    S[feasible] = np.where(coin == 0, a[feasible], b[feasible])
    return S[:, None].astype(int)


class ArraySurvival:
    """pymoo's ``ReferenceDirectionSurvival._do`` on an objective array: the same steps
    with the same pymoo pieces (moocore's ``pareto_rank`` as pymoo's
    ``NonDominatedSorting`` calls it, ``HyperplaneNormalization``, which keeps its
    extreme points across the calls of one run, the compiled perpendicular distance,
    ``calc_niche_count`` and ``niching`` with the generator), without its population
    objects and without the ``opt`` it records (no draw, nothing here reads it)."""

    def __init__(self, ref_dirs: np.ndarray):
        from pymoo.algorithms.moo.nsga3 import HyperplaneNormalization

        self.ref_dirs = ref_dirs
        self.norm = HyperplaneNormalization(ref_dirs.shape[1])
        self.distance = _perpendicular_distance()

    def select(self, F: np.ndarray, n_survive: int, random_state) -> np.ndarray:
        """Indices into F (n, M) of the survivors, in the order pymoo's ``_do`` returns
        them."""
        from moocore import pareto_rank
        from pymoo.algorithms.moo.nsga3 import calc_niche_count

        ranks = pareto_rank(F.astype(float))
        fronts, n_ranked = [], 0
        for r in range(ranks.max() + 1):  # NonDominatedSorting.do's n_stop_if_ranked
            fronts.append(np.where(ranks == r)[0])
            n_ranked += len(fronts[-1])
            if n_ranked >= n_survive:
                break
        self.norm.update(F, nds=fronts[0])
        ideal, nadir = self.norm.ideal_point, self.norm.nadir_point
        order = np.concatenate(fronts)
        if len(order) <= n_survive:  # all survive (the niches below decide nothing)
            return order
        F = F[order]
        # associate_to_niches
        utopian = ideal - 0.0
        denom = nadir - utopian
        denom[denom == 0] = 1e-12
        dist = self.distance((F - utopian) / denom, self.ref_dirs)
        niche = np.argmin(dist, axis=1)
        to_niche = dist[np.arange(F.shape[0]), niche]
        start = len(order) - len(fronts[-1])  # the splitting front, in the new order
        last = np.arange(start, len(order))
        if len(fronts) == 1:
            until, n_remaining = np.array([], dtype=int), n_survive
            count = np.zeros(len(self.ref_dirs), dtype=int)
        else:
            until, n_remaining = np.arange(start), n_survive - start
            count = calc_niche_count(len(self.ref_dirs), niche[until])
        chosen = niching(n_remaining, count, niche[last], to_niche[last], random_state)
        return order[np.concatenate((until, last[chosen].tolist())).astype(int)]


def niching(n_remaining: int, niche_count: np.ndarray, niche: np.ndarray, dist: np.ndarray,
            random_state) -> list[int]:
    """pymoo's ``nsga3.niching`` for the individuals 0 .. len(niche) - 1: the positions of
    the ``n_remaining`` chosen, in pymoo's order, ``niche_count`` updated in place. The
    same draws in the same order (a permutation of the least crowded niches still
    holding someone, then per niche a shuffle of its members in increasing order), so
    the same survivors; each niche's members are kept in a list instead of searched for
    with ``np.where`` at every pick, and a niche's last member needs no shuffle (one
    element: no draw)."""
    members: dict[int, list[int]] = {}
    for i, k in enumerate(niche.tolist()):
        members.setdefault(k, []).append(i)
    survivors: list[int] = []
    while len(survivors) < n_remaining:
        present = np.array(sorted(members), dtype=niche.dtype)  # np.unique(niche[mask])
        counts = niche_count[present]
        least = present[np.where(counts == counts.min())[0]]
        least = least[random_state.permutation(len(least))[:n_remaining - len(survivors)]]
        for k in least.tolist():
            ind = members[k]
            if len(ind) > 1:
                ind = np.array(ind, dtype=np.intp)
                random_state.shuffle(ind)  # pymoo's tie break
                pick = int(ind[np.argmin(dist[ind])] if niche_count[k] == 0 else ind[0])
            else:
                pick = ind[0]
            members[k].remove(pick)
            if not members[k]:
                del members[k]
            survivors.append(pick)
            niche_count[k] += 1
    return survivors


@cache
def _perpendicular_distance():
    """pymoo's compiled ``calc_perpendicular_distance``, looked up once per process
    (``load_function`` rebuilds pymoo's whole function table, ~2 ms, at every call)."""
    from pymoo.functions import load_function

    return load_function("calc_perpendicular_distance")


def prepare() -> None:
    """Import what :class:`ArraySurvival` and :class:`ArrayNSGA3` import at their first
    call, and look up the compiled distance (``JointOptimizer.prepare``)."""
    from moocore import pareto_rank  # noqa: F401
    from pymoo.algorithms.moo.nsga3 import calc_niche_count  # noqa: F401
    from pymoo.core.variable import get  # noqa: F401

    _perpendicular_distance()


def _cv(G: np.ndarray) -> np.ndarray:
    """pymoo's constraint violation of one inequality constraint per row
    (``calc_cv`` with the default config: max(0, g - 0) summed, plus the empty equality
    part's 0)."""
    return np.maximum(0.0, G[:, 0] - 0.0) + 0.0


class ArrayNSGA3:
    """One solve: ``run`` evolves an initial population for ``generations`` offspring
    generations as ``pymoo.algorithms.moo.nsga3.NSGA3(ref_dirs, pop_size, sampling=X0,
    repair=..., eliminate_duplicates=False)`` with ``setup(problem, seed=seed)`` and
    ask-and-tell would, and returns the final population's X, F and G in pymoo's order.
    ``evaluated``: (F, G) of X0 when the caller has repaired and evaluated it already.

    ``problem``: a pymoo ``Problem`` (its bounds and variable count are what the
    operators read); ``evaluate(X) -> (F, G)`` evaluates a population; ``repair(X)``
    returns the repaired array (in place is fine).
    """

    def __init__(self, ref_dirs: np.ndarray, pop_size: int):
        from pymoo.algorithms.moo.nsga3 import NSGA3
        from pymoo.operators.selection.tournament import TournamentSelection

        self.ref_dirs, self.pop_size = ref_dirs, pop_size
        template = NSGA3(ref_dirs=ref_dirs, pop_size=pop_size)
        # NSGA-III's tournament, its comparator on arrays (the population is its CV)
        self.selection = TournamentSelection(func_comp=cv_then_random,
                                             pressure=template.mating.selection.pressure)
        self.crossover = template.mating.crossover
        self.mutation = template.mating.mutation
        self.n_offsprings = template.n_offsprings
        self.n_max_iterations = template.mating.n_max_iterations

    def run(self, problem, X0: np.ndarray, evaluate, repair, generations: int, seed: int,
            evaluated: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        random_state = np.random.default_rng(seed)
        survival = ArraySurvival(self.ref_dirs)  # its normalisation persists
        if evaluated is None:
            X = repair(np.array(X0, dtype=float))
            F, G = evaluate(X)
        else:  # X0 repaired and evaluated by the caller
            X, (F, G) = X0, evaluated
        pop = self._survive(survival, X, F, G, len(X), random_state)
        for _ in range(generations):
            Xo = self._mate(problem, pop[0], _cv(pop[2]), repair, random_state)
            Fo, Go = evaluate(Xo)
            merged = tuple(np.concatenate([a, b]) for a, b in zip(pop, (Xo, Fo, Go),
                                                                  strict=True))
            pop = self._survive(survival, *merged, self.pop_size, random_state)
        return pop

    @staticmethod
    def _survive(survival, X, F, G, n_survive: int, random_state):
        """``Survival.do`` with NSGA-III's ``_do``: the feasible points by reference-
        direction survival, filled up with the infeasible ones by increasing violation."""
        n_survive = min(n_survive, len(X))
        cv = _cv(G)
        feasible = np.where(cv <= 0.0)[0]
        infeasible = np.where(~(cv <= 0.0))[0]
        infeasible = infeasible[np.argsort(cv[infeasible])]
        if len(feasible):
            kept = feasible[survival.select(F[feasible], min(len(feasible), n_survive),
                                            random_state)]
        else:
            kept = np.zeros(0, dtype=int)
        keep = np.concatenate([kept, infeasible[:n_survive - len(kept)]]).astype(int)
        return X[keep], F[keep], G[keep]

    def _mate(self, problem, X: np.ndarray, cv: np.ndarray, repair, random_state
              ) -> np.ndarray:
        """``Mating.do``: tournament, crossover, mutation and repair until
        ``n_offsprings`` offspring exist (no duplicate elimination)."""
        from pymoo.core.variable import get

        out, n_off = [], 0
        for _ in range(self.n_max_iterations):
            n_remaining = self.n_offsprings - n_off
            n_matings = math.ceil(n_remaining / self.crossover.n_offsprings)
            parents = self.selection._do(problem, cv, n_matings,
                                         n_parents=self.crossover.n_parents,
                                         random_state=random_state)
            Xp = self._crossover(problem, np.swapaxes(X[parents], 0, 1), random_state)
            Xm = self.mutation._do(problem, Xp, random_state=random_state)
            mut = random_state.random(size=len(Xp)) <= get(self.mutation.prob,
                                                            size=len(Xp))
            Xp[mut] = Xm[mut]
            Xp = repair(Xp)[:n_remaining]
            out.append(Xp)
            n_off += len(Xp)
            if n_off >= self.n_offsprings:
                break
        return np.concatenate(out)

    def _crossover(self, problem, X: np.ndarray, random_state) -> np.ndarray:
        """``Crossover.do`` on the parents' variables X (n_parents, n_matings, n_var)."""
        from pymoo.core.variable import get

        c = self.crossover
        n_matings = X.shape[1]
        Xp = np.empty((c.n_offsprings, n_matings, X.shape[2]), dtype=X.dtype)
        cross = random_state.random(n_matings) < get(c.prob, size=n_matings)
        if np.any(cross):
            Q = c._do(problem, X, random_state=random_state)
            Xp[:, cross] = Q[:, cross]
        # a mating without crossover passes its parents on (SBX: two parents, two
        # offspring; other counts would draw which parents, as pymoo does)
        assert c.n_offsprings == c.n_parents
        Xp[:, ~cross] = X[:, ~cross]
        return Xp.reshape(-1, X.shape[-1])
