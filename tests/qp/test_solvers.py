"""Solvers agree, satisfy equilibrium and bounds, and report infeasible frames (bonemech.qp)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from bonemech.errors import DataError, SolverError
from bonemech.qp import solve_static_optimization
from bonemech.qp.costs import BendingCost, parse_cost
from bonemech.qp.solvers import available_solvers
from bonemech.qp.testing import random_problem

QP_SOLVERS = [s for s in ("daqp", "clarabel", "osqp", "highs", "proxsuite", "quadprog") if s in available_solvers()]


def _check_solution(prob, res):
    """Bounds exactly; equilibrium to 1e-6 relative (recomputed from the arrays, not the result)."""
    assert (res.status == "optimal").all(), res.status_reason
    a, e = res.activations, res.reserve_controls
    assert (a >= prob.min_activation).all() and (a <= prob.max_activation).all()
    assert (e >= prob.min_control).all() and (e <= prob.max_control).all()
    Fm = prob.passive + a * prob.capacity
    gen = (np.einsum("kjc,kj->kc", prob.moment_arms, Fm)
           + np.einsum("krc,kr->kc", prob.actuator_map, e * prob.optimal_force) + prob.tau_passive)
    scale = np.maximum(1.0, np.abs(prob.tau).max(axis=1, keepdims=True))
    assert np.abs(gen - prob.tau).max() <= 1e-6 * scale.max()
    assert np.allclose(res.forces, Fm)


def _kkt_residual(prob, res, p):
    """Independent optimality certificate for sum |x|^p (unit weights) under B x = c and
    box bounds: the multipliers lambda fitted on the free variables must make the reduced
    gradient vanish there and point outwards at every bound (relative to the gradient's size)."""
    x = np.concatenate([res.activations, res.reserve_controls], axis=1)
    lo = np.broadcast_to(prob.lower, x.shape)
    hi = np.broadcast_to(prob.upper, x.shape)
    B, c = prob.equality(np.arange(prob.n_frames))
    worst = 0.0
    for k in range(prob.n_frames):
        g = p * np.sign(x[k]) * np.abs(x[k]) ** (p - 1)
        width = hi[k] - lo[k]
        span = np.where(np.isfinite(width), np.maximum(width, 1.0), 1.0)
        at_lo = x[k] <= lo[k] + 1e-9 * span
        at_hi = x[k] >= hi[k] - 1e-9 * span
        free = ~(at_lo | at_hi)
        lam, *_ = np.linalg.lstsq(B[k][:, free].T, g[free], rcond=None)
        red = g - B[k].T @ lam  # reduced gradient: 0 on free variables, >= 0 at lower, <= 0 at upper bounds
        scale = max(np.abs(g).max(), 1e-300)
        worst = max(worst, np.abs(red[free]).max(initial=0.0) / scale,
                    np.maximum(-red[at_lo], 0).max(initial=0.0) / scale,
                    np.maximum(red[at_hi], 0).max(initial=0.0) / scale)
    return worst


problems = st.builds(lambda seed, M, C, passive: random_problem(4, M, C, seed=seed, passive_scale=passive,
                                                                smooth=False),
                     st.integers(0, 10_000), st.integers(6, 24), st.integers(2, 6), st.floats(0, 50))


@settings(max_examples=15, deadline=None)
@given(problems)
def test_quadratic_solvers_agree(prob):
    ref = solve_static_optimization(prob, "activation:p=2 reserves", "clarabel", progress=False)
    _check_solution(prob, ref)
    for solver in ["auto", "newton", *QP_SOLVERS, "cvxpy"]:
        res = solve_static_optimization(prob, "activation:p=2 reserves", solver, progress=False)
        _check_solution(prob, res)
        np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-6, atol=1e-12, err_msg=solver)
        np.testing.assert_allclose(res.activations, ref.activations, atol=1e-4, err_msg=solver)


