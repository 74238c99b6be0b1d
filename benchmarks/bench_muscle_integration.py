"""Time the contraction integration: 1500 frames x 92 muscles, u = 0 and u = 1.

Synthetic but gait2392-like: the Thelen2003Muscle parameters of gait2392's
subject01 (read from the shared data) and l_MTU(t) = rest length + 1.5 cm
sinusoids at the walking cadence (1 Hz) with random phases, sampled at 1 kHz
(as the subject01 walk). Both excitations are integrated in one call (184
columns), as the "hill_integrated" bounds mode does. Prints the median of the
timed runs (default 7, at least 5; ``--runs N``) after one untimed warm-up run,
the per-frame time and every run's time (the machine is shared: quote medians).

Reference (2-core machine): 4.5-5.0 s before the fast path of
bonemech.muscle.contraction (per-family fused curve kernels, corrected Newton
slope, quadratic predictor, step-independent work hoisted out of the time loop);
about 0.4-0.6 s after.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bonemech.muscle.bounds import force_bounds  # noqa: E402
from tests.conftest import shared_data_dir  # noqa: E402
from tests.muscle._dynamics_fixtures import gait2392_thelen_params  # noqa: E402


def main(n_runs: int = 7) -> None:
    n_runs = max(int(n_runs), 5)
    p = gait2392_thelen_params(str(shared_data_dir() / "opensim/gait2392/subject01_simbody_adjusted.osim"))
    rng = np.random.default_rng(0)
    t = np.arange(1500) * 1e-3
    rest = p.tendon_slack_length + p.optimal_fiber_length * np.cos(p.pennation_angle_at_optimal)
    l = rest + 0.015 * np.sin(2 * np.pi * t[:, None] + rng.uniform(0, 2 * np.pi, p.n_muscles))
    force_bounds(p, l, None, t, "hill_integrated")  # warm-up (imports, caches)
    times = []
    for _ in range(n_runs):
        t0 = time.perf_counter()
        b = force_bounds(p, l, None, t, "hill_integrated")
        times.append(time.perf_counter() - t0)
    print(f"hill_integrated: {t.size} frames x {p.n_muscles} muscles x 2 excitations: "
          f"median {np.median(times):.3f} s over {n_runs} runs (goal < 1 s); "
          f"per frame {1e3 * np.median(times) / t.size:.3f} ms "
          f"(OpenSim static optimization: 73 ms a frame)")
    print("runs (s): " + " ".join(f"{x:.3f}" for x in times))
    assert np.all(b.force_max >= b.force_min)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="timed runs (at least 5)")
    main(ap.parse_args().runs)
