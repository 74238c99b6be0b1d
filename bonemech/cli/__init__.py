"""The ``bonemech`` command line: thin subcommands, each one library call.

Exit status: 0 when every frame was solved; 3 when some frames have no solution (their count
on stderr, their rows left out of the files); 2 for bad input (one line on stderr naming the
argument or file and the fix); 130 when interrupted (Ctrl-C or SIGTERM; what was complete is
kept, see :mod:`bonemech.io.outputs`); 1 for an internal error (a defect: one line, the
traceback with ``BONEMECH_DEBUG=1``). Warnings are printed by one formatter, one line each:
``warning: <message>``.

Output folders: a run replaces the previous run's files in its ``--out`` as a set (see
:mod:`bonemech.io.outputs`); ``run.json``, written last, describes the run.

Every subcommand is registered here: the core ones in this module, the studies' in
:mod:`bonemech.cli.studies` (the study modules neither parse arguments nor print). Building the
parser imports no computation: the handlers import what they call, and the choices that come
from a registry (the force bound modes) are read when argparse needs them.
"""

from __future__ import annotations

import signal
import sys

# A Ctrl-C between the start of the console script and main() must not print a traceback:
# when run as the ``bonemech`` program, signals arriving before main() are remembered here
# (first thing on import) and main() turns them into the interrupted exit.
_EARLY_SIGNALS: list[int] = []


def _early(signum, frame):  # pragma: no cover - timing dependent
    _EARLY_SIGNALS.append(signum)


def _run_as_program() -> bool:
    """True when this process is the ``bonemech`` program: the console script, or
    ``python -m bonemech`` / ``python -m bonemech.cli`` (while the package imports, ``sys.argv[0]``
    is still ``-m``; ``sys.orig_argv`` holds the module's name)."""
    if not sys.argv:
        return False
    if sys.argv[0].rsplit("/", 1)[-1] in ("bonemech", "bonemech.exe"):
        return True
    orig = list(getattr(sys, "orig_argv", ()))
    return sys.argv[0] == "-m" and any(a == "-m" and b in ("bonemech", "bonemech.cli") for a, b in zip(orig, orig[1:]))


_AS_PROGRAM = _run_as_program()
if _AS_PROGRAM:
    try:
        signal.signal(signal.SIGINT, _early)
        signal.signal(signal.SIGTERM, _early)
    except ValueError:  # pragma: no cover - not the main thread
        pass

import argparse  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from bonemech.errors import BonemechError  # noqa: E402

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _console():
    from rich.console import Console

    return Console()


def _err(text: str) -> None:
    """One line on stderr, whatever the terminal width."""
    print(" ".join(str(text).split()), file=sys.stderr)


def _unsolved(n_bad: int, n: int, what: str = "frames", detail: str = "") -> int:
    """Exit status for ``n_bad`` of ``n`` frames without a result (message on stderr)."""
    if n_bad == 0:
        return EXIT_OK
    none = " (none solved)" if n_bad == n else ""
    _err(f"bonemech: {n_bad} of {n} {what} have no solution{none}{detail}; they are left out of the files "
         f"(exit status 3)")
    return EXIT_INFEASIBLE


def _so_status(res) -> int:
    import numpy as np

    st = np.asarray(res.status).astype(str)
    bad = st != "optimal"
    kinds = ", ".join(f"{k}: {int((st == k).sum())}" for k in ("infeasible", "solver_failed") if (st == k).any())
    return _unsolved(int(bad.sum()), st.size, detail=f" ({kinds})" if kinds else "")


