"""Static optimization over all frames: pick an exact solver, solve, classify every frame.

Shapes: ``F`` frames, ``M`` muscles, ``A`` actuators, ``C`` coordinates, ``N = M + A``.
"""

from __future__ import annotations

import numpy as np

from bonemech.errors import DataError, SolverError
from bonemech.qp.costs import Cost, parse_cost, terms_value
from bonemech.qp.problem import StaticOptimizationProblem
from bonemech.qp.results import StaticOptimizationResult
from bonemech.qp.solvers import check_solver, get_solver, phase_one, separable_form, term_family

__all__ = ["solve_static_optimization", "choose_solver", "DEFAULT_QP_SOLVER", "result_from_unknowns",
           "describe_infeasible"]

#: fastest exact QP backend on the 92-muscle benchmark (benchmarks/bench_qp.py): daqp's dense
#: active-set method; clarabel (interior point) is the robust second choice.
DEFAULT_QP_SOLVER = "daqp"


#: the backends _default_qp_solver tries, in order, with the module each needs
_QP_BACKEND_MODULES = ((DEFAULT_QP_SOLVER, "daqp"), ("clarabel", "clarabel"), ("highs", "highspy"),
                       ("proxsuite", "proxsuite"), ("quadprog", "quadprog"), ("osqp", "osqp"))


def _default_qp_solver() -> str:
    """The first installed backend of :data:`_QP_BACKEND_MODULES`, else "cvxpy". Looked up
    with importlib's find_spec: importing qpsolvers (which imports every backend) costs a
    quarter of a second at start-up, and the fallback is seldom used."""
    from importlib.util import find_spec

    if find_spec("qpsolvers") is not None:
        for s, module in _QP_BACKEND_MODULES:
            if find_spec(module) is not None:
                return s
    return "cvxpy"


def choose_solver(terms, n_frames: int, n_unknowns: int) -> tuple[str, str]:
    """``(primary, fallback)`` solver names for a list of primitive terms.

    Measured on the gait2392 walk (benchmarks/bench_qp.py: 1500 frames, 92 muscles, 6 pelvis
    residual actuators, 23 coordinates): at p = 2 the vectorised ``newton`` path (semismooth Newton,
    exact to round-off) takes about 0.1 s for all frames against 0.45 s for daqp frame by frame
    (0.3 ms a frame), 1.8 ms a frame for clarabel and 7 ms for cvxpy; at p = 3 and 10 its vectorised
    interior-point method takes about 1 s against 25 ms a frame for cvxpy (which fails on most
    frames at p = 10). Hence: separable costs (every unknown in one power term with p > 1, e.g.
    OpenSim's ``activation:p=P reserves:p=P``) go to ``newton``, with :data:`DEFAULT_QP_SOLVER`
    (p = 2) or cvxpy for the frames it does not finish; other QP-representable costs (p in {1, 2},
    least squares, min/max blends) to :data:`DEFAULT_QP_SOLVER`; purely linear costs to
    ``linprog`` (HiGHS); anything else to cvxpy (Clarabel).
    """
    family = term_family(terms)
    if family == "linear":
        return "linprog", "cvxpy"
    if family == "separable_candidate" and separable_form(terms, n_frames, n_unknowns) is not None:
        quadratic = all(t.p == 2 for t in terms)
        return "newton", (_default_qp_solver() if quadratic else "cvxpy")
    if family == "quadratic" or (family == "separable_candidate" and all(t.p == 2 for t in terms)):
        return _default_qp_solver(), "clarabel"
    return "cvxpy", "cvxpy"


