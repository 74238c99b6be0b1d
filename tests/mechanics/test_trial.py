"""The Trial: kinematics, geometry and inverse dynamics computed once and kept; the analyses that
take a Trial give the numbers they give from paths; an SO run with bones does two
forward-kinematics passes; wrong inputs are refused by name."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import bonemech as bm
from bonemech.errors import ArgumentError, DataError
from bonemech.mechanics.trial import Trial, analyze_frames

REPO = Path(__file__).resolve().parents[2]
GAIT = REPO / "models" / "gait2392"
MODEL = GAIT / "subject01_simbody_adjusted.osim"
WALK = GAIT / "subject01_walk1_RRA_Kinematics_q.sto"
GRF = GAIT / "subject01_walk1_grf.xml"
ACT = GAIT / "gait2392_SO_weak_Residual_Actuators.xml"
RANGE = (0.6, 0.68)
BONES = ["femur_r", "tibia_r"]


@pytest.fixture(scope="module")
def model():
    return bm.read_model(MODEL)


@pytest.fixture(scope="module")
def trial(model):
    return Trial(model, WALK, GRF, time_range=RANGE)


def _count_fk(monkeypatch) -> list[int]:
    """Replace forward_kinematics wherever bonemech imported it by a counter of the rows of each call."""
    import bonemech.geometry.kinematics as kin

    orig = kin.forward_kinematics
    calls: list[int] = []

    def counting(model, q, **kw):
        calls.append(np.asarray(q).shape[0])
        return orig(model, q, **kw)

    for name, mod in list(sys.modules.items()):
        if name.startswith("bonemech") and getattr(mod, "forward_kinematics", None) is orig:
            monkeypatch.setattr(mod, "forward_kinematics", counting)
    return calls


@pytest.mark.parametrize("cost", [None, "activation:p=2 bending"])
def test_so_with_bones_does_two_forward_kinematics_passes(model, monkeypatch, cost):
    import bonemech.bones.section_loads  # noqa: F401 (imported before the patch, as in a run)
    import bonemech.geometry.paths  # noqa: F401
    import bonemech.mechanics.inverse_dynamics  # noqa: F401

    calls = _count_fk(monkeypatch)
    t = Trial(model, WALK, GRF, time_range=RANGE)
    run = bm.static_optimization(t, actuators=ACT, bones=BONES, cost=cost, progress=False)
    F = t.n_frames
    assert (run.result.status == "optimal").all()
    # the poses (with the muscle geometry) and the body accelerations' twists at q +- h qdot
    assert calls == [F, 2 * F]


def test_a_trial_gives_the_numbers_of_the_paths(model, trial):
    kw = dict(actuators=ACT, bones=BONES, cost="activation:p=2 bending", progress=False)
    by_paths = bm.static_optimization(MODEL, WALK, external_loads=GRF, time_range=RANGE, **kw)
    by_trial = bm.static_optimization(trial, **kw)
    assert by_trial.trial is trial
    np.testing.assert_array_equal(by_trial.result.activations, by_paths.result.activations)
    np.testing.assert_array_equal(by_trial.result.reserve_forces, by_paths.result.reserve_forces)
    np.testing.assert_array_equal(by_trial.sections.loads, by_paths.sections.loads)
    np.testing.assert_array_equal(by_trial.sections.edge(), by_paths.sections.edge())
    assert by_trial.spec == by_paths.spec == "activation:p=2 bending reserves:weight=1,p=2"
    assert [c.name for c in by_trial.cost.costs] == ["activation", "bending", "reserves"]


def test_the_kinematics_are_computed_once_and_kept(model, trial):
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics

    mo = trial.motion
    assert trial.geometry is trial.geometry
    assert trial.kinematics is trial.geometry.kinematics
    assert trial.body_motion is trial.body_motion
    assert trial.inverse_dynamics is trial.inverse_dynamics
    ref = muscle_geometry(model, mo.q, mo.qdot)
    np.testing.assert_array_equal(trial.geometry.moment_arms, ref.moment_arms)
    tau = inverse_dynamics(model, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=trial.external_loads)
    np.testing.assert_array_equal(trial.inverse_dynamics, tau)
    assert trial.model is model and "Trial(model=" in repr(trial)


def test_poses_without_geometry_come_from_their_own_pass(model):
    from bonemech.geometry.kinematics import forward_kinematics

    t = Trial(model, WALK, time_range=(0.6, 0.62))
    ref = forward_kinematics(model, t.motion.q)
    np.testing.assert_array_equal(t.kinematics.R, ref.R)
    assert "geometry" not in t.__dict__ and t.external_loads is None


def test_frames_are_those_the_analyze_tool_analyses(model, trial):
    from bonemech.io.motion import read_motion

    full = read_motion(model, WALK, method="analyze")
    rows = analyze_frames(full.time, RANGE)
    np.testing.assert_array_equal(trial.time, full.time[rows])
    np.testing.assert_array_equal(trial.motion.qddot, full.qddot[rows])
    assert trial.span == (full.time[0], full.time[-1])
    every_2nd = Trial(model, WALK, time_range=RANGE, step_interval=2)
    assert every_2nd.n_frames < trial.n_frames
    # a Motion is taken as it is
    t = Trial(model, trial.motion)
    np.testing.assert_array_equal(t.motion.q, trial.motion.q)


def test_section_loads_and_joint_reactions_take_a_trial(model, trial, tmp_path):
    from bonemech.io.motion import read_motion
    from bonemech.workflows import bone_loads_report, joint_reaction_files

    run = bm.static_optimization(trial, actuators=ACT, progress=False, out=tmp_path / "so")
    forces = next(f for f in run.files if f.name.endswith("_force.sto"))
    # the paths' frames: those the trial analyses (t0 <= t <= t1 of the same differentiation)
    rng = (trial.time[0], trial.time[-1])
    same = Trial(model, read_motion(model, WALK, method="analyze", time_range=rng), GRF)
    by_paths = bone_loads_report(MODEL, WALK, forces, external_loads=GRF, actuators=ACT, bones=BONES,
                                 time_range=rng, summary=False)
    by_trial = bm.section_loads(same, forces, actuators=ACT, bones=BONES, summary=False)
    np.testing.assert_array_equal(by_trial.sections.loads, by_paths.sections.loads)
    t1, jr1 = joint_reaction_files(MODEL, WALK, forces, external_loads=GRF, actuators=ACT, time_range=rng)
    t2, jr2 = bm.joint_reactions(same, forces, actuators=ACT)
    np.testing.assert_array_equal(t1, t2)
    for a, b in zip(jr1, jr2):
        np.testing.assert_array_equal(a.force, b.force)
        np.testing.assert_array_equal(a.moment, b.moment)


def test_bending_terms_and_contexts_take_a_trial(model, trial):
    from bonemech.bones.bending import bending_terms
    from bonemech.bones.definition import default_bones
    from bonemech.bones.section_loads import build_context, section_loads

    mo, el = trial.motion, trial.external_loads
    bones = default_bones(model, BONES)
    a = bending_terms(trial, bones, stations=5, chunk=3)
    b = bending_terms(model, mo.q, mo.qdot, mo.qddot, mo.time, bones, stations=5, external_loads=el)
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.b, b.b)
    c1 = build_context(trial)
    c2 = build_context(model, mo.q, mo.qdot, mo.qddot, mo.time, external_loads=el)
    np.testing.assert_array_equal(c1.wrenches.inertial, c2.wrenches.inertial)
    np.testing.assert_array_equal(c1.wrenches.external, c2.wrenches.external)
    T = np.full((trial.n_frames, model.n_muscles), 100.0)
    s1 = section_loads(trial, T, bones, stations=5)
    s2 = section_loads(model, mo.q, mo.qdot, mo.qddot, mo.time, T, bones, stations=5, external_loads=el)
    np.testing.assert_array_equal(s1.loads, s2.loads)
    with pytest.raises(DataError, match="a Trial carries its frames"):
        bending_terms(trial, mo.q, mo.qdot, mo.qddot, bones)
    with pytest.raises(DataError, match="a Trial carries its frames"):
        section_loads(trial, mo.q, mo.qdot, mo.qddot, mo.time, T, bones)
    with pytest.raises(DataError, match="expected the bones"):
        bending_terms(trial)


@pytest.mark.parametrize("args, argument, accepted", [
    ((3, WALK), "model", r"\.osim file, or a Model"),
    ((MODEL, 2.0), "motion", "coordinates file, a Storage"),
    ((MODEL, WALK, 7), "external_loads", "ExternalLoads"),
])
def test_a_wrong_type_is_refused_by_name(args, argument, accepted):
    with pytest.raises(ArgumentError, match=rf"^{argument}: expected .*{accepted}"):
        Trial(*args)


def test_bad_inputs_beside_a_trial_are_refused(model, trial):
    with pytest.raises(DataError, match="lowpass: a Motion is already differentiated"):
        Trial(model, trial.motion, lowpass=6.0)
    other = bm.read_model(REPO / "models" / "standing2d" / "standing2d.osim")
    with pytest.raises(DataError, match="are not those of model"):
        Trial(other, trial.motion)
    with pytest.raises(DataError, match="lowpass, time_range: a Trial carries"):
        bm.static_optimization(trial, time_range=(0.6, 0.7), lowpass=6.0)
    with pytest.raises(DataError, match="coordinates: a Trial carries"):
        bm.static_optimization(trial, WALK)
    with pytest.raises(DataError, match="step_interval: a Trial carries"):
        bm.static_optimization(trial, step_interval=2)
    with pytest.raises(DataError, match="external_loads: a Trial carries"):
        bm.section_loads(trial, WALK, WALK, external_loads=GRF)
    with pytest.raises(DataError, match="no frame between"):
        Trial(model, WALK, time_range=(5.0, 6.0))
    from bonemech.mechanics.trial import check_external_loads

    with pytest.raises(DataError, match=r"cover .* but the frames run from 0 to 10 s"):
        check_external_loads(model, GRF, np.array([0.0, 10.0]))
    assert check_external_loads(model, None) is None


def test_bm_trial_is_the_class():
    assert bm.Trial is Trial
    assert "Trial" in bm.__all__


def test_the_passive_study_takes_a_trial(model):
    t = Trial(model, WALK, time_range=(0.6, 0.62))
    a = bm.passive_diagnostics(t)
    b = bm.passive_diagnostics(model, t.motion)
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.passive_force, b.passive_force)
    with pytest.raises(DataError, match="a Trial carries its motion"):
        bm.passive_diagnostics(t, WALK)


def test_the_curated_functions_take_a_trial(model, trial):
    from bonemech.muscle.bounds import force_bounds

    assert bm.muscle_geometry(trial) is trial.geometry
    assert bm.inverse_dynamics(trial) is trial.inverse_dynamics
    short = bm.muscle_geometry(trial, moment_arms=False)
    np.testing.assert_array_equal(short.length, trial.geometry.length)
    geo = trial.geometry
    ref = force_bounds(model.muscle_parameters, geo.length, geo.speed, trial.time, "rigid_flv")
    np.testing.assert_array_equal(bm.force_bounds(trial).force_max, ref.force_max)
    with pytest.raises(DataError, match=r"motion: a Trial carries its motion; give muscle_geometry\(trial\) alone"):
        bm.muscle_geometry(trial, WALK)
    with pytest.raises(DataError, match="external_loads: a Trial carries its external loads"):
        bm.inverse_dynamics(trial, external_loads=GRF)
