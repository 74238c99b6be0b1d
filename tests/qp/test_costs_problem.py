"""Costs (qualitative behaviour, parser, QP terms), problem checks and result files (bonemech.qp)."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import DataError, InfeasibleFrameError
from bonemech.io.storage import read_storage
from bonemech.qp import StaticOptimizationProblem, solve_static_optimization
from bonemech.qp.costs import ActivationCost, CompositeCost, ForceCost, MinMaxCost, ReserveCost, parse_cost
from bonemech.qp.testing import random_problem


def _synergists(n=8, seed=0):
    """One coordinate, n flexors of different capacities and moment arms, a costly reserve."""
    rng = np.random.default_rng(seed)
    R = rng.uniform(0.02, 0.06, (1, n, 1))
    cap = rng.uniform(300, 2000, (1, n))
    tau = np.array([[0.3 * np.sum(R[0, :, 0] * cap[0])]])
    return StaticOptimizationProblem(time=[0.0], moment_arms=R, passive=np.zeros((1, n)), capacity=cap,
                                     tau=tau, actuator_map=np.ones((1, 1, 1)), optimal_force=[1.0])


def test_higher_p_spreads_activation():
    prob = _synergists()
    a2 = solve_static_optimization(prob, "activation:p=2 reserves:weight=1000", progress=False).activations[0]
    a10 = solve_static_optimization(prob, "activation:p=10 reserves:weight=1000", progress=False).activations[0]
    assert a10.max() < a2.max()
    assert np.std(a10) < 0.5 * np.std(a2)  # activations closer to each other
    assert (a10 > 1e-3).sum() >= (a2 > 1e-3).sum()


def test_minmax_equalises_the_most_loaded_muscles():
    prob = _synergists()
    a = solve_static_optimization(prob, "minmax reserves:weight=1000", progress=False).activations[0]
    a2 = solve_static_optimization(prob, "activation:p=2 reserves:weight=1000", progress=False).activations[0]
    assert np.sum(np.isclose(a, a.max(), atol=1e-7)) >= 3
    assert a.max() <= a2.max() + 1e-9


def test_opensim_cost_is_sum_of_control_powers():
    prob = random_problem(5, 10, 3, seed=2)
    res = solve_static_optimization(prob, "activation:p=2 reserves:p=2", progress=False)
    expected = np.sum(res.activations ** 2, axis=1) + np.sum(res.reserve_controls ** 2, axis=1)
    np.testing.assert_allclose(res.cost, expected, rtol=1e-12)
    res3 = solve_static_optimization(prob, "activation:p=3 reserves:p=3", progress=False)
    expected3 = np.sum(np.abs(res3.activations) ** 3, axis=1) + np.sum(np.abs(res3.reserve_controls) ** 3, axis=1)
    np.testing.assert_allclose(res3.cost, expected3, rtol=1e-12)


def test_qp_terms_reproduce_values():
    prob = random_problem(4, 7, 2, seed=3)
    rng = np.random.default_rng(1)
    a, e = rng.uniform(0, 1, (4, 7)), rng.normal(size=(4, 2))
    x = np.hstack([a, e])
    for spec in ("activation:p=2", "force:p=2,normalized=true", "force:p=2,normalized=false", "reserves:weight=3",
                 "activation:p=2,weights=volume + reserves"):
        cost = parse_cost(spec, {"volume": np.arange(1.0, 8.0)})
        qp = cost.qp_terms(prob)
        val = 0.5 * np.einsum("kn,knm,km->k", x, qp.P, x) + np.einsum("kn,kn->k", qp.q, x) + qp.r
        np.testing.assert_allclose(val, cost.value(prob, a, e), rtol=1e-10)
    F = prob.passive + a * prob.capacity
    np.testing.assert_allclose(ForceCost(p=3).value(prob, a, e),
                               np.sum((F / prob.max_isometric_force) ** 3, axis=1), rtol=1e-12)
    w = np.arange(1.0, 8.0)
    np.testing.assert_allclose(parse_cost("activation:p=3,weights=volume", {"volume": w}).value(prob, a, e),
                               np.sum(w / w.mean() * a ** 3, axis=1), rtol=1e-12)


def test_parser():
    c = parse_cost("activation:p=3,weights=volume + reserves:weight=2  minmax:quadratic=0.01",
                   {"volume": np.ones(4)})
    assert isinstance(c, CompositeCost)
    kinds = [type(x) for x in c.costs]
    assert kinds == [ActivationCost, ReserveCost, MinMaxCost]
    assert c.costs[0].p == 3 and c.costs[1].weight == 2 and c.costs[2].quadratic == 0.01
    assert parse_cost("force:p=2,normalized=false").normalized is False
    with pytest.raises(DataError, match=r"unknown term 'activaton'.*known terms"):
        parse_cost("activaton:p=2")
    with pytest.raises(DataError, match="p must be a finite number >= 1"):
        parse_cost("activation:p=0.5")
    with pytest.raises(DataError, match="expected key=value"):
        parse_cost("activation:p")
    with pytest.raises(DataError, match="needs muscle volumes"):
        parse_cost("activation:weights=volume")
    with pytest.raises(DataError, match="refers to array 'bending_A'"):
        parse_cost("bending")
    with pytest.raises(DataError, match="empty specification"):
        parse_cost("  ")
    with pytest.raises(DataError, match="bad parameters"):
        parse_cost("reserves:q=2")
    with pytest.raises(DataError, match="needs the problem's max_isometric_force"):
        prob = random_problem(2, 4, 2)
        prob = StaticOptimizationProblem(time=prob.time, moment_arms=prob.moment_arms, passive=prob.passive,
                                         capacity=prob.capacity, tau=prob.tau)
        ForceCost().terms(prob)


def test_problem_checks():
    p = random_problem(3, 5, 2)
    kw = dict(time=p.time, moment_arms=p.moment_arms, passive=p.passive, capacity=p.capacity, tau=p.tau)
    with pytest.raises(DataError, match=r"tau: expected shape \(n_frames, n_coords\) = \(3, 2\), found \(3, 3\)"):
        StaticOptimizationProblem(**{**kw, "tau": np.zeros((3, 3))})
    with pytest.raises(DataError, match=r"moment_arms: expected 3 axes"):
        StaticOptimizationProblem(**{**kw, "moment_arms": np.zeros((3, 5))})
    bad = p.capacity.copy()
    bad[1, 3] = np.nan
    with pytest.raises(DataError, match=r"capacity: NaN at frame 1, column 'm3' \(index 3\)"):
        StaticOptimizationProblem(**{**kw, "capacity": bad, "muscle_names": ["m0", "m1", "m2", "m3", "m4"]})
    with pytest.raises(DataError, match="muscle_names: expected 5 names"):
        StaticOptimizationProblem(**{**kw, "muscle_names": ["a"]})
    with pytest.raises(DataError, match="time: expected strictly increasing"):
        StaticOptimizationProblem(**{**kw, "time": [0.0, 0.0, 1.0]})
    with pytest.raises(DataError, match="min_control/max_control"):
        StaticOptimizationProblem(**kw, actuator_map=np.ones((3, 1, 2)), min_control=[1.0], max_control=[0.0])


def test_result_table_and_sto_files(tmp_path):
    prob = random_problem(6, 5, 2, seed=1, reserve_bound=0.1)
    tau = prob.tau.copy()
    tau[2] *= 100  # one impossible frame
    prob = StaticOptimizationProblem(time=prob.time, moment_arms=prob.moment_arms, passive=prob.passive,
                                     capacity=prob.capacity, tau=tau, actuator_map=prob.actuator_map,
                                     optimal_force=[10.0, 20.0], min_control=prob.min_control,
                                     max_control=prob.max_control, actuator_names=["FX", "MZ"])
    res = solve_static_optimization(prob, progress=False)
    assert list(res.status) == ["optimal", "optimal", "infeasible", "optimal", "optimal", "optimal"]
    df = res.to_dataframe()
    assert len(df) == 6 and df.loc[2, "status"] == "infeasible"
    np.testing.assert_array_equal(df["activation/muscle_1"].to_numpy(), res.activations[:, 1])
    np.testing.assert_allclose(res.reserve_forces, res.reserve_controls * [10.0, 20.0])
    pa, pf = res.write_sto(tmp_path, "subject01")
    assert pa.name == "subject01_StaticOptimization_activation.sto"
    sa, sf = read_storage(pa), read_storage(pf)
    assert list(sa.labels) == [*prob.muscle_names, "FX", "MZ"] == list(sf.labels)
    keep = res.optimal
    np.testing.assert_allclose(sa.time, prob.time[keep])
    np.testing.assert_allclose(sa.data, np.hstack([res.activations, res.reserve_controls])[keep])
    np.testing.assert_allclose(sf.data, np.hstack([res.forces, res.reserve_forces])[keep])
    text = pa.read_text()
    assert text.startswith("Static Optimization\nversion=1\n") and "Omitted 1 frame(s)" in text
    with pytest.raises(InfeasibleFrameError, match="1 frame\\(s\\) are not optimal"):
        res.write_sto(tmp_path, "x", on_infeasible="raise")


def test_costs_compose_as_objects_and_describe_themselves():
    """``to_spec`` writes a cost back in the parser's syntax (scalar parameters); ``frames``
    cuts a cost with per-frame arrays (bending) to some frames and leaves the others as they are."""
    from bonemech.qp.costs import ActivationCost, BendingCost, CompositeCost, ReserveCost, parse_cost

    c = CompositeCost([parse_cost("activation:p=3"), ReserveCost(p=2), ActivationCost(p=2, weight=1e-6)])
    assert c.names == ("activation", "reserves", "activation")
    again = parse_cost(c.to_spec())
    assert [(x.name, x.p, x.weight) for x in again.costs] == [(x.name, x.p, x.weight) for x in c.costs]
    A = np.arange(24, dtype=float).reshape(4, 3, 2)
    b = np.arange(12, dtype=float).reshape(4, 3)
    both = BendingCost(A, b, W=np.array([1.0, 2.0, 3.0]), weight=0.5) + ReserveCost()
    cut = both.frames([2])
    assert cut.names == ("bending", "reserves") and cut.costs[1] is both.costs[1]
    np.testing.assert_array_equal(cut.costs[0].A, A[2:3])
    np.testing.assert_array_equal(cut.costs[0].b, b[2:3])
    np.testing.assert_array_equal(cut.costs[0].W, np.diag([1.0, 2.0, 3.0]))
    assert cut.costs[0].weight == 0.5
    assert ReserveCost().frames([0]).to_spec() == "reserves:weight=1,p=2"


def test_the_problem_builder_selects_muscles_coordinates_and_actuators():
    """static_optimization_problem against the problem built by hand from the same arrays."""
    from bonemech.muscle.bounds import ForceBounds
    from bonemech.qp.problem import ActuatorControls, static_optimization_problem

    rng = np.random.default_rng(3)
    F, M, C = 4, 5, 3
    R = rng.normal(size=(F, M, C))
    tau = rng.normal(size=(F, C))
    pas, cap = rng.uniform(0, 1, (F, M)), rng.uniform(1, 2, (F, M))
    fb = ForceBounds("test", pas, cap, pas, pas + cap, {})
    S = rng.normal(size=(2, C))
    acts = ActuatorControls(("r0", "r1"), np.array([1.0, 2.0]), np.array([-1.0, -2.0]), np.array([1.0, 2.0]), S)
    mus, crd = [0, 2, 3], [0, 2]
    p = static_optimization_problem(np.arange(F, dtype=float), R, tau, fb, muscles=mus, coordinates=crd,
                                    actuators=acts, muscle_names=("a", "c", "d"), coordinate_names=("x", "z"))
    ref = StaticOptimizationProblem(
        time=np.arange(F, dtype=float), moment_arms=R[:, mus][:, :, crd], passive=pas[:, mus], capacity=cap[:, mus],
        tau=tau[:, crd], actuator_map=np.broadcast_to(S[:, crd], (F, 2, 2)), optimal_force=acts.optimal_force,
        min_control=acts.min_control, max_control=acts.max_control, muscle_names=("a", "c", "d"),
        coordinate_names=("x", "z"), actuator_names=("r0", "r1"))
    for a, b in zip(p.equality(), ref.equality()):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(p.lower, ref.lower)
    np.testing.assert_array_equal(p.upper, ref.upper)
    assert p.actuator_names == ("r0", "r1") and p.n_muscles == 3
    # per-frame actuator maps and (passive, capacity) pairs
    q = static_optimization_problem(np.arange(F, dtype=float), R, tau, (pas, cap),
                                    actuators=ActuatorControls(acts.names, acts.optimal_force, acts.min_control,
                                                               acts.max_control, np.broadcast_to(S, (F, 2, C))))
    np.testing.assert_array_equal(q.actuator_map, np.broadcast_to(S, (F, 2, C)))
    assert static_optimization_problem(np.arange(F, dtype=float), R, tau, fb).n_actuators == 0
