"""``controller.dmpc.compiled``: the numba kernels give the bits of the numpy blocks they
replace, kernel by kernel on constructed cases (stale plans, braking and lane-change modes,
non-finite entries, signed zeros) and on whole runs in SUMO."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.comm.beacons import Inbox, shift_plans
from dynaroute_sumo.config import ConfigError, SafetyConfig, load_scenario
from dynaroute_sumo.control import dmpc
from dynaroute_sumo.sim import cosim
from dynaroute_sumo.vehicles import profile as pr
from dynaroute_sumo.vehicles.platoon import Topology, VehicleModels
from dynaroute_sumo.vehicles.states import VehicleStates

dk = pytest.importorskip("dynaroute_sumo.control.dmpc_kernels")
pk = pytest.importorskip("dynaroute_sumo.vehicles.profile_kernel")

ROOT = Path(__file__).resolve().parents[2]
ROAD = ROOT / "sumo_scenarios" / "straight_road"
SC = SafetyConfig()


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_the_profile_plan_is_the_numpy_plan_bit_for_bit():
    rng = np.random.default_rng(3)
    profiles = [((3.5, 5.5, 0.5), (6.0, 7.5, 1.0), (8.0, 10.0, 0.5), (14.5, 16.5, -0.5),
                 (17.0, 18.5, -1.0), (19.0, 21.0, -1.0)),
                ((0.0, 2.0, -0.5), (1.0, 3.0, -1.5))]  # all negative: -0.0 terms
    for profile in profiles:
        for t in [0.0, 2.0, 3.5, 21.0, *rng.uniform(-5.0, 40.0, 300)]:
            s, v = rng.uniform(0.0, 3000.0, 2), rng.uniform(0.0, 30.0, 2)
            want = pr.planned_trajectory(t, s, v, profile, 50, 0.1)
            got = pk.profile_plan(t, pr.step_offsets(50, 0.1), s, v, *pr.profile_rows(profile))
            assert same_bits(got, want), t


def test_a_profile_of_eight_rows_or_more_keeps_the_numpy_plan():
    """numpy sums 8 or more rows pairwise, the kernel row by row: such a profile's leader
    plans in numpy even with the field on, and its plans are numpy's."""
    from dynaroute_sumo.vehicles.leader import ProfileLeader

    profile = [[2.0 * k, 2.0 * k + 1.5, (-1.0) ** k * 0.5] for k in range(8)]
    extra = {"controller": {"name": "dmpc", "dmpc": {"compiled": True}},
             "leader": {"profile": profile}}
    config = load_scenario(ROAD, extra=extra)
    leader = ProfileLeader(config, np.array([20.0]), dk)
    assert leader.kernels is None
    short = load_scenario(ROAD, extra={**extra, "leader": {"profile": profile[:7]}})
    assert ProfileLeader(short, np.array([20.0]), dk).kernels is not None
    states = VehicleStates(t=3.3, s=np.array([100.0]), x=np.zeros(1), y=np.zeros(1),
                           heading=np.zeros(1), speed=np.array([20.0]), accel=np.zeros(1),
                           lane=np.zeros(1, dtype=int))
    want = pr.planned_trajectory(3.3, states.s, states.speed, config.leader.profile,
                                 leader.length, leader.dt)
    assert same_bits(leader.plans(states, np.array([True])), want)


def _diagnostics_case(rng, n=8):  # the straight road's 8 vehicles
    states = VehicleStates(t=3.0, s=np.sort(rng.uniform(0, 200, n))[::-1].copy(),
                           x=np.zeros(n), y=np.zeros(n), heading=np.zeros(n),
                           speed=rng.uniform(15, 25, n), accel=rng.uniform(-1, 1, n),
                           lane=rng.integers(0, 2, n))
    topology = Topology(np.arange(-1, n - 1), np.where(np.arange(n) == 0, -1, 0),
                        np.full(n, 10.0), rng.random(n) < 0.3)
    plans = rng.uniform(-3.0, 1.0, (n, n, 51, 3))
    inbox = Inbox(3.0 - 0.1 * rng.integers(0, 40, (n, n)), plans)
    return states, topology, inbox