def cmd_run(args) -> int:
    from rich.table import Table

    from bonemech.workflows import walk_analysis

    import contextlib

    con = _console()
    reachable = args.bounds == "reachable"  # frame by frame, with its own progress bar
    with (contextlib.nullcontext() if reachable else
          con.status("geometry, inverse dynamics, static optimization and bone loads of the walk...")):
        s = walk_analysis(args.model, args.coordinates, external_loads=args.external_loads, actuators=args.actuators,
                          bones=args.bones, bounds=args.bounds, out=args.out, dedupe_time=args.dedupe_time,
                          lenient=args.lenient, progress=reachable)
    con.print(f"[bold]{s.model}[/bold]: {s.n_frames} frames, {s.duration:.3f} s of motion; "
              f"static optimization optimal on {s.n_optimal}/{s.n_frames} frames")
    con.print("timings: geometry {geometry:.2f} s, inverse dynamics {inverse_dynamics:.2f} s, "
              "static optimization + bone loads {static_optimization_and_bones:.2f} s".format(**s.seconds))
    tab = Table(title="peak muscle forces (static optimization)")
    tab.add_column("muscle")
    tab.add_column("peak force (N)", justify="right")
    for mu, v in sorted(s.peak_forces.items(), key=lambda kv: -(kv[1] if kv[1] == kv[1] else -1))[: args.top]:
        tab.add_row(mu, f"{v:.0f}")
    con.print(tab)
    if s.peak_bending:
        tb = Table(title="peak net bending moment per bone (station s: fraction of the joint-centre axis; "
                         "edge: first or last 2% of the trial)")
        tb.add_column("bone")
        tb.add_column("peak (N m)", justify="right")
        tb.add_column("at s, t (s)", justify="right")
        tb.add_column("without edge frames", justify="right")
        tb.add_column("diaphysis (20-80%), without edge frames", justify="right")
        for b, v in s.peak_bending.items():
            w = (s.bending_peaks or {}).get(b, {})
            d = (s.diaphysis_peaks or {}).get(b, {})
            at = f"{w['position']:.2f}, {w['time']:.3f}{' (edge)' if w['edge'] else ''}" if w else ""
            inner = f"{w['peak_interior']:.1f} at s {w['position_interior']:.2f}" if w else ""
            shaft = f"{d['peak_interior']:.1f} at s {d['position_interior']:.2f}" if d else ""
            tb.add_row(b, f"{v:.1f}", at, inner, shaft)
        con.print(tb)
        con.print("a station at a joint centre carries the loads at or beyond that joint's plane (e.g. gait2392's "
                  "quadriceps insertions above the knee centre on the tibia): 'bonemech bones --explain BONE'",
                  highlight=False)
    if s.bone_summary is not None:
        _print_summary(con, s.bone_summary)
    con.print(f"wrote {len(s.files)} files under {args.out} (run.json describes the run)")
    return _unsolved(s.n_frames - s.n_optimal, s.n_frames)


def cmd_analyze(args) -> int:
    from bonemech.workflows import muscle_analysis

    res = muscle_analysis(args.model, args.coordinates, coords=args.coords, lowpass=args.lowpass, out=args.out,
                          dedupe_time=args.dedupe_time, lenient=args.lenient)
    _console().print(
        f"{len(res.muscles)} muscles, {res.time.size} frames, moment arms about {len(res.coordinates)} coordinates "
        f"-> {args.out}/lengths.sto, moment_arms_<coordinate>.sto"
    )
    return EXIT_OK


def cmd_id(args) -> int:
    from bonemech.workflows import inverse_dynamics_files

    res = inverse_dynamics_files(args.model, args.coordinates, external_loads=args.external_loads,
                                 lowpass=args.lowpass, out=args.out, dedupe_time=args.dedupe_time,
                                 lenient=args.lenient)
    _console().print(f"{res.time.size} frames, {len(res.labels)} generalized forces -> {args.out}")
    return EXIT_OK


def cmd_muscles(args) -> int:
    from bonemech.workflows import muscle_report

    rep = muscle_report(args.model, args.coordinates, bounds=args.bounds, include_passive=args.include_passive,
                        lowpass=args.lowpass, out=args.out, dedupe_time=args.dedupe_time, lenient=args.lenient)
    _console().print(f"{len(rep.muscles)} muscles, {rep.time.size} frames, bounds '{args.bounds}' -> "
                     + ", ".join(p.name for p in rep.files))
    return EXIT_OK


