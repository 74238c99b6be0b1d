"""Time the contraction integration: 1500 frames x 92 muscles, u = 0 and u = 1.

Synthetic but gait2392-like: the Thelen2003Muscle parameters of gait2392's
subject01 (read from the shared data) and l_MTU(t) = rest length + 1.5 cm
sinusoids at the walking cadence (1 Hz) with random phases, sampled at 1 kHz
(as the subject01 walk). Both excitations are integrated in one call (184
columns), as the "hill_integrated" bounds mode does. Prints the median of 5 runs.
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


def main(n_runs: int = 5) -> None:
    p = gait2392_thelen_params(str(shared_data_dir() / "opensim/gait2392/subject01_simbody_adjusted.osim"))
    rng = np.random.default_rng(0)
    t = np.arange(1500) * 1e-3
    rest = p.tendon_slack_length + p.optimal_fiber_length * np.cos(p.pennation_angle_at_optimal)
    l = rest + 0.015 * np.sin(2 * np.pi * t[:, None] + rng.uniform(0, 2 * np.pi, p.n_muscles))
    times = []
    for _ in range(n_runs):
        t0 = time.perf_counter()
        b = force_bounds(p, l, None, t, "hill_integrated")
        times.append(time.perf_counter() - t0)
    print(f"hill_integrated: {t.size} frames x {p.n_muscles} muscles x 2 excitations: "
          f"median {np.median(times):.3f} s over {n_runs} runs (goal < 1 s); "
          f"per frame {1e3 * np.median(times) / t.size:.3f} ms "
          f"(OpenSim static optimization: 73 ms a frame)")
    assert np.all(b.force_max >= b.force_min)


if __name__ == "__main__":
    main()