@settings(max_examples=8, deadline=None)
@given(problems, st.sampled_from([3.0, 5.0]))
def test_newton_matches_cvxpy_for_higher_powers(prob, p):
    cost = f"activation:p={p} reserves:p={p}"
    ref = solve_static_optimization(prob, cost, "cvxpy", progress=False)
    res = solve_static_optimization(prob, cost, "newton", progress=False)
    _check_solution(prob, res)
    _check_solution(prob, ref)
    # our answer is a KKT point to round-off (an exact certificate, independent of Clarabel)
    assert _kkt_residual(prob, res, p) < 1e-8
    # Clarabel stops at an absolute duality gap of 1e-12 (set in solvers._CVXPY_OPTIONS), which
    # is the attainable agreement on tiny costs; the KKT-exact Newton answer may only be better,
    # up to what Clarabel's feasibility tolerance (1e-11 on B x = c) buys it: lambda * 1e-11
    assert (res.cost <= ref.cost * (1 + 1e-9) + 1e-12).all()
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-6, atol=1e-12)
    # an activation below 0.05 weighs < 3e-7 at p = 5 and is not determined by Clarabel's
    # tolerances (the KKT-exact answer may have it at its bound where Clarabel has 1e-4)
    loaded = ref.activations > 0.05
    np.testing.assert_allclose(res.activations[loaded], ref.activations[loaded], atol=1e-4)


def test_p10_auto_is_exact():
    prob = random_problem(6, 20, 4, seed=3)
    ref = solve_static_optimization(prob, "activation:p=10 reserves", "cvxpy", progress=False)
    res = solve_static_optimization(prob, "activation:p=10 reserves:p=10", "auto", progress=False)
    _check_solution(prob, res)
    assert _kkt_residual(prob, res, 10.0) < 1e-8
    res = solve_static_optimization(prob, "activation:p=10 reserves", "auto", progress=False)
    _check_solution(prob, res)
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-6)
    # at p = 10 an activation of 0.05 adds 1e-13 to a cost of ~1e-5, below any interior-point
    # tolerance: only the loaded muscles are determined by the cost, and the KKT-exact Newton
    # answer must not cost more than the interior-point one
    assert (res.cost <= ref.cost * (1 + 1e-9)).all()
    loaded = ref.activations > 0.2
    np.testing.assert_allclose(res.activations[loaded], ref.activations[loaded], atol=1e-4)


@settings(max_examples=8, deadline=None)
@given(problems)
def test_vectorised_newton_equals_frame_loop(prob):
    for cost in ("activation:p=2 reserves", "activation:p=3 reserves:p=3"):
        v = solve_static_optimization(prob, cost, "newton", progress=False, vectorized=True)
        s = solve_static_optimization(prob, cost, "newton", progress=False, vectorized=False)
        np.testing.assert_allclose(v.activations, s.activations, atol=1e-8)
        np.testing.assert_allclose(v.cost, s.cost, rtol=1e-9)


@settings(max_examples=6, deadline=None)
@given(problems)
def test_minmax_lp_and_qp_agree(prob):
    lp = solve_static_optimization(prob, "minmax reserves:p=1", "auto", progress=False)
    cv = solve_static_optimization(prob, "minmax reserves:p=1", "cvxpy", progress=False)
    _check_solution(prob, lp)
    np.testing.assert_allclose(lp.cost, cv.cost, rtol=1e-6)
    for solver in ["auto", *QP_SOLVERS[:2], "cvxpy"]:
        r = solve_static_optimization(prob, "minmax:quadratic=0.01 reserves", solver, progress=False)
        _check_solution(prob, r)
        ref = solve_static_optimization(prob, "minmax:quadratic=0.01 reserves", "clarabel", progress=False)
        np.testing.assert_allclose(r.cost, ref.cost, rtol=1e-6)