@pytest.mark.parametrize("seed", range(12))
def test_the_barrier_diagnostics_kernel_is_the_numpy_function(seed):
    rng = np.random.default_rng(seed)
    states, topology, inbox = _diagnostics_case(rng)
    if seed % 3 == 0:  # all following: the margin is skipped
        topology = topology.with_changing_lane(np.zeros(8, dtype=bool))
        inbox.plans[..., 2] = np.abs(inbox.plans[..., 2])
    if seed % 4 == 1:
        inbox.plans[2, 1, 5, 2] = np.nan
    config = load_scenario(ROAD)
    models = VehicleModels.from_config(config)
    gap = cosim.gap_to_predecessor(states.s, topology.predecessor, models.length_m)
    want = cosim.barrier_diagnostics(states, topology, inbox, config, models, gap)
    got = cosim.barrier_diagnostics(states, topology, inbox, config, models, gap, dk)
    assert same_bits(got[0], want[0]) and same_bits(got[1], want[1])
    assert seed % 3 == 0 or (want[0] > 0).any()  # the margins were exercised


def _plan_barrier_case(rng, nf=5, T=20):
    raw = rng.uniform(0.0, 30.0, (nf, T + 1, 3))
    raw[:, :, 0] = np.cumsum(raw[:, :, 1], axis=1) * 0.1
    beyond = np.maximum(np.arange(T + 1)[None, :] - rng.integers(10, 25, nf)[:, None], 0) * 0.1
    return (raw, beyond, 2.5, rng.uniform(10, 25, nf), rng.uniform(2, 20, nf),
            np.full(nf, 4.0), rng.uniform(10, 25, (nf, T)), rng.uniform(10, 25, nf))


@pytest.mark.parametrize("modes", [(0, 0, 0, 0, 0), (0, 1, 0, 2, 1), (2, 2, 2, 2, 2)])
def test_rule_two_barrier_terms_are_the_numpy_ones(modes):
    config = load_scenario(ROAD)
    c = dmpc.DmpcController(config)
    rng = np.random.default_rng(sum(modes))
    raw, beyond, b, v_p, gap, length, own_v, v_i = _plan_barrier_case(rng)
    nf, T = own_v.shape
    mode = np.array(modes)
    f = np.arange(1, nf + 1)
    c.models = VehicleModels.uniform(config.vehicle, nf + 1)
    states = VehicleStates(t=0.0, s=np.zeros(nf + 1), x=np.zeros(nf + 1), y=np.zeros(nf + 1),
                           heading=np.zeros(nf + 1), speed=np.r_[0.0, v_i],
                           accel=np.zeros(nf + 1), lane=np.zeros(nf + 1, dtype=int))
    want = c._barrier_terms(np.zeros(nf, dtype=int), mode, raw, beyond, gap, f, states, own_v,
                            np.zeros((nf, T)), np.zeros(nf), v_p, np.full(nf, np.nan), length)
    got = dk.plan_barrier(raw, beyond, b, v_p, gap, length, own_v, v_i, mode, *c.plan_bound,
                          c.models.a_max_mps2[f], SC.tau1_s, SC.tau2_s, SC.tau2_s**2,
                          SC.tau3_s, SC.safe_radius_m)
    for g, w in zip(got, want, strict=True):
        assert same_bits(g, w)
    assert (np.abs(want[1]).max() > 0) == bool(mode.any())  # margins only off following


def test_feasibility_kernel_matches_with_non_finite_and_violating_inputs():
    rng = np.random.default_rng(5)
    nf, T = 6, 20
    qp = {"a": rng.standard_normal((nf, T, 3 * T)), "lba": np.full((nf, 3 * T), -5.0),
          "uba": np.full((nf, 3 * T), 5.0), "lbx": np.full((nf, T), -3.0),
          "ubx": np.full((nf, T), 1.5)}
    U = rng.uniform(-0.2, 0.2, (nf, T))
    U[1, 3], U[2, 0], U[3, 5] = np.nan, np.inf, 2.0  # non-finite, and a bound violated
    qp["uba"][4, 7] = -50.0  # a row violated
    want = dmpc._feasible(U, qp)
    got = dk.feasible(U, qp["a"], qp["lba"], qp["uba"], qp["lbx"], qp["ubx"],
                      dmpc.FEASIBILITY_TOL)
    assert same_bits(got, want) and list(want) == [True, False, False, False, False, True]


