"""The ``bonemech`` command line: thin subcommands, each one library call.

Errors the user can fix (bad files, names, values) print one clear message and
exit with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from bonemech.errors import BonemechError


def _console():
    from rich.console import Console

    return Console()


def cmd_run(args) -> int:
    from rich.table import Table

    from bonemech.workflows import walk_analysis

    con = _console()
    with con.status("geometry and inverse dynamics of the walk..."):
        s = walk_analysis(args.model, args.coordinates, external_loads=args.external_loads, out=args.out)
    con.print(f"[bold]{s.model}[/bold]: {s.n_frames} frames, {s.duration:.3f} s of motion")
    con.print(
        "timings: load {load:.2f} s, muscle geometry {geometry:.2f} s, inverse dynamics {inverse_dynamics:.2f} s".format(**s.seconds)
    )
    tab = Table(title="peak generalized forces (inverse dynamics)")
    tab.add_column("coordinate")
    tab.add_column("peak |tau|", justify="right")
    for lab, v in sorted(s.peak_moments.items(), key=lambda kv: -kv[1])[:10]:
        tab.add_row(lab, f"{v:.1f} {'N' if lab.endswith('_force') else 'N m'}")
    con.print(tab)
    con.print(f"wrote {len(s.files)} files under {args.out}")
    return 0


def cmd_analyze(args) -> int:
    from bonemech.workflows import muscle_analysis

    res = muscle_analysis(args.model, args.coordinates, coords=args.coords, lowpass=args.lowpass, out=args.out)
    _console().print(
        f"{len(res.muscles)} muscles, {res.time.size} frames, moment arms about {len(res.coordinates)} coordinates "
        f"-> {args.out}/lengths.sto, moment_arms_<coordinate>.sto"
    )
    return 0


def cmd_id(args) -> int:
    from bonemech.workflows import inverse_dynamics_files

    res = inverse_dynamics_files(
        args.model, args.coordinates, external_loads=args.external_loads, lowpass=args.lowpass, out=args.out
    )
    _console().print(f"{res.time.size} frames, {len(res.labels)} generalized forces -> {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bonemech",
        description="Static optimization and long-bone loads from OpenSim models.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="the main job on a walking trial (default: the bundled gait2392 walk)")
    r.add_argument("model", nargs="?", default=None, help=".osim model (default: bundled gait2392 subject01)")
    r.add_argument("coordinates", nargs="?", default=None, help="coordinates .mot/.sto")
    r.add_argument("--external-loads", default=None, help="ExternalLoads .xml")
    r.add_argument("--out", default="bonemech_results", help="output folder (default: bonemech_results)")
    r.set_defaults(func=cmd_run)

    a = sub.add_parser("analyze", help="musculotendon lengths and moment arms (like OpenSim's MuscleAnalysis)")
    a.add_argument("model")
    a.add_argument("coordinates")
    a.add_argument("--coords", nargs="+", default=None, metavar="NAME", help="coordinates for moment arms (default: all unlocked)")
    a.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    a.add_argument("--out", default="analyze_results")
    a.set_defaults(func=cmd_analyze)

    i = sub.add_parser("id", help="inverse dynamics (like OpenSim's InverseDynamicsTool)")
    i.add_argument("model")
    i.add_argument("coordinates")
    i.add_argument("--external-loads", default=None, metavar="XML")
    i.add_argument("--lowpass", type=float, default=None, metavar="HZ")
    i.add_argument("--out", default="inverse_dynamics.sto", metavar="FILE")
    i.set_defaults(func=cmd_id)

    _register_optional(sub)
    return p


def _register_optional(sub) -> None:
    """Subcommands of later layers register themselves here when present."""
    for modname in ("bonemech.cli_muscles", "bonemech.cli_so"):
        try:
            mod = __import__(modname, fromlist=["register"])
        except ImportError:
            continue
        mod.register(sub)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            return int(args.func(args) or 0)
    except BonemechError as exc:
        _console().print(f"[bold red]error:[/bold red] {exc}", highlight=False)
        return 2
    except KeyboardInterrupt:
        _console().print("[yellow]interrupted[/yellow]")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
