"""pymoo's NSGA-III run on arrays: the joint optimiser's ask-and-tell loop without
pymoo's per-individual objects.

pymoo keeps a population as an array of ``Individual`` objects and reads and writes
every attribute of every individual one by one (``Population.get``/``set``, the
evaluator's bookkeeping, the survival's feasibility split); for the joint scheme's
population of 56 that bookkeeping costs several times the evaluation itself. Here the
population is four arrays (X, F, G, CV) and each step of pymoo's ``NSGA3`` calls the
same pymoo operator it would call, on those arrays, with the same random generator,
so the draws come in the same order and the result is pymoo's to the bit:

- mating: ``TournamentSelection`` with NSGA-III's ``comp_by_cv_then_random``, then
  the crossover's and the mutation's own array functions (``SBX._do``, ``PM._do``),
  wrapped as ``Crossover.do`` and ``Mutation.do`` wrap them; the repair after each;
- survival: ``ReferenceDirectionSurvival._do`` itself (non-dominated sorting, the
  hyperplane normalisation it keeps across generations, niching), on a population
  that holds only indices and objectives (:class:`_Rows`); the feasibility split
  around it is ``Survival.do``'s.

``tests/joint/test_evolve.py`` checks the result against pymoo's ``NSGA3`` through
ask-and-tell, bit for bit, on constructed problems with ties, infeasible points and
integer variables (pymoo is pinned in pyproject.toml: a new pymoo may order its
draws differently, which that test would show).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


class _Rows:
    """The part of a pymoo ``Population`` that ``ReferenceDirectionSurvival._do`` uses:
    indexing, length, ``get("F")`` and ``set`` (whose attributes nothing here reads)."""

    def __init__(self, index: np.ndarray, F: np.ndarray):
        self.index, self.F = index, F

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, item) -> _Rows:
        item = np.asarray(item, dtype=int)
        return _Rows(self.index[item], self.F[item])

    def get(self, key: str) -> np.ndarray:
        assert key == "F", key
        return self.F

    def set(self, *args) -> _Rows:
        return self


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

        self.ref_dirs, self.pop_size = ref_dirs, pop_size
        template = NSGA3(ref_dirs=ref_dirs, pop_size=pop_size)
        self.selection = template.mating.selection
        self.crossover = template.mating.crossover
        self.mutation = template.mating.mutation
        self.n_offsprings = template.n_offsprings
        self.n_max_iterations = template.mating.n_max_iterations

    def run(self, problem, X0: np.ndarray, evaluate, repair, generations: int, seed: int,
            evaluated: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from pymoo.algorithms.moo.nsga3 import ReferenceDirectionSurvival

        random_state = np.random.default_rng(seed)
        survival = ReferenceDirectionSurvival(self.ref_dirs)  # its normalisation persists
        if evaluated is None:
            X = repair(np.array(X0, dtype=float))
            F, G = evaluate(X)
        else:  # X0 repaired and evaluated by the caller
            X, (F, G) = X0, evaluated
        pop = self._survive(problem, survival, X, F, G, len(X), random_state)
        for _ in range(generations):
            Xo = self._mate(problem, pop[0], _cv(pop[2]), repair, random_state)
            Fo, Go = evaluate(Xo)
            merged = tuple(np.concatenate([a, b]) for a, b in zip(pop, (Xo, Fo, Go),
                                                                  strict=True))
            pop = self._survive(problem, survival, *merged, self.pop_size, random_state)
        return pop

    @staticmethod
    def _survive(problem, survival, X, F, G, n_survive: int, random_state):
        """``Survival.do`` with NSGA-III's ``_do``: the feasible points by reference-
        direction survival, filled up with the infeasible ones by increasing violation."""
        n_survive = min(n_survive, len(X))
        cv = _cv(G)
        feasible = np.where(cv <= 0.0)[0]
        infeasible = np.where(~(cv <= 0.0))[0]
        infeasible = infeasible[np.argsort(cv[infeasible])]
        if len(feasible):
            kept = survival._do(problem, _Rows(feasible, F[feasible]),
                                n_survive=min(len(feasible), n_survive),
                                random_state=random_state).index
        else:
            kept = np.zeros(0, dtype=int)
        keep = np.concatenate([kept, infeasible[:n_survive - len(kept)]]).astype(int)
        return X[keep], F[keep], G[keep]

    def _mate(self, problem, X: np.ndarray, cv: np.ndarray, repair, random_state
              ) -> np.ndarray:
        """``Mating.do``: tournament, crossover, mutation and repair until
        ``n_offsprings`` offspring exist (no duplicate elimination)."""
        from pymoo.core.variable import get

        # the comparator reads pop[i].CV: pymoo's CV of an individual is a (1,) array
        pop = [SimpleNamespace(CV=cv[i:i + 1]) for i in range(len(X))]
        out, n_off = [], 0
        for _ in range(self.n_max_iterations):
            n_remaining = self.n_offsprings - n_off
            n_matings = math.ceil(n_remaining / self.crossover.n_offsprings)
            parents = self.selection._do(problem, pop, n_matings,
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
        for k in np.flatnonzero(~cross):
            if c.n_offsprings < c.n_parents:
                s = random_state.choice(np.arange(c.n_parents), size=c.n_offsprings,
                                        replace=False)
            elif c.n_offsprings == c.n_parents:
                s = np.arange(c.n_parents)
            else:
                s = []
                while len(s) < c.n_offsprings:
                    s.extend(random_state.permutation(c.n_parents))
                s = s[:c.n_offsprings]
            Xp[:, k] = np.copy(X[s, k])
        return Xp.reshape(-1, X.shape[-1])
