"""The array-level NSGA-III (joint/evolve.py) against pymoo's NSGA3 through ask-and-tell:
the same final population to the bit, on problems with ties, infeasible points and
integer variables."""

import numpy as np
import pytest
from pymoo.algorithms.moo.nsga3 import NSGA3
from pymoo.core.problem import Problem
from pymoo.core.repair import Repair
from pymoo.util.ref_dirs import get_reference_directions

from dynaroute_sumo.joint.evolve import ArrayNSGA3

REF = get_reference_directions("das-dennis", 3, n_partitions=9)


def _objectives(X: np.ndarray, infeasible_share: float) -> tuple[np.ndarray, np.ndarray]:
    """Three objectives with many ties (the first two variables are integers and
    decide the first objective alone) and one inequality constraint."""
    f1 = -(X[:, 0] + 2.0 * X[:, 1])
    f2 = np.sum((X[:, 2:] - 0.3) ** 2, axis=1)
    f3 = np.abs(X[:, 2]) + 0.1 * X[:, 0]
    g = X[:, -1] - (1.0 - 2.0 * infeasible_share)  # x_last in [-1, 1]
    return np.column_stack([f1, f2, f3]), g


def _pymoo(xl, xu, X0, integer, generations, seed, pop_size, share, **options):
    class _Problem(Problem):
        def __init__(self):
            super().__init__(n_var=len(xl), n_obj=3, n_ieq_constr=1, xl=xl, xu=xu)

        def _evaluate(self, X, out, *args, **kwargs):
            out["F"], g = _objectives(X, share)
            out["G"] = g[:, None]

    class _Round(Repair):
        def _do(self, problem, X, **kwargs):
            X[:, integer] = np.rint(X[:, integer])
            return X

    algorithm = NSGA3(ref_dirs=REF, pop_size=pop_size, sampling=X0, repair=_Round(),
                      eliminate_duplicates=False, **options)
    algorithm.setup(_Problem(), termination=("n_gen", generations + 1), seed=seed,
                    verbose=False)
    while algorithm.has_next():
        pop = algorithm.ask()
        algorithm.evaluator.eval(algorithm.problem, pop)
        algorithm.tell(infills=pop)
    return algorithm.pop.get("X"), algorithm.pop.get("F"), algorithm.pop.get("G"), \
        algorithm.problem


@pytest.mark.parametrize("seed", [0, 1, 7, 12345])
@pytest.mark.parametrize("generations,pop_size,share,cross", [
    (1, 56, 0.2, 1.0), (3, 56, 0.0, 1.0), (2, 57, 0.5, 1.0), (1, 56, 1.0, 1.0),
    (2, 56, 0.2, 0.5)])  # the last: matings without crossover pass their parents on
def test_the_array_loop_is_pymoos_nsga3_to_the_bit(seed, generations, pop_size, share,
                                                   cross):
    from pymoo.operators.crossover.sbx import SBX

    rng = np.random.default_rng(seed + 100)
    n_var = 7
    xl = np.array([0.0, 0.0, -1.0, -1.0, -2.0, -0.5, -1.0])
    xu = np.array([2.0, 3.0, 1.0, 1.0, 2.0, 0.5, 1.0])
    integer = np.arange(n_var) < 2
    X0 = xl + rng.random((pop_size, n_var)) * (xu - xl)
    X0[:5] = X0[0]  # duplicates: equal objectives, equal distances to the niches
    # feasible (an infeasible tie is decided by an unseeded generator in pymoo)
    X0[:5, -1] = -1.0
    want_X, want_F, want_G, problem = _pymoo(xl, xu, X0, integer, generations, seed,
                                             pop_size, share,
                                             crossover=SBX(eta=30, prob=cross))

    def repair(X):
        X[:, integer] = np.rint(X[:, integer])
        return X

    def evaluate(X):
        F, g = _objectives(X, share)
        return F, g[:, None]

    algorithm = ArrayNSGA3(REF, pop_size)
    algorithm.crossover = SBX(eta=30, prob=cross)
    X, F, G = algorithm.run(problem, X0, evaluate, repair, generations, seed)
    assert X.tobytes() == want_X.tobytes()
    assert F.tobytes() == want_F.tobytes()
    assert G.tobytes() == want_G.tobytes()
    # the loop evolved something: offspring entered the population
    assert not np.array_equal(np.sort(X, axis=0), np.sort(repair(X0.copy()), axis=0))


@pytest.mark.parametrize("seed", [0, 7])
@pytest.mark.parametrize("generations,share", [(1, 0.2), (3, 0.5)])
def test_a_population_the_caller_evaluated_gives_pymoos_nsga3_to_the_bit(seed, generations,
                                                                        share):
    """``run(evaluated=(F, G))``, the joint solve's path: X0 repaired and evaluated by the
    caller, not by ``run``; the result is still pymoo's, which repairs and evaluates the
    sample itself."""
    rng = np.random.default_rng(seed + 200)
    xl = np.array([0.0, 0.0, -1.0, -1.0, -2.0, -1.0])
    xu = np.array([2.0, 3.0, 1.0, 1.0, 2.0, 1.0])
    integer = np.arange(len(xl)) < 2
    X0 = xl + rng.random((56, len(xl))) * (xu - xl)
    want_X, want_F, want_G, problem = _pymoo(xl, xu, X0.copy(), integer, generations, seed,
                                             56, share)
    evaluated = []

    def repair(X):
        X[:, integer] = np.rint(X[:, integer])
        return X

    def evaluate(X):
        evaluated.append(len(X))
        F, g = _objectives(X, share)
        return F, g[:, None]

    X0 = repair(X0)
    F0, G0 = _objectives(X0, share)
    X, F, G = ArrayNSGA3(REF, 56).run(problem, X0, evaluate, repair, generations, seed,
                                      evaluated=(F0, G0[:, None]))
    assert evaluated == [56] * generations  # the offspring only
    assert X.tobytes() == want_X.tobytes()
    assert F.tobytes() == want_F.tobytes()
    assert G.tobytes() == want_G.tobytes()


