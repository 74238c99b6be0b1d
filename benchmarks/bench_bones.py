"""Bone-load benchmark on the gait2392 walk (1500 frames, 92 muscles).

Times (median of ``--repeat`` runs after one warm-up):

1. section loads of femur_r and tibia_r at 51 stations from OpenSim's
   static-optimization forces: the context (kinematics, body motion, muscle force
   lines, external and actuator loads; ``build_context``) and the loads themselves
   (``section_loads_from_context``) separately, and the linear form
   (``section_load_matrix``) that the bending cost uses;
2. the bending criterion: ``static_optimization(cost="bending", bones=[femur_r, tibia_r],
   stations=21)`` end to end, its bending terms alone (``bending_terms``), and the QP alone
   (``bonemech.qp.solve_static_optimization(run.problem, run.spec, arrays=...)`` with the
   arrays rebuilt exactly as the workflow builds them), with OpenSim's cost
   (``activation:p=2 reserves:p=2``) on the same problem for comparison.

Goals: section loads < 1 ms a frame; bending QP < 1 ms a frame. OpenSim's
StaticOptimization took 73 ms a frame on this walk (110 s for 1500 frames).

Run: ``python benchmarks/bench_bones.py [--repeat 5] [--skip-so]``
"""

from __future__ import annotations

import argparse
import os
import platform

import numpy as np

from _common import median_time, shared_data

OPENSIM_MS_PER_FRAME = 110.0 / 1500 * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per item (median reported), >= 5 advised")
    ap.add_argument("--skip-so", action="store_true", help="skip the end-to-end static optimization (slowest item)")
    args = ap.parse_args()

    from bonemech.bones.bending import bending_terms
    from bonemech.bones.definition import default_bones
    from bonemech.bones.section_loads import build_context, section_load_matrix, section_loads_from_context
    from bonemech.io.actuators import read_actuators
    from bonemech.io.external_loads import read_external_loads
    from bonemech.io.motion import read_motion
    from bonemech.io.storage import read_storage
    from bonemech.qp import solve_static_optimization
    from bonemech.workflows import load_model, static_optimization

    d = shared_data() / "opensim" / "gait2392"
    model_file = d / "subject01_simbody_adjusted.osim"
    coords = d / "subject01_walk1_RRA_Kinematics_q.sto"
    grf = d / "subject01_walk1_grf.xml"
    acts_file = d / "gait2392_SO_weak_Residual_Actuators.xml"
    m = load_model(model_file)
    mo = read_motion(m, coords, method="analyze")
    el = read_external_loads(grf)
    aset = read_actuators(acts_file)
    st = read_storage(d / "reference" / "opensim_so_force.sto")
    T = st.columns(list(m.muscle_names))
    AF = st.columns([a.name for a in aset.actuators if a.enabled])
    bones = default_bones(m, ["femur_r", "tibia_r"])
    F = mo.time.size
    print(f"gait2392 walk: {F} frames, {m.n_muscles} muscles, bones femur_r tibia_r; "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, numpy {np.__version__}")
    print(f"{'item':62s} {'median s':>9s} {'ms/frame':>9s}")

    def row(name, t):
        print(f"{name:62s} {t:9.3f} {1e3 * t / F:9.3f}", flush=True)

    ctx_holder = {}

    def ctx_fn():
        ctx_holder["ctx"] = build_context(m, mo.q, mo.qdot, mo.qddot, mo.time, external_loads=el, actuators=aset,
                                          actuator_forces=AF)

    t_ctx, _ = median_time(ctx_fn, args.repeat)
    ctx = ctx_holder["ctx"]
    t_loads, _ = median_time(lambda: section_loads_from_context(ctx, bones, 51, T, mo.time), args.repeat)
    t_matrix, _ = median_time(lambda: [section_load_matrix(ctx, b, 51) for b in bones], args.repeat)
    row("section loads: context (build_context)", t_ctx)
    row("section loads: loads, 2 bones x 51 stations", t_loads)
    row("section loads: context + loads", t_ctx + t_loads)
    row("section loads: linear form A, b (2 bones x 51 stations)", t_matrix)

    # --- the bending criterion -----------------------------------------------------------
    kw = dict(external_loads=grf, actuators=[acts_file], bones=["femur_r", "tibia_r"], stations=21, progress=False)
    run_holder = {}

    def so_fn():
        run_holder["run"] = static_optimization(m, coords, cost="bending", **kw)

    if args.skip_so:
        so_fn()
    else:
        t_so, _ = median_time(so_fn, args.repeat)
        row("static_optimization(cost='bending'), end to end", t_so)
    run = run_holder["run"]
    res = run.result
    print(f"  spec {run.spec!r}; {int((res.status == 'optimal').sum())}/{F} frames optimal; "
          f"max |residual| {np.nanmax(np.abs(res.residual)):.2g}")

    terms_holder = {}

    def terms_fn():
        terms_holder["bt"] = bending_terms(m, mo.q, mo.qdot, mo.qddot, mo.time, bones, stations=21, external_loads=el)

    t_terms, _ = median_time(terms_fn, args.repeat)
    row("bending terms (bending_terms, 2 bones x 21 stations x 2)", t_terms)
    bt = terms_holder["bt"]
    mp = m.muscle_parameters
    arrays = {"volume": mp.max_isometric_force * mp.optimal_fiber_length, "bending_A": bt.A, "bending_b": bt.b}
    out = {}

    def qp_fn():
        out["res"] = solve_static_optimization(run.problem, run.spec, arrays=arrays, progress=False)

    t_qp, _ = median_time(qp_fn, args.repeat)
    row(f"QP alone, cost {run.spec!r}", t_qp)
    dev = np.nanmax(np.abs(out["res"].activations - res.activations))
    solvers = ", ".join(f"{s}: {n}" for s, n in zip(*np.unique(out["res"].solver, return_counts=True)))
    print(f"  same problem as the run: max |da| {dev:.2g}; solvers {solvers}")
    t_qp_os, _ = median_time(lambda: solve_static_optimization(run.problem, "activation:p=2 reserves:p=2",
                                                               progress=False), args.repeat)
    row("QP alone, cost 'activation:p=2 reserves:p=2' (OpenSim's)", t_qp_os)

    print()
    sl_ms = 1e3 * (t_ctx + t_loads) / F
    qp_ms = 1e3 * t_qp / F
    print(f"goal section loads < 1 ms/frame: {sl_ms:.3f} ms ({'met' if sl_ms < 1 else 'NOT met'})")
    print(f"goal bending QP < 1 ms/frame: {qp_ms:.3f} ms ({'met' if qp_ms < 1 else 'NOT met'}); "
          f"with its terms {1e3 * (t_qp + t_terms) / F:.3f} ms; "
          f"OpenSim StaticOptimization {OPENSIM_MS_PER_FRAME:.0f} ms/frame")


if __name__ == "__main__":
    main()
