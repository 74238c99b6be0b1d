"""Limb-collapse search: how many body weights can a limb carry in a static pose?

After Wiseman, Charles & Hutchinson (2024, seed 003) and Bishop, Cuff & Hutchinson
(2021): a single-support pose is held static (zero speeds and accelerations); a
vertical ground reaction force (vGRF) of ``k`` body weights is applied to the stance
foot and ``k`` is raised in steps (0.2 BW from 0.2 BW in the paper) until static
optimization has no solution. Then the exact threshold between the last feasible and
the first failing step is found by one linear program.

Load step ``k`` (conventions)
-----------------------------
- Body weight ``BW = m_body |g_model|`` with ``m_body`` the model's total mass.
- GRF on the stance-foot body at the centre of pressure ``P`` (ground frame):
  ``k BW (e_up + ml_ratio e_ml)``; ``e_up = -g/|g|``; ``e_ml`` is the ground z axis
  (OpenSim: x forward, y up, z to the right) pointing from ``P`` towards the whole-body
  centre of mass, i.e. medially for a foot lateral of the centre of mass (the sign
  of ``ml_ratio`` flips it); no antero-posterior component. Default ``P``: the midpoint
  of the centres of mass of the two foot bodies (seed 003: pes and digits).
- Gravity is scaled to ``k g`` so the body's weight equals the vertical GRF (force
  balance; 1.6 BW of a 34.7 kg body is 544.5 N and g = 15.69 m/s^2).
- Static pose, so the generalized forces are linear in ``k``:
  ``tau(k) = k tau_1`` with ``tau_1`` the inverse dynamics at one body weight.
- Unknowns and equilibrium are those of :mod:`bonemech.qp.problem`:
  ``R^T (passive + a capacity) + S^T (f e) = k tau_1`` on the unlocked coordinates
  (the ones named; the others are locked at the pose), ``a`` in
  ``[min_activation, 1]``; the muscle bounds (``capacity``, ``passive``) do not depend
  on ``k`` because the pose does not change.
- The threshold ``k*`` is the largest ``k`` for which some ``(a, e)`` within the bounds
  satisfies the equilibrium: a linear program in ``(a, e, k)``. The feasible ``k`` form an
  interval (the feasible set is convex), so every step below ``k*`` is feasible and
  every step above it fails.
- Residual actuators (``actuators=``) are penalised by ``reserves:p=2,weight=1000``
  unless the cost names them. A pelvis (root) residual can never stand in for a muscle:
  no muscle length changes when the whole body moves rigidly, so the root residuals
  are exactly the moment the pose's own imbalance needs (centre of mass not above the
  centre of pressure) and grow linearly with ``k``. ``residual_tolerance`` bounds them:
  ``None`` (default) keeps the actuators' own control bounds (what OpenSim's static
  optimization would use), a number bounds every actuator's force (N) or moment (N m),
  ``"hicks"`` uses Hicks et al. (2015): forces below 5% of the applied vGRF, moments
  below 1% of the centre-of-mass height times the vGRF. Every row reports the ratio of
  the largest residual to the Hicks limit.
- Muscle groups: a muscle belongs to the group of the unlocked, non-root coordinate
  about which it has the largest moment arm at the pose, and the sign of that arm
  ("ankle plantarflexors" = negative moment arm about ``ankle_angle_r``).
- Limiting muscles at the threshold: those whose upper activation bound has a non-zero
  dual value in the linear program (raising their maximal force would raise ``k*``),
  ranked by ``dk*/dF_max``.

Shapes: ``M`` muscles, ``C`` unlocked coordinates, ``A`` actuators, ``n`` load steps.

Modules: :mod:`~bonemech.studies.collapse_setup` (the pose and the :class:`CollapseSetup`),
:mod:`~bonemech.studies.collapse_lp` (the threshold LP), :mod:`~bonemech.studies.collapse_report`
(the rows and the :class:`CollapseResult`) and this one (the search and its command); every
public name is importable from here.
"""

from __future__ import annotations

import csv
import json
import math
import time as _time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from bonemech.errors import DataError
from bonemech.model.model import Model
from bonemech.studies.collapse_lp import LPThreshold, collapse_threshold_lp
from bonemech.studies.collapse_report import CollapseResult, _jsonable
from bonemech.studies.collapse_report import step_row as _row
from bonemech.studies.collapse_setup import (ML_RATIO, NAMED_POSES, CollapseSetup, collapse_setup, load_pose,
                                             muscle_groups)

