"""Static optimization with ``reachable`` bounds: the frames solved in sequence, each frame's
activations restricted to what activation (or contraction) dynamics reach in one step from the
previous frame's solution.

Shapes: F frames, M muscles, C coordinates, A actuators, N = M + A unknowns.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bonemech.errors import DataError, Interrupted
from bonemech.muscle.bounds import ForceBounds, ReachableBounds, RigidReachableBounds
from bonemech.qp.costs import Cost, parse_cost
from bonemech.qp.problem import StaticOptimizationProblem
from bonemech.qp.solve import _phase_one, solve_static_optimization

__all__ = ["reachable_static_optimization"]


def reachable_static_optimization(parameters, length: np.ndarray, speed: np.ndarray, time: np.ndarray,
                                  problem: StaticOptimizationProblem, cost: Cost, solver: str = "auto", *,
                                  progress: bool = True, tendon: str = "rigid", include_passive: bool = False):
    """Static optimization with ``reachable`` bounds, frame by frame.

    ``tendon="rigid"`` (default): ``rigid_flv``'s capacity with the activation of each
    muscle restricted to what activation dynamics reach in one step from the previous
    frame's solved activation (:class:`~bonemech.muscle.bounds.RigidReachableBounds`); the
    unknowns are the activations. Frame 0 has the static range [a_min, 1], so the muscles
    start in equilibrium and able to produce the first frame's moments. The frames are first
    solved all at once without the rate limit; a frame whose unrestricted solution lies inside
    its reachable range is that solution (for a convex problem the optimum inside a smaller
    feasible set is the unrestricted optimum when it belongs to the set), and only the other
    frames are solved one by one.

    ``tendon="elastic"``: the state is activation and fibre length, the range the one of
    :class:`~bonemech.muscle.bounds.ReachableBounds` (contraction dynamics integrated with
    u = 0 and u = 1 over the step); the unknown of each muscle is the fraction s of its
    range; frame 0 has the static equilibrium range and the state after it the equilibrium
    state carrying its solved forces.

    A frame without a solution advances with the unknowns that come closest (the phase-one
    solution: the least extra generalized force), so the next frames start from the state
    nearest the motion. Ctrl-C raises :class:`~bonemech.errors.Interrupted` with the frames
    solved so far.

    Parameters
    ----------
    parameters : MuscleParameters
        Of the M muscles (:attr:`bonemech.model.model.Model.muscle_parameters`).
    length, speed : ndarray (F, M)
        Musculotendon lengths, m, and lengthening speeds, m/s.
    time : ndarray (F,)
        s.
    problem : StaticOptimizationProblem
        The problem of the frames (moment arms, generalized forces, actuators); its passive
        forces, capacities and activation bounds are replaced by the reachable ones.
    cost : Cost or str
        The objective (:func:`bonemech.qp.costs.parse_cost`); a cost with per-frame arrays
        (bending) is cut to each frame (:meth:`~bonemech.qp.costs.Cost.frames`).
    solver : str
        As :func:`~bonemech.qp.solve.solve_static_optimization`.
    progress : bool
        A progress bar over the frames.
    tendon : {"rigid", "elastic"}
    include_passive : bool
        ``"rigid"``: the passive fibre force in the bounds, as ``rigid_flv`` takes it.

    Returns
    -------
    (StaticOptimizationProblem, ForceBounds, StaticOptimizationResult)
        The problem with the bounds that were solved, those bounds (mode ``"reachable"``; extras
        ``activation`` and, rigid, ``activation_min``/``activation_max`` (F, M)) and the result.
    """
    cost = parse_cost(cost)
    if tendon not in ("rigid", "elastic"):
        raise DataError(f"reachable tendon: expected 'rigid' or 'elastic', found {tendon!r}")
    mp = parameters
    F, M = length.shape
    out = np.full((4, F, M), np.nan)
    act = np.full((F, M), np.nan)
    frames: list = []
    bar = task = None
    if progress and F > 1:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(TextColumn(f"static optimization, reachable bounds ({tendon} tendon)"), BarColumn(),
                       MofNCompleteColumn(), TimeRemainingColumn(), transient=True)
        bar.start()
        task = bar.add_task("frames", total=F)

    def solve_one(one, k):
        r = solve_static_optimization(one, cost.frames([k]), solver, progress=False)
        if r.status[0] == "optimal":
            return r, r.activations[0], r.forces[0]
        B, c = one.equality()
        _, xs = _phase_one(B[0], c[0], one.lower, one.upper)  # the closest the muscles can come
        if isinstance(xs, str):  # non-finite data or a failing LP: the least activation
            return r, one.min_activation.copy(), one.passive[0] + one.min_activation * one.capacity[0]
        x = np.clip(xs[:M], one.min_activation, one.max_activation)
        return r, x, one.passive[0] + x * one.capacity[0]

    try:
        if tendon == "rigid":
            return _reachable_rigid(mp, length, speed, time, problem, cost, solver, include_passive, bar, task)
        else:
            rb = ReachableBounds(mp, length, speed, time)
            zeros, ones = np.zeros(M), np.ones(M)
            state = None
            for k in range(F):
                pas, cap, fmin, fmax = rb.first_frame_bounds() if k == 0 else rb.bounds_at(k, state)
                out[:, k] = pas, cap, fmin, fmax
                one = dataclasses.replace(problem.subset([k]), passive=pas[None], capacity=cap[None],
                                          min_activation=zeros, max_activation=ones)
                r, _, force = solve_one(one, k)
                force = np.clip(force, fmin, fmax)
                state = rb.state_from_force(0, force) if k == 0 else rb.advance(k, state, force)
                act[k] = state.activation
                frames.append(r)
                if bar is not None:
                    bar.advance(task)
            fb = ForceBounds("reachable", out[0], out[1], out[2], out[3], {"activation": act, "tendon": "elastic"})
            problem = dataclasses.replace(problem, passive=out[0], capacity=out[1], min_activation=zeros,
                                          max_activation=ones)
    except Interrupted:
        raise  # already carries its partial result
    except KeyboardInterrupt as exc:
        partial = _stack_results(frames, problem, act, len(frames))
        raise Interrupted(str(exc) or "interrupted", partial=partial,
                          signal_name=getattr(exc, "signal_name", "SIGINT")) from None
    finally:
        if bar is not None:
            bar.stop()
    return problem, fb, _stack_results(frames, problem, act, F)


def _reachable_rigid(mp, length, speed, time, problem, cost, solver, include_passive, bar, task):
    """The ``tendon="rigid"`` branch of :func:`reachable_static_optimization` (see there)."""
    from bonemech.qp.solve import (_default_qp_solver, _describe_failure, _phase_one, describe_infeasible,
                                   result_from_unknowns)
    from bonemech.qp.solvers import (build_standard_qp, separable_form, solve_quadratic_frame, solve_standard_qp,
                                     term_family)

    F, M = length.shape
    rr = RigidReachableBounds(mp, length, speed, time, include_passive=include_passive)
    base = dataclasses.replace(problem, passive=rr.passive, capacity=rr.capacity)
    terms = cost.terms(base)
    B, c = base.equality()
    scale = np.maximum(1.0, np.abs(c).max(axis=1))
    lo_all, hi_all = base.lower, base.upper
    fam = term_family(terms)
    quadratic = fam == "quadratic" or (fam == "separable_candidate" and all(t.p == 2 for t in terms))
    # one frame at a time: a dense active-set QP (daqp) is the fastest exact method on a single frame
    if solver == "auto":
        qp_solver = _default_qp_solver() if quadratic else None
    else:
        qp_solver = solver if quadratic and solver not in ("newton", "cvxpy", "linprog") else None
    # separable costs (OpenSim's sum a^p + sum e^p): the dual Newton method, warm-started from the
    # previous frame's multipliers, takes 1-3 steps a frame
    sep = separable_form(terms, F, base.n_unknowns) if solver in ("auto", "newton") and fam == "separable_candidate" \
        else None
    if sep is not None and not (sep[2] == 2).all():
        sep = None  # p != 2: the general per-frame path
    lam_prev = None
    free = solve_static_optimization(base, cost, solver, progress=False)  # without the rate limit
    Xfree = np.hstack([free.activations, free.reserve_controls])
    N = base.n_unknowns
    X = np.full((F, N), np.nan)
    status = np.full(F, "interrupted", dtype=object)
    reason = np.full(F, "the run was interrupted before this frame was solved", dtype=object)
    p1 = np.full((F, base.n_coords), np.nan)
    used = np.full(F, "", dtype=object)
    out = np.full((4, F, M), np.nan)
    lows = np.full((F, M), np.nan)
    highs = np.full((F, M), np.nan)
    a_prev = None
    tol = 1e-9
    try:
        for k in range(F):  # sequential by nature: each frame starts from the last one's activation
            lo_a, hi_a = rr.activation_range(k, a_prev)
            lows[k], highs[k] = lo_a, hi_a
            out[:, k] = (rr.passive[k], rr.capacity[k], rr.passive[k] + lo_a * rr.capacity[k],
                         rr.passive[k] + hi_a * rr.capacity[k])
            lo, hi = lo_all.copy(), hi_all.copy()
            lo[:M], hi[:M] = lo_a, hi_a
            if base.frame_errors[k]:  # non-finite data: reported, and the next frame starts afresh
                status[k], reason[k], used[k] = "infeasible", base.frame_errors[k], "none"
                a_prev = None
                if bar is not None:
                    bar.advance(task)
                continue
            xk = Xfree[k]
            x, why, who = None, "", ""
            if free.status[k] == "optimal" and np.all(xk >= lo - tol) and np.all(xk <= hi + tol):
                x, who = np.clip(xk, lo, hi), str(free.solver[k])  # the unrestricted optimum is reachable
            if x is None and sep is not None:
                coef, shift, pw = sep
                xs_, lam_, conv_ = solve_quadratic_frame(B[k], c[k], coef[k], shift[k], lo, hi, lam0=lam_prev)
                if conv_:
                    x, who, lam_prev = xs_, "newton", lam_
                else:
                    lam_prev = None
            if x is not None:
                pass
            elif qp_solver is not None:
                x, why = solve_standard_qp(build_standard_qp(terms, k, B[k], c[k], lo, hi), qp_solver)
                who = qp_solver
                if x is not None:
                    x = np.clip(x, lo, hi)
                    if np.abs(B[k] @ x - c[k]).max() > 1e-6 * scale[k]:
                        x, why = None, f"{qp_solver}: solution violates equilibrium"
                if x is None and qp_solver != "clarabel":
                    x2, why2 = solve_standard_qp(build_standard_qp(terms, k, B[k], c[k], lo, hi), "clarabel")
                    if x2 is not None and np.abs(B[k] @ np.clip(x2, lo, hi) - c[k]).max() <= 1e-6 * scale[k]:
                        x, who = np.clip(x2, lo, hi), "clarabel"
                    elif why2:
                        why = f"{why}; {why2}"
            else:
                one = dataclasses.replace(base.subset([k]), min_activation=lo_a, max_activation=hi_a)
                r = solve_static_optimization(one, cost.frames([k]), solver, progress=False)
                who = str(r.solver[0])
                if r.status[0] == "optimal":
                    x = np.concatenate([r.activations[0], r.reserve_controls[0]])
                else:
                    why = str(r.status_reason[0])
            used[k] = who
            if x is not None:
                X[k], status[k], reason[k] = x, "optimal", ""
                a_k = x[:M]
            else:
                sk, xs = _phase_one(B[k], c[k], lo, hi)
                if sk is None:  # the phase-one LP failed too
                    status[k], reason[k], used[k] = "infeasible", _describe_failure(base, k, f"{why}; {xs}"), \
                        "phase_one"
                    a_prev = None
                    if bar is not None:
                        bar.advance(task)
                    continue
                p1[k] = sk
                if np.abs(sk).sum() > 1e-7 * scale[k]:
                    one = dataclasses.replace(base.subset([k]), min_activation=lo_a, max_activation=hi_a)
                    status[k] = "infeasible"
                    reason[k] = describe_infeasible(sk, xs, one, scale[k], 0) + (
                        " (within the activations reachable from the previous frame)" if k else "")
                else:
                    status[k], reason[k] = "solver_failed", why
                used[k] = "phase_one"
                a_k = np.clip(xs[:M], lo_a, hi_a)  # the closest the muscles can come: next frame starts there
            a_prev = a_k
            if bar is not None:
                bar.advance(task)
    except KeyboardInterrupt as exc:
        partial = result_from_unknowns(base, terms, X, status, reason, p1, used, B, c)
        raise Interrupted(str(exc) or "interrupted", partial=partial,
                          signal_name=getattr(exc, "signal_name", "SIGINT")) from None
    res = result_from_unknowns(base, terms, X, status, reason, p1, used, B, c)
    fb = ForceBounds("reachable", out[0], out[1], out[2], out[3],
                     {"activation": res.activations, "activation_min": lows, "activation_max": highs,
                      "tendon": "rigid"})
    return base, fb, res


def _stack_results(frames, problem, act, done):
    """One result from per-frame results (frames beyond ``done`` not reached: interrupted)."""
    from bonemech.qp.results import StaticOptimizationResult

    F = problem.n_frames
    M, A, C = problem.n_muscles, problem.n_actuators, problem.n_coords

    def col(attr, shape, fill=np.nan, dtype=float):
        a = np.full((F,) + shape, fill, dtype=dtype)
        for k, r in enumerate(frames[:done]):
            a[k] = getattr(r, attr)[0]
        return a

    status = col("status", (), "interrupted", object)
    reason = col("status_reason", (), "the run was interrupted before this frame was solved", object)
    ok = status == "optimal"
    activations = np.where(ok[:, None], act, np.nan)  # the activations the dynamics reach
    return StaticOptimizationResult(
        time=problem.time.copy(), activations=activations, forces=col("forces", (M,)),
        reserve_controls=col("reserve_controls", (A,)), reserve_forces=col("reserve_forces", (A,)),
        status=status.astype(str), status_reason=reason.astype(str), residual=col("residual", (C,)),
        cost=col("cost", ()), phase_one=col("phase_one", (C,)), solver=col("solver", (), "", object).astype(str),
        muscle_names=problem.muscle_names, actuator_names=problem.actuator_names,
        coordinate_names=problem.coordinate_names)
