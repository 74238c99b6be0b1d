"""The bending criterion (Munih & Kralj 1996) in static optimization, and the range of
bending that coordination allows (bonemech.bones.bending).

On a window of the gait2392 walk (0.5-0.7 s, 201 frames) with the residual
actuators and the GRF:

- ``cost="bending"`` (least squares of the femur's and tibia's bending components at
  21 stations, plus the reserves and a 1e-6 activation term) against OpenSim's
  ``activation:p=2 reserves:p=2``: every frame optimal, equilibrium to round-off;
  the quantity minimised (the sum of squares at the cost's stations) is never
  higher, and the peak resultant bending along each bone (51 stations) is never
  higher and lower on most frames;
- ``bending_range``: the LP minimum and maximum bracket both solutions at chosen
  stations, and equal the hand-computed range on a two-muscle problem.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.bones.bending import BENDING_COMPONENTS, bending_range, bending_terms
from bonemech.bones.definition import default_bones
from bonemech.errors import DataError
from bonemech.io.external_loads import read_external_loads
from bonemech.io.motion import read_motion
from bonemech.qp.problem import StaticOptimizationProblem
from bonemech.workflows import load_model, static_optimization

WINDOW = (0.5, 0.7)
COST_STATIONS = 21
BONES = ["femur_r", "tibia_r"]
TOL = 1e-6  # N m


class _Runs:
    pass


@pytest.fixture(scope="module")
def runs(gait2392_dir):
    d = gait2392_dir
    r = _Runs()
    r.model = m = load_model(d / "subject01_simbody_adjusted.osim")
    coords = d / "subject01_walk1_RRA_Kinematics_q.sto"
    kw = dict(external_loads=d / "subject01_walk1_grf.xml", actuators=[d / "gait2392_SO_weak_Residual_Actuators.xml"],
              bones=BONES, stations=COST_STATIONS, time_range=WINDOW, progress=False)
    r.bending = static_optimization(m, coords, cost="bending", **kw)
    r.opensim = static_optimization(m, coords, cost="activation:p=2 reserves:p=2", **kw)
    mo = read_motion(m, coords, time_range=WINDOW, method="analyze")
    r.terms = bending_terms(m, mo.q, mo.qdot, mo.qddot, mo.time, default_bones(m, BONES), stations=COST_STATIONS,
                            external_loads=read_external_loads(d / "subject01_walk1_grf.xml"))
    return r


def test_both_costs_solve_every_frame_in_equilibrium(runs):
    for run in (runs.bending, runs.opensim):
        res = run.result
        assert res.time.size == 201
        assert (res.status == "optimal").all()
        assert np.abs(res.residual).max() < 1e-6
    assert runs.bending.spec.split()[0] == "bending" and "reserves" in runs.bending.spec


def test_bending_cost_lowers_what_it_minimises_on_every_frame(runs):
    """The sum of squared bending components at the 21 cost stations: the bending
    solution's is never higher (up to the 1e-6-weighted activation term it carries)."""
    A, b = runs.terms.A, runs.terms.b

    def ss(run):
        return ((np.einsum("ftm,fm->ft", A, run.result.forces) + b) ** 2).sum(axis=1)

    sb, sa = ss(runs.bending), ss(runs.opensim)
    assert np.all(sb <= sa + 1e-4)
    assert np.median(sb / sa) < 0.5


def test_peak_bending_never_higher_and_lower_on_most_frames(runs):
    for i, bone in enumerate(BONES):
        pb = runs.bending.sections.bending[:, i].max(axis=1)  # (F,), peak over 51 stations
        pa = runs.opensim.sections.bending[:, i].max(axis=1)
        assert runs.bending.sections.stations.size == 51
        worst = (pb - pa).max()
        assert worst <= TOL, f"{bone}: bending solution's peak exceeds OpenSim cost's by {worst:.3g} N m"
        lower = np.mean(pb < pa - TOL)
        assert lower > 0.5, f"{bone}: peak lower on only {lower:.0%} of frames"


def test_bending_terms_are_the_section_loads_of_the_solution(runs):
    """The cost's terms A F + b at a station equal the run's section loads there
    (the residual actuators act on the pelvis, outside both bones' distal parts)."""
    t = runs.terms
    sec = runs.bending.sections
    F = runs.bending.result.forces
    for bone_i, bone in enumerate(BONES):
        for s in (0.0, 0.5, 1.0):
            k51 = int(np.argmin(np.abs(sec.stations - s)))
            for comp in BENDING_COMPONENTS["3d"]:
                k = _term(t, bone, s, comp)
                val = np.einsum("fm,fm->f", t.A[:, k], F) + t.b[:, k]
                ci = 3 if comp == "bending_x" else 4
                np.testing.assert_allclose(val, sec.loads[:, bone_i, k51, ci], rtol=0, atol=1e-9)


