"""Time the standing study: the whole 40 s Munih & Kralj protocol (801 frames of 50 ms).

    python benchmarks/bench_standing.py [--repeat 3]

Target (issue): under 5 s for the whole protocol on the 2-core machine. Reference: OpenSim 4.6's
StaticOptimization needed 73 ms a frame on gait2392 (../shared/data/README.md), i.e. about 58 s for
801 frames of static optimization alone (different model, no bounds integration, no bending cost).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bonemech.studies.standing import standing_analysis  # noqa: E402
from bonemech.studies.recording import read_recording  # noqa: E402
from bonemech.studies.standing_model import load_standing_model  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    rec = read_recording()
    standing_analysis(rec, criterion="activation:p=2")  # warm-up (imports, caches)
    for crit in ("bending", "activation:p=2"):
        runs = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            r = standing_analysis(rec, model=load_standing_model(), criterion=crit)
            runs.append((time.perf_counter() - t, r.seconds))
        wall = statistics.median(x for x, _ in runs)
        stages = {k: statistics.median(s[k] for _, s in runs) for k in runs[0][1]}
        print(f"{crit:>15}: {r.n_frames} frames, median {wall:.2f} s ({1000 * wall / r.n_frames:.2f} ms a frame), "
              f"{'PASS' if wall < 5.0 else 'FAIL'} (< 5 s)")
        print("                 " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items() if k != "total"))
    print(f"OpenSim StaticOptimization at 73 ms a frame (gait2392) would take {0.073 * r.n_frames:.0f} s "
          "for the same number of frames")


if __name__ == "__main__":
    main()