def cmd_so(args) -> int:
    import numpy as np

    from bonemech.workflows import static_optimization, static_optimization_from_setup

    con = _console()
    if args.setup:
        if args.model or args.coordinates:
            raise BonemechError("so: give either --setup FILE.xml or MODEL COORDINATES, not both")
        # the setup file says these; refuse silently overriding or ignoring them
        given = [opt for opt, val, default in (
            ("--external-loads", args.external_loads, None), ("--actuators", args.actuators, None),
            ("--cost", args.cost, None), ("--activation-exponent", args.activation_exponent, 2.0),
            ("--bounds", args.bounds, "rigid_flv"), ("--lowpass", args.lowpass, None),
            ("--no-model-actuators", args.no_model_actuators, False)) if val != default]
        if given:
            raise BonemechError(
                f"so --setup: {', '.join(given)} cannot be combined with a setup file (it sets them); "
                "edit the setup file or run 'bonemech so MODEL COORDINATES ...' instead"
            )
        run = static_optimization_from_setup(args.setup, out=args.out, solver=args.solver, progress=True,
                                             bones=args.bones, stations=args.stations, plane=args.plane,
                                             lenient=args.lenient, dedupe_time=args.dedupe_time)
    else:
        if not (args.model and args.coordinates):
            raise BonemechError("so: give MODEL and COORDINATES (or --setup FILE.xml)")
        run = static_optimization(
            args.model, args.coordinates, external_loads=args.external_loads, actuators=args.actuators,
            cost=" ".join(args.cost) if args.cost else None, activation_exponent=args.activation_exponent,
            bounds=args.bounds, solver=args.solver, lowpass=args.lowpass, out=args.out or "so_results",
            bones=args.bones, stations=args.stations, plane=args.plane, dedupe_time=args.dedupe_time,
            lenient=args.lenient, use_model_force_set=not args.no_model_actuators,
        )
    if run.sections is not None:
        for i, b in enumerate(run.sections.bones):
            v = run.sections.bending[:, i]
            peak = f"{np.nanmax(v):.1f} N m" if np.isfinite(v).any() else "no frame solved"
            con.print(f"{b}: peak bending {peak}", highlight=False)
    res = run.result
    n = res.time.size
    ok = int((res.status == "optimal").sum())
    con.print(f"static optimization: {ok}/{n} frames optimal")
    bad = [(float(t), s, r) for t, s, r in zip(res.time, res.status, res.status_reason) if s != "optimal"]
    for t, s, r in bad[:10]:
        con.print(f"  t={t:.4f} s: {s}: {r}", highlight=False)
    if len(bad) > 10:
        con.print(f"  ... and {len(bad) - 10} more non-optimal frames")
    for f in run.files:
        con.print(f"wrote {f}")
    return _so_status(res)


def cmd_batch(args) -> int:
    from bonemech.batches import batch

    res = batch(args.trials, out=args.out, scheduler=args.scheduler, n_workers=args.workers, resume=args.resume,
                bones=args.bones, joint_reactions=args.joint_reactions is not None, joints=args.joint_reactions or None,
                solver=args.solver, stations=args.stations, lenient=args.lenient, dedupe_time=args.dedupe_time,
                progress=True, timeout=args.timeout)
    con = _console()
    s = res.summary
    n = len(s)
    done = int((s["status"] == "complete").sum())
    con.print(f"{done}/{n} trials complete ({len(res.skipped)} already complete, skipped), {len(res.failed)} failed; "
              f"{res.seconds:.1f} s on {res.scheduler}", highlight=False, soft_wrap=True)
    for name, err in zip(s["trial"], s["error"]):
        if name in res.failed:
            con.print(f"  {name}: failed: {err}", highlight=False, soft_wrap=True)
    for name in res.unsolved:
        con.print(f"  {name}: some frames have no solution (see its row)", highlight=False)
    con.print(f"wrote {res.out / 'batch_summary.csv'} and one folder per trial under {res.out}", highlight=False)
    if res.exit_status == EXIT_INFEASIBLE:
        _err(f"bonemech: {len(res.failed)} of {n} trials failed, {len(res.unsolved)} with frames without a solution "
             f"(exit status 3)")
    return res.exit_status


def _bone_options(args):
    """--axis BONE=SPEC ... and --region SPEC ... -> (axes, spans, region)."""
    from bonemech.bones.definition import region_options

    axes = {}
    for spec in args.axis or ():
        bone, eq, ax = spec.partition("=")
        if not eq or not bone.strip() or not ax.strip():
            raise BonemechError(f"--axis {spec!r}: expected BONE=SPEC, e.g. tibia_r=markers:R.Shank.Upper,R.Ankle.Lat+R.Ankle.Med")
        if bone.strip() in axes:
            raise BonemechError(f"--axis: bone {bone.strip()!r} is given twice; give one axis per bone")
        axes[bone.strip()] = ax.strip()
    spans, region = region_options(args.region)
    return axes, spans, region