def _term(t, bone, s, comp):
    k = [i for i in range(len(t.bone)) if t.bone[i] == bone and abs(t.station[i] - s) < 1e-12 and t.component[i] == comp]
    assert len(k) == 1
    return k[0]


@pytest.mark.parametrize("bone,s,comp", [("femur_r", 0.5, "bending_y"), ("tibia_r", 0.35, "bending_x"),
                                         ("femur_r", 0.9, "bending_x")])
def test_bending_range_brackets_both_solutions(runs, bone, s, comp):
    frames = np.array([0, 40, 100, 160, 200])
    t = runs.terms
    k = _term(t, bone, s, comp)
    prob = runs.bending.problem.subset(frames)
    rng = bending_range(prob, t.A[frames, k], t.b[frames, k])
    assert (rng.status == "optimal").all()
    assert np.all(rng.maximum > rng.minimum)
    for run in (runs.bending, runs.opensim):
        v = np.einsum("fm,fm->f", t.A[frames, k], run.result.forces[frames]) + t.b[frames, k]
        assert np.all(rng.minimum <= v + TOL) and np.all(v <= rng.maximum + TOL)


def _two_muscle_problem(tau):
    """One coordinate, two muscles: moment arms 0.05 and 0.02 m, capacities 1000 N,
    no passive force, activations in [0, 1]."""
    tau = np.asarray(tau, float)
    F = tau.size
    return StaticOptimizationProblem(
        time=np.arange(F, dtype=float), moment_arms=np.tile([[[0.05], [0.02]]], (F, 1, 1)),
        passive=np.zeros((F, 2)), capacity=np.full((F, 2), 1000.0), tau=tau[:, None])


def test_bending_range_on_two_muscles_is_the_hand_computed_one():
    """50 a1 + 20 a2 = tau with a in [0, 1]; bending M = 0.1 F1 - 0.05 F2 + b.
    tau = 30: a1 in [0.2, 0.6], a2 = (30 - 50 a1)/20, so M = 225 a1 - 75 + b in [-30 + b, 60 + b].
    tau = 60: a1 in [0.8, 1.0]: M = 225 a1 - 150 + b in [30 + b, 75 + b].
    tau = 100 > 70 (both at full activation): no solution."""
    prob = _two_muscle_problem([30.0, 60.0, 100.0])
    A = np.tile([0.1, -0.05], (3, 1))
    b = np.array([2.0, -1.0, 0.0])
    r = bending_range(prob, A, b)
    np.testing.assert_allclose(r.minimum[:2], [-30.0 + 2.0, 30.0 - 1.0], atol=1e-7)
    np.testing.assert_allclose(r.maximum[:2], [60.0 + 2.0, 75.0 - 1.0], atol=1e-7)
    assert list(r.status) == ["optimal", "optimal", "infeasible"]
    assert np.isnan(r.minimum[2]) and np.isnan(r.maximum[2])


def test_bending_range_with_passive_force_and_activation_bounds():
    """Passive force 100 N on muscle 1 and min activation 0.1 on muscle 2: the tension is
    F = passive + a capacity, the same hand computation on the shifted bounds:
    5 + 50 a1 + 20 a2 = 30 with a2 >= 0.1 -> a1 in [0.1, 0.46];
    M = 0.1 (100 + 1000 a1) - 0.05 * 1000 a2 = 225 a1 - 52.5 in [-30, 51]."""
    F = 1
    prob = StaticOptimizationProblem(
        time=np.zeros(F), moment_arms=np.array([[[0.05], [0.02]]]), passive=np.array([[100.0, 0.0]]),
        capacity=np.full((F, 2), 1000.0), tau=np.array([[30.0]]), min_activation=np.array([0.0, 0.1]))
    r = bending_range(prob, np.array([[0.1, -0.05]]), np.zeros(1))
    np.testing.assert_allclose([r.minimum[0], r.maximum[0]], [-30.0, 51.0], atol=1e-7)


def test_bending_range_checks_shapes():
    prob = _two_muscle_problem([30.0, 60.0])
    with pytest.raises(DataError, match="A_row"):
        bending_range(prob, np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(DataError, match="b_row"):
        bending_range(prob, np.zeros((2, 2)), np.zeros(3))


def test_bending_cost_without_bones_is_refused(gait2392_dir):
    d = gait2392_dir
    with pytest.raises(DataError, match="bones"):
        static_optimization(d / "subject01_simbody_adjusted.osim", d / "subject01_walk1_RRA_Kinematics_q.sto",
                            cost="bending", time_range=(0.5, 0.52), progress=False)
