"""Solver-only benchmark of bonemech.qp (no OpenSim).

A 1500-frame problem with 92 muscles, 23 coordinates and 23 weak reserves (random but realistic:
moment arms of a few cm, capacities up to 3 kN, reserves of 1 N m per unit control), solved with
OpenSim's cost at exponent 2 (``activation:p=2 reserves:p=2``). Prints the wall time of each
solver and the median per-frame time, and the ratio against OpenSim's StaticOptimization on the
gait2392 walk (110 s for 1500 frames on the 2-core development machine).

Run: ``python benchmarks/bench_qp.py [--frames 1500] [--per-frame-solvers 100]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bonemech.qp.costs import parse_cost
from bonemech.qp.solve import solve_static_optimization
from bonemech.qp.testing import random_problem

OPENSIM_SECONDS_PER_FRAME = 110.0 / 1500


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--per-frame-solvers", type=int, default=150,
                    help="frames used to time the per-frame solvers (they are slow on all frames)")
    ap.add_argument("--cost", default="activation:p=2 reserves:p=2")
    args = ap.parse_args()
    import qpsolvers

    prob = random_problem(args.frames, 92, 23, seed=4, optimal_force=1.0)
    print(f"problem: {args.frames} frames, 92 muscles, 23 coordinates, 23 reserves; cost {args.cost!r}")
    ref = None
    rows = []
    qp = [s for s in ("daqp", "highs", "clarabel", "osqp", "proxsuite", "quadprog") if s in qpsolvers.available_solvers]
    quadratic = parse_cost(args.cost).is_quadratic
    for solver in ["auto", "newton", *(qp if quadratic else []), "cvxpy"]:
        n = args.frames if solver in ("auto", "newton") else min(args.frames, args.per_frame_solvers)
        sub = prob if n == args.frames else prob.subset(slice(0, n))
        t0 = time.perf_counter()
        res = solve_static_optimization(sub, args.cost, solver, progress=False)
        dt = time.perf_counter() - t0
        if ref is None:
            ref = res
        dev = np.nanmax(np.abs(res.activations - ref.activations[:n]))
        rows.append((solver, n, dt, dt / n, dev, int(res.optimal.sum())))
    print(f"{'solver':10s} {'frames':>6s} {'total s':>9s} {'ms/frame':>9s} {'x1500 s':>8s} "
          f"{'vs OpenSim':>10s} {'max|da| vs auto':>16s} {'optimal':>7s}")
    for solver, n, dt, per, dev, ok in rows:
        print(f"{solver:10s} {n:6d} {dt:9.3f} {1e3 * per:9.3f} {1500 * per:8.2f} "
              f"{OPENSIM_SECONDS_PER_FRAME / per:9.0f}x {dev:16.2e} {ok:7d}")


if __name__ == "__main__":
    main()
