"""Solver-only benchmark of bonemech.qp (no OpenSim).

Two problems, each solved with OpenSim's cost ``activation:p=P reserves:p=P``:

- random: 1500 frames, 92 muscles, 23 coordinates and 23 weak reserves (moment arms of a few cm,
  capacities up to 3 kN, reserves of 1 N m per unit control);
- gait2392 (when ``../shared/data/opensim/gait2392`` or ``--gait2392 DIR`` exists): the real
  static-optimization problem of the subject01 walk, 1500 frames, 92 muscles and 6 pelvis residual
  actuators on 23 coordinates, built by :func:`bonemech.workflows.static_optimization_from_setup`.

Prints the median wall time of each solver over ``--repeat`` runs (per-frame solvers on
``--per-frame-solvers`` frames only, extrapolated to 1500), the largest activation difference
against the first solver, the number of optimal frames, and the ratio against OpenSim's
StaticOptimization on the gait2392 walk (110 s for 1500 frames on the 2-core development machine).

Run: ``python benchmarks/bench_qp.py [--frames 1500] [--powers 2 3 10] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from bonemech.qp.solve import solve_static_optimization
from bonemech.qp.testing import random_problem

OPENSIM_SECONDS_PER_FRAME = 110.0 / 1500
try:  # the shared reference data beside the repository (or BONEMECH_SHARED_DATA)
    from _common import shared_data

    GAIT2392 = shared_data() / "opensim" / "gait2392"
except SystemExit:
    GAIT2392 = Path("shared-data-not-found")


def gait2392_problem(src: Path):
    """The StaticOptimizationProblem of the gait2392 walk (setup files copied to a temporary folder)."""
    from bonemech.workflows import static_optimization_from_setup

    tmp = Path(tempfile.mkdtemp(prefix="bench_qp_"))
    try:
        for f in src.iterdir():
            if f.is_file():
                shutil.copy(f, tmp / f.name)
        run = static_optimization_from_setup(tmp / "setup_static_optimization.xml", out=tmp / "out", progress=False)
        return run.problem
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench(name: str, prob, powers, per_frame: int, repeat: int) -> None:
    import qpsolvers

    F = prob.n_frames
    print(f"\n== {name}: {F} frames, {prob.n_muscles} muscles, {prob.n_coords} coordinates, "
          f"{prob.n_actuators} reserves")
    qp = [s for s in ("daqp", "highs", "clarabel", "osqp", "proxsuite", "quadprog") if s in qpsolvers.available_solvers]
    print(f"{'p':>4s} {'solver':10s} {'frames':>6s} {'median s':>9s} {'ms/frame':>9s} {'x1500 s':>8s} "
          f"{'vs OpenSim':>10s} {'max|da| vs first':>17s} {'optimal':>7s}  picked")
    for p in powers:
        cost = f"activation:p={p:g} reserves:p={p:g}"
        ref = None
        for solver in ["auto", "newton", *(qp if p == 2 else []), "cvxpy"]:
            n = F if solver in ("auto", "newton") else min(F, per_frame)
            sub = prob if n == F else prob.subset(np.linspace(0, F - 1, n).astype(int))
            times = []
            for _ in range(repeat if n == F else 1):
                t0 = time.perf_counter()
                res = solve_static_optimization(sub, cost, solver, progress=False)
                times.append(time.perf_counter() - t0)
            dt = float(np.median(times))
            if ref is None:
                ref = res
            idx = np.arange(F) if n == F else np.linspace(0, F - 1, n).astype(int)
            dev = np.nanmax(np.abs(res.activations - ref.activations[idx])) if res.optimal.any() else np.nan
            names, counts = np.unique(res.solver, return_counts=True)
            picked = ", ".join(f"{a} {b}" for a, b in zip(names, counts))
            per = dt / n
            print(f"{p:4g} {solver:10s} {n:6d} {dt:9.3f} {1e3 * per:9.3f} {1500 * per:8.2f} "
                  f"{OPENSIM_SECONDS_PER_FRAME / per:9.0f}x {dev:17.2e} {int(res.optimal.sum()):7d}  {picked}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500, help="frames of the random problem")
    ap.add_argument("--per-frame-solvers", type=int, default=150,
                    help="frames used to time the per-frame solvers (they are slow on all frames)")
    ap.add_argument("--powers", type=float, nargs="+", default=[2.0, 3.0, 10.0])
    ap.add_argument("--repeat", type=int, default=5, help="runs of the vectorised solvers (median printed)")
    ap.add_argument("--gait2392", type=Path, default=GAIT2392, help="folder of the gait2392 setup files")
    ap.add_argument("--skip-random", action="store_true")
    args = ap.parse_args()
    if not args.skip_random:
        prob = random_problem(args.frames, 92, 23, seed=4, optimal_force=1.0)
        bench("random", prob, args.powers, args.per_frame_solvers, args.repeat)
    if (args.gait2392 / "setup_static_optimization.xml").exists():
        bench("gait2392 walk", gait2392_problem(args.gait2392), args.powers, args.per_frame_solvers, args.repeat)
    else:
        print(f"\n(gait2392 data not found in {args.gait2392}; skipped)")


if __name__ == "__main__":
    main()