def cmd_bones(args) -> int:
    import numpy as np

    from bonemech.workflows import bone_loads_report, explain_bone_files

    con = _console()
    axes, spans, region = _bone_options(args)
    if args.explain:
        ex, files = explain_bone_files(args.model, args.explain, args.coordinates, axes=axes, spans=spans,
                                       lowpass=args.lowpass, out=args.out, dedupe_time=args.dedupe_time,
                                       lenient=args.lenient)
        con.print(ex.text(), highlight=False, markup=False, soft_wrap=True)
        for f in files:
            con.print(f"wrote {f}", highlight=False)
        return EXIT_OK
    if not args.coordinates or not args.forces:
        raise BonemechError("bones: give MODEL COORDINATES --forces FORCES.sto (or --explain BONE)")
    rep = bone_loads_report(args.model, args.coordinates, args.forces, actuators=args.actuators,
                            external_loads=args.external_loads, bones=args.bones, stations=args.stations,
                            region=region, axes=axes, spans=spans, units=args.units, lowpass=args.lowpass,
                            time_range=args.time_range, max_gap=args.max_gap, out=args.out,
                            dedupe_time=args.dedupe_time, lenient=args.lenient)
    sl = rep.sections
    from bonemech.bones.summary import bending_peaks
    from bonemech.bones.units import unit_system

    u = unit_system(args.units, sl.body_weight)
    peaks = bending_peaks(sl)
    missing = ~np.isfinite(sl.loads).all(axis=(1, 2, 3))
    for i, b in enumerate(sl.bones):
        if missing.all():
            con.print(f"{b}: no frame has forces", highlight=False)
            continue
        p = peaks[b]
        where = (f"s = {p['position']:.2f}" if sl.region == "bone" else
                 f"station {_station_of(sl, i, p['position']):.2f} of the {sl.region} (s = {p['position']:.2f})")
        con.print(f"{b}: peak bending {p['peak'] * u.moment_scale:.3g} {u.moment} at {where}, t = {p['time']:.3f} s"
                  f"{' (edge frame)' if p['edge'] else ''}; without edge frames {p['peak_interior'] * u.moment_scale:.3g} "
                  f"{u.moment}; peak axial {np.nanmax(np.abs(sl.loads[:, i, :, 2])) * u.force_scale:.3g} {u.force}; "
                  f"worst dynamic inconsistency {np.nanmax(np.abs(sl.inconsistency[:, i, :, :3])):.2g} N",
                  highlight=False)
    if rep.summary is not None:
        _print_summary(con, rep.summary)
    con.print(f"wrote {len(rep.files)} files under {args.out}")
    return _unsolved(int(missing.sum()), missing.size, detail=" (no forces in the forces file)")


def _print_summary(con, df) -> None:
    """The per-bone summary (bonemech.bones.summary) as a table: peaks without the edge
    frames, with them in brackets where they differ."""
    from rich.table import Table

    fu, mu = df.attrs["units"]["force"], df.attrs["units"]["moment"]
    tab = Table(title="peaks at the diaphysis levels without the edge frames (with them, in brackets, when larger); "
                      "s: fraction of the joint-centre axis")
    for c in ("bone", "level", "s", f"axial ({fu})", f"sagittal bending ({mu})", f"frontal bending ({mu})",
              f"torsion ({mu})"):
        tab.add_column(c, justify="left" if c == "bone" else "right")
    for (bone, lev), g in df.groupby(["bone", "level"], sort=False):
        cell = {}
        for _, r in g.iterrows():
            v = f"{r.peak_interior:.2f}"
            if abs(r.peak) > abs(r.peak_interior) and f"{r.peak:.2f}" != v:
                v += f" ({r.peak:.2f})"
            cell[r.quantity] = v
        tab.add_row(bone, f"{100 * lev:g}%", f"{g['position'].iloc[0]:.2f}", cell["axial"], cell["bending_sagittal"],
                    cell["bending_frontal"], cell["torsion"])
    con.print(tab)


def _station_of(sl, i, position):
    """The station fraction (of the region) whose position is ``position`` (nearest)."""
    import numpy as np

    k = int(np.nanargmin(np.abs(np.nanmean(sl.positions[:, i], axis=0) - position)))
    return float(sl.stations[k])


def cmd_jr(args) -> int:
    import numpy as np

    from bonemech.workflows import joint_reaction_files

    t, jr = joint_reaction_files(args.model, args.coordinates, args.forces, actuators=args.actuators,
                                 external_loads=args.external_loads, joints=args.joints, on=args.on,
                                 frame=getattr(args, "in"), lowpass=args.lowpass, time_range=args.time_range,
                                 max_gap=args.max_gap, out=args.out, dedupe_time=args.dedupe_time,
                                 lenient=args.lenient)
    con = _console()
    missing = ~np.isfinite(jr[0].force).all(axis=1) if jr else np.zeros(t.size, bool)
    for r in jr:
        mag = np.linalg.norm(r.force, axis=1)
        peak = f"{np.nanmax(mag):.0f} N" if np.isfinite(mag).any() else "no frame has forces"
        con.print(f"{r.joint} on {r.on_body} in {r.in_frame}: peak |F| {peak}")
    con.print(f"wrote {args.out}")
    return _unsolved(int(missing.sum()), missing.size, detail=" (no forces in the forces file)")


