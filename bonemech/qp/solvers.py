"""The solver registry of static optimization, and the public solver functions.

Shapes: ``F`` frames, ``C`` equality rows (coordinates), ``N`` unknowns ``x = [a; e]``.

The algorithms live in two modules:

- :mod:`bonemech.qp.separable`: the vectorised solver for separable strictly convex costs
  (semismooth Newton at p = 2, an interior-point method otherwise), all frames at once;
- :mod:`bonemech.qp.backends`: per-frame adapters to qpsolvers' backends, scipy's HiGHS
  (``"linprog"``), cvxpy, and the phase-one linear program.

Their public names are importable from here too.

The registry
------------
:data:`SOLVERS` maps each name usable as ``solve_static_optimization(..., solver=name)`` to a
:class:`Solver`. :func:`bonemech.qp.solve.solve_static_optimization` looks the name up here and
dispatches through the entry; :func:`available_solvers` and :func:`check_solver` read it.

The contract of an entry (a :class:`Solver`):

``name``
    The ``solver=`` name.
``refuse(name, terms, n_frames, n_unknowns, cost) -> str | None``
    Why the entry cannot solve this cost (a whole sentence naming ``name`` and ``cost`` and
    saying what to use instead), or None when it can. ``terms`` are the cost's primitive terms
    (:mod:`bonemech.qp.costs`); the caller raises :class:`~bonemech.errors.SolverError` with it.
``make(terms, B, c, lo, hi, *, tol, vectorized)``
    Prepares the solver on the whole problem: ``B`` (F, C, N), ``c`` (F, C), bounds ``lo, hi``
    (N,). It returns a callable:

    - ``batched=False``: ``solve(k, init) -> FrameSolution`` for frame ``k``, with ``init`` (N,)
      the previous frame's solution or None (a warm start the solver may ignore);
    - ``batched=True``: ``solve() -> list[FrameSolution]``, one per frame, all frames at once.

    Each frame's answer is a :class:`~bonemech.qp.results.FrameSolution` (status ``"optimal"``
    or ``"failed"``, reason, ``x`` (N,), ``duals`` (C,) with ``grad f(x) = B^T duals``). A solver
    reports failure rather than raising for one bad frame; the caller checks every ``x`` for
    finiteness and equilibrium, clips it to the bounds and sends failed frames to phase one and
    a fallback solver.
``batched``
    As above.
``package``
    The package that provides the solver when it is optional (``"qpsolvers"``), else None.
``summary``
    One line for listings.

To add a solver, write its ``make`` (and ``refuse``) in this file and call :func:`register_solver`
below the others; nothing else changes. qpsolvers' backends are registered by name from
:data:`QPSOLVERS_BACKENDS`; a backend qpsolvers reports as installed but that list does not name
gets the same entry when first asked for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from bonemech.errors import SolverError
from bonemech.qp.backends import (CvxpyFrameSolver, StandardQP, build_standard_qp, phase_one,
                                  solve_standard_frame, solve_standard_qp)
from bonemech.qp.costs import LeastSquaresTerm, MaxTerm, PowerTerm
from bonemech.qp.results import FrameSolution
from bonemech.qp.separable import separable_form, solve_quadratic_frame, solve_separable

__all__ = [
    "available_solvers", "check_solver", "separable_form", "solve_separable", "StandardQP",
    "build_standard_qp", "solve_standard_qp", "CvxpyFrameSolver", "phase_one", "term_family",
    "solve_quadratic_frame", "FrameSolution", "Solver", "SOLVERS", "register_solver", "get_solver",
    "QPSOLVERS_BACKENDS",
]


@dataclass(frozen=True)
class Solver:
    """One entry of :data:`SOLVERS`; the contract is in the module docstring."""

    name: str
    make: Callable
    refuse: Callable
    batched: bool = False
    package: str | None = None
    summary: str = ""


#: every solver by name, in registration order (bonemech's own first)
SOLVERS: dict[str, Solver] = {}


def register_solver(entry: Solver) -> Solver:
    """Add ``entry`` to :data:`SOLVERS` under ``entry.name`` (replacing one of that name)."""
    if not isinstance(entry, Solver):
        raise SolverError(f"register_solver: expected a Solver, found {type(entry).__name__}")
    SOLVERS[entry.name] = entry
    return entry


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


def _is_qp(terms) -> bool:
    """Whether a standard QP represents the cost (p in {1, 2}, least squares, max terms)."""
    family = term_family(terms)
    return family in ("linear", "quadratic") or (family == "separable_candidate"
                                                 and all(t.p == 2 for t in terms))


# --- the entries ---------------------------------------------------------------------------------
def _refuse_newton(name, terms, n_frames, n_unknowns, cost):
    if separable_form(terms, n_frames, n_unknowns) is None:
        return ("solver 'newton' needs a separable, strictly convex cost (every activation and control in "
                "exactly one power term with p > 1, e.g. 'activation:p=2 reserves'); found " + repr(cost)
                + "; use solver='auto'")
    return None


def _make_newton(terms, B, c, lo, hi, *, tol, vectorized):
    F, C, N = B.shape
    coef, shift, p = separable_form(terms, F, N)
    # at p = 2 the frames Newton does not finish (infeasible ones, mostly) go to phase one and
    # the caller's active-set QP fallback rather than to the interior point method
    method = "newton" if (p == 2).all() else "auto"

    def solve() -> list[FrameSolution]:
        if vectorized:
            x, lam, conv, _ = solve_separable(B, c, coef, shift, p, lo, hi, tol=tol, method=method)
        else:  # one frame at a time: the same answers, used to check the batch code
            x, lam, conv = np.empty((F, N)), np.empty((F, C)), np.zeros(F, bool)
            for k in range(F):
                sl = slice(k, k + 1)
                xk, lk, ck, _ = solve_separable(B[sl], c[sl], coef[sl], shift[sl], p, lo, hi, tol=tol,
                                                method=method)
                x[k], lam[k], conv[k] = xk[0], lk[0], ck[0]
        return [FrameSolution.optimal(x[k], lam[k]) if conv[k] else
                FrameSolution.failed("newton: not converged") for k in range(F)]

    return solve


def _refuse_linprog(name, terms, n_frames, n_unknowns, cost):
    if term_family(terms) != "linear":
        return (f"solver 'linprog' needs a linear cost (minmax, p=1 terms); found {cost!r}; "
                f"use solver='auto' or a QP solver")
    return None


def _refuse_qp(name, terms, n_frames, n_unknowns, cost):
    if not _is_qp(terms):
        return (f"solver {name!r} solves quadratic programs, but the cost {cost!r} has "
                f"non-quadratic terms (p > 2); use solver='cvxpy', 'newton' or 'auto'")
    return None


def _make_standard(name):
    """``make`` of a solver that takes one standard-form program a frame (:mod:`~bonemech.qp.backends`)."""

    def make(terms, B, c, lo, hi, *, tol, vectorized):
        def solve(k, init=None) -> FrameSolution:
            return solve_standard_frame(build_standard_qp(terms, k, B[k], c[k], lo, hi), name, init)

        return solve

    return make


def _make_cvxpy(terms, B, c, lo, hi, *, tol, vectorized):
    frame_solver = CvxpyFrameSolver(terms, B.shape[1], B.shape[2], lo, hi)

    def solve(k, init=None) -> FrameSolution:
        return frame_solver.solve_frame(k, B[k], c[k], init)

    return solve


def _accept_any(name, terms, n_frames, n_unknowns, cost):
    return None


def _qpsolvers_entry(name: str) -> Solver:
    return Solver(name, _make_standard(name), _refuse_qp, package="qpsolvers",
                  summary=f"qpsolvers' {name} backend, one standard-form QP a frame")


#: qpsolvers' backends bonemech knows by name (installed or not: an uninstalled one gets an
#: error saying how to install it)
QPSOLVERS_BACKENDS = ("proxsuite", "quadprog", "highs", "piqp", "qpoases", "qpalm", "cvxopt", "ecos",
                      "gurobi", "mosek", "hpipm", "qpswift", "scs", "osqp", "clarabel", "daqp")

register_solver(Solver("newton", _make_newton, _refuse_newton, batched=True,
                       summary="vectorised semismooth Newton (p = 2) / interior point, separable costs"))
register_solver(Solver("cvxpy", _make_cvxpy, _accept_any,
                       summary="cvxpy (Clarabel), any convex cost, one frame at a time"))
register_solver(Solver("linprog", _make_standard("linprog"), _refuse_linprog,
                       summary="scipy.optimize.linprog (HiGHS), linear costs"))
for _name in QPSOLVERS_BACKENDS:
    register_solver(_qpsolvers_entry(_name))
del _name


def _own_solvers() -> list[str]:
    return [n for n, s in SOLVERS.items() if s.package is None]


def available_solvers() -> list[str]:
    """Names usable as ``solver=``: bonemech's own and qpsolvers' installed backends."""
    import qpsolvers

    return [*_own_solvers(), *qpsolvers.available_solvers]


def check_solver(name: str) -> str:
    """Return ``name`` if usable, else raise :class:`SolverError` listing the available ones."""
    if not isinstance(name, str):
        raise SolverError(f"solver: expected a solver name (str), found {type(name).__name__}")
    if name == "auto" or (name in SOLVERS and SOLVERS[name].package is None):
        return name  # without importing qpsolvers and its backends (slow)
    import qpsolvers

    avail = available_solvers()
    if name in avail:
        return name
    if name in qpsolvers.solvers.__dict__.get("__all__", ()) or name in SOLVERS:
        hint = f"it is not installed; install it with `pip install qpsolvers[{name}]` (or `pip install {name}`)"
    else:
        hint = "it is not a known solver name"
    raise SolverError(f"solver: {name!r} is not available ({hint}); available: {['auto', *avail]}")


def get_solver(name: str, *, check: bool = True) -> Solver:
    """The registry entry of solver ``name``.

    ``check=True`` first refuses an unavailable name (:func:`check_solver`); ``check=False`` skips
    that (and the import of qpsolvers it needs), for a name already chosen among the installed
    ones: an uninstalled backend then fails frame by frame with the backend's message.
    """
    if check:
        name = check_solver(name)
    if name == "auto":
        raise SolverError("solver: 'auto' is a choice among the registered solvers, not one of them; "
                          "see bonemech.qp.solve.choose_solver")
    return SOLVERS.get(name) or _qpsolvers_entry(name)
