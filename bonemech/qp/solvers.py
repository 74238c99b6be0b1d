"""Solvers for the per-frame static-optimization problem.

Shapes: ``F`` frames, ``C`` equality rows (coordinates), ``N`` unknowns ``x = [a; e]``.

Three families, chosen from the kinds of primitive terms in the cost
(:mod:`bonemech.qp.costs`):

- ``"newton"``: the structure-exploiting path for separable strictly convex costs
  ``sum_i c_i |x_i + d_i|^p_i`` with box bounds and ``C`` equalities ``B x = c``. The KKT
  conditions give ``x_i(lambda) = clip(g_i((B^T lambda)_i), lo_i, hi_i)`` with ``g_i`` the
  inverse of ``f_i'``; the multipliers ``lambda`` (C,) maximise the concave dual function, which
  is done by a damped semismooth Newton method (Armijo backtracking on the dual), vectorised
  over frames. Frames that do not converge go to a generic solver.
- per-frame quadratic programs through qpsolvers (``osqp``, ``clarabel``, ``daqp``,
  ``proxsuite``, ``quadprog``, ``highs``, ... as installed), linear programs through
  ``scipy.optimize.linprog`` (HiGHS) as ``"linprog"``, and general convex costs through
  ``"cvxpy"`` (Clarabel), built once with parameters and re-solved per frame.
- :func:`phase_one`: the L1-minimal extra generalized force a frame would need, a linear
  program that tells an infeasible frame from a solver failure.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from bonemech.errors import SolverError
from bonemech.qp.costs import LeastSquaresTerm, MaxTerm, PowerTerm

__all__ = [
    "available_solvers", "check_solver", "separable_form", "solve_separable", "StandardQP",
    "build_standard_qp", "solve_standard_qp", "CvxpyFrameSolver", "phase_one", "term_family",
]

#: bonemech's own solver names beside qpsolvers'
OWN_SOLVERS = ("newton", "cvxpy", "linprog")
_SPARSE_SOLVERS = {"clarabel", "highs", "osqp", "scs", "piqp", "mosek", "gurobi", "ecos"}
# tight tolerances for the iterative solvers, so that they agree with the active-set ones
_SOLVER_OPTIONS = {
    "osqp": dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000, polish=True, verbose=False),
    "scs": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200000, verbose=False),
    "clarabel": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, verbose=False),
    "proxsuite": dict(eps_abs=1e-10, eps_rel=0, verbose=False),
}


_CVXPY_OPTIONS = {"CLARABEL": dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-11)}


def available_solvers() -> list[str]:
    """Names usable as ``solver=``: bonemech's own and qpsolvers' installed backends."""
    import qpsolvers

    return [*OWN_SOLVERS, *qpsolvers.available_solvers]


def check_solver(name: str) -> str:
    """Return ``name`` if usable, else raise :class:`SolverError` listing the available ones."""
    import qpsolvers

    if not isinstance(name, str):
        raise SolverError(f"solver: expected a solver name (str), found {type(name).__name__}")
    avail = available_solvers()
    if name == "auto" or name in avail:
        return name
    if name in qpsolvers.solvers.__dict__.get("__all__", ()) or name in (
            "proxsuite", "quadprog", "highs", "piqp", "qpoases", "qpalm", "cvxopt", "ecos", "gurobi",
            "mosek", "hpipm", "qpswift", "scs", "osqp", "clarabel", "daqp"):
        hint = f"it is not installed; install it with `pip install qpsolvers[{name}]` (or `pip install {name}`)"
    else:
        hint = "it is not a known solver name"
    raise SolverError(f"solver: {name!r} is not available ({hint}); available: {['auto', *avail]}")


# --- classification of the cost ----------------------------------------------------------------
def term_family(terms) -> str:
    """``"separable"``, ``"linear"``, ``"quadratic"`` or ``"convex"`` for a list of primitive terms.

    ``separable`` means every term is a power with ``p > 1`` and the merged per-variable form exists
    (see :func:`separable_form`); ``linear`` means only ``p = 1`` powers and max terms (a linear
    program); ``quadratic`` means every term is representable in a QP (``p`` in {1, 2}, least squares,
    max terms); anything else needs cvxpy.
    """
    if all(isinstance(t, PowerTerm) and t.p > 1 for t in terms):
        return "separable_candidate"
    if all((isinstance(t, PowerTerm) and t.p == 1) or isinstance(t, MaxTerm) for t in terms):
        return "linear"
    if all((isinstance(t, PowerTerm) and t.p in (1, 2)) or isinstance(t, (LeastSquaresTerm, MaxTerm))
           for t in terms):
        return "quadratic"
    return "convex"


def separable_form(terms, n_frames: int, n_unknowns: int):
    """Merge power terms into one ``c_i |x_i + d_i|^p_i`` per unknown.

    Returns
    -------
    (coef (F, N), shift (F, N), p (N,)) or None
        None when a term is not a power, when two different powers (or non-quadratic powers)
        act on the same unknown, or when some unknown has no strictly positive coefficient (the
        Newton path needs strict convexity in every unknown).
    """
    coef = np.zeros((n_frames, n_unknowns))
    shift = np.zeros((n_frames, n_unknowns))
    p = np.zeros(n_unknowns)
    for t in terms:
        if not isinstance(t, PowerTerm) or t.p <= 1:
            return None
        used = (t.coef > 0).any(axis=0)
        clash = used & (p > 0)
        if clash.any():
            if t.p != 2 or (p[clash] != 2).any():
                return None
            # sum of quadratics: c1 (x + d1)^2 + c2 (x + d2)^2 = (c1 + c2)(x + d)^2 + const
            cs = coef[:, clash] + t.coef[:, clash]
            shift[:, clash] = np.divide(coef[:, clash] * shift[:, clash] + t.coef[:, clash] * t.shift[:, clash],
                                        cs, out=np.zeros_like(cs), where=cs > 0)
            coef[:, clash] = cs
        new = used & ~clash
        coef[:, new] = t.coef[:, new]
        shift[:, new] = t.shift[:, new]
        p[new] = t.p
    if (p == 0).any() or (coef <= 0).any():
        return None
    return coef, shift, p


# --- the structure-exploiting Newton path ------------------------------------------------------
def _primal(y, coef, shift, p, lo, hi):
    """x(y) = clip(g(y)) and dx/dy (0 where clipped); all (F, N)."""
    cp_ = coef * p
    ay = np.abs(y) / cp_
    inv = 1.0 / (p - 1.0)
    mag = ay ** inv
    xu = -shift + np.sign(y) * mag
    x = np.clip(xu, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        # d/dy (|y|/cp)^(1/(p-1)) = inv * (|y|/cp)^(inv-1) / cp ; infinite at y = 0 when p > 2
        dx = inv * ay ** (inv - 1.0) / cp_
    dx = np.where(np.isfinite(dx), dx, 1e300)
    free = (xu > lo) & (xu < hi)
    return x, np.where(free, np.minimum(dx, 1e12 * (1.0 / cp_ + 1.0)), 0.0)


def _dual(x, lam, coef, shift, p, B, c):
    f = np.sum(coef * np.abs(x + shift) ** p, axis=1)
    return f + np.einsum("kc,kc->k", lam, c - np.einsum("kcn,kn->kc", B, x))


def solve_separable(B, c, coef, shift, p, lo, hi, *, lam0=None, tol=1e-10, max_iter=60):
    """Solve ``min sum_i c_i |x_i + d_i|^p_i  s.t.  B x = c, lo <= x <= hi`` for all frames at once.

    Parameters
    ----------
    B : ndarray, shape (F, C, N)
    c : ndarray, shape (F, C)
    coef, shift : ndarray, shape (F, N)
        ``coef > 0``.
    p : ndarray, shape (N,)
        Exponents, all > 1.
    lo, hi : ndarray, shape (N,)
        Bounds (may be infinite).
    lam0 : ndarray, shape (F, C), optional
        Starting multipliers (warm start); default from the unbounded quadratic estimate.
    tol : float
        Convergence when ``max|B x - c| <= tol * max(1, max|c|)`` per frame.

    Returns
    -------
    x : ndarray (F, N)
        Within the bounds exactly (clipped by construction).
    lam : ndarray (F, C)
        Equality multipliers (``f'(x) = B^T lambda`` on free unknowns).
    converged : ndarray of bool (F,)
    iterations : int
    """
    F, C, N = B.shape
    scale = np.maximum(1.0, np.abs(c).max(axis=1))
    Bt = np.swapaxes(B, 1, 2)
    eye = np.eye(C)
    if lam0 is None:
        # exact for p = 2 when no bound is active: lambda = (B W B^T)^-1 (c + B d), W = 1/(2 coef)
        W = 1.0 / (2.0 * coef)
        J = (B * W[:, None, :]) @ Bt + 1e-12 * eye
        lam = np.linalg.solve(J, (c + np.einsum("kcn,kn->kc", B, shift))[..., None])[..., 0]
    else:
        lam = np.array(lam0, dtype=float, copy=True)
    lo = np.broadcast_to(lo, (F, N))
    hi = np.broadcast_to(hi, (F, N))
    x, D = _primal(np.einsum("knc,kc->kn", Bt, lam), coef, shift, p, lo, hi)
    r = c - np.einsum("kcn,kn->kc", B, x)
    d = _dual(x, lam, coef, shift, p, B, c)
    converged = np.abs(r).max(axis=1) <= tol * scale
    it = 0
    for it in range(1, max_iter + 1):
        act = np.flatnonzero(~converged)
        if act.size == 0:
            break
        Ba, Bta = B[act], Bt[act]
        J = (Ba * D[act][:, None, :]) @ Bta
        # Levenberg term keeps J invertible when most unknowns sit on their bounds
        mu = 1e-10 * np.trace(J, axis1=1, axis2=2)[:, None, None] / C + 1e-14
        step = np.linalg.solve(J + mu * eye, r[act][..., None])[..., 0]
        slope = np.einsum("kc,kc->k", r[act], step)
        t = np.ones(act.size)
        pending = np.ones(act.size, dtype=bool)
        lam_new = lam[act].copy()
        x_new, D_new, r_new, d_new = x[act].copy(), D[act].copy(), r[act].copy(), d[act].copy()
        for _ in range(40):
            idx = np.flatnonzero(pending)
            if idx.size == 0:
                break
            sub = act[idx]
            lt = lam[sub] + t[idx, None] * step[idx]
            xt, Dt = _primal(np.einsum("knc,kc->kn", Bt[sub], lt), coef[sub], shift[sub], p, lo[sub], hi[sub])
            dt = _dual(xt, lt, coef[sub], shift[sub], p, B[sub], c[sub])
            rt = c[sub] - np.einsum("kcn,kn->kc", B[sub], xt)
            # accept on Armijo ascent of the dual, or when the residual is already at tolerance
            ok = (dt >= d[sub] + 1e-4 * t[idx] * slope[idx] - 1e-15 * np.abs(d[sub])) | (
                np.abs(rt).max(axis=1) <= tol * scale[sub])
            acc = idx[ok]
            lam_new[acc], x_new[acc], D_new[acc] = lt[ok], xt[ok], Dt[ok]
            r_new[acc], d_new[acc] = rt[ok], dt[ok]
            pending[acc] = False
            t[idx[~ok]] *= 0.5
        lam[act], x[act], D[act], r[act], d[act] = lam_new, x_new, D_new, r_new, d_new
        converged[act] = np.abs(r_new).max(axis=1) <= tol * scale[act]
    return x, lam, converged, it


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
    if solver == "linprog":
        if not qp.is_linear:
            raise SolverError("solver 'linprog' needs a linear cost (min/max, p=1 terms); this cost is "
                              "quadratic, use a QP solver such as 'daqp' or 'clarabel'")
        res = linprog(qp.q, A_ub=qp.G, b_ub=qp.h, A_eq=qp.A, b_eq=qp.b,
                      bounds=np.column_stack([qp.lb, qp.ub]), method="highs")
        if res.status == 0:
            return res.x[: qp.n_x], ""
        return None, f"linprog (HiGHS): {res.message}"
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
            return None, f"{solver}: {type(exc).__name__}: {exc}"
    if sol.found and sol.x is not None and np.isfinite(sol.x).all():
        return sol.x[: qp.n_x], ""
    status = ""
    if sol.extras:
        info = sol.extras.get("info")
        status = str(sol.extras.get("status", getattr(info, "status", "")))
    return None, f"{solver}: no solution found{f' ({status})' if status else ''}"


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
        cons = [self.B @ self.x == self.c]
        flo, fhi = np.isfinite(lo), np.isfinite(hi)
        if flo.any():
            cons.append(self.x[np.flatnonzero(flo)] >= lo[flo])
        if fhi.any():
            cons.append(self.x[np.flatnonzero(fhi)] <= hi[fhi])
        self.problem = cp.Problem(cp.Minimize(expr), cons)

    def solve(self, k: int, B_k, c_k, initvals=None):
        """Solve frame ``k``; returns ``(x or None, reason)``."""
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
            return None, f"cvxpy ({self.solver}): {exc}"
        if self.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.x.value is not None:
            return np.asarray(self.x.value, dtype=float), ""
        return None, f"cvxpy ({self.solver}): status {self.problem.status}"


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
    res = linprog(cost, A_eq=A, b_eq=c_k, bounds=bounds, method="highs")
    if res.status != 0:
        raise SolverError(f"phase-one linear program failed: {res.message}")
    z = res.x
    return z[N:N + C] - z[N + C:], z[:N]
