"""Static optimization with `reachable` bounds: each frame's forces are reachable from
the previous frame's solved state (activation dynamics respected frame to frame)."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.muscle.bounds import force_bounds
from bonemech.workflows import static_optimization


@pytest.fixture(scope="module")
def run(gait10dof_dir):
    d = gait10dof_dir
    return static_optimization(
        d / "subject01.osim", d / "subject01_walk_IK.mot", external_loads=d / "subject01_walk_grf.xml",
        actuators=d / "gait10dof_Reserve_Actuators.xml", bounds="reachable", time_range=(0.5, 0.8), progress=False,
    )


def test_every_frame_solved_within_its_reachable_range(run):
    res, fb = run.result, run.bounds
    assert (res.status == "optimal").all()
    assert np.all(res.forces >= fb.force_min - 1e-9 * np.abs(fb.force_max).max())
    assert np.all(res.forces <= fb.force_max + 1e-9 * np.abs(fb.force_max).max())
    act = fb.extras["activation"]
    assert np.all((act >= 0) & (act <= 1))
    # equilibrium, recomputed from the problem's arrays
    P = run.problem
    gen = np.einsum("fmc,fm->fc", P.moment_arms, res.forces) + np.einsum(
        "frc,fr->fc", P.actuator_map, res.reserve_forces)
    assert np.abs(gen - P.tau).max() <= 1e-8 * max(1.0, np.abs(P.tau).max())


def test_bounds_equal_an_independent_replay_of_the_solution(run, gait10dof_dir):
    """Replaying the solved forces through the bounds layer (a second code path) gives the
    same reachable ranges the sequential solve used."""
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.motion import read_motion
    from bonemech.io.osim import read_osim

    m = read_osim(gait10dof_dir / "subject01.osim")
    mo = read_motion(m, gait10dof_dir / "subject01_walk_IK.mot", time_range=(0.5, 0.8), method="analyze")
    geo = muscle_geometry(m, mo.q, mo.qdot)
    rep = force_bounds(m.muscle_parameters, geo.length, geo.speed, mo.time, "reachable", forces=run.result.forces)
    scale = np.abs(run.bounds.force_max).max()
    np.testing.assert_allclose(rep.force_min, run.bounds.force_min, rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(rep.force_max, run.bounds.force_max, rtol=0, atol=1e-6 * scale)
    # activation dynamics bind: the range is narrower than the static equilibrium bounds somewhere
    eq = force_bounds(m.muscle_parameters, geo.length, geo.speed, mo.time, "equilibrium")
    assert (run.bounds.force_max < eq.force_max - 1e-3 * scale).any()
