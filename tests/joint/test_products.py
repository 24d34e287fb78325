"""``joint.products``: the follower model by einsum (default) or by BLAS matmul."""

from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.config import ConfigError, load_scenario
from dynaroute_sumo.joint.optimizer import (
    FollowerCost,
    JointInstance,
    _stacked,
    evaluate,
    follower_response,
    offsets_shift,
)
from dynaroute_sumo.vehicles.dynamics import longitudinal_model, prediction_matrices

T = 20
SCENARIO = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "straight_road"


def _instance(products: str, per_platoon: int = 2) -> JointInstance:
    """Two platoons: a leader and ``per_platoon`` followers each; the followers a little
    off their targets, each differently, so that every follower's QP pieces differ."""
    phi, gamma = prediction_matrices(*longitudinal_model(0.1, 0.5), T)
    gp, gv = gamma[:, 0, :], gamma[:, 1, :]
    rng = np.random.default_rng(3)
    followers = []
    size = per_platoon + 1
    pairs = [(p * size + i, p * size + i - 1) for p in range(2) for i in range(1, size)]
    for k, (node, pred) in enumerate(pairs):
        wp, wv = 20.5 + k, 10.5 - k / per_platoon
        H = 2.0 * (np.eye(T) + wp * gp.T @ gp + wv * gv.T @ gv)
        followers.append(FollowerCost(H, np.linalg.inv(H), rng.normal(0, 0.3, T),
                                      rng.normal(0, 0.2, T), wp, wv, gp, gv,
                                      k // per_platoon, node, pred))
    pos = np.column_stack([100.0 - 10.0 * np.arange(2 * size) - 10.0 * (np.arange(2 * size)
                                                                         >= size),
                           np.zeros(2 * size)])
    return JointInstance(packets=[], position=pos,
                         velocity=np.tile([20.0, 0.0], (2 * size, 1)),
                         followers=followers, n_platoons=2,
                         horizon_t=0.1 * np.arange(1, T + 1), spacing=10.0, safe_gap=3.2,
                         bounds=np.tile([[-3.0, 3.0], [-6.0, 6.0], [-2.5, 2.5]], (2, 1, 1)),
                         success=lambda d, n, v2i: np.ones_like(d),
                         beacon_success=lambda d, n: 0.9 ** np.asarray(n) * np.ones_like(d),
                         products=products)


def _offsets(n=9):
    rng = np.random.default_rng(5)
    return rng.uniform([-3.0, -6.0, -2.5], [3.0, 6.0, 2.5], size=(n, 2, 3))


@pytest.mark.parametrize("per_platoon", [2, 5])  # 10 followers: J's sum over them is pairwise
def test_one_gamma_for_all_followers_keeps_the_general_products_bits(per_platoon,
                                                                     monkeypatch):
    """The controller's Gamma_p, Gamma_v are every follower's: the products take the
    (T, n F) layout, which must give the bits of the per-follower einsums, the einsums'
    memory layout included (J sums over the followers by it)."""
    import dynaroute_sumo.joint.optimizer as optimizer

    fast_calls = []
    by_shared = optimizer._by_shared
    monkeypatch.setattr(optimizer, "_by_shared", lambda *a: fast_calls.append(1)
                        or by_shared(*a))
    offsets = _offsets(40)
    fast, general = _instance("einsum", per_platoon), _instance("einsum", per_platoon)
    assert _stacked(fast)["shared"]
    _stacked(general)["shared"] = False  # the per-follower einsums
    j_f, moved_f = follower_response(fast, offsets)
    assert fast_calls  # the fast path
    j_g, moved_g = follower_response(general, offsets)
    assert np.ptp(j_f) > 1.0
    assert j_f.tobytes() == j_g.tobytes() and moved_f.tobytes() == moved_g.tobytes()
    other = _instance("einsum")
    other.followers[2].gp = other.followers[2].gp * (1.0 + 1e-9)
    assert not _stacked(other)["shared"]


def test_blas_products_give_the_einsum_model_up_to_rounding():
    offsets = _offsets()
    j_e, moved_e = follower_response(_instance("einsum"), offsets)
    j_b, moved_b = follower_response(_instance("blas"), offsets)
    assert np.ptp(j_e) > 1.0  # the offsets matter, so agreement is not trivial
    # blas is another product, not einsum's: its bits differ ...
    assert not np.array_equal(j_b, j_e) and not np.array_equal(moved_b, moved_e)
    # ... while it is the same model
    assert j_b == pytest.approx(j_e, rel=1e-12)
    assert np.abs(moved_b - moved_e).max() < 1e-12 * np.abs(moved_e).max()
    assert np.all(moved_b[:, :, 0] == 0.0)
    # and the whole objective vector
    X = offsets.reshape(len(offsets), -1)  # no packets: the offsets are the whole vector
    ev_e, ev_b = evaluate(_instance("einsum"), X), evaluate(_instance("blas"), X)
    assert not np.array_equal(ev_b["J_track"], ev_e["J_track"])
    assert ev_b["J_track"] == pytest.approx(ev_e["J_track"], rel=1e-12)
    assert ev_b["J_comm"] == pytest.approx(ev_e["J_comm"], rel=1e-12)


def test_blas_products_are_the_qp_by_hand():
    """One follower's J_track by direct products, follower by follower."""
    inst, offsets = _instance("blas"), _offsets(3)
    dp, dv = offsets_shift(offsets, inst.horizon_t)
    total = np.zeros(len(offsets))
    for f in inst.followers:
        rp, rv = f.r_p - dp[:, f.platoon], f.r_v - dv[:, f.platoon]
        g = 2.0 * (f.wp * rp @ f.gp + f.wv * rv @ f.gv)
        U = -g @ f.h_inv
        total += f.wp * np.sum((f.r_p + U @ f.gp.T) ** 2, axis=1) \
            + f.wv * np.sum((f.r_v + U @ f.gv.T) ** 2, axis=1) + np.sum(U * U, axis=1)
    assert follower_response(inst, offsets)[0] == pytest.approx(total, rel=1e-9)


def test_products_field_defaults_to_einsum_and_is_checked():
    assert load_scenario(SCENARIO).joint.products == "einsum"
    assert load_scenario(SCENARIO, extra={"joint": {"products": "blas"}}).joint.products \
        == "blas"
    with pytest.raises(ConfigError) as err:
        load_scenario(SCENARIO, extra={"joint": {"products": "gemm"}})
    assert err.value.field_name == "joint.products"


@pytest.mark.parametrize("products", ["einsum", "blas"])
def test_scheme_instance_takes_products_from_the_config(products):
    """The scheme's instance multiplies the follower model as ``joint.products`` says."""
    from types import SimpleNamespace

    from dynaroute_sumo.joint.scheme import SchemeRunner
    from dynaroute_sumo.vehicles.platoon import Roster

    config = load_scenario(SCENARIO, extra={"joint": {"products": products}})
    roster = Roster.from_config(config)
    n = len(roster.ids)
    nodes = SimpleNamespace(position=np.column_stack([-10.0 * np.arange(n), np.zeros(n)]),
                            velocity=np.tile([20.0, 0.0], (n, 1)), n_vehicles=n)
    view = SimpleNamespace(links=SimpleNamespace(nodes=nodes), accel=np.zeros(n),
                           beacon_access=None)
    runner = SchemeRunner(config, roster, SimpleNamespace())  # no QP: no followers
    assert runner.instance(view, []).products == products


BAD_ARGUMENTS = [("joint_products", args) for args in (
    ["x"], ["1", "1", "nowhere"], ["0"],
    ["1", "nan"], ["1", "inf"], ["1", "0.15"],  # found by the config: before the table
    ["1", "1", "straight_case1", "extra"])] + [("joint_period", args) for args in (
    ["x"], ["1", "nan"], ["0"], ["1", "1", "2,x"], ["1", "1", "0"],
    ["1", "1", "2", "nowhere"], ["1", "1", "2", "multihop", "extra"])]


@pytest.mark.parametrize(("script", "args"), BAD_ARGUMENTS)
def test_the_study_scripts_reject_bad_arguments_in_one_line(script, args):
    """Every argument is checked (joint_condition.seeds_duration_conditions), and every
    run's config built, before anything is printed: bad input gives one line on stderr,
    exit 2 and an empty stdout."""
    import subprocess
    import sys

    path = Path(__file__).resolve().parents[2] / "scripts" / f"{script}.py"
    proc = subprocess.run([sys.executable, str(path), *args], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"{script}: error:") and proc.stderr.count("\n") == 1
    assert proc.stdout == ""
