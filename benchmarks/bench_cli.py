"""The command line as a user runs it: whole processes, bonemech against OpenSim 4.6 on the same setup.

Times, in one run of this script:

- ``python -c "import bonemech"`` (median of ``--repeat-import``; ``python -c pass`` beside it);
- ``bonemech so --setup setup_static_optimization.xml`` on the gait2392 walk (the AnalyzeTool
  setup of the reference data: 1500 frames, the model's 92 muscles, the residual actuators,
  ground reactions), median of ``--repeat`` after one warm-up run;
- OpenSim's StaticOptimization on the same setup as a whole process
  (``python -c "import opensim; opensim.AnalyzeTool(setup).run()"``), once over all 1500 frames
  (about 110 s on the 2-core development machine; ``--opensim-repeat N``: the median of N runs). ``--opensim-frames N`` times it on the first
  N frames instead and scales the time to 1500 frames (the output then says so);

then the ratio OpenSim / bonemech, and the largest difference between the activations the two
wrote (the same job). Every process runs in a copy of the setup's folder, with bytecode caching on
(``PYTHONDONTWRITEBYTECODE`` removed) as in an installed package. Beside each wall-clock time
the CPU time (user + system) of the process is printed: on a machine that other work loads, it
moves much less than the wall clock (the ratio is still taken on wall-clock times).

Run: ``python benchmarks/bench_cli.py [--repeat 5] [--opensim-repeat 1] [--opensim-frames N] [--skip-opensim]``
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import shared_data

FULL_FRAMES = 1500
T0, DT = 0.5, 0.001  # the setup's first frame and the walk's sampling interval, s
OPENSIM = ("import sys, opensim\n"
           "opensim.Logger.setLevelString('warn')\n"
           "sys.exit(0 if opensim.AnalyzeTool(sys.argv[1]).run() else 1)\n")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


#: CPU seconds (user + system) of the last process _wall ran
_CPU = [0.0]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _wall(cmd: list[str], cwd: Path) -> float:
    c0 = _children_cpu()
    t = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t
    _CPU[0] = _children_cpu() - c0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return dt


def _median(cmd: list[str], cwd: Path, repeat: int) -> tuple[float, list[float], float]:
    """Median wall time, the wall times, and the median CPU time of ``repeat`` runs."""
    times, cpu = [], []
    for _ in range(repeat):
        times.append(_wall(cmd, cwd))
        cpu.append(_CPU[0])
    return statistics.median(times), times, statistics.median(cpu)


def _bonemech() -> list[str]:
    exe = Path(sys.executable).with_name("bonemech")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "bonemech.cli"]


def _setup_for(folder: Path, n_frames: int | None, results: str) -> Path:
    """A copy of the setup writing into ``results``, on the first ``n_frames`` frames (None: all)."""
    text = (folder / "setup_static_optimization.xml").read_text()
    text = re.sub(r"<results_directory>.*?</results_directory>", f"<results_directory> {results} </results_directory>", text)
    if n_frames is not None:
        t1 = round(T0 + (n_frames - 1) * DT, 6)
        for tag in ("final_time", "end_time"):
            text = re.sub(rf"<{tag}>.*?</{tag}>", f"<{tag}> {t1!r} </{tag}>", text)
    out = folder / f"setup_so_{results}.xml"
    out.write_text(text)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs of bonemech so --setup (default 5)")
    ap.add_argument("--repeat-import", type=int, default=11, help="runs of python -c 'import bonemech' (default 11)")
    ap.add_argument("--opensim-frames", type=int, default=None, metavar="N",
                    help="time OpenSim on the first N frames and scale to 1500 (default: all frames)")
    ap.add_argument("--opensim-repeat", type=int, default=1, metavar="N",
                    help="runs of OpenSim's StaticOptimization, median (default 1: about 110 s each)")
    ap.add_argument("--skip-opensim", action="store_true")
    args = ap.parse_args()

    print("load average (1, 5, 15 min) at the start: " + ", ".join(f"{v:.2f}" for v in os.getloadavg())
          + f" on {os.cpu_count()} cores")
    src = shared_data() / "opensim" / "gait2392"
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        folder = Path(tmp) / "gait2392"
        shutil.copytree(src, folder)
        py = sys.executable
        _wall([py, "-c", "import bonemech"], folder)  # writes the bytecode caches once
        imp, imp_runs, imp_cpu = _median([py, "-c", "import bonemech"], folder, args.repeat_import)
        bare, _, bare_cpu = _median([py, "-c", "pass"], folder, args.repeat_import)
        print(f'python -c "import bonemech": median {imp:.3f} s of {args.repeat_import}, CPU {imp_cpu:.3f} s '
              f"(python -c pass: {bare:.3f} s, CPU {bare_cpu:.3f} s)")

        so = _bonemech() + ["so", "--setup", str(_setup_for(folder, None, "ResultsBonemech"))]
        _wall(so, folder)  # warm-up: bytecode caches, file cache
        bm, bm_runs, bm_cpu = _median(so, folder, args.repeat)
        print(f"bonemech so --setup setup_static_optimization.xml ({FULL_FRAMES} frames), whole process: "
              f"median {bm:.3f} s of {args.repeat} ({', '.join(f'{t:.3f}' for t in bm_runs)}), CPU {bm_cpu:.3f} s")
        if args.skip_opensim:
            return

        n = args.opensim_frames
        setup = _setup_for(folder, n, "ResultsOpenSim")
        os_t, os_runs, os_cpu = _median([py, "-c", OPENSIM, setup.name], folder, max(1, args.opensim_repeat))
        os_of = f"median of {len(os_runs)} ({', '.join(f'{t:.1f}' for t in os_runs)})" if len(os_runs) > 1 else "one run"
        from bonemech.io.storage import read_storage

        ours = read_storage(folder / "ResultsBonemech" / "subject01_StaticOptimization_activation.sto")
        theirs = read_storage(folder / "ResultsOpenSim" / "subject01_StaticOptimization_activation.sto")
        rows = theirs.time.size
        idx = [int(round((t - ours.time[0]) / DT)) for t in theirs.time]
        labels = [lab for lab in theirs.labels if lab in ours.labels]
        dev = abs(ours.columns(labels)[idx] - theirs.columns(labels)).max()
        if n is None:
            full = os_t
            print(f"OpenSim 4.6 AnalyzeTool (StaticOptimization), whole process, {rows} frames: {os_t:.1f} s "
                  f"({os_of}), CPU {os_cpu:.1f} s")
        else:
            full = os_t * FULL_FRAMES / rows
            print(f"OpenSim 4.6 AnalyzeTool (StaticOptimization), whole process, on a SUBSET of {rows} frames: "
                  f"{os_t:.1f} s ({os_of}, CPU {os_cpu:.1f} s), scaled to {FULL_FRAMES} frames: {full:.1f} s (x {FULL_FRAMES}/{rows})")
        print(f"max |activation bonemech - OpenSim| over {rows} frames and {len(labels)} columns: {dev:.2e}")
        print(f"ratio OpenSim / bonemech (whole processes): {full / bm:.0f}x"
              + (f" (CPU times: {os_cpu / bm_cpu:.0f}x)" if n is None else ""))
        print("load average at the end: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