# ------------------------------------------------------------------------------ parsing
class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``error: bonemech so: ...``) and exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        _err(f"error: {self.prog}: {message} (see '{self.prog} --help')")
        raise SystemExit(EXIT_BAD_INPUT)


class _Unique(argparse.Action):
    """A list option (nargs='+') whose values must be distinct."""

    def __call__(self, parser, namespace, values, option_string=None):
        seen = set()
        for v in values:
            if v in seen:
                parser.error(f"{option_string}: {v!r} is given twice; give each value once")
            seen.add(v)
        setattr(namespace, self.dest, list(values))


class _BoundModes:
    """The force bound modes of :data:`bonemech.muscle.bounds.MODES` (sorted, less ``exclude``)
    as argparse choices, read when argparse first needs them (a value to check, help to
    show): building the parser imports no muscle module, and a new mode needs no edit here."""

    def __init__(self, exclude=()):
        self._exclude = set(exclude)
        self._names = None

    def _modes(self) -> list[str]:
        if self._names is None:
            from bonemech.muscle.bounds import MODES

            self._names = sorted(set(MODES) - self._exclude)
        return self._names

    def __iter__(self):
        return iter(self._modes())

    def __contains__(self, value) -> bool:
        return value in self._modes()

    def __len__(self) -> int:
        return len(self._modes())


def _bounds_option(p, exclude=(), **kw):
    """``--bounds MODE`` (default rigid_flv) with the modes as choices, set after
    ``add_argument`` (which formats the choices of an option without a metavar)."""
    action = p.add_argument("--bounds", default="rigid_flv", **kw)
    action.choices = _BoundModes(exclude)
    return action


def _lists(p):
    """Common options of the subcommands that read a trial."""
    p.add_argument("--dedupe-time", action="store_true",
                   help="merge time stamps closer than 1e-6 of the median step (one sample written twice) "
                        "instead of refusing the coordinates file")
    p.add_argument("--lenient", action="store_true",
                   help="ignore elements OpenSim models do not have (with a warning) instead of refusing the model")