def describe_infeasible(s, x, problem, scale, k) -> str:
    """Why frame k has no solution: the extra generalized force each short coordinate
    needs (phase one), and for each of those the muscles that would help it but are
    already at full activation (or that no muscle acts on it at all)."""
    names = problem.coordinate_names
    order = [i for i in np.argsort(-np.abs(s)) if abs(s[i]) > 1e-9 * scale][:6]
    need = [f"{names[i]} {s[i]:+.4g}" for i in order]
    M = problem.n_muscles
    R = problem.moment_arms[k]  # (M, C)
    at_max = x[:M] >= problem.max_activation - 1e-7
    msg = (f"t = {problem.time[k]:.6g} s: no activations within the bounds produce the moments; extra "
           f"generalized force needed: {', '.join(need)}")
    parts = []
    for i in order:
        helps = R[:, i] * np.sign(s[i]) * problem.capacity[k] > 0  # more force from j would reduce the deficit
        if not helps.any():
            parts.append(f"{names[i]}: no muscle acts in that direction")
            continue
        sat = [problem.muscle_names[j] for j in np.flatnonzero(helps & at_max)]
        if sat:
            parts.append(f"{names[i]}: saturated {', '.join(sat[:8])}{' ...' if len(sat) > 8 else ''}")
    if parts:
        msg += "; " + "; ".join(parts)
    return msg


def _describe_failure(problem, k, why: str) -> str:
    """Why a frame on which the solvers failed has no result: the solver's message, the
    time, and the data that most likely made the problem ill-posed (the muscle with the
    largest passive force or capacity, the coordinate needing the largest generalized
    force)."""
    t = problem.time[k]
    _, c = problem.equality(slice(k, k + 1))
    i = int(np.argmax(np.abs(c[0])))
    msg = f"t = {t:.6g} s: {why}"
    if problem.n_muscles:
        pas, cap = np.abs(problem.passive[k]), problem.capacity[k]
        j = int(np.argmax(np.maximum(pas, cap)))
        msg += (f"; largest muscle force: {problem.muscle_names[j]!r} (passive {problem.passive[k, j]:.4g} N, "
                f"capacity {cap[j]:.4g} N)")
    return msg + f"; largest generalized force needed: {problem.coordinate_names[i]!r} ({c[0, i]:.4g})"


def _phase_one(B_k, c_k, lo, hi):
    """:func:`phase_one`, or ``(None, message)`` when its linear program fails."""
    if not (np.isfinite(B_k).all() and np.isfinite(c_k).all()):
        return None, "the frame's equilibrium has non-finite coefficients"
    try:
        return phase_one(B_k, c_k, lo, hi)
    except SolverError as exc:
        return None, str(exc)


