"""The solver registry (bonemech.qp.solvers): its contract, and dispatch through it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bonemech.errors import SolverError
from bonemech.qp import solve_static_optimization
from bonemech.qp.results import FrameSolution
from bonemech.qp.solvers import (QPSOLVERS_BACKENDS, SOLVERS, Solver, available_solvers, check_solver,
                                 get_solver, register_solver)
from bonemech.qp.testing import random_problem


def test_every_entry_keeps_the_contract():
    for name, entry in SOLVERS.items():
        assert isinstance(entry, Solver) and entry.name == name
        assert callable(entry.make) and callable(entry.refuse) and entry.summary
    assert [n for n, s in SOLVERS.items() if s.package is None] == ["newton", "cvxpy", "linprog"]
    assert set(QPSOLVERS_BACKENDS) <= set(SOLVERS)
    assert available_solvers()[:3] == ["newton", "cvxpy", "linprog"]


def test_frame_solution_is_frozen():
    sol = FrameSolution.optimal(np.zeros(2), np.ones(1))
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.status = "failed"
    bad = FrameSolution.failed("x: no")
    assert (bad.status, bad.reason, bad.x, bad.duals) == ("failed", "x: no", None, None)


def test_unknown_and_wrong_names_are_refused():
    with pytest.raises(SolverError, match=r"'nosuch' is not available \(it is not a known solver name\)"):
        get_solver("nosuch")
    with pytest.raises(SolverError, match="expected a solver name"):
        check_solver(3)
    with pytest.raises(SolverError, match="'auto' is a choice"):
        get_solver("auto")
    with pytest.raises(SolverError, match="expected a Solver"):
        register_solver("newton")


def _frames(prob):
    B, c = prob.equality()
    return B, c, prob.lower, prob.upper


@pytest.mark.parametrize("name", ["newton", "cvxpy", *[s for s in ("daqp", "clarabel") if s in available_solvers()]])
def test_each_solver_returns_frame_solutions_with_duals(name):
    """Every entry answers with FrameSolutions whose duals satisfy grad f = B^T duals on the
    unknowns off their bounds (the convention of the registry), checked against the cost's gradient."""
    prob = random_problem(5, 12, 4, seed=3, passive_scale=5.0, smooth=True)
    from bonemech.qp.costs import parse_cost

    terms = parse_cost("activation:p=2 reserves").terms(prob)
    B, c, lo, hi = _frames(prob)
    entry = get_solver(name)
    assert entry.refuse(name, terms, prob.n_frames, prob.n_unknowns, "cost") is None
    solve = entry.make(terms, B, c, lo, hi, tol=1e-10, vectorized=True)
    sols = solve() if entry.batched else [solve(k, None) for k in range(prob.n_frames)]
    assert len(sols) == prob.n_frames
    coef = terms[0].coef + terms[1].coef  # activation and reserve terms act on disjoint unknowns
    shift = terms[0].shift + terms[1].shift
    for k, sol in enumerate(sols):
        assert isinstance(sol, FrameSolution) and sol.status == "optimal", sol.reason
        x = sol.x
        assert np.abs(B[k] @ x - c[k]).max() < 1e-6 * max(1, np.abs(c[k]).max())
        free = (x > lo + 1e-6) & (x < hi - 1e-6)
        grad = 2 * coef[k] * (x + shift[k])
        np.testing.assert_allclose((B[k].T @ sol.duals)[free], grad[free], atol=1e-5 * np.abs(grad).max())


def test_linprog_duals_follow_the_convention():
    prob = random_problem(3, 10, 3, seed=5, passive_scale=0.0, smooth=True)
    from bonemech.qp.costs import parse_cost

    terms = parse_cost("activation:p=1 reserves:p=1").terms(prob)
    B, c, lo, hi = _frames(prob)
    solve = get_solver("linprog").make(terms, B, c, lo, hi, tol=1e-10, vectorized=True)
    for k in range(prob.n_frames):
        sol = solve(k, None)
        assert sol.status == "optimal"
        # perturbing c changes the optimal value by duals . dc (HiGHS marginals)
        dc = 1e-6 * np.ones(prob.n_coords)
        from bonemech.qp.backends import build_standard_qp, solve_standard_frame

        qp = build_standard_qp(terms, k, B[k], c[k] + dc, lo, hi)
        x2 = solve_standard_frame(qp, "linprog").x
        val = lambda x: float(np.sum(terms[0].coef[k] * np.abs(x + terms[0].shift[k]))
                              + np.sum(terms[1].coef[k] * np.abs(x + terms[1].shift[k])))
        assert val(x2) - val(sol.x) == pytest.approx(sol.duals @ dc, rel=1e-3, abs=1e-12)


def test_a_registered_solver_is_dispatched_to(monkeypatch):
    """Adding a solver is one register_solver call: solve_static_optimization then uses it."""
    calls = []
    daqp_like = get_solver("cvxpy")

    def make(terms, B, c, lo, hi, *, tol, vectorized):
        inner = daqp_like.make(terms, B, c, lo, hi, tol=tol, vectorized=vectorized)

        def solve(k, init=None):
            calls.append(k)
            return inner(k, init)

        return solve

    monkeypatch.setitem(SOLVERS, "mine", Solver("mine", make, lambda *a: None, summary="test"))
    prob = random_problem(4, 10, 3, seed=1, passive_scale=5.0, smooth=True)
    res = solve_static_optimization(prob, solver="mine", progress=False)
    ref = solve_static_optimization(prob, solver="cvxpy", progress=False)
    assert calls == [0, 1, 2, 3] and (res.solver == "mine").all()
    np.testing.assert_array_equal(res.activations, ref.activations)


def test_a_solver_that_refuses_the_cost_names_it():
    prob = random_problem(2, 6, 2, seed=0)
    with pytest.raises(SolverError, match="solver 'daqp' solves quadratic programs"):
        solve_static_optimization(prob, "activation:p=3 reserves", solver="daqp", progress=False)