def cmd_scale_muscles(args) -> int:
    from bonemech.muscle.scaling import scale_muscles_file

    res = scale_muscles_file(args.generic, args.scaled, args.out, method=args.method, strength=args.strength,
                             height=args.height, mass=args.mass, sigma=args.sigma)
    df = res.to_dataframe()
    con = _console()
    for col, what in (("ofl", "optimal fibre length"), ("tsl", "tendon slack length"), ("mif", "max isometric force")):
        r = df[col] / df[f"{col}_generic"]
        con.print(f"{what}: scaled / generic {r.min():.3f} to {r.max():.3f} (median {r.median():.3f})")
    con.print(f"{len(df)} muscles, OFL/TSL {args.method}, MIF {args.strength} -> {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="bonemech",
        description="Static optimization and long-bone loads from OpenSim models.",
        epilog="Exit status: 0 all frames solved, 3 some frames without a solution (count on stderr), "
               "2 bad input, 130 interrupted. A run replaces the previous run's files in its --out as a set; "
               "run.json, written last, lists its inputs (sha256), options, frame counts and files.",
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="the main job on a walking trial (default: the bundled gait2392 walk)")
    r.add_argument("model", nargs="?", default=None, help=".osim model (default: bundled gait2392 subject01)")
    r.add_argument("coordinates", nargs="?", default=None, help="coordinates .mot/.sto")
    r.add_argument("--external-loads", default=None, help="ExternalLoads .xml")
    r.add_argument("--actuators", nargs="+", default=None, metavar="XML", action=_Unique,
                   help="reserve/residual actuator ForceSet files")
    r.add_argument("--bones", nargs="+", default=["femur_r", "tibia_r"], metavar="BODY", action=_Unique)
    _bounds_option(r, help="force bound mode")
    r.add_argument("--top", type=int, default=15, help="muscles to list (default 15)")
    r.add_argument("--out", default="bonemech_results", help="output folder (default: bonemech_results)")
    _lists(r)
    r.set_defaults(func=cmd_run)

    a = sub.add_parser("analyze", help="musculotendon lengths and moment arms (like OpenSim's MuscleAnalysis)")
    a.add_argument("model")
    a.add_argument("coordinates")
    a.add_argument("--coords", nargs="+", default=None, metavar="NAME", action=_Unique,
                   help="coordinates for moment arms (default: all unlocked)")
    a.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    a.add_argument("--out", default="analyze_results")
    _lists(a)
    a.set_defaults(func=cmd_analyze)

    i = sub.add_parser("id", help="inverse dynamics (like OpenSim's InverseDynamicsTool)")
    i.add_argument("model")
    i.add_argument("coordinates")
    i.add_argument("--external-loads", default=None, metavar="XML")
    i.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    i.add_argument("--out", default="inverse_dynamics.sto", metavar="FILE")
    _lists(i)
    i.set_defaults(func=cmd_id)

    mu = sub.add_parser("muscles", help="muscle force bounds and fibre diagnostics over a trial")
    mu.add_argument("model")
    mu.add_argument("coordinates")
    _bounds_option(mu, exclude=("reachable",), help="force bound mode")
    mu.add_argument("--include-passive", action="store_true", help="rigid_flv: add the passive fibre force")
    mu.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    mu.add_argument("--out", default="muscles_results")
    _lists(mu)
    mu.set_defaults(func=cmd_muscles)

    so = sub.add_parser("so", help="static optimization (like OpenSim's StaticOptimization)")
    so.add_argument("model", nargs="?", default=None)
    so.add_argument("coordinates", nargs="?", default=None)
    so.add_argument("--setup", default=None, metavar="FILE.xml", help="an OpenSim AnalyzeTool setup with a StaticOptimization")
    so.add_argument("--external-loads", default=None, metavar="XML")
    so.add_argument("--actuators", nargs="+", default=None, metavar="XML", action=_Unique,
                    help="ForceSet files of reserve/residual actuators")
    so.add_argument("--cost", nargs="+", default=None, action=_Unique,
                    help="cost terms, e.g. activation:p=2 reserves (default: OpenSim's)")
    so.add_argument("--activation-exponent", type=float, default=2.0)
    _bounds_option(so)
    so.add_argument("--solver", default="auto", help="auto, newton, cvxpy, linprog or a qpsolvers name")
    so.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    so.add_argument("--bones", nargs="+", default=None, metavar="BODY", action=_Unique,
                    help="bones for section loads and the bending cost (also with --setup)")
    so.add_argument("--stations", type=int, default=21, help="stations per bone for the bending cost")
    so.add_argument("--plane", default="3d", choices=["3d", "sagittal", "frontal"], help="bending components of the cost")
    so.add_argument("--no-model-actuators", action="store_true",
                    help="leave out the actuators of the model's own ForceSet (OpenSim: use_model_force_set=false "
                         "drops the muscles instead; by default they take part, as in OpenSim)")
    so.add_argument("--out", default=None, metavar="DIR")
    _lists(so)
    so.set_defaults(func=cmd_so)

    def forces_options(q):
        q.add_argument("--time-range", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                       help="analyse only this part of the motion (s); needed when the forces cover less")
        q.add_argument("--max-gap", type=float, default=None, metavar="S",
                       help="interpolate forces between rows at most S seconds apart (default: only frames "
                            "the forces file holds; others stay empty)")

    bo = sub.add_parser("bones", help="section loads along bones from a forces file; --explain BONE for the conventions")
    bo.add_argument("model")
    bo.add_argument("coordinates", nargs="?", default=None, help="coordinates .mot/.sto (optional with --explain)")
    bo.add_argument("--forces", default=None, metavar="FORCES.sto", help="muscle (and actuator) forces, e.g. *_StaticOptimization_force.sto")
    bo.add_argument("--actuators", nargs="+", default=None, metavar="XML", action=_Unique)
    bo.add_argument("--external-loads", default=None, metavar="XML")
    bo.add_argument("--bones", nargs="+", default=None, metavar="BODY", action=_Unique,
                    help="default: femur_r tibia_r femur_l tibia_l")
    bo.add_argument("--stations", type=int, default=51, help="stations spread over the region (default 51)")
    bo.add_argument("--region", nargs="+", default=None, metavar="SPEC", action=_Unique,
                    help="where the stations lie: bone (default: joint centre to joint centre), attachments "
                         "(first to last attachment between the joint centres), diaphysis (default 20:80), or "
                         "[BONE:]NAME=X:Y to define a region in %% of the length")
    bo.add_argument("--axis", nargs="+", default=None, metavar="BONE=SPEC", action=_Unique,
                    help="anatomical axis: BONE=markers:A,B (A+B: midpoint), BONE=points:x,y,z;x,y,z (body frame, m) "
                         "or BONE=mechanical (default)")
    bo.add_argument("--units", default="N", help="N (N, N m), BW (BW, BW m), BW.cm or BW.mm (body weight = mass x |g|)")
    bo.add_argument("--explain", default=None, metavar="BONE", help="print which loads act on each side of the stations")
    bo.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    bo.add_argument("--out", default="bones_results")
    forces_options(bo)
    _lists(bo)
    bo.set_defaults(func=cmd_bones)

    jr = sub.add_parser("jr", help="joint reaction loads (like OpenSim's JointReaction)")
    jr.add_argument("model")
    jr.add_argument("coordinates")
    jr.add_argument("--forces", required=True, metavar="FORCES.sto")
    jr.add_argument("--actuators", nargs="+", default=None, metavar="XML", action=_Unique)
    jr.add_argument("--external-loads", default=None, metavar="XML")
    jr.add_argument("--joints", nargs="+", default=None, action=_Unique)
    jr.add_argument("--on", default="child", choices=["child", "parent"])
    jr.add_argument("--in", default="child", choices=["child", "parent", "ground"])
    jr.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    jr.add_argument("--out", default="joint_reactions.sto", metavar="FILE.sto")
    forces_options(jr)
    _lists(jr)
    jr.set_defaults(func=cmd_jr)

    sm = sub.add_parser("scale-muscles", help="muscle-tendon parameters of a scaled model (OFL, TSL, MIF)",
                        description="OFL and TSL of the generic model scaled linearly (OpenSim's ScaleTool) or "
                                    "non-linearly (operating range kept, Winby 2008 / Modenese 2016), MIF generic or "
                                    "from Handsfield 2014 muscle volumes; writes the scaled .osim with them.")
    sm.add_argument("generic", help="generic .osim model (reference parameters)")
    sm.add_argument("scaled", help="the same model scaled to the subject (e.g. by OpenSim's ScaleTool)")
    sm.add_argument("--method", default="linear", choices=["linear", "nonlinear"])
    sm.add_argument("--strength", default="generic", choices=["generic", "handsfield"])
    sm.add_argument("--height", type=float, default=None, help="subject height, m (handsfield)")
    sm.add_argument("--mass", type=float, default=None, help="subject mass, kg (handsfield)")
    sm.add_argument("--sigma", type=float, default=60.0, help="specific tension, N/cm^2 (default 60)")
    sm.add_argument("--out", required=True, metavar="FILE.osim")
    sm.set_defaults(func=cmd_scale_muscles)

    ba = sub.add_parser("batch", help="static optimization (bone loads, joint reactions) of many trials, on Dask",
                        description="Run every trial of a study as one task: AnalyzeTool setup files (a glob) or a "
                                    "table (.csv/.toml, one row per trial). Each trial writes its own folder under "
                                    "--out (the files and run.json of 'bonemech so'); batch_summary.csv has one row "
                                    "per trial. Exit status 3 when a trial failed or has frames without a solution.")
    ba.add_argument("trials", nargs="+", help="setup files (.xml, globs allowed: quote them) or a trial table")
    ba.add_argument("--out", default="batch_results", metavar="DIR", help="batch folder (default: batch_results)")
    ba.add_argument("--scheduler", default="local",
                    help="'local' (a Dask LocalCluster, default), 'none' (in-process) or tcp://HOST:8786")
    ba.add_argument("--workers", type=int, default=None, help="worker processes of the local cluster (default: cores)")
    ba.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a scheduler address")
    ba.add_argument("--resume", action="store_true", help="skip trials whose folder holds a complete run of them")
    ba.add_argument("--bones", nargs="+", default=None, metavar="BODY", action=_Unique,
                    help="bones for section loads (a table's bones column overrides it)")
    ba.add_argument("--joint-reactions", nargs="*", default=None, metavar="JOINT", action=_Unique,
                    help="also joint reactions (default joints: hip_r knee_r ankle_r when the model has them)")
    ba.add_argument("--solver", default="auto", help="auto, newton, cvxpy, linprog or a qpsolvers name")
    ba.add_argument("--stations", type=int, default=21, help="stations per bone for the bending cost")
    _lists(ba)
    ba.set_defaults(func=cmd_batch)

    from bonemech.cli.studies import add_study_commands

    add_study_commands(sub)
    return p