__all__ = [
    "CollapseSetup", "CollapseResult", "LPThreshold", "collapse_setup", "collapse_search",
    "collapse_threshold_lp", "load_pose", "NAMED_POSES", "muscle_groups",
]

RESERVE_WEIGHT = 1000.0  # weight of the residuals' reserves:p=2 term when the cost does not name them


def _factors(start, step, max_factor) -> np.ndarray:
    for name, v in (("start", start), ("step", step), ("max", max_factor)):
        if not np.isfinite(v):
            raise DataError(f"{name}: expected a finite number of body weights, found {v!r}")
    if step <= 0:
        raise DataError(f"step: expected a positive number of body weights (e.g. 0.2), found {step!r}")
    if start <= 0:
        raise DataError(f"start: expected a positive number of body weights (e.g. 0.2), found {start!r}")
    if max_factor < start:
        raise DataError(f"max: expected at least start ({start!r}), found {max_factor!r}")
    n = int(math.floor((max_factor - start) / step + 1e-9)) + 1
    if n > 100000:
        raise DataError(f"step: {n} steps from {start} to {max_factor} BW; take a larger step")
    return np.round(start + step * np.arange(n), 10)


def collapse_search(
    model: Model | str | Path,
    pose,
    *,
    time: float | None = None,
    stance_foot: str = "calcn_r",
    foot_bodies: Sequence[str] | None = None,
    unlocked: Sequence[str] | None = None,
    start: float = 0.2,
    step: float = 0.2,
    max_factor: float = 6.0,
    ml_ratio: float = ML_RATIO,
    cop=None,
    bounds: str = "rigid_flv",
    cost: str = "activation:p=2",
    actuators=None,
    residual_tolerance=None,
    solver: str = "auto",
    stop_at_failure: bool = True,
    out: str | Path | None = None,
    progress: bool = True,
    callback: Callable[[dict], None] | None = None,
    setup: CollapseSetup | None = None,
) -> CollapseResult:
    """Incremental vertical-GRF failure test of a static pose, and its exact LP threshold.

    Load factors ``start, start + step, ... <= max_factor`` (body weights) are solved in
    turn as static optimization (``cost``; residual actuators get ``reserves:p=2,weight=1000``
    unless the cost names them) until the first failing step (``stop_at_failure``): a
    step fails when the QP layer reports it infeasible or a residual exceeds
    ``residual_tolerance``. Then :func:`collapse_threshold_lp` gives the exact threshold.
    Setup options: see :func:`collapse_setup`.

    ``out``: folder; rows are appended to ``collapse.csv`` as they are computed, and
    ``collapse.json`` and ``collapse_heatmap.png`` are written at the end. ``callback(row)``
    is called after each step. Ctrl-C (KeyboardInterrupt, also from the callback) stops the
    search and returns (and writes) the rows already computed, with ``interrupted=True``.
    """
    import contextlib

    from bonemech.io.outputs import atomic_file, run_outputs

    factors = _factors(start, step, max_factor)
    with contextlib.ExitStack() as stack:
        # one run in ``out``: files complete or absent, run.json last (bonemech.io.outputs)
        run = stack.enter_context(run_outputs(
            out, "collapse", inputs={"model": model if isinstance(model, (str, Path)) else getattr(model, "source", None),
                                     "pose": pose if isinstance(pose, (str, Path)) and Path(str(pose)).is_file() else None},
            options=dict(pose=str(pose), time=time, stance_foot=stance_foot, start=start, step=step,
                         max_factor=max_factor, bounds=bounds, cost=cost)))
        result = _collapse_search(model, pose, factors, time=time, stance_foot=stance_foot, foot_bodies=foot_bodies,
                                  unlocked=unlocked, ml_ratio=ml_ratio, cop=cop, bounds=bounds, cost=cost,
                                  actuators=actuators, residual_tolerance=residual_tolerance, solver=solver,
                                  stop_at_failure=stop_at_failure, out=out, progress=progress, callback=callback,
                                  setup=setup, stack=stack, atomic_file=atomic_file)
        if run is not None:
            run.set_frames(steps=len(result.rows), feasible=int(result.feasible.sum()) if result.rows else 0)
            if result.interrupted:
                run.note("interrupted by the user: the rows computed are kept")
                run.final_status = "interrupted"
    if run is not None:
        result.files = [Path(f) for f in run.files] + [run.manifest_path]
    return result