def test_the_fast_rule_path_hands_stale_plans_and_rule_changes_to_numpy():
    """Each reason to leave the fast path alone (its values against numpy's ``_rule`` and
    ``_govern``: the side-by-side test below)."""
    args = (np.full(3, 0.1), np.full(3, 20.0), np.full(3, 20.0), np.zeros(3),
            np.zeros(3, dtype=np.int64), np.array([0.5, -0.2, 0.0]), 2.0, 0.5, 0.5, 0.2)
    assert dk.plan_rule(*args)[0]
    stale = (np.array([0.1, 0.9, 0.1]), *args[1:])  # older than plan_max_age_s
    assert not dk.plan_rule(*stale)[0]
    slower = (args[0], args[1], np.array([20.0, 10.0, 20.0]), *args[3:])  # radar disagrees
    assert not dk.plan_rule(*slower)[0]
    back = (*args[:4], np.array([0, 1, 0]), *args[5:])  # leaves rule 1
    assert not dk.plan_rule(*back)[0]


@pytest.mark.parametrize("override", [None, "stoch_loss100.toml"])
def test_a_compiled_run_in_sumo_is_the_numpy_run_bit_for_bit(tmp_path, override):
    """Whole runs: the paper's conditions (rule 2 throughout), and 100% beacon loss with a
    stochastic leader (rules 1 and safe, the fallbacks to numpy)."""
    from dynaroute_sumo.sim.runner import execute

    over = None
    if override:
        over = tmp_path / override
        over.write_text('[leader]\nmode = "stochastic"\n[sensors]\nradar_range_m = 150.0\n'
                        'gap_noise_std_m = 0.1\nspeed_noise_std_mps = 0.1\n'
                        '[channel]\nloss_model = "markov"\n[channel.markov]\np_gb = 1.0\n'
                        'p_bg = 0.0\nloss_good = 1.0\nloss_bad = 1.0\n')
    folders = []
    for compiled in (False, True):
        config = load_scenario(ROAD, over, {"simulation": {"duration_s": 6.0},
                                            "controller": {"dmpc": {"compiled": compiled}}})
        folders.append(execute(config, tmp_path, f"c{int(compiled)}", plots=False)[1])
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_runs.py"), "--exact",
                          *map(str, folders)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads((folders[1] / "summary.json").read_text())
    fallback = summary["steps_barrier_radar"] + summary["steps_barrier_safe"]
    assert (fallback > 0) == bool(override)  # the lossy run leaves the kernels' fast path