def _independent_phase_one(B, c, lo, hi):
    # the same LP in another form: s = c - B x split with inequalities |c - B x| <= u
    C, N = B.shape
    cost = np.concatenate([np.zeros(N), np.ones(C)])
    A_ub = np.block([[B, -np.eye(C)], [-B, -np.eye(C)]])
    b_ub = np.concatenate([c, -c])
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=list(zip(lo, hi)) + [(0, None)] * C, method="highs")
    return res.fun


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.floats(3.0, 20.0), st.sampled_from(["auto", "newton", "daqp", "clarabel"]))
def test_infeasible_frames_are_reported(seed, factor, solver):
    prob = random_problem(3, 10, 3, seed=seed, reserve_bound=0.1, infeasible_factor=factor, smooth=False)
    B, c = prob.equality()
    res = solve_static_optimization(prob, "activation:p=2 reserves", solver, progress=False)
    for k in range(prob.n_frames):
        need = _independent_phase_one(B[k], c[k], prob.lower, prob.upper)
        if need > 1e-3:
            assert res.status[k] == "infeasible"
            assert np.isnan(res.activations[k]).all() and np.isnan(res.forces[k]).all()
            assert np.abs(res.phase_one[k]).sum() == pytest.approx(need, rel=1e-6)
            assert "extra generalized force needed" in res.status_reason[k]
        elif res.status[k] == "optimal":
            assert np.isfinite(res.activations[k]).all()


def test_infeasible_frame_detail():
    prob = random_problem(2, 8, 2, seed=1, reserve_bound=0.0, infeasible_factor=50.0)
    res = solve_static_optimization(prob, progress=False)
    assert (res.status == "infeasible").all()
    assert np.isnan(res.cost).all()
    # the reason names, per short coordinate, saturated muscles that would help it
    for k, reason in enumerate(res.status_reason):
        assert "saturated" in reason, reason
        for part in reason.split("; ")[1:]:
            coord, found, rest = part.partition(": saturated ")
            if not found:  # "<coord>: no muscle acts in that direction"
                continue
            i = prob.coordinate_names.index(coord)
            sign = np.sign(res.phase_one[k, i])
            for name in rest.replace(" ...", "").split(", "):
                j = prob.muscle_names.index(name)
                assert prob.moment_arms[k, j, i] * sign > 0, (coord, name)


def test_infeasible_reason_names_a_coordinate_no_muscle_acts_on():
    import dataclasses

    prob = random_problem(2, 8, 3, seed=2, reserve_bound=0.0)
    R = prob.moment_arms.copy()
    R[:, :, 2] = 0.0  # nothing crosses the third coordinate
    tau = prob.tau.copy()
    tau[:, 2] = 5.0
    prob = dataclasses.replace(prob, moment_arms=R, tau=tau)
    res = solve_static_optimization(prob, progress=False)
    assert (res.status == "infeasible").all()
    assert f"{prob.coordinate_names[2]}: no muscle acts in that direction" in res.status_reason[0]


def test_bending_cost_matches_cvxpy():
    import cvxpy as cp

    prob = random_problem(3, 10, 3, seed=5)
    rng = np.random.default_rng(0)
    A = rng.normal(0, 0.02, (3, 4, 10))
    b = rng.normal(0, 5, (3, 4))
    W = np.array([1.0, 2.0, 0.5, 1.0])
    cost = parse_cost("activation:p=2 reserves") + BendingCost(A, b, W, weight=0.3)
    res = solve_static_optimization(prob, cost, "auto", progress=False)
    _check_solution(prob, res)
    B, c = prob.equality()
    for k in range(3):
        a = cp.Variable(10)
        e = cp.Variable(3)
        Fm = prob.passive[k] + cp.multiply(a, prob.capacity[k])
        obj = cp.sum_squares(a) + cp.sum_squares(e) + 0.3 * cp.sum_squares(cp.multiply(W, A[k] @ Fm + b[k]))
        gen = prob.moment_arms[k].T @ Fm + prob.actuator_map[k].T @ cp.multiply(prob.optimal_force, e)
        pr = cp.Problem(cp.Minimize(obj), [gen == prob.tau[k], a >= 0, a <= 1])
        pr.solve(solver="CLARABEL")
        assert res.cost[k] == pytest.approx(pr.value, rel=1e-6)
        np.testing.assert_allclose(res.activations[k], a.value, atol=1e-4)


