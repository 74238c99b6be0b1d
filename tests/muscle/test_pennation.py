"""bonemech.muscle.pennation against OpenSim's MuscleFixedWidthPennationModel and identities."""

from __future__ import annotations

import math

import numpy as np
from tests._opensim import osim
import pytest

from bonemech.errors import ModelError
from bonemech.model.muscle_parameters import MuscleParameters
from bonemech.muscle import pennation as pn
from bonemech.muscle.curves import curves_for

L_OPT = np.array([0.1, 0.05, 0.2, 0.08])
ALPHA = np.array([0.3, 0.0, 0.45, 1.2])
TSL = np.array([0.2, 0.3, 0.1, 0.25])


def make(alpha=ALPHA, l_opt=L_OPT, tsl=TSL, fmax=None, classes=None, cps=None, names=None):
    n = len(l_opt)
    one = np.ones(n)
    return MuscleParameters(
        names=tuple(names or (f"m{i}" for i in range(n))),
        model_class=tuple(classes or ("Thelen2003Muscle",) * n),
        max_isometric_force=np.asarray(fmax if fmax is not None else 1000 * one, float),
        optimal_fiber_length=np.asarray(l_opt, float),
        tendon_slack_length=np.asarray(tsl, float),
        pennation_angle_at_optimal=np.asarray(alpha, float),
        max_contraction_velocity=10 * one,
        activation_time_constant=0.01 * one,
        deactivation_time_constant=0.04 * one,
        minimum_activation=0.01 * one,
        curve_parameters=tuple(cps or ({},) * n),
    )


def opensim_models(P):
    out = []
    for lo, a, mx in zip(P.optimal_fiber_length, P.pennation_angle_at_optimal, pn.maximum_pennation_angle(P)):
        m = osim.MuscleFixedWidthPennationModel(float(lo), float(a), float(mx))
        m.finalizeFromProperties()
        out.append(m)
    return out


