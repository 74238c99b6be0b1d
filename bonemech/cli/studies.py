"""The study subcommands of ``bonemech``: collapse, standing, criteria, passive, montecarlo.

Each handler is one call of its study (:mod:`bonemech.studies`) and prints its summary; the
studies themselves neither parse arguments nor print. Building these parsers imports no study
module (start-up stays short): the few values the options need from a study are constants
here, and a test checks that they are the study's (``tests/test_cli_registration.py``).
"""

from __future__ import annotations

import argparse

#: :data:`bonemech.studies.collapse.ML_RATIO` (seed 003: median ML / vertical GRF at 30% of the
#: gait cycle), the default of ``collapse --ml-ratio``
COLLAPSE_ML_RATIO = 0.011265


class _LazyHelp(argparse._StoreAction):
    """A store action whose help text is made when help is shown (``help_fn()``), so that
    building the parser imports nothing it names."""

    def __init__(self, *args, help_fn=None, **kw):
        self._help_fn = help_fn
        super().__init__(*args, **kw)

    @property
    def help(self):  # noqa: D401 - argparse reads it as an attribute
        return self._help_fn() if self._help_fn is not None else self._help

    @help.setter
    def help(self, value):
        self._help = value


def _pose_help() -> str:
    from bonemech.studies.collapse import NAMED_POSES

    return "coordinates file (FILE or FILE@TIME) or a named pose (" + ", ".join(NAMED_POSES) + ")"


# ----------------------------------------------------------------------------- collapse
def _tolerance_arg(text):
    from bonemech.errors import DataError

    if text is None or text == "none":
        return None
    if text == "hicks":
        return "hicks"
    try:
        return float(text)
    except ValueError:
        raise DataError(f"--residual-tolerance: expected none, hicks or a number (N, N m), found {text!r}") from None


