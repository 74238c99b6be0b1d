"""Architecture estimation (bonemech.studies.architecture) against hand calculations
from the equations of Wiseman, Charles & Hutchinson (2024, seed 003), the 0.5-1.5 l_o
tendon-slack rule, and the model variants it builds."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bonemech.errors import DataError, ModelError
from bonemech.io.osim import read_osim
from bonemech.models import bundled
from bonemech.studies.architecture import (
    architecture_report, architecture_variant, fibre_span, max_isometric_force, model_architecture_table,
    mtu_length_range, normalised_fibre_length, normalised_mass, pcsa, specialisation_ratio, tendon_slack_from_span,
)

# a soleus-like muscle of a 72.6 kg body, worked by hand:
# cos 25 deg = 0.906308; PCSA = 0.906308 * 0.3 / (1060 * 0.05) = 5.13004e-3 m^2; F_max = 1539.01 N
# 72.6^0.33 = exp(0.33 ln 72.6) = exp(0.33 * 4.284965) = exp(1.414038) = 4.112540; l* = 0.05 / 4.112540 = 0.0121580
M, LO, ALPHA, MB = 0.3, 0.05, np.radians(25.0), 72.6


def test_equations_by_hand():
    assert normalised_mass(M, MB) == pytest.approx(0.3 / 72.6)
    assert normalised_mass(M, MB, ALPHA, kind="static") == pytest.approx(0.3 * 0.906308 / 72.6, rel=1e-6)
    assert normalised_fibre_length(LO, MB) == pytest.approx(0.0121580, rel=1e-5)
    a = pcsa(M, LO, ALPHA)
    assert a == pytest.approx(5.13004e-3, rel=1e-5)
    assert pcsa(M, LO) == pytest.approx(0.3 / 53.0)  # dynamic-muscle Eq. 4 without alpha
    assert max_isometric_force(a) == pytest.approx(1539.01, rel=1e-5)
    assert specialisation_ratio(LO, a) == pytest.approx(0.05 / 5.13004e-3, rel=1e-5)


def test_bad_architecture_input():
    with pytest.raises(DataError, match="pennation: expected angles in"):
        pcsa(M, LO, 25.0)  # degrees passed as radians
    with pytest.raises(DataError, match="mass: expected finite positive"):
        normalised_mass(-1.0, MB)
    with pytest.raises(DataError, match="kind: expected 'static' or 'dynamic'"):
        normalised_mass(M, MB, kind="hill")


def test_span_rule_without_pennation():
    # excursion exactly l_o: the fibres span exactly 0.5 to 1.5 l_o
    Lmin, Lmax = 0.30, 0.30 + LO
    ls, fits = tendon_slack_from_span(Lmin, Lmax, LO)
    assert ls == pytest.approx((Lmin + Lmax) / 2 - LO)
    assert fits
    lo_n, hi_n = fibre_span(Lmin, Lmax, LO, ls)
    assert (lo_n, hi_n) == (pytest.approx(0.5), pytest.approx(1.5))
    # a longer excursion cannot fit
    _, fits = tendon_slack_from_span(0.30, 0.30 + 1.2 * LO, LO)
    assert not fits


def test_span_rule_with_pennation_centres_the_fibres():
    Lmin, Lmax = np.array([0.30, 0.25]), np.array([0.33, 0.29])
    ls, fits = tendon_slack_from_span(Lmin, Lmax, [LO, 0.06], [ALPHA, 0.1])
    lo_n, hi_n = fibre_span(Lmin, Lmax, np.array([LO, 0.06]), ls, np.array([ALPHA, 0.1]))
    np.testing.assert_allclose((lo_n + hi_n) / 2, 1.0, atol=1e-10)
    assert fits.all() and (lo_n >= 0.5).all() and (hi_n <= 1.5).all()


@pytest.fixture(scope="module")
def human():
    return read_osim(bundled("gait2392", "subject01_simbody_adjusted.osim"))


RIGHT_KNEE_ANKLE = ["knee_angle_r", "ankle_angle_r"]
SHANK = ["soleus_r", "med_gas_r", "tib_ant_r", "vas_lat_r"]


def test_variants(human):
    tab = pd.DataFrame({"muscle": SHANK, "mass": [0.28, 0.11, 0.08, 0.38],
                        "optimal_fiber_length": [0.044, 0.051, 0.068, 0.099], "pennation_deg": [28.3, 9.9, 9.6, 18.4]})
    q = np.array([c.default_value for c in human.coordinates])
    ranges = {"knee_angle_r": (-1.2, 0.0), "ankle_angle_r": (-0.5, 0.3)}
    dyn = architecture_variant(human, tab, "dynamic", coordinates=RIGHT_KNEE_ANKLE, ranges=ranges, pose=q)
    sta = architecture_variant(human, tab, "static")
    j = [human.muscle_index(m) for m in SHANK]
    pen = np.radians(tab["pennation_deg"].to_numpy())
    m, lo = tab["mass"].to_numpy(), tab["optimal_fiber_length"].to_numpy()
    np.testing.assert_allclose(dyn.model.muscle_parameters.max_isometric_force[j], m / (1060 * lo) * 300e3)
    np.testing.assert_allclose(sta.model.muscle_parameters.max_isometric_force[j],
                               np.cos(pen) * m / (1060 * lo) * 300e3)
    np.testing.assert_allclose(dyn.model.muscle_parameters.pennation_angle_at_optimal[j], pen)
    np.testing.assert_allclose(sta.model.muscle_parameters.pennation_angle_at_optimal[j], 0.0)
    np.testing.assert_allclose(sta.model.muscle_parameters.tendon_slack_length[j], 1.0)
    assert (dyn.bounds, sta.bounds) == ("equilibrium", "constant")
    np.testing.assert_allclose(sta.table["m_star"], m * np.cos(pen) / human.total_mass)
    # other muscles and the original model are untouched
    k = human.muscle_index("glut_max1_r")
    for v in (dyn, sta):
        assert v.model.muscle_parameters.max_isometric_force[k] == human.muscle_parameters.max_isometric_force[k]
    assert human.muscle_parameters.max_isometric_force[j[0]] != dyn.model.muscle_parameters.max_isometric_force[j[0]]
    # the span rule holds on the model: fibres (rigid tendon) within 0.5-1.5 l_o over a random sample of the ranges
    rng = np.random.default_rng(0)
    Q = np.tile(q, (400, 1))
    for c, (a, b) in ranges.items():
        Q[:, human.coordinate_index(c)] = rng.uniform(a, b, 400)
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.muscle.contraction import rigid_tendon_fiber_kinematics

    L = muscle_geometry(dyn.model, Q, moment_arms=False).length
    lm = rigid_tendon_fiber_kinematics(dyn.model.muscle_parameters, L)[0][:, j] / lo
    fits = dyn.table["span_fits"].to_numpy()
    assert fits.any()
    assert (lm[:, fits] >= 0.5 - 1e-6).all() and (lm[:, fits] <= 1.5 + 1e-6).all()
    np.testing.assert_allclose(lm.min(0)[fits], dyn.table["fibre_min"][fits], atol=0.02)


def test_table_errors(human):
    with pytest.raises(DataError, match="missing column"):
        architecture_variant(human, {"muscle": ["soleus_r"], "mass": [0.3]})
    with pytest.raises(ModelError, match="not in the model"):
        architecture_variant(human, {"muscle": ["SOL"], "mass": [0.3], "optimal_fiber_length": [0.04]})


def test_model_table_round_trip_and_report(human):
    # masses implied by the model at sigma = 300 kPa give back its F_max in a dynamic variant
    tab = model_architecture_table(human, SHANK)
    v = architecture_variant(human, tab, "dynamic", tendon_slack="model")
    j = [human.muscle_index(m) for m in SHANK]
    np.testing.assert_allclose(v.model.muscle_parameters.max_isometric_force[j],
                               human.muscle_parameters.max_isometric_force[j], rtol=1e-12)
    q = np.array([c.default_value for c in human.coordinates])
    rep = architecture_report(human, q, kind="static", muscles=SHANK)
    lo = human.muscle_parameters.optimal_fiber_length[j]
    np.testing.assert_allclose(rep["specialisation_ratio"], lo / (human.muscle_parameters.max_isometric_force[j] / 300e3))
    assert set(rep["region"]) <= {"steep_ascending", "shallow_ascending", "plateau", "descending"}


def test_mtu_length_range_brackets_the_pose(human):
    q = np.array([c.default_value for c in human.coordinates])
    Lmin, Lmax = mtu_length_range(human, q, RIGHT_KNEE_ANKLE, n=5)
    from bonemech.geometry.paths import muscle_geometry

    L0 = muscle_geometry(human, q[None], moment_arms=False).length[0]
    assert (Lmin <= L0 + 1e-12).all() and (Lmax >= L0 - 1e-12).all()
    s = human.muscle_index("soleus_r")
    assert Lmax[s] - Lmin[s] > 0.01
    g = human.muscle_index("glut_max1_r")  # crosses neither knee nor ankle
    assert Lmax[g] == pytest.approx(Lmin[g])
