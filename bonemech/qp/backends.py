"""Adapters to the general solvers: per-frame standard-form programs for qpsolvers backends and
scipy's HiGHS, a cvxpy problem re-solved per frame, and phase one.

Shapes: ``C`` equality rows (coordinates), ``N`` unknowns ``x = [a; e]`` of one frame.

- :func:`build_standard_qp` / :func:`solve_standard_qp`: per-frame quadratic programs through
  qpsolvers (``osqp``, ``clarabel``, ``daqp``, ``proxsuite``, ``quadprog``, ``highs``, ... as
  installed) and linear programs through ``scipy.optimize.linprog`` (HiGHS) as ``"linprog"``;
- :class:`CvxpyFrameSolver`: general convex costs through cvxpy (Clarabel), built once with
  parameters and re-solved per frame;
- :func:`phase_one`: the L1-minimal extra generalized force a frame would need, a linear
  program that tells an infeasible frame from a solver failure.

They are registered by name in :mod:`bonemech.qp.solvers`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from bonemech.errors import SolverError
from bonemech.qp.costs import LeastSquaresTerm, MaxTerm, PowerTerm
from bonemech.qp.results import FrameSolution

__all__ = ["StandardQP", "build_standard_qp", "solve_standard_qp", "solve_standard_frame", "CvxpyFrameSolver",
           "phase_one"]

_SPARSE_SOLVERS = {"clarabel", "highs", "osqp", "scs", "piqp", "mosek", "gurobi", "ecos"}
# tight tolerances for the iterative solvers, so that they agree with the active-set ones
_SOLVER_OPTIONS = {
    "osqp": dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000, polish=True, verbose=False),
    "scs": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200000, verbose=False),
    "clarabel": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, verbose=False),
    "proxsuite": dict(eps_abs=1e-10, eps_rel=0, verbose=False),
}


_CVXPY_OPTIONS = {"CLARABEL": dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-11)}


# --- generic per-frame standard form -----------------------------------------------------------
@dataclass
class StandardQP:
    """``min 0.5 z^T P z + q^T z + r  s.t.  G z <= h, A z = b, lb <= z <= ub``; ``z = [x; aux]``."""

    P: np.ndarray
    q: np.ndarray
    r: float
    G: np.ndarray | None
    h: np.ndarray | None
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    n_x: int

    @property
    def is_linear(self) -> bool:
        return not self.P.any()


def build_standard_qp(terms, k: int, B_k, c_k, lo, hi) -> StandardQP:
    """Standard QP of frame ``k`` from primitive terms (p in {1, 2}, least squares, max).

    ``p = 1`` powers get one auxiliary ``u_i >= |x_i + d_i|`` each; a max term gets ``t >= x_i``.
    """
    N = B_k.shape[1]
    P_blocks, q_x, r = np.zeros((N, N)), np.zeros(N), 0.0
    aux_cost, rows, rhs = [], [], []  # rows of G as (x part, aux index, aux coefficient)
    for t in terms:
        if isinstance(t, PowerTerm):
            cf, d = t.coef[k], t.shift[k]
            if t.constant is not None:
                r += float(t.constant[k])
            if t.p == 2:
                P_blocks[np.arange(N), np.arange(N)] += 2 * cf
                q_x += 2 * cf * d
                r += float(np.sum(cf * d * d))
            elif t.p == 1:
                for i in np.flatnonzero(cf):
                    j = len(aux_cost)
                    aux_cost.append(cf[i])
                    e = np.zeros(N)
                    e[i] = 1.0
                    rows += [(e, j, -1.0), (-e, j, -1.0)]
                    rhs += [-d[i], d[i]]
            else:
                raise SolverError(f"a power term with p={t.p} is not a QP; use solver='cvxpy' or 'newton'")
        elif isinstance(t, LeastSquaresTerm):
            G, h = t.G[k], t.h[k]
            P_blocks += 2 * G.T @ G
            q_x += 2 * G.T @ h
            r += float(h @ h)
        elif isinstance(t, MaxTerm):
            j = len(aux_cost)
            aux_cost.append(t.weight)
            for i in t.index:
                e = np.zeros(N)
                e[i] = 1.0
                rows.append((e, j, -1.0))
                rhs.append(0.0)
    n_aux = len(aux_cost)
    n = N + n_aux
    P = np.zeros((n, n))
    P[:N, :N] = P_blocks
    q = np.concatenate([q_x, np.asarray(aux_cost, dtype=float)])
    if rows:
        G = np.zeros((len(rows), n))
        for m, (e, j, a) in enumerate(rows):
            G[m, :N] = e
            G[m, N + j] = a
        h = np.asarray(rhs, dtype=float)
    else:
        G = h = None
    A = np.zeros((B_k.shape[0], n))
    A[:, :N] = B_k
    lb = np.concatenate([lo, np.full(n_aux, -np.inf)])
    ub = np.concatenate([hi, np.full(n_aux, np.inf)])
    return StandardQP(P, q, r, G, h, A, np.asarray(c_k, float), lb, ub, N)


def solve_standard_qp(qp: StandardQP, solver: str, initvals=None):
    """Solve one standard QP/LP; returns ``(x (n_x,) or None, reason)``."""
    sol = solve_standard_frame(qp, solver, initvals)
    return sol.x, sol.reason


def solve_standard_frame(qp: StandardQP, solver: str, initvals=None) -> FrameSolution:
    """Solve one standard QP/LP with ``solver`` (``"linprog"`` or a qpsolvers backend name).

    Returns
    -------
    FrameSolution
        ``x`` (n_x,) and ``duals`` (C,) the multipliers of ``A z = b`` in the convention
        ``grad f(x) = A^T duals`` on the free unknowns (None when the backend reports none), or
        ``status="failed"`` with the backend's message as ``reason``.
    """
    if solver == "linprog":
        if not qp.is_linear:
            raise SolverError("solver 'linprog' needs a linear cost (min/max, p=1 terms); this cost is "
                              "quadratic, use a QP solver such as 'daqp' or 'clarabel'")
        from scipy.optimize import linprog  # imported when used: scipy.optimize is slow to import

        res = linprog(qp.q, A_ub=qp.G, b_ub=qp.h, A_eq=qp.A, b_eq=qp.b,
                      bounds=np.column_stack([qp.lb, qp.ub]), method="highs")
        if res.status == 0:
            # HiGHS's marginals are d(objective)/d(b_eq): the multipliers in our convention
            duals = getattr(getattr(res, "eqlin", None), "marginals", None)
            return FrameSolution.optimal(res.x[: qp.n_x], None if duals is None else np.asarray(duals, float))
        return FrameSolution.failed(f"linprog (HiGHS): {res.message}")
    import scipy.sparse as sp
    from qpsolvers import Problem, solve_problem

    P, G, A = qp.P, qp.G, qp.A
    if solver in _SPARSE_SOLVERS:
        P, A = sp.csc_matrix(P), sp.csc_matrix(A)
        G = None if G is None else sp.csc_matrix(G)
    init = None
    if initvals is not None and solver in ("osqp", "proxsuite", "scs", "quadprog"):
        init = np.concatenate([initvals, np.zeros(qp.P.shape[0] - qp.n_x)])
        init = np.clip(np.where(np.isfinite(init), init, 0.0), qp.lb, qp.ub)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            sol = solve_problem(Problem(P, qp.q, G, qp.h, A, qp.b, qp.lb, qp.ub), solver=solver,
                                initvals=init, **_SOLVER_OPTIONS.get(solver, {}))
        except Exception as exc:  # backends raise their own types
            return FrameSolution.failed(f"{solver}: {type(exc).__name__}: {exc}")
    if sol.found and sol.x is not None and np.isfinite(sol.x).all():
        # qpsolvers' Lagrangian adds y^T (A z - b): grad f = -A^T y
        duals = None if sol.y is None or np.size(sol.y) != qp.A.shape[0] else -np.asarray(sol.y, float)
        return FrameSolution.optimal(sol.x[: qp.n_x], duals)
    status = ""
    if sol.extras:
        info = sol.extras.get("info")
        status = str(sol.extras.get("status", getattr(info, "status", "")))
    return FrameSolution.failed(f"{solver}: no solution found{f' ({status})' if status else ''}")


class CvxpyFrameSolver:
    """A cvxpy problem built once with parameters (DPP) and re-solved frame by frame."""

    def __init__(self, terms, n_coords: int, n_unknowns: int, lo, hi, solver: str = "CLARABEL"):
        import cvxpy as cp

        self.terms, self.solver = terms, solver
        N = n_unknowns
        self.x = cp.Variable(N)
        self.B = cp.Parameter((n_coords, N))
        self.c = cp.Parameter(n_coords)
        expr = 0
        self._params = []
        for t in terms:
            if isinstance(t, PowerTerm):
                used = np.flatnonzero((t.coef > 0).any(axis=0))
                if used.size == 0:
                    continue
                cf = cp.Parameter(used.size, nonneg=True)
                # a parameter shift inside the power would break DPP (parameter times a
                # parameter-dependent atom), so it is a parameter only when it is not all zero
                d = cp.Parameter(used.size) if t.shift[:, used].any() else None
                z = self.x[used] if d is None else self.x[used] + d
                e = cp.abs(z) if t.p == 1 else (cp.square(z) if t.p == 2 else cp.power(cp.abs(z), t.p))
                expr = expr + cf @ e
                self._params.append((t, "power", used, cf, d))
            elif isinstance(t, LeastSquaresTerm):
                G = cp.Parameter(t.G.shape[1:])
                h = cp.Parameter(t.h.shape[1])
                expr = expr + cp.sum_squares(G @ self.x + h)
                self._params.append((t, "lsq", None, G, h))
            elif isinstance(t, MaxTerm):
                expr = expr + t.weight * cp.max(self.x[t.index])
        self._equilibrium = self.B @ self.x == self.c
        cons = [self._equilibrium]
        flo, fhi = np.isfinite(lo), np.isfinite(hi)
        if flo.any():
            cons.append(self.x[np.flatnonzero(flo)] >= lo[flo])
        if fhi.any():
            cons.append(self.x[np.flatnonzero(fhi)] <= hi[fhi])
        self.problem = cp.Problem(cp.Minimize(expr), cons)

    def solve(self, k: int, B_k, c_k, initvals=None):
        """Solve frame ``k``; returns ``(x or None, reason)``."""
        sol = self.solve_frame(k, B_k, c_k, initvals)
        return sol.x, sol.reason

    def solve_frame(self, k: int, B_k, c_k, initvals=None) -> FrameSolution:
        """Solve frame ``k``: a :class:`FrameSolution` with the equality multipliers as ``duals``
        (``grad f(x) = B^T duals``)."""
        import cvxpy as cp

        self.B.value, self.c.value = B_k, c_k
        for t, kind, used, a, b in self._params:
            if kind == "power":
                a.value = t.coef[k, used]
                if b is not None:
                    b.value = t.shift[k, used]
            else:
                a.value, b.value = t.G[k], t.h[k]
        if initvals is not None:
            self.x.value = initvals
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.problem.solve(solver=self.solver, **_CVXPY_OPTIONS.get(self.solver, {}))
        except cp.error.SolverError as exc:
            return FrameSolution.failed(f"cvxpy ({self.solver}): {exc}")
        if self.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.x.value is not None:
            y = self._equilibrium.dual_value
            # cvxpy's Lagrangian adds y^T (B x - c): grad f = -B^T y
            duals = None if y is None else -np.asarray(y, dtype=float).reshape(-1)
            return FrameSolution.optimal(np.asarray(self.x.value, dtype=float), duals)
        return FrameSolution.failed(f"cvxpy ({self.solver}): status {self.problem.status}")


# --- phase one ---------------------------------------------------------------------------------
def phase_one(B_k, c_k, lo, hi):
    """Smallest extra generalized forces (L1) that make one frame feasible.

    Solves ``min sum_i |s_i|  s.t.  B x + s = c, lo <= x <= hi`` with HiGHS.

    Returns
    -------
    s : ndarray (C,)
        Extra generalized force each coordinate needs, N m or N (0 where feasible).
    x : ndarray (N,)
        An unknown vector attaining it (used to list the muscles at their bounds).
    """
    C, N = B_k.shape
    cost = np.concatenate([np.zeros(N), np.ones(2 * C)])
    A = np.hstack([B_k, np.eye(C), -np.eye(C)])
    bounds = np.column_stack([np.concatenate([lo, np.zeros(2 * C)]),
                              np.concatenate([hi, np.full(2 * C, np.inf)])])
    from scipy.optimize import linprog

    res = linprog(cost, A_eq=A, b_eq=c_k, bounds=bounds, method="highs")
    if res.status != 0:
        raise SolverError(f"phase-one linear program failed: {res.message}")
    z = res.x
    return z[N:N + C] - z[N + C:], z[:N]