# ------------------------------------------------------------------------ warnings, signals
def _show_warning(message, category, filename, lineno, file=None, line=None):
    """The one formatter of warnings on the command line: ``warning: <message>``, one line,
    no source path."""
    text = str(message)
    if not issubclass(category, UserWarning):  # numerical warnings (overflow ...) from a computation
        text = f"{text} (numerical; the results of the frames concerned may be unreliable)"
    _err(f"warning: {text}")


#: signals received while main() runs (an exception that follows one is the interrupt's doing)
_RECEIVED: list[int] = []


class _SignalsToInterrupt:
    """SIGINT raises KeyboardInterrupt and SIGTERM :class:`~bonemech.errors.Interrupted`, both
    remembered in ``_RECEIVED``; the previous handlers come back at exit."""

    def __enter__(self):
        from bonemech.errors import Interrupted

        def on_term(signum, frame):
            _RECEIVED.append(signum)
            raise Interrupted("terminated (SIGTERM)", signal_name="SIGTERM")

        def on_int(signum, frame):
            _RECEIVED.append(signum)
            raise KeyboardInterrupt

        def unraisable(u):
            # an interrupt that landed in a callback Python ignores (a weakref callback inside the
            # import machinery, a __del__): say nothing and deliver it again, to the main flow
            if isinstance(u.exc_value, KeyboardInterrupt):
                import os
                import threading

                sig = signal.SIGTERM if isinstance(u.exc_value, Interrupted) else signal.SIGINT
                threading.Timer(0.002, os.kill, (os.getpid(), sig)).start()  # after the callback returns
                return
            self.old_hook(u)

        _RECEIVED.clear()
        self.old = {}
        self.old_hook = sys.unraisablehook
        try:
            self.old[signal.SIGTERM] = signal.signal(signal.SIGTERM, on_term)
            self.old[signal.SIGINT] = signal.signal(signal.SIGINT, on_int)
            sys.unraisablehook = unraisable
        except ValueError:  # not the main thread
            pass
        return self

    def __exit__(self, *exc):
        for s, h in self.old.items():
            try:
                signal.signal(s, h)
            except (ValueError, TypeError):
                pass
        sys.unraisablehook = self.old_hook
        return False