@pytest.mark.opensim
def test_matches_opensim_pennation_model():
    P = make()
    refs = opensim_models(P)
    rng = np.random.default_rng(3)
    l_fiber = rng.uniform(0.005, 0.3, size=(200, 4))
    l_mtu = rng.uniform(0.1, 0.6, size=(200, 4))
    l_tendon = np.broadcast_to(TSL, l_mtu.shape)
    v_along = rng.uniform(-1, 1, size=(200, 4))
    phi = pn.pennation_angle(l_fiber, P)
    lf_mtu = pn.fiber_length_from_mtu(l_mtu, l_tendon, P)
    v_f = pn.fiber_velocity_from_along_tendon(v_along, l_fiber, P)
    at = pn.fiber_length_along_tendon(l_fiber, P)
    dphi = pn.pennation_angular_velocity(l_fiber, v_f, P)
    np.testing.assert_allclose(pn.pennation_minimum_fiber_length(P), [m.getMinimumFiberLength() for m in refs],
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(pn.parallelogram_height(P), [m.getParallelogramHeight() for m in refs],
                               rtol=0, atol=1e-15)
    for j, m in enumerate(refs):
        want_phi = [m.calcPennationAngle(float(x)) for x in l_fiber[:, j]]
        np.testing.assert_allclose(phi[:, j], want_phi, rtol=0, atol=1e-14)
        want_lf = [m.calcFiberLength(float(a), float(b)) for a, b in zip(l_mtu[:, j], l_tendon[:, j])]
        np.testing.assert_allclose(lf_mtu[:, j], want_lf, rtol=0, atol=1e-14)
        cphi = np.cos(phi[:, j])
        want_v = [m.calcFiberVelocity(float(c), float(v), 0.0) for c, v in zip(cphi, v_along[:, j])]
        np.testing.assert_allclose(v_f[:, j], want_v, rtol=0, atol=1e-14)
        want_at = [m.calcFiberLengthAlongTendon(float(x), float(c)) for x, c in zip(l_fiber[:, j], cphi)]
        np.testing.assert_allclose(at[:, j], want_at, rtol=0, atol=1e-14)
        want_dphi = [m.calcPennationAngularVelocity(math.tan(p), float(x), float(v))
                     for p, x, v in zip(phi[:, j], l_fiber[:, j], v_f[:, j])]
        np.testing.assert_allclose(dphi[:, j], want_dphi, rtol=0, atol=1e-12)
    # The clamp was exercised: some fibres sit at the maximum angle.
    assert np.any(np.isclose(phi[:, 3], pn.DEFAULT_MAXIMUM_PENNATION_ANGLE))


def test_identities_constant_height_and_projection():
    P = make()
    l_mtu = np.array([[0.31, 0.36, 0.32, 0.31], [0.28, 0.33, 0.27, 0.30]])
    lf = pn.fiber_length_from_mtu(l_mtu, TSL, P)
    phi = pn.pennation_angle(lf, P)
    assert (phi < pn.DEFAULT_MAXIMUM_PENNATION_ANGLE).all()  # away from the clamp
    np.testing.assert_allclose(lf * np.cos(phi) + TSL, l_mtu, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pn.tendon_length(l_mtu, lf, P), np.broadcast_to(TSL, l_mtu.shape), atol=1e-15)
    np.testing.assert_allclose(lf * np.sin(phi), np.broadcast_to(L_OPT * np.sin(ALPHA), lf.shape), atol=1e-15)
    # At optimal length the angle is the optimal one.
    np.testing.assert_allclose(pn.pennation_angle(L_OPT, P), ALPHA, atol=1e-15)
    # Along-tendon velocity and fibre velocity invert each other.
    v = np.array([0.3, -0.2, 0.1, -0.4])
    vf = pn.fiber_velocity_from_along_tendon(v, L_OPT, P)
    np.testing.assert_allclose(pn.fiber_velocity_along_tendon(L_OPT, vf, P), v, atol=1e-15)


@pytest.mark.opensim
def test_minimum_fiber_length_matches_opensim_muscles():
    P = make(classes=["Millard2012EquilibriumMuscle", "Millard2012EquilibriumMuscle",
                      "Thelen2003Muscle", "Thelen2003Muscle"],
             cps=[{"ActiveForceLengthCurve": {"min_norm_active_fiber_length": 0.5}}, {}, {}, {}])
    want = []
    for j in range(4):
        args = (f"m{j}", 1000.0, float(L_OPT[j]), float(TSL[j]), float(ALPHA[j]))
        if j < 2:
            m = osim.Millard2012EquilibriumMuscle(*args)
            if j == 0:
                m.upd_ActiveForceLengthCurve().set_min_norm_active_fiber_length(0.5)
        else:
            m = osim.Thelen2003Muscle(*args)
        m.finalizeFromProperties()
        want.append(m.getMinimumFiberLength())
    np.testing.assert_allclose(pn.minimum_fiber_length(P), want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pn.minimum_fiber_length(P, curves_for(P)), want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pn.clamp_fiber_length(np.zeros(4), P), want, atol=1e-15)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("l_opt", 0.0, r"muscle 'm1': optimal_fiber_length must be > 0 m, found 0"),
        ("l_opt", -0.1, r"muscle 'm1': optimal_fiber_length must be > 0 m, found -0.1"),
        ("alpha", math.pi / 2, r"muscle 'm1': pennation_angle_at_optimal must be in \[0, pi/2\)"),
        ("tsl", -0.01, r"muscle 'm1': tendon_slack_length must be >= 0 m, found -0.01"),
        ("fmax", 0.0, r"muscle 'm1': max_isometric_force must be > 0 N, found 0"),
        ("fmax", float("nan"), r"muscle 'm1': max_isometric_force must be > 0 N, found nan"),
    ],
)
def test_invalid_parameters_raise(field, value, match):
    vals = {"l_opt": L_OPT.copy(), "alpha": ALPHA.copy(), "tsl": TSL.copy(), "fmax": np.full(4, 1000.0)}
    vals[field][1] = value
    P = make(alpha=vals["alpha"], l_opt=vals["l_opt"], tsl=vals["tsl"], fmax=vals["fmax"])
    with pytest.raises(ModelError, match=match):
        pn.validate_muscle_parameters(P)
    with pytest.raises(ModelError, match=match):
        pn.pennation_angle(L_OPT, P)


def test_maximum_pennation_angle_from_curve_parameters():
    P = make(cps=[{"maximum_pennation_angle": 1.0}, {}, {}, {}])
    mx = pn.maximum_pennation_angle(P)
    assert mx[0] == 1.0 and mx[1] == pytest.approx(math.acos(0.1))
    # Shorter than h / sin(1.0): held at the maximum angle.
    assert pn.pennation_angle(np.array([0.02, 0.05, 0.2, 0.08]), P)[0] == 1.0
    bad = make(cps=[{"maximum_pennation_angle": 2.0}, {}, {}, {}], names=["a", "b", "c", "d"])
    with pytest.raises(ModelError, match=r"muscle 'a': maximum_pennation_angle must be in \[0, pi/2\]"):
        pn.validate_muscle_parameters(bad)


def test_fiber_length_and_its_projection_are_inverse_and_match_the_angle():
    """The one home of the fixed-width geometry: l = sqrt(h^2 + x^2), x = l cos(alpha) with
    sin(alpha) = h / l (closed form), and a fibre shorter than h projects to 0."""
    from bonemech.muscle.pennation import along_tendon_length, fiber_length_from_along_tendon

    h = np.array([0.0, 0.01, 0.03])
    x = np.array([0.1, 0.05, 0.02])
    lm = fiber_length_from_along_tendon(x, h)
    np.testing.assert_allclose(lm * np.cos(np.arcsin(h / lm)), x, rtol=1e-14)
    np.testing.assert_allclose(along_tendon_length(lm, h), x, rtol=1e-14)
    assert along_tendon_length(np.array([0.01]), np.array([0.02]))[0] == 0.0