def test_bad_solver_names():
    prob = random_problem(2, 6, 2)
    with pytest.raises(SolverError, match=r"'nosuch' is not available.*available: \['auto'"):
        solve_static_optimization(prob, solver="nosuch", progress=False)
    with pytest.raises(SolverError, match=r"pip install qpsolvers\[gurobi\]"):
        solve_static_optimization(prob, solver="gurobi", progress=False)
    with pytest.raises(SolverError, match="needs a separable"):
        solve_static_optimization(prob, "minmax reserves", solver="newton", progress=False)
    with pytest.raises(SolverError, match="non-quadratic terms"):
        solve_static_optimization(prob, "activation:p=3 reserves", solver="daqp", progress=False)
    with pytest.raises(SolverError, match="needs a linear cost"):
        solve_static_optimization(prob, "activation:p=2 reserves", solver="linprog", progress=False)
    with pytest.raises(DataError, match="expected a StaticOptimizationProblem"):
        solve_static_optimization(np.zeros(3), progress=False)


# --- the vectorised separable path (bonemech.qp.solvers.solve_separable) -----------------------
def _decoupled(prob, n_free=2):
    """The same problem with the first ``n_free`` coordinates crossed by no muscle (as the pelvis
    residual actuators of an OpenSim model): their reserves form a square block of their own."""
    R = prob.moment_arms.copy()
    R[:, :, :n_free] = 0.0
    tau = prob.tau.copy()
    tau[:, :n_free] = (np.einsum("krc,kr->kc", prob.actuator_map, np.full((prob.n_frames, prob.n_actuators), 0.3)
                                 * prob.optimal_force))[:, :n_free]
    tau[:, n_free:] = (np.einsum("kjc,kj->kc", R, prob.passive + 0.2 * prob.capacity)
                       + np.einsum("krc,kr->kc", prob.actuator_map, 0.1 * np.ones((prob.n_frames, prob.n_actuators))
                                   * prob.optimal_force))[:, n_free:]
    from dataclasses import replace

    return replace(prob, moment_arms=R, tau=tau)


@settings(max_examples=10, deadline=None)
@given(problems)
def test_newton_p2_matches_daqp_closely(prob):
    if "daqp" not in available_solvers():
        pytest.skip("daqp not installed")
    ref = solve_static_optimization(prob, "activation:p=2 reserves", "daqp", progress=False)
    res = solve_static_optimization(prob, "activation:p=2 reserves", "auto", progress=False)
    _check_solution(prob, res)
    assert (res.solver == "newton").all()
    np.testing.assert_allclose(res.activations, ref.activations, atol=1e-7)
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-9, atol=1e-14)
    B, c = prob.equality()
    X = np.hstack([res.activations, res.reserve_controls])
    assert np.abs(np.einsum("kcn,kn->kc", B, X) - c).max() <= 1e-9 * max(1.0, np.abs(c).max())


def test_coarse_to_fine_frames_match_per_frame_solver():
    # enough frames for the coarse-to-fine warm start (every 2^L-th frame first)
    prob = random_problem(300, 40, 8, seed=11, reserve_bound=5.0)
    ref = solve_static_optimization(prob, "activation:p=2 reserves", "clarabel", progress=False)
    res = solve_static_optimization(prob, "activation:p=2 reserves", "newton", progress=False)
    loop = solve_static_optimization(prob, "activation:p=2 reserves", "newton", progress=False, vectorized=False)
    _check_solution(prob, res)
    np.testing.assert_allclose(res.activations, ref.activations, atol=1e-6)
    np.testing.assert_allclose(res.activations, loop.activations, atol=1e-9)


@pytest.mark.parametrize("p", [2.0, 3.0, 10.0])
def test_square_block_of_residual_actuators(p):
    from bonemech.qp.separable import _components

    prob = _decoupled(random_problem(5, 14, 4, seed=2, reserve_bound=50.0))
    B, _ = prob.equality()
    blocks, _ = _components(B)
    assert any(r.size == 1 and k.size == 1 for r, k in blocks)  # each free coordinate with its reserve
    cost = f"activation:p={p:g} reserves:p={p:g}"
    ref = solve_static_optimization(prob, cost, "cvxpy", progress=False)
    res = solve_static_optimization(prob, cost, "auto", progress=False)
    _check_solution(prob, res)
    assert (res.solver == "newton").all()
    np.testing.assert_allclose(res.reserve_controls[:, :2], 0.3, rtol=1e-9)
    assert (res.cost <= ref.cost * (1 + 1e-9)).all()
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-6)