def _interrupted_message(exc) -> str:
    name = getattr(exc, "signal_name", "SIGINT")
    kept = getattr(exc, "bonemech_outputs", None)
    if kept:
        return f"interrupted ({name}): " + "; ".join(kept)
    return f"interrupted ({name}): nothing was written"


def main(argv: list[str] | None = None) -> int:
    with _SignalsToInterrupt():
        try:
            if _EARLY_SIGNALS:
                from bonemech.errors import Interrupted

                raise Interrupted(signal_name="SIGTERM" if signal.SIGTERM in _EARLY_SIGNALS else "SIGINT")
            parser = build_parser()
            try:
                args = parser.parse_args(argv)
            except SystemExit as exc:  # a usage error (already said in one line) or --help
                return int(exc.code or 0) if isinstance(exc.code, int) or exc.code is None else EXIT_BAD_INPUT
            with warnings.catch_warnings():
                warnings.simplefilter("default")
                warnings.showwarning = _show_warning
                return int(args.func(args) or 0)
        except BonemechError as exc:
            _err(f"error: {exc}")
            return EXIT_BAD_INPUT
        except MemoryError:
            _err("error: out of memory; use fewer frames (a time range), fewer stations or fewer bones")
            return EXIT_BAD_INPUT
        except Exception as exc:
            if not _RECEIVED:
                # not the user's input (that is a BonemechError): a defect, said in one line
                import os
                import traceback

                if os.environ.get("BONEMECH_DEBUG"):
                    traceback.print_exc()
                where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
                at = f" at {Path(where.filename).name}:{where.lineno}" if where else ""
                _err(f"error: internal error{at}: {type(exc).__name__}: {exc}; please report it (BONEMECH_DEBUG=1 "
                     f"prints the traceback)")
                return EXIT_INTERNAL
            # an interrupt that surfaced as another exception (e.g. an ImportError of a module
            # whose import it cut short)
            from bonemech.errors import Interrupted

            return _interrupted_exit(Interrupted(signal_name="SIGTERM" if signal.SIGTERM in _RECEIVED else "SIGINT"))
        except KeyboardInterrupt as exc:
            return _interrupted_exit(exc)


def _interrupted_exit(exc) -> int:
    _err(_interrupted_message(exc))
    if _AS_PROGRAM:
        # CPython turns an exit into death by SIGINT when a KeyboardInterrupt ever crossed code it
        # ran through its C API (an import inside an extension), even once handled: the outputs
        # are committed, so leave with the documented status now
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_INTERRUPTED)
    return EXIT_INTERRUPTED