def cmd_collapse(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from bonemech.studies.collapse import collapse_search

    pose = args.pose
    res = collapse_search(
        args.model, pose, time=args.time, stance_foot=args.stance_foot, foot_bodies=args.foot_bodies,
        unlocked=args.unlocked, start=args.start, step=args.step, max_factor=args.max, ml_ratio=args.ml_ratio,
        cop=args.cop, bounds=args.bounds, cost=" ".join(args.cost), actuators=args.actuators,
        residual_tolerance=_tolerance_arg(args.residual_tolerance), solver=args.solver, out=args.out,
        progress=True,
    )
    con = Console(soft_wrap=True)
    if res.lp is not None:
        tab = Table(title="limiting muscles at the LP threshold (dk*/dF_max)")
        tab.add_column("muscle")
        tab.add_column("group")
        tab.add_column("BW per kN", justify="right")
        st = res.setup
        for mu, s in list(zip(res.lp.limiting, res.lp.sensitivity))[:10]:
            tab.add_row(mu, st.groups[st.muscle_names.index(mu)], f"{1000 * s:.3f}")
        con.print(tab)
    for f in res.files:
        con.print(f"wrote {f}")
    return 130 if res.interrupted else 0


def add_collapse(subparsers) -> None:
    """Add ``bonemech collapse MODEL --pose POSE ...``."""
    p = subparsers.add_parser(
        "collapse", help="incremental vertical-GRF failure test of a static pose (limb collapse)",
        description="Load a static single-support pose with ever larger vertical GRFs (body weights) until "
                    "static optimization fails; print the rows and the exact LP threshold.")
    p.add_argument("model", help=".osim model")
    p.add_argument("--pose", required=True, action=_LazyHelp, help_fn=_pose_help)
    p.add_argument("--time", type=float, default=None, help="time of the pose in a multi-row file (s)")
    p.add_argument("--stance-foot", default="calcn_r", help="body the GRF acts on (default calcn_r)")
    p.add_argument("--foot-bodies", nargs="+", default=None, metavar="BODY",
                   help="bodies whose centres of mass give the default CoP (default: the stance foot and its child)")
    p.add_argument("--unlocked", nargs="+", default=None, metavar="COORD",
                   help="coordinates free to balance (default: rotations from the pelvis to the stance foot)")
    p.add_argument("--start", type=float, default=0.2, help="first factor (BW)")
    p.add_argument("--step", type=float, default=0.2, help="factor increment (BW)")
    p.add_argument("--max", type=float, default=6.0, help="largest factor (BW)")
    p.add_argument("--ml-ratio", type=float, default=COLLAPSE_ML_RATIO, help="medio-lateral / vertical GRF")
    p.add_argument("--cop", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="centre of pressure in ground (m)")
    p.add_argument("--bounds", default="rigid_flv", choices=["constant", "rigid_flv", "equilibrium"])
    p.add_argument("--cost", nargs="+", default=["activation:p=2"], help="cost terms (default activation:p=2)")
    p.add_argument("--actuators", nargs="+", default=None, metavar="XML", help="residual/reserve actuator files")
    p.add_argument("--residual-tolerance", default=None, metavar="none|hicks|NUMBER",
                   help="bound on residuals (N, N m); default: the actuators' own control bounds")
    p.add_argument("--solver", default="auto")
    p.add_argument("--out", default="collapse_results", metavar="DIR")
    p.set_defaults(func=cmd_collapse)


# ----------------------------------------------------------------------------- standing
def cmd_standing(args) -> int:
    import sys

    import numpy as np
    from rich.console import Console

    from bonemech.studies.standing import standing_analysis

    con = Console()
    r = standing_analysis(args.recording, model=args.model, criterion=args.criterion, out=args.out)
    who = r.subject.get("subject", "?")
    syn = " (SYNTHETIC recording)" if str(r.subject.get("synthetic", "")).lower() == "yes" else ""
    ok = int((r.status == "optimal").sum())
    con.print(f"subject {who}{syn}: {r.n_frames} frames of {r.time[1] - r.time[0]:.3f} s, {r.body_mass:.1f} kg, "
              f"criterion {r.criterion}; optimal on {ok}/{r.n_frames} frames; worst equilibrium residual "
              f"{np.abs(r.residual).max():.2g} N m; {r.seconds['total']:.2f} s", highlight=False)
    for ph in ("normal", "forward", "backward"):
        pk = r.peak_bending(ph)
        con.print(f"  {ph:>8}: peak net bending femur {pk['femur']:.2f} N m, tibia {pk['tibia']:.2f} N m", highlight=False)
    if args.out:
        con.print(f"wrote results under {args.out}")
    bad = int(r.n_frames - ok)
    if bad:
        print(f"bonemech: {bad} of {r.n_frames} frames have no solution; they are left out of the files "
              f"(exit status 3)", file=sys.stderr)
        return 3
    return 0


def add_standing(subparsers) -> None:
    """Add ``bonemech standing [RECORDING] [--criterion ...] [--out DIR]``."""
    p = subparsers.add_parser(
        "standing", help="Munih & Kralj standing analysis: bending-optimal muscle forces (default: bundled synthetic recording)")
    p.add_argument("recording", nargs="?", default=None,
                   help="standing recording .csv (or .trc with its .mot); default: bundled synthetic subject 1")
    p.add_argument("--model", default=None, help="standing .osim with its sidecar (default: bundled standing2d)")
    p.add_argument("--criterion", default="bending", help="bending (default) or activation:p=2")
    p.add_argument("--out", default=None, metavar="DIR", help="write forces, excitations and bending profiles here")
    p.set_defaults(func=cmd_standing)


# ----------------------------------------------------------------------------- criteria
def cmd_criteria(args) -> int:
    import sys

    from rich.console import Console
    from rich.table import Table

    from bonemech.io.outputs import check_target
    from bonemech.studies.criteria import run_criteria_study

    check_target(args.out)  # before any work
    res = run_criteria_study(args.study, scheduler=args.scheduler, workers=args.workers, timeout=args.timeout,
                             progress=not args.quiet)
    con = Console()
    files = res.write(args.out, figures=not args.no_figures)
    s = res.summary_table()
    tab = Table(title=f"{res.study.name}: mean over channels (on/off %, r, RMSE)")
    for c in ("model", "scaling", "criterion", "on/off %", "r", "RMSE"):
        tab.add_column(c)
    for _, r in s.iterrows():
        tab.add_row(r["model"], r["scaling"], r["criterion"], f"{r['on_off']:.1f}", f"{r['r']:.3f}", f"{r['rmse']:.3f}")
    con.print(tab)
    if len(res.failures):
        con.print(f"[yellow]{len(res.failures)} frame(s) or combination(s) without a solution[/yellow] "
                  f"(listed in criteria_failures.csv)")
    for n in res.notes:
        con.print(f"note: {n}", markup=False, highlight=False)
    con.print(f"{len(res.study.combinations)} combinations x {len(res.study.trials)} trial(s) in "
              f"{res.seconds['total']:.1f} s; wrote {len(files)} files under {args.out}")
    bad, n = res.frames.get("failed", 0), res.frames.get("failed", 0) + res.frames.get("solved", 0)
    if bad:
        print(f"bonemech: {bad} of {n} static-optimization frames (over all combinations) have no solution; "
              f"they are listed in criteria_failures.csv and left out of every metric (exit status 3)", file=sys.stderr)
        return 3
    return 0


def add_criteria(subparsers) -> None:
    """Add ``bonemech criteria STUDY.toml``."""
    p = subparsers.add_parser(
        "criteria", help="models x scalings x criteria against EMG (seed 001)",
        description="Run a criteria study file: static optimization of every model x scaling x criterion, "
                    "excitations by inverse activation dynamics, agreement with EMG.")
    p.add_argument("study", help="study file (.toml)")
    p.add_argument("--scheduler", default=None,
                   help="'local' (a Dask LocalCluster, the default unless the study file says otherwise), "
                        "'none' (in-process) or tcp://HOST:8786")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: the cores; 1 = in-process)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a scheduler address")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="write the tables only")
    p.add_argument("--out", default="criteria_results", metavar="DIR")
    p.set_defaults(func=cmd_criteria)