@pytest.mark.parametrize("seed", range(6))
def test_the_tournament_on_arrays_draws_as_pymoos_comparator(seed):
    from types import SimpleNamespace

    from pymoo.algorithms.moo.nsga3 import comp_by_cv_then_random

    from dynaroute_sumo.joint.evolve import cv_then_random

    rng = np.random.default_rng(seed)
    n = 57
    # feasible, infeasible with ties in the violation, and a NaN
    cv = np.where(rng.random(n) < 0.5, 0.0, rng.random(n) + 0.5)
    cv[:4] = 0.0  # ties between feasible points
    P = rng.integers(0, n, (200, 2))
    pop = [SimpleNamespace(CV=cv[i:i + 1]) for i in range(n)]
    a, b = np.random.default_rng(seed + 50), np.random.default_rng(seed + 50)
    want = comp_by_cv_then_random(pop, P, random_state=a)
    got = cv_then_random(cv, P, random_state=b)
    assert np.array_equal(got, want) and got.shape == want.shape
    assert a.random() == b.random()  # the generators end in the same state


def test_an_infeasible_tie_goes_to_the_first_without_a_draw():
    # pymoo would draw this coin from an unseeded generator; here it is reproducible
    from dynaroute_sumo.joint.evolve import cv_then_random

    cv = np.array([0.0, 2.0, 2.0, 1.0])
    P = np.array([[1, 2], [2, 1], [1, 3], [0, 1]])
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    assert cv_then_random(cv, P, random_state=a)[:, 0].tolist() == [1, 2, 3, 0]
    assert a.random() == b.random()  # no feasible pair: nothing drawn


@pytest.mark.parametrize("seed", range(6))
def test_array_survival_is_pymoos_reference_direction_survival(seed):
    """ArraySurvival.select against ReferenceDirectionSurvival._do over five consecutive
    calls (its normalisation carries over): same survivors in the same order, the
    generator left in the same state; populations with many fronts, duplicated points
    and points on a grid (ties in the niches' distances)."""
    from pymoo.algorithms.moo.nsga3 import ReferenceDirectionSurvival
    from pymoo.core.population import Population

    from dynaroute_sumo.joint.evolve import ArraySurvival

    draw = np.random.default_rng(seed)
    ours, theirs = ArraySurvival(REF), ReferenceDirectionSurvival(REF)
    rng_a, rng_b = np.random.default_rng(seed + 100), np.random.default_rng(seed + 100)
    for call in range(5):
        n = int(draw.integers(20, 120))
        F = draw.random((n, 3)) * [1.0, 10.0, 0.1]
        if call % 2:
            F = np.round(F * 4) / 4  # a grid: duplicates and equal distances
        F[: n // 5] = F[n // 5: 2 * (n // 5)]  # duplicated rows
        n_survive = int(draw.integers(5, n + 10))
        got = ours.select(F, n_survive, rng_a)
        pop = Population.new(X=np.arange(n)[:, None].astype(float), F=F)
        want = theirs._do(None, pop, n_survive=n_survive, random_state=rng_b)
        assert np.array_equal(got, want.get("X")[:, 0].astype(int))
        assert rng_a.bit_generator.state == rng_b.bit_generator.state


@pytest.mark.parametrize("seed", range(4))
def test_niching_draws_and_chooses_as_pymoos(seed):
    """evolve.niching against pymoo's nsga3.niching: the same survivors in the same order,
    the same niche counts after, the generator in the same state; niches with none, one
    and many members, counts already above zero, distances with ties."""
    from pymoo.algorithms.moo.nsga3 import niching as pymoo_niching

    from dynaroute_sumo.joint.evolve import niching

    draw = np.random.default_rng(seed)
    for case in range(200):
        n = int(draw.integers(1, 90))
        niche = draw.integers(0, int(draw.integers(1, 56)), n)
        dist = draw.random(n) if case % 3 else np.round(draw.random(n), 1)
        count = draw.integers(0, 3, 55) * (draw.random(55) < 0.5)
        n_remaining = int(draw.integers(1, n + 1))
        rng_a, rng_b = np.random.default_rng(case), np.random.default_rng(case)
        ours, theirs = count.copy(), count.copy()
        got = niching(n_remaining, ours, niche, dist, rng_a)
        want = pymoo_niching(np.arange(n), n_remaining, theirs, niche, dist, random_state=rng_b)
        assert got == want
        assert np.array_equal(ours, theirs)
        assert rng_a.bit_generator.state == rng_b.bit_generator.state
