"""Whole static optimization of the gait2392 walk: bonemech against OpenSim 4.6.

bonemech: ``static_optimization_from_setup`` on the 1500-frame setup (model load, kinematics,
inverse dynamics, muscle bounds, the QP and writing both .sto files), median of ``--repeat`` runs.
OpenSim: ``AnalyzeTool(setup).run()`` with the same StaticOptimization setup on a copy whose time
range is cut to ``--opensim-frames`` frames from 0.5 s, in a temporary folder; scaled to 1500
frames twice: naively (x 1500/n) and with the fixed cost (model load, a 2-frame run) removed
before scaling. The reference folder records 110 s for 1500 frames on the 2-core machine.

Run: ``python benchmarks/bench_static_optimization.py [--repeat 5] [--opensim-frames 150]``
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import median_time, shared_data

FULL_FRAMES = 1500
DT = 0.001  # the walk's sampling interval, s
T0 = 0.5
OPENSIM_REFERENCE_SECONDS = 110.0


def _set_times(text: str, t0: float, t1: float) -> str:
    for tag in ("initial_time", "start_time"):
        text = re.sub(rf"<{tag}>.*?</{tag}>", f"<{tag}> {t0!r} </{tag}>", text)
    for tag in ("final_time", "end_time"):
        text = re.sub(rf"<{tag}>.*?</{tag}>", f"<{tag}> {t1!r} </{tag}>", text)
    return text


def run_opensim(folder: Path, n_frames: int, tag: str) -> tuple[float, int, Path]:
    """AnalyzeTool on ``n_frames`` frames from 0.5 s, run inside ``folder``; (seconds, rows, file)."""
    import opensim

    t1 = round(T0 + (n_frames - 1) * DT, 6)
    setup = folder / f"setup_so_{tag}.xml"
    text = (folder / "setup_static_optimization.xml").read_text()
    text = re.sub(r"<results_directory>.*?</results_directory>",
                  f"<results_directory> Results_{tag} </results_directory>", text)
    setup.write_text(_set_times(text, T0, t1))
    here = os.getcwd()
    os.chdir(folder)
    try:
        t = time.perf_counter()
        tool = opensim.AnalyzeTool(setup.name)
        ok = tool.run()
        dt = time.perf_counter() - t
    finally:
        os.chdir(here)
    if not ok:
        raise SystemExit(f"OpenSim's AnalyzeTool failed on {setup}")
    out = folder / f"Results_{tag}" / "subject01_StaticOptimization_activation.sto"
    from bonemech.io.storage import read_storage

    return dt, read_storage(out).time.size, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--opensim-frames", type=int, default=150)
    ap.add_argument("--skip-opensim", action="store_true")
    args = ap.parse_args()

    from bonemech.io.storage import read_storage
    from bonemech.workflows import static_optimization_from_setup

    src = shared_data() / "opensim" / "gait2392"
    with tempfile.TemporaryDirectory(prefix="bench_so_") as tmp:
        folder = Path(tmp) / "gait2392"
        shutil.copytree(src, folder)
        here = os.getcwd()
        os.chdir(folder)  # OpenSim (and anything else) writes its log here
        try:
            setup = folder / "setup_static_optimization.xml"
            runs = []

            def bonemech_run():
                out = Path(tempfile.mkdtemp(dir=tmp))
                runs.append(static_optimization_from_setup(setup, out=out, progress=False))

            t = time.perf_counter()
            bonemech_run()  # the first run in the process also pays imports and first-use caches
            cold = time.perf_counter() - t
            bm, times = median_time(bonemech_run, repeat=args.repeat, warmup=0)
            res = runs[-1].result
            n_opt = int((res.status == "optimal").sum())
            print(f"bonemech: {res.n_frames} frames ({n_opt} optimal), whole static optimization "
                  f"median {bm:.2f} s of {args.repeat} ({', '.join(f'{t:.2f}' for t in times)}); "
                  f"{1e3 * bm / res.n_frames:.2f} ms/frame; first run in the process {cold:.2f} s")
            if args.skip_opensim:
                return
            import opensim

            opensim.Logger.setLevelString("warn")
            fixed, _, _ = run_opensim(folder, 2, "fixed")
            os_t, rows, out = run_opensim(folder, args.opensim_frames, "subset")
            # the same job: OpenSim's subset against its own 1500-frame reference
            ref = read_storage(folder / "reference" / "opensim_so_activation.sto")
            mine = read_storage(out)
            idx = np.searchsorted(ref.time, mine.time - 1e-9)
            dev = np.abs(mine.columns(list(ref.labels)) - ref.columns(list(ref.labels))[idx]).max()
            naive = os_t * FULL_FRAMES / rows
            per = (os_t - fixed) / max(rows - 2, 1)
            corrected = fixed + per * (FULL_FRAMES - 2)
            print(f"OpenSim 4.6 AnalyzeTool: {rows} frames in {os_t:.2f} s ({1e3 * os_t / rows:.1f} ms/frame; "
                  f"fixed cost {fixed:.2f} s from a 2-frame run); max |activation - reference| {dev:.2e}")
            print(f"OpenSim scaled to {FULL_FRAMES} frames: {naive:.1f} s (x {FULL_FRAMES}/{rows}), "
                  f"{corrected:.1f} s (fixed cost + per-frame); reference folder: "
                  f"{OPENSIM_REFERENCE_SECONDS:.0f} s")
            print(f"ratio OpenSim / bonemech: {naive / bm:.0f}x (naive), {corrected / bm:.0f}x (fixed cost "
                  f"removed), {OPENSIM_REFERENCE_SECONDS / bm:.0f}x (against the recorded 110 s); "
                  f"{corrected / cold:.0f}x against bonemech's first run")
        finally:
            os.chdir(here)


if __name__ == "__main__":
    main()