def _quiet_overflow(fn):
    """Frames with absurd (finite) data, e.g. passive forces of a pose far outside the
    coordinate ranges, overflow inside the vectorised solvers; every solution is checked
    for finiteness and equilibrium before it is accepted, so those intermediate overflows
    only leave their own frame unsolved and are not worth a warning."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return fn(*args, **kwargs)

    return wrapper


@_quiet_overflow
def solve_static_optimization(
    problem: StaticOptimizationProblem,
    cost: "str | Cost" = "activation:p=2 reserves",
    solver: str = "auto",
    *,
    warm_start: bool = True,
    progress: bool = True,
    arrays=None,
    vectorized: bool = True,
    tol: float = 1e-10,
    feasibility_tol: float = 1e-7,
) -> StaticOptimizationResult:
    """Solve static optimization frame by frame.

    Parameters
    ----------
    problem : StaticOptimizationProblem
    cost : str or Cost
        Specification (see :func:`bonemech.qp.costs.parse_cost`); ``"activation:p=P reserves:p=P"``
        is OpenSim's StaticOptimization cost at ``activation_exponent = P``.
    solver : str
        ``"auto"``, ``"newton"`` (vectorised, separable costs: semismooth Newton at p = 2, an
        interior-point method otherwise), ``"linprog"``, ``"cvxpy"`` or a
        qpsolvers backend name (see :func:`bonemech.qp.solvers.available_solvers`).
    warm_start : bool
        Start each frame from the previous frame's solution (per-frame solvers that accept an
        initial guess). The vectorised ``newton`` path always starts each frame from its solved
        neighbours' multipliers (coarse-to-fine in time).
    progress : bool
        Show a rich progress bar over per-frame solves of more than 100 frames.
    arrays : mapping, optional
        Named arrays for the cost specification (``volume``, ``bending_A``, ...).
    vectorized : bool
        With ``solver="newton"``: all frames at once (True) or one frame at a time (False; same
        answers, used to check the batch code).
    tol : float
        Newton convergence: ``max|B x - c| <= tol * max(1, max|c|)``.
    feasibility_tol : float
        A frame is infeasible when its phase-one extra generalized forces exceed
        ``feasibility_tol * max(1, max|c|)`` in L1 norm.

    Returns
    -------
    StaticOptimizationResult
        Non-optimal frames have NaN activations, forces and controls. A frame whose data
        is invalid (``problem.frame_errors``) or on which every solver, phase one included,
        fails is ``"infeasible"`` with a reason naming the time, muscle and coordinate;
        the other frames are solved.
    """
    if not isinstance(problem, StaticOptimizationProblem):
        raise DataError(f"problem: expected a StaticOptimizationProblem, found {type(problem).__name__}")
    cost = parse_cost(cost, arrays)
    solver = check_solver(solver)
    terms = cost.terms(problem)
    F, C, N = problem.n_frames, problem.n_coords, problem.n_unknowns
    B, c = problem.equality()
    lo, hi = problem.lower, problem.upper
    scale = np.maximum(1.0, np.abs(c).max(axis=1))

    primary, fallback = choose_solver(terms, F, N)
    if solver != "auto":
        primary = solver
        if fallback == primary and primary not in ("cvxpy", "linprog"):
            fallback = "clarabel"  # a second exact QP backend (a no-op when primary is clarabel)
    entry = get_solver(primary, check=False)
    why_not = entry.refuse(primary, terms, F, N, cost)
    if why_not is not None:
        raise SolverError(why_not)
    X = np.full((F, N), np.nan)
    status = np.full(F, "optimal", dtype=object)
    reason = np.full(F, "", dtype=object)
    used = np.full(F, primary, dtype=object)
    p1 = np.full((F, C), np.nan)
    invalid = problem.frame_errors != ""
    status[invalid], reason[invalid], used[invalid] = "infeasible", problem.frame_errors[invalid], "none"
    todo = np.flatnonzero(~invalid)

    if entry.batched:
        sols = entry.make(terms, B, c, lo, hi, tol=tol, vectorized=vectorized)()
        conv = np.array([sol.status == "optimal" for sol in sols], dtype=bool)
        x = np.array([sol.x if sol.status == "optimal" else np.full(N, np.nan) for sol in sols],
                     dtype=float).reshape(F, N)
        conv &= ~invalid & np.isfinite(x).all(axis=1)
        X[conv] = x[conv]
        todo = np.flatnonzero(~conv & ~invalid)
        primary = fallback
        used[todo] = fallback
        # a frame Newton could not solve is often infeasible: check that first (one LP)
        still = []
        for k in todo:
            s, xs = _phase_one(B[k], c[k], lo, hi)
            if s is None:
                status[k], reason[k], used[k] = "infeasible", _describe_failure(problem, k, xs), "phase_one"
            elif np.abs(s).sum() > feasibility_tol * scale[k]:
                status[k], p1[k] = "infeasible", s
                reason[k] = describe_infeasible(s, xs, problem, scale[k], k)
                used[k] = "phase_one"
            else:
                still.append(k)
        todo = np.asarray(still, dtype=int)

    if todo.size:
        solve_frame = get_solver(primary, check=False).make(terms, B, c, lo, hi, tol=tol, vectorized=vectorized)
        solve_fallback = None
        bar = None
        if progress and todo.size > 100:
            from rich.progress import Progress

            bar = Progress(transient=True)
            bar.start()
            task = bar.add_task(f"static optimization ({primary})", total=todo.size)
        prev = None
        done_upto = 0
        try:
            for done_upto, k in enumerate(todo):
                init = prev if warm_start else None
                try:
                    sol = solve_frame(k, init)
                    xk, why = sol.x, sol.reason
                except (SolverError, ValueError, ArithmeticError) as exc:  # one bad frame never stops the run
                    xk, why = None, f"{primary}: {exc}"
                if xk is not None and not np.isfinite(xk).all():
                    xk, why = None, f"{primary}: non-finite solution"
                if xk is not None:
                    xk = np.clip(xk, lo, hi)  # solver tolerance; the residual below is honest
                    if np.abs(B[k] @ xk - c[k]).max() > 1e-6 * scale[k]:
                        why, xk = f"{primary}: solution violates equilibrium by " \
                                  f"{np.abs(B[k] @ xk - c[k]).max():.3g}", None
                if xk is None and fallback not in (primary, "cvxpy"):
                    # a second exact backend before giving the frame up
                    try:
                        if solve_fallback is None:
                            solve_fallback = get_solver(fallback, check=False).make(terms, B, c, lo, hi, tol=tol,
                                                                       vectorized=vectorized)
                        sol2 = solve_fallback(k, None)
                        xk2, why2 = sol2.x, sol2.reason
                    except (SolverError, ValueError, ArithmeticError) as exc:
                        xk2, why2 = None, f"{fallback}: {exc}"
                    if xk2 is not None and np.isfinite(xk2).all() and np.abs(B[k] @ np.clip(xk2, lo, hi) - c[k]).max() <= 1e-6 * scale[k]:
                        xk, used[k] = np.clip(xk2, lo, hi), fallback
                    else:
                        why = f"{why}; {why2}" if why2 else why
                if xk is None:
                    s, xs = _phase_one(B[k], c[k], lo, hi)
                    if s is None:
                        status[k], reason[k] = "infeasible", _describe_failure(problem, k, f"{why}; {xs}")
                    else:
                        p1[k] = s
                        if np.abs(s).sum() > feasibility_tol * scale[k]:
                            status[k], reason[k] = "infeasible", describe_infeasible(s, xs, problem, scale[k], k)
                        else:
                            status[k], reason[k] = "solver_failed", why
                    prev = None
                else:
                    X[k] = xk
                    prev = xk
                if bar is not None:
                    bar.advance(task)
        except KeyboardInterrupt as exc:
            # keep what is complete: the frames solved so far; the others were not reached
            from bonemech.errors import Interrupted

            status[todo[done_upto:]] = "interrupted"
            reason[todo[done_upto:]] = "the run was interrupted before this frame was solved"
            partial = result_from_unknowns(problem, terms, X, status, reason, p1, used, B, c)
            raise Interrupted(str(exc) or "interrupted", partial=partial,
                              signal_name=getattr(exc, "signal_name", "SIGINT")) from None
        finally:
            if bar is not None:
                bar.stop()

    return result_from_unknowns(problem, terms, X, status, reason, p1, used, B, c)


def result_from_unknowns(problem, terms, X, status, reason, p1, used, B, c) -> StaticOptimizationResult:
    """The result object from the unknowns X (F, N) and per-frame status, reason (F,), phase-one
    extra forces p1 (F, C), solver names (F,), with the equality B (F, C, N), c (F, C) and the
    primitive cost terms; frames that are not optimal get NaN unknowns, forces and cost."""
    M = problem.n_muscles
    F = problem.n_frames
    X = np.array(X, dtype=float)
    ok = status == "optimal"
    X[~ok] = np.nan
    a, e = X[:, :M], X[:, M:]
    Fm = problem.passive + a * problem.capacity
    residual = (B @ X[..., None])[..., 0] - c
    value = np.full(F, np.nan)
    if ok.any():
        value[ok] = terms_value(terms, np.where(ok[:, None], X, 0.0))[ok]
    return StaticOptimizationResult(
        time=problem.time.copy(), activations=a, forces=Fm, reserve_controls=e,
        reserve_forces=e * problem.optimal_force, status=status.astype(str), status_reason=reason.astype(str),
        residual=residual, cost=value, phase_one=p1, solver=used.astype(str),
        muscle_names=problem.muscle_names, actuator_names=problem.actuator_names,
        coordinate_names=problem.coordinate_names)
