"""The sequential ``reachable`` solve (bonemech.qp.reachable) called directly: the same numbers as
through the workflow, a cost given as a specification or as objects, per-frame cost arrays cut
to each frame, and a bad tendon refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bonemech.errors import DataError
from bonemech.mechanics.trial import Trial
from bonemech.qp.costs import ActivationCost, BendingCost, ReserveCost
from bonemech.qp.reachable import reachable_static_optimization

GAIT = Path(__file__).resolve().parents[2] / "models" / "gait2392"


@pytest.fixture(scope="module")
def setup():
    import bonemech as bm

    trial = Trial(GAIT / "subject01_simbody_adjusted.osim", GAIT / "subject01_walk1_RRA_Kinematics_q.sto",
                  GAIT / "subject01_walk1_grf.xml", time_range=(0.6, 0.62))
    run = bm.static_optimization(trial, actuators=GAIT / "gait2392_SO_weak_Residual_Actuators.xml",
                                 bounds="reachable", progress=False)
    return trial, run


def test_direct_call_gives_the_workflow_numbers(setup):
    trial, run = setup
    geo = trial.geometry
    p, fb, res = reachable_static_optimization(trial.model.muscle_parameters, geo.length, geo.speed, trial.time,
                                               run.problem, "activation:p=2 reserves:p=2", progress=False)
    np.testing.assert_array_equal(res.activations, run.result.activations)
    np.testing.assert_array_equal(fb.force_max, run.bounds.force_max)
    assert fb.extras["tendon"] == "rigid" and (res.status == "optimal").all()
    same = reachable_static_optimization(trial.model.muscle_parameters, geo.length, geo.speed, trial.time,
                                         run.problem, ActivationCost(p=2) + ReserveCost(p=2), progress=False)[2]
    np.testing.assert_array_equal(same.activations, res.activations)


def test_a_per_frame_cost_is_cut_to_each_frame(setup):
    trial, run = setup
    geo = trial.geometry
    F, M = geo.length.shape
    rng = np.random.default_rng(0)
    bend = BendingCost(rng.normal(size=(F, 3, M)) * 1e-3, rng.normal(size=(F, 3)), weight=1e-3)
    cost = ActivationCost(p=2) + ReserveCost(p=2) + bend
    for tendon in ("rigid", "elastic"):
        _, fb, res = reachable_static_optimization(trial.model.muscle_parameters, geo.length, geo.speed, trial.time,
                                                   run.problem, cost, "auto", progress=False, tendon=tendon)
        ok = res.status == "optimal"
        assert res.n_frames == F and ok[0] and np.isfinite(res.forces[ok]).all(), tendon
        assert fb.extras["tendon"] == tendon
        if tendon == "rigid":  # the rigid ranges hold this walk at every frame (the elastic ones do not)
            assert ok.all()


def test_a_bad_tendon_is_refused(setup):
    trial, run = setup
    geo = trial.geometry
    with pytest.raises(DataError, match="reachable tendon: expected 'rigid' or 'elastic', found 'stiff'"):
        reachable_static_optimization(trial.model.muscle_parameters, geo.length, geo.speed, trial.time,
                                      run.problem, "activation", tendon="stiff")