def _collapse_search(model, pose, factors, *, time, stance_foot, foot_bodies, unlocked, ml_ratio, cop, bounds,
                     cost, actuators, residual_tolerance, solver, stop_at_failure, out, progress, callback, setup,
                     stack, atomic_file):
    from bonemech.qp import solve_static_optimization

    t0 = _time.perf_counter()
    if setup is None:
        setup = collapse_setup(model, pose, time=time, stance_foot=stance_foot, foot_bodies=foot_bodies,
                               unlocked=unlocked, ml_ratio=ml_ratio, cop=cop, bounds=bounds, actuators=actuators,
                               residual_tolerance=residual_tolerance)
    from bonemech.qp.costs import CompositeCost, ReserveCost, parse_cost

    objective = parse_cost(cost)  # once; a bad cost fails before the first step
    if setup.actuator_names and "reserves" not in objective.names:
        objective = CompositeCost([objective, ReserveCost(p=2, weight=RESERVE_WEIGHT)])
    rows: list[dict] = []
    acts: list[np.ndarray] = []
    csv_path = None
    writer = fh = None
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        csv_path = Path(out) / "collapse.csv"
    con = None
    if progress:
        from rich.console import Console

        con = Console(soft_wrap=True)
        con.print(f"[bold]{setup.model.name}[/bold]: {setup.pose_source}; bounds {setup.bounds}; "
                  f"BW {setup.body_weight:.1f} N; CoP {np.round(setup.cop, 4).tolist()} on {setup.stance_foot}; "
                  f"{len(setup.unlocked)} unlocked coordinates", highlight=False)
        con.print(f"{'factor':>7} {'force N':>9} {'feasible':>8} {'sum a^2':>9} {'max a':>6}  "
                  f"largest activations / reason", highlight=False)
    interrupted = False
    try:
        for k in factors:
            res = solve_static_optimization(setup.problem([k]), objective, solver, progress=False)
            row = _row(setup, float(k), res)
            rows.append(row)
            acts.append(np.array([row[f"activation/{n}"] for n in setup.muscle_names]))
            if csv_path is not None:
                if writer is None:
                    # streamed row by row under a temporary name; renamed when the run commits
                    fh = open(stack.enter_context(atomic_file(csv_path)), "w", newline="")
                    writer = csv.DictWriter(fh, fieldnames=list(row))
                    writer.writeheader()
                writer.writerow(row)
                fh.flush()
            if con is not None:
                tail = row["top_activations"] if row["feasible"] else f"[red]{row['status']}[/red]: {row['reason'][:150]}"
                con.print(f"{row['factor']:7.3f} {row['force_N']:9.1f} {str(row['feasible']):>8} "
                          f"{row['activation_cost']:9.4g} {row['max_activation']:6.3f}  {tail}", highlight=False)
            if callback is not None:
                callback(row)
            if stop_at_failure and not row["feasible"]:
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if fh is not None:
            fh.close()
    lp = None
    if not interrupted:
        try:
            lp = collapse_threshold_lp(setup)
        except KeyboardInterrupt:
            interrupted = True
    M = len(setup.muscle_names)
    result = CollapseResult(setup=setup, rows=rows, activations=np.array(acts) if acts else np.zeros((0, M)),
                            lp=lp, interrupted=interrupted, seconds=_time.perf_counter() - t0)
    if con is not None:
        if interrupted:
            con.print(f"[yellow]interrupted after {len(rows)} step(s); the rows computed are kept[/yellow]")
        elif lp is not None:
            con.print(f"largest sustained factor {result.largest_sustained:g} BW; first failure "
                      f"{result.first_failure:g} BW; LP threshold {lp.factor:.4f} BW ({lp.force:.1f} N); "
                      f"limiting: {', '.join(lp.limiting_groups[:3]) or '-'}", highlight=False)
    if out is not None:
        from bonemech.io.outputs import write_text

        if interrupted:
            # the CSV holds the rows; add the summary so the folder is self-describing
            write_text(Path(out) / "collapse.json", json.dumps(
                {"summary": result.summary(), "rows": [_jsonable(r) for r in rows]}, indent=1, default=_jsonable))
        else:
            result.write(out)
    return result