@settings(max_examples=6, deadline=None)
@given(problems, st.sampled_from([3.0, 10.0]))
def test_interior_point_matches_cvxpy(prob, p):
    # reserves without bounds (curvature 0 at 0 for p > 2) and, at p = 10, a flat dual map
    cost = f"activation:p={p:g} reserves:p={p:g}"
    res = solve_static_optimization(prob, cost, "newton", progress=False)
    ref = solve_static_optimization(prob, cost, "cvxpy", progress=False)
    _check_solution(prob, res)
    assert (res.solver == "newton").all()
    assert (res.cost <= ref.cost * (1 + 1e-9) + 1e-12).all()
    # Clarabel's absolute gap tolerance (1e-12, on its scaled problem) is coarse for the tiny
    # costs of p = 10 (1e-11 when every activation is below 0.1): its cost is then the higher one
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-6, atol=1e-10)
    loaded = ref.activations > (0.05 if p == 3 else 0.3)
    np.testing.assert_allclose(res.activations[loaded], ref.activations[loaded], atol=1e-3 if p == 10 else 1e-4)


def test_ipm_and_newton_agree_at_p2():
    from bonemech.qp.solvers import solve_separable

    prob = random_problem(40, 30, 6, seed=8, reserve_bound=2.0)
    B, c = prob.equality()
    F, N = prob.n_frames, prob.n_unknowns
    args = (B, c, np.ones((F, N)), np.zeros((F, N)), np.full(N, 2.0), prob.lower, prob.upper)
    xn, _, cn, _ = solve_separable(*args, method="newton")
    xi, _, ci, _ = solve_separable(*args, method="ipm")
    assert cn.all() and ci.all()
    np.testing.assert_allclose(xi, xn, atol=1e-6)
    assert (xn >= prob.lower).all() and (xn <= prob.upper).all()
    with pytest.raises(SolverError, match="method must be"):
        solve_separable(*args, method="simplex")


@pytest.mark.parametrize("p", [2.0, 3.0])
def test_fixed_unknowns(p):
    # reserve_bound = 0: every reserve fixed at 0 (lo == hi), no interior for a barrier
    prob = random_problem(4, 16, 3, seed=4, reserve_bound=0.0)
    cost = f"activation:p={p:g} reserves:p={p:g}"
    res = solve_static_optimization(prob, cost, "newton", progress=False)
    ref = solve_static_optimization(prob, cost, "cvxpy", progress=False)
    _check_solution(prob, res)
    assert (res.reserve_controls == 0).all()
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-6, atol=1e-12)


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 10_000), st.floats(3.0, 20.0))
def test_infeasible_frames_are_reported_at_p3(seed, factor):
    prob = random_problem(3, 10, 3, seed=seed, reserve_bound=0.1, infeasible_factor=factor, smooth=False)
    B, c = prob.equality()
    res = solve_static_optimization(prob, "activation:p=3 reserves:p=3", "auto", progress=False)
    for k in range(prob.n_frames):
        need = _independent_phase_one(B[k], c[k], prob.lower, prob.upper)
        if need > 1e-3:
            assert res.status[k] == "infeasible"
            assert np.isnan(res.activations[k]).all() and np.isnan(res.cost[k])
        elif res.status[k] == "optimal":
            assert np.abs(B[k] @ np.r_[res.activations[k], res.reserve_controls[k]] - c[k]).max() <= 1e-6 * max(
                1.0, np.abs(c[k]).max())


def test_auto_picks_newton_for_separable_costs():
    from bonemech.qp.solve import choose_solver

    prob = random_problem(2, 6, 2)
    for spec, expect in [("activation:p=2 reserves", "newton"), ("activation:p=3 reserves:p=3", "newton"),
                         ("minmax reserves:p=1", "linprog")]:
        terms = parse_cost(spec).terms(prob)
        assert choose_solver(terms, prob.n_frames, prob.n_unknowns)[0] == expect, spec
