"""Benchmark of the limb-collapse search (bonemech.studies.collapse) on the bundled gait2392 model.

Times (medians over ``--repeat`` runs after one warm-up), for each bound mode:

- the default incremental run from the model file: read the .osim, the mid-stance pose, the pelvis
  residuals, build the pose's problem, solve 0.2, 0.4, ... BW until the first failure, then the LP
  threshold (``collapse_search(path, "midstance", actuators=...)``, no output folder, no printing);
- the LP threshold alone on a built setup (``collapse_threshold_lp(setup)``);
- building the setup (geometry, inverse dynamics at 1 BW, muscle bounds).

Targets (issue): incremental run under 2 s, LP threshold under 50 ms. For scale: OpenSim's
StaticOptimization takes about 73 ms a frame on this model (shared/data README), so the ~20 steps of
one incremental run would take about 1.5 s of solver time alone, before any model loading.

Run: ``python benchmarks/bench_collapse.py [--repeat 7]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import median_time  # noqa: E402

from bonemech.models import bundled  # noqa: E402
from bonemech.studies.collapse import collapse_search, collapse_setup, collapse_threshold_lp  # noqa: E402

OPENSIM_SECONDS_PER_FRAME = 110.0 / 1500


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    model = bundled("gait2392", "subject01_simbody_adjusted.osim")
    acts = bundled("gait2392", "gait2392_SO_weak_Residual_Actuators.xml")
    print(f"{'bounds':<12} {'steps':>5} {'run (s)':>9} {'setup (s)':>10} {'LP (ms)':>8} {'k*':>7}  OpenSim SO for the steps")
    for mode in ("rigid_flv", "constant", "equilibrium"):
        out = {}

        def run():
            out["r"] = collapse_search(model, "midstance", bounds=mode, actuators=acts, progress=False)

        t_run, _ = median_time(run, repeat=args.repeat)
        setup = collapse_setup(model, "midstance", bounds=mode, actuators=acts)
        t_setup, _ = median_time(lambda: collapse_setup(model, "midstance", bounds=mode, actuators=acts),
                                 repeat=args.repeat)
        t_lp, _ = median_time(lambda: collapse_threshold_lp(setup), repeat=max(args.repeat, 21))
        r = out["r"]
        n = len(r.rows)
        print(f"{mode:<12} {n:>5} {t_run:9.3f} {t_setup:10.3f} {1e3 * t_lp:8.2f} {r.lp.factor:7.3f}  "
              f"~{n * OPENSIM_SECONDS_PER_FRAME:.2f} s ({n * OPENSIM_SECONDS_PER_FRAME / t_run:.0f}x the whole run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