def test_numba_is_imported_only_when_compiled_is_asked_for():
    probe = ("import sys\nfrom pathlib import Path\n"
             "from dynaroute_sumo.config import load_scenario\n"
             "from dynaroute_sumo.control import compiled_kernels, make_controller\n"
             f"road = Path({str(ROAD)!r})\n"
             "off = load_scenario(road)\n"
             "print(compiled_kernels(off) is None, make_controller(off).kernels is None)\n"
             "print('numba' in sys.modules)\n"
             "on = load_scenario(road, None, {'controller': {'dmpc': {'compiled': True}}})\n"
             "kernels = compiled_kernels(on)\n"
             "print(make_controller(on, kernels=kernels).kernels is kernels)\n"
             "print('numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                         text=True, timeout=600, check=True).stdout.split()
    assert out[-5:] == ["True", "True", "False", "True", "True"]


def test_compiled_must_be_true_or_false():
    with pytest.raises(ConfigError, match="controller.dmpc.compiled.*expected true or false"):
        load_scenario(ROAD, None, {"controller": {"dmpc": {"compiled": "yes"}}})


def test_the_plan_shift_extension_and_trajectory_kernels_are_the_numpy_blocks():
    """shift_one, extend_into and trajectories, each against the numpy code it stands for,
    bit for bit, on random plans (rows repeated and out of order) and inputs."""
    rng = np.random.default_rng(9)
    plans = rng.normal(size=(7, 21, 3)) * 20
    rows = np.array([6, 0, 3, 3])
    assert same_bits(dk.shift_one(plans, rows, 0.1), shift_plans(plans, 1, 0.1, rows=rows))
    out = rng.normal(size=(7, 51, 3))
    want = out.copy()
    want[rows[:3]] = cosim._extend(plans[rows[:3]], 50, 0.1)
    dk.extend_into(out, rows[:3], plans, 0.1)
    assert same_bits(out, want)
    U = rng.normal(size=(6, 20))
    free = [rng.normal(size=(6, 20)) for _ in range(3)]
    gammas = [np.tril(rng.normal(size=(20, 20))) for _ in range(3)]
    got = dk.trajectories(U, *free, *(g.T for g in gammas))
    for mine, f, g in zip(got, free, gammas, strict=True):
        assert same_bits(mine, f + dmpc._times(U, np.swapaxes(g, -1, -2)))


def test_the_held_plans_kernel_is_the_numpy_gather_extension_and_continuation():
    """held_plans against Inbox.assumed_and_age, DmpcController._beyond_plan and
    _continue_plans: fresh, old and run-out plans, a leader's longer horizon, braking and
    accelerating radar estimates (speeds clipped at 0)."""
    rng = np.random.default_rng(4)
    ctrl = dmpc.DmpcController(load_scenario(ROAD))
    T, dt, n = ctrl.horizon, ctrl.dt, 8
    inbox = Inbox(3.0 - dt * rng.integers(0, 3 * T, (n, n)), rng.uniform(-3.0, 30.0,
                                                                         (n, n, T + 1, 3)))
    receiver, sender = np.array([1, 2, 3, 5, 1, 2, 3, 5]), np.array([0, 1, 2, 4, 7, 0, 1, 6])
    nf = 4
    horizon = np.array([T, T, 3 * T, T])
    a_radar = np.array([-6.0, 0.4, -0.5, 2.0])
    got = dk.held_plans(inbox.t, inbox.plans, receiver, sender, 3.0, dt, T, horizon, a_radar)
    both, age = inbox.assumed_and_age(receiver, sender, 3.0, dt, T)
    beyond = ctrl._beyond_plan(age[:nf], horizon)
    want = (both, beyond, dmpc._continue_plans(both[:nf].copy(), beyond, a_radar))
    for mine, theirs in zip(got, want, strict=True):
        assert same_bits(mine, theirs)
    assert (beyond > 0).any() and (beyond == 0).any() and (want[2][:, :, 1] == 0.0).any()


def test_the_plan_rows_kernel_is_the_numpy_rows_and_deviation_nan_included():
    rng = np.random.default_rng(6)
    nf, T = 5, 20
    s, v, a = (rng.uniform(0, 100, nf) for _ in range(3))
    p, vp, ap, own = (rng.normal(size=(nf, T)) * 10 for _ in range(4))
    own[2, 7] = np.nan  # a follower whose own assumed trajectory is not finite
    rows, deviation = dk.plan_rows(s, v, a, p, vp, ap, own)
    want = np.empty((nf, T + 1, 3))
    want[:, 0, 0], want[:, 0, 1], want[:, 0, 2] = s, v, a
    want[:, 1:, 0], want[:, 1:, 1], want[:, 1:, 2] = s[:, None] + p, vp, ap
    assert same_bits(rows, want)
    assert same_bits(deviation, np.abs(p - (own - s[:, None])).max(axis=1))
    assert np.isnan(deviation[2]) and np.isfinite(deviation[[0, 1, 3, 4]]).all()


def test_the_fast_rule_path_keeps_the_numpy_rules_governor_and_counts_step_by_step():
    """A DMPC with the kernels and one without, stepped side by side on the same states
    (the loop's own model): each step's rules, governor offsets, rule counts, inputs and
    plans are the numpy ones (``_rule`` + ``_govern``), bit for bit, while rule 2 holds
    for all (the kernel's fast path decides), while a follower without fresh plans is on
    rule 1 (a large gap) or in safe mode (a small one), when fresh plans return, and when
    the radar contradicts a young plan (the leader brakes harder than it announced)."""
    from types import SimpleNamespace

    from dynaroute_sumo.comm.beacons import constant_acceleration_plans
    from dynaroute_sumo.vehicles.dynamics import lagged_acceleration, next_speed

    from .conftest import make_states

    config = load_scenario(ROAD, extra={"controller": {"name": "dmpc"},
                                        "safety": {"plan_max_age_s": 0.3}})
    fast_steps = []

    def plan_rule(*args):
        fast, offset = dk.plan_rule(*args)
        fast_steps.append(fast)
        return fast, offset

    kernels = SimpleNamespace(**{k: getattr(dk, k) for k in dir(dk) if not k.startswith("_")})
    kernels.plan_rule = plan_rule
    numpy_ctrl, kernel_ctrl = dmpc.DmpcController(config), dmpc.DmpcController(config, kernels)
    dt, length, lag, T = (config.simulation.step_s, config.vehicle.length_m,
                          config.vehicle.actuator_lag_s, 20)
    n = 5
    topology = Topology(np.array([-1, 0, 1, 2, 3]), np.array([-1, 0, 0, 0, 0]),
                        np.full(n, 10.0))
    s = 500.0 - np.cumsum(np.r_[0.0, length + np.array([10.0, 30.0, 8.0, 10.0])])  # gaps
    v, a = np.full(n, 20.0), np.zeros(n)
    states = make_states(0.0, s, v, a)
    inboxes = [Inbox.from_plans(constant_acceleration_plans(states, T, dt), 0.0)
               for _ in range(2)]
    sent, rules = None, []
    for k in range(40):
        states = make_states(k * dt, s, v, a)
        # followers 2 and 3 hear nothing from step 1 until steps 16 and 24
        heard = np.array([True, True, k >= 16, k >= 24, True])
        if sent is not None:
            for inbox in inboxes:
                inbox.receive(heard[:, None] & ~np.eye(n, dtype=bool), sent,
                              np.full(n, (k - 1) * dt))
        before = len(fast_steps)
        u = numpy_ctrl.step(states, topology, inboxes[0])
        u_k = kernel_ctrl.step(states, topology, inboxes[1])
        assert len(fast_steps) == before + 1
        for name in ("rule", "gap_offset", "rule_steps", "plans", "deviation"):
            assert same_bits(getattr(kernel_ctrl, name), getattr(numpy_ctrl, name)), (k, name)
        assert same_bits(u_k, u) and kernel_ctrl.plans_contradicted == \
            numpy_ctrl.plans_contradicted
        rules.append(numpy_ctrl.rule[1:].copy())
        assert not fast_steps[-1] or (numpy_ctrl.rule[1:] == dmpc.RULE_PLAN).all()
        sent = constant_acceleration_plans(states, T, dt)
        sent[1:] = numpy_ctrl.plans[1:]
        a_next = lagged_acceleration(a, u, dt, lag)
        a_next[0] = -6.0 if 30 <= k < 33 else 0.0
        v_next = next_speed(v, a_next, dt)
        s, a, v = s + 0.5 * dt * (v + v_next), a_next, v_next
    rules = np.array(rules)
    assert {dmpc.RULE_RADAR, dmpc.RULE_SAFE} <= set(rules[:, 1:3].ravel())
    assert (rules[-1] == dmpc.RULE_PLAN).all()  # fresh plans returned to both
    fast = np.array(fast_steps)
    assert fast[:3].all() and not fast[5:16].any() and fast[-1]  # both ways taken
    assert np.abs(numpy_ctrl.gap_offset).max() > 0  # the governor moved
    assert numpy_ctrl.plans_contradicted > 0 and not fast[31]


def test_a_compiled_heterogeneous_run_is_the_numpy_run_bit_for_bit(tmp_path):
    """Platoon p1 of heavier vehicles (its own length, lag and limits): the DMPC keeps
    numpy's QP set-up, while the plan broadcast, the barrier diagnostics (each vehicle's
    own a_max in the margins, which the braking mode exercises from 15 s on) and the
    profile leader's plan are kernels. The two runs pass ``compare_runs.py --exact``."""
    import pandas as pd

    from dynaroute_sumo.sim.runner import execute

    preset = ROOT / "sumo_scenarios" / "presets" / "heterogeneous_p1.toml"
    folders = []
    for compiled in (False, True):
        config = load_scenario(ROAD, preset, {"simulation": {"duration_s": 18.0},
                                              "controller": {"name": "dmpc",
                                                             "dmpc": {"compiled": compiled}}})
        folders.append(execute(config, tmp_path, f"h{int(compiled)}", plots=False)[1])
    assert len(set(VehicleModels.from_config(config).a_max_mps2)) == 2
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_runs.py"), "--exact",
                          *map(str, folders)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    modes = pd.read_parquet(folders[1] / "timeseries.parquet", columns=["cbf_mode"])
    assert (modes["cbf_mode"] == "braking").any()