# ------------------------------------------------------------------------------ passive
def cmd_passive(args) -> int:
    from pathlib import Path

    from rich.console import Console

    from bonemech.errors import DataError
    from bonemech.studies.passive import SYNTHETIC_LABEL, compare_passive, synthetic_pedalling

    con = Console()
    models = {Path(p).stem: p for p in args.models}
    side = args.side
    if args.motion is None and not args.pedalling:
        raise DataError("passive: give --motion FILE or --pedalling (a synthetic pedalling motion)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    motion = args.motion
    percent_range = None
    if args.pedalling:
        first = next(iter(models.values()))
        motion = out / "synthetic_pedalling.mot"
        synthetic_pedalling(first, out=motion, side=side)
        percent_range = (50.0, 100.0)
        con.print(f"[yellow]{SYNTHETIC_LABEL}[/yellow] pedalling motion from crank geometry -> {motion}")
    cmp = compare_passive(models, motion, tendon=args.tendon, lowpass=args.lowpass,
                          static_optimization=args.so, external_loads=args.external_loads, side=side)
    coords = cmp.default_coordinates(side)
    cmp.write(out, coordinates=coords, top=args.top, percent_range=percent_range)
    pk = cmp.peak(coords, percent_range=percent_range)
    label = f" [yellow]({SYNTHETIC_LABEL})[/yellow]" if cmp.synthetic else ""
    where = " in the upstroke (50-100 %)" if percent_range else ""
    for _, r in pk.iterrows():
        con.print(f"{r['model']}: peak net passive {r['coordinate']} moment{where} {r['peak_passive_moment']:+.1f} N m "
                  f"at {r['angle_deg']:.0f} deg{label}", highlight=False)
    if cmp.coactivation is not None:
        con.print("static optimization of the leg with the passive fibre forces in the equilibrium "
                  "(F = passive + a * capacity; OpenSim's StaticOptimization leaves them out)", highlight=False)
        for _, r in cmp.coactivation.iterrows():
            con.print(f"{r['model']}: co-activation index, {r['pair']}: {r['index']:.3f}", highlight=False)
    con.print(f"wrote {out}")
    return 0


def add_passive(subparsers) -> None:
    """Add ``bonemech passive MODEL... --motion FILE``."""
    p = subparsers.add_parser(
        "passive", help="net passive moments, passive fibre forces and co-activation of models (seed 002)",
        description="Passive-force diagnostics of one or more models on the same motion (or on a synthetic "
                    "pedalling motion made from crank geometry).")
    p.add_argument("models", nargs="+", help=".osim models (named by file name)")
    p.add_argument("--motion", default=None, help="coordinates .mot/.sto")
    p.add_argument("--pedalling", action="store_true", help="use a SYNTHETIC pedalling motion (crank geometry defaults)")
    p.add_argument("--tendon", default="rigid", choices=["rigid", "equilibrium"])
    p.add_argument("--so", action="store_true", help="also one-leg static optimization and the co-activation index")
    p.add_argument("--external-loads", default=None, metavar="XML", help="ExternalLoads for the static optimization")
    p.add_argument("--side", default="r", choices=["r", "l"])
    p.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    p.add_argument("--top", type=int, default=5, help="top contributors to list per coordinate")
    p.add_argument("--out", default="passive_results", metavar="DIR")
    p.set_defaults(func=cmd_passive)


# --------------------------------------------------------------------------- montecarlo
def cmd_montecarlo(args) -> int:
    from rich.console import Console

    from bonemech.studies.montecarlo import run_montecarlo

    over = dict(speed=args.speed, seed=args.seed, max_samples=args.max_samples, batch_size=args.batch_size,
                min_samples=args.min_samples, bounds=args.bounds, reference=args.reference, threshold=args.threshold,
                frames=args.frames)
    if args.thigh_support:
        over["thigh_support"] = True
    res = run_montecarlo(args.model, args.study, out=args.out, scheduler=args.scheduler, n_workers=args.workers,
                         resume=args.resume, progress=not args.quiet, timeout=args.timeout, **over)
    con = Console(soft_wrap=True)
    if res.interrupted:
        con.print(f"[yellow]interrupted[/yellow] after {res.n_samples} samples in order; the finished batches are in "
                  f"{res.out}; continue with --resume")
        return 130
    s = res.summary()
    con.print(f"{res.notes['geometry']}")
    con.print(f"reference: {res.notes['reference']}")
    con.print(f"{s['n_samples']} samples ({'converged' if res.converged else 'not converged'}), feasible "
              f"{100 * s['feasible_fraction']:.1f}%")
    con.print("minimum feasible OFL (% of baseline): " + ", ".join(
        f"{g} {v:.1f}" for g, v in s["min_feasible_ofl_percent"].items()))
    reg = res.analysis.regression
    if reg.table is not None:
        con.print("regression (odds ratio per %, 99% CI): " + "; ".join(
            f"{t} {v[0]:.3f} ({v[1]:.3f}-{v[2]:.3f})" for t, v in reg.odds_ratios().items()))
    else:
        con.print(f"regression: {reg.note}")
    if res.out is not None:
        con.print(f"wrote {res.out}/report.md and {len(res.files)} files")
    return 0


def add_montecarlo(subparsers) -> None:
    """Add ``bonemech montecarlo [MODEL] [--study FILE] ...``."""
    p = subparsers.add_parser(
        "montecarlo", help="Monte Carlo of Hill parameters on an isokinetic knee extension (seed 000), on Dask",
        description="Perturb the Hill parameters of the knee flexors, knee extensors and non-knee muscles within "
                    "Table 1's bounds, solve the task's static optimization for every sample, and report which "
                    "parameters decide whether the muscles can do it (feasible fraction, minimum feasible OFL, "
                    "step-wise logistic regression).")
    p.add_argument("model", nargs="?", default=None, help=".osim model (e.g. RajagopalLaiUhlrich2023.osim); "
                                                            "or 'model' in the study file")
    p.add_argument("--study", default=None, metavar="FILE", help="study file (.toml, .yaml): groups, bounds, settings")
    p.add_argument("--speed", type=float, default=None, help="knee speed, deg/s (default 30)")
    p.add_argument("--reference", default=None, metavar="STO",
                   help="reference knee_extension_moment (N m; default: bonemech's SYNTHETIC reference)")
    p.add_argument("--bounds", default=None, choices=["hill_integrated", "rigid_flv", "reachable"],
                   help="muscle force bounds (default hill_integrated)")
    p.add_argument("--threshold", type=float, default=None, help="feasible when |knee reserve| <= THRESHOLD x "
                                                                  "reference (default 0.09)")
    p.add_argument("--thigh-support", action="store_true",
                   help="the seat and strap carry the pad load on the thigh (hip balances the leg's weight only)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument("--max-samples", type=int, default=None, help="stop here if not converged (default 100000)")
    p.add_argument("--min-samples", type=int, default=None, help="check convergence from here on (default 2000)")
    p.add_argument("--batch-size", type=int, default=None, help="samples per batch (default 500)")
    p.add_argument("--frames", type=int, default=None, help="frames of the motion (default 51)")
    p.add_argument("--scheduler", default="local",
                   help="'local' (a Dask LocalCluster, default), 'none' (in-process) or tcp://HOST:8786")
    p.add_argument("--workers", type=int, default=None, help="worker processes of the local cluster (default: cores)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a scheduler address")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--out", default="montecarlo_results", metavar="DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_montecarlo)


def add_study_commands(subparsers) -> None:
    """Add the study subcommands, in the order ``bonemech --help`` lists them."""
    for add in (add_collapse, add_standing, add_criteria, add_passive, add_montecarlo):
        add(subparsers)
