"""Limb-collapse search (bonemech.studies.collapse).

- a two-muscle planar model (one pin joint, an agonist and an antagonist): the LP
  threshold equals the closed form k* = (r1 C1 + r2 C2 a_min) / (m g (c_x - p_x)) and
  the increments change feasibility exactly there;
- load scaling of seed 003: 1.6 BW of a 34.7 kg body is 544.5 N with g = 15.691 m/s^2;
- the human model (gait2392, mid-stance): for every bound mode the LP threshold lies
  between the last feasible and the first failing increment, the LP sensitivities
  predict the change of k* when a limiting muscle gets stronger;
- bad input gets clear errors; an interrupted run keeps its rows; the CLI.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bonemech.errors import BonemechError, DataError, ModelError
from bonemech.io.osim import read_osim
from bonemech.models import bundled
from bonemech.studies.collapse import collapse_search, collapse_setup, collapse_threshold_lp
from tests.geometry.test_paths import body_xml, model_xml, muscle_xml, pin_xml, point_xml

G = 9.80665
MASS, CX, PX = 3.0, 0.1, -0.02  # link mass, its centre of mass x, centre of pressure x
A1, B1 = np.array([0.05, 0.4, 0.0]), np.array([0.06, -0.2, 0.0])  # agonist: ground origin, link insertion
A2, B2 = np.array([-0.05, 0.4, 0.0]), np.array([-0.04, -0.2, 0.0])  # antagonist
F1, F2 = 800.0, 600.0


def _arm(a, b):
    u = (a - b) / np.linalg.norm(a - b)
    return float(np.cross(b, u)[2])  # moment arm about the pin (z through the origin), r = -dL/dq


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    text = model_xml(
        "planar", [body_xml("link", MASS, (CX, -0.3, 0.0))],
        [pin_xml("pin", "/ground", "/bodyset/link", "q")],
        [muscle_xml("agonist", [point_xml("o", "/ground", A1), point_xml("i", "/bodyset/link", B1)], fmax=F1,
                    lopt=0.5, lts=0.1),
         muscle_xml("antagonist", [point_xml("o", "/ground", A2), point_xml("i", "/bodyset/link", B2)], fmax=F2,
                    lopt=0.5, lts=0.1)],
    )
    p = tmp_path_factory.mktemp("planar") / "planar.osim"
    p.write_text(text)
    return read_osim(p)


def test_planar_moment_arms_have_opposite_signs():
    assert _arm(A1, B1) > 0 > _arm(A2, B2)


@pytest.mark.parametrize("bounds", ["constant", "rigid_flv"])
def test_planar_threshold_equals_closed_form(planar, bounds):
    s = collapse_setup(planar, {"q": 0.0}, stance_foot="link", cop=[PX, 0.0, 0.0], bounds=bounds)
    r1, r2 = _arm(A1, B1), _arm(A2, B2)
    np.testing.assert_allclose(s.moment_arms[:, 0], [r1, r2], rtol=1e-10)
    np.testing.assert_allclose(s.tau_1, [MASS * G * (CX - PX)], rtol=1e-10)
    amin = planar.muscle_parameters.minimum_activation
    cap = s.capacity if bounds == "rigid_flv" else np.array([F1, F2])
    if bounds == "constant":
        np.testing.assert_allclose(s.capacity, [F1, F2])
    k_closed = (r1 * cap[0] + r2 * cap[1] * amin[1]) / (MASS * G * (CX - PX))
    lp = collapse_threshold_lp(s)
    assert lp.factor == pytest.approx(k_closed, rel=1e-9)
    assert lp.limiting == ("agonist",)
    # the increments agree: feasible up to k*, infeasible beyond
    step = k_closed / 7.5
    res = collapse_search(None, None, setup=s, start=step, step=step, max_factor=20 * step, progress=False)
    assert res.largest_sustained == pytest.approx(7 * step)
    assert res.first_failure == pytest.approx(8 * step)
    assert res.rows[-1]["status"] == "infeasible"


def test_load_scaling_of_the_paper(tmp_path):
    # seed 003: 1.6 BW of the 34.7 kg australopith is about 544 N and g = 15.691 m/s^2
    text = model_xml("lucy", [body_xml("link", 34.7, (0.0, -0.3, 0.0))], [pin_xml("pin", "/ground", "/bodyset/link", "q")],
                     [muscle_xml("m", [point_xml("o", "/ground", A1), point_xml("i", "/bodyset/link", B1)])])
    p = tmp_path / "lucy.osim"
    p.write_text(text)
    m = read_osim(p)
    res = collapse_search(m, {"q": 0.0}, stance_foot="link", cop=[0, 0, 0], start=1.6, step=0.2, max_factor=1.6,
                          progress=False)
    row = res.rows[0]
    assert row["force_N"] == pytest.approx(1.6 * 34.7 * G, rel=1e-12) and row["force_N"] == pytest.approx(544.2, abs=0.5)
    assert row["gravity"] == pytest.approx(15.691, abs=5e-4)


# ------------------------------------------------------------------ the human model
@pytest.fixture(scope="module")
def human():
    return read_osim(bundled("gait2392", "subject01_simbody_adjusted.osim"))


ACTS = bundled("gait2392", "gait2392_SO_weak_Residual_Actuators.xml")


@pytest.fixture(scope="module")
def human_runs(human):
    return {b: collapse_search(human, "midstance", bounds=b, actuators=ACTS, progress=False)
            for b in ("constant", "rigid_flv", "equilibrium")}


@pytest.mark.parametrize("bounds", ["constant", "rigid_flv", "equilibrium"])
def test_human_lp_threshold_between_increments(human_runs, bounds):
    r = human_runs[bounds]
    assert np.isfinite(r.largest_sustained) and np.isfinite(r.first_failure)
    assert r.first_failure == pytest.approx(r.largest_sustained + 0.2)
    assert r.largest_sustained <= r.lp.factor < r.first_failure
    assert r.feasible[:-1].all() and not r.feasible[-1]
    # the LP solution satisfies the equilibrium at k* within the bounds
    s = r.setup
    a, e = r.lp.activations, r.lp.controls
    lhs = s.moment_arms.T @ (s.passive + a * s.capacity) + s.S.T @ (e * s.optimal_force)
    np.testing.assert_allclose(lhs, r.lp.factor * s.tau_1, atol=1e-6 * np.abs(s.tau_1).max() * r.lp.factor)
    assert (a >= s.min_activation - 1e-9).all() and (a <= 1 + 1e-9).all()
    assert r.lp.limiting and r.lp.limiting_groups


def test_human_limiting_muscles_and_sensitivity(human, human_runs):
    r = human_runs["rigid_flv"]
    s = r.setup
    lim = r.lp.limiting[0]
    j = s.muscle_names.index(lim)
    assert r.lp.activations[j] == pytest.approx(1.0)  # a limiting muscle is saturated at k*
    # dk*/dF_max from the duals predicts a 1 % stronger limiting muscle
    import dataclasses

    mp = human.muscle_parameters
    F = np.array(mp.max_isometric_force, float)
    dF = 0.01 * F[j]
    F[j] += dF
    stronger = dataclasses.replace(human, muscle_parameters=dataclasses.replace(mp, max_isometric_force=F))
    k2 = collapse_threshold_lp(stronger, "midstance", bounds="rigid_flv", actuators=ACTS).factor
    assert k2 > r.lp.factor
    assert k2 - r.lp.factor == pytest.approx(r.lp.sensitivity[0] * dF, rel=0.05)
    # a muscle that crosses no unlocked coordinate never limits
    assert not any(m.endswith("_l") for m in r.lp.limiting)


def test_human_rows_and_files(human, tmp_path):
    res = collapse_search(human, "midstance", bounds="rigid_flv", actuators=ACTS, out=tmp_path, progress=False,
                          max_factor=1.0)
    df = pd.read_csv(tmp_path / "collapse.csv")
    assert list(df["factor"]) == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    for col in ("force_N", "feasible", "cost", "max_activation", "top_activations", "saturated", "residual/MX",
                "hicks_ratio", "activation/soleus_r"):
        assert col in df.columns
    assert (tmp_path / "collapse.json").exists() and (tmp_path / "collapse_heatmap.png").exists()
    # pelvis residual moments grow linearly with the load (the pose's own imbalance)
    mx = df["residual/MX"].to_numpy()
    np.testing.assert_allclose(mx / df["factor"].to_numpy(), mx[0] / 0.2, rtol=1e-3)


def test_hicks_tolerance_fails_an_unbalanced_pose(human):
    # the walking frame is not statically balanced: its pelvis residuals exceed Hicks' 1 % rule
    res = collapse_search(human, "midstance", actuators=ACTS, residual_tolerance="hicks", progress=False)
    assert not res.rows[0]["feasible"] and len(res.rows) == 1
    assert res.lp.factor == pytest.approx(0.0, abs=1e-9)


# ------------------------------------------------------------------- bad input
def test_pose_file_without_named_coordinates(human, tmp_path):
    from bonemech.io.storage import write_storage

    p = write_storage(tmp_path / "pose.sto", [0.0], ["hip_flexion_r", "knee_angle_r"], [[10.0, -5.0]], in_degrees=True)
    with pytest.raises(DataError, match=r"no column for the unlocked coordinate\(s\) ankle_angle_r"):
        collapse_setup(human, p, unlocked=["hip_flexion_r", "knee_angle_r", "ankle_angle_r"])
    s = collapse_setup(human, p, unlocked=["hip_flexion_r", "knee_angle_r"])  # the named ones suffice
    assert s.coordinate_names == ("hip_flexion_r", "knee_angle_r")
    assert s.q[human.coordinate_index("hip_flexion_r")] == pytest.approx(np.radians(10.0))


def test_multi_row_pose_needs_a_time(human):
    walk = bundled("gait2392", "subject01_walk1_RRA_Kinematics_q.sto")
    with pytest.raises(DataError, match="say which time"):
        collapse_setup(human, walk)
    s = collapse_setup(human, f"{walk}@0.989")
    ref = collapse_setup(human, "midstance")
    np.testing.assert_allclose(s.q, ref.q, atol=1e-9)


def test_missing_stance_body(human):
    with pytest.raises(ModelError, match="stance foot 'foot_r'.*no such body"):
        collapse_setup(human, "midstance", stance_foot="foot_r")
    with pytest.raises(ModelError, match="foot body 'digits'"):
        collapse_setup(human, "midstance", foot_bodies=["calcn_r", "digits"])


@pytest.mark.parametrize("step", [0.0, -0.2])
def test_bad_step(human, step):
    with pytest.raises(DataError, match="step: expected a positive number"):
        collapse_search(human, "midstance", step=step, progress=False)


def test_bad_pose_and_bounds(human):
    with pytest.raises(DataError, match="no such file and no named pose"):
        collapse_setup(human, "nowhere.sto")
    with pytest.raises(DataError, match="bounds: expected constant, rigid_flv or equilibrium"):
        collapse_setup(human, "midstance", bounds="reachable")


# ---------------------------------------------------------------- interruption
def test_interrupted_run_keeps_rows(human, tmp_path):
    seen = []

    def cb(row):
        seen.append(row["factor"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    res = collapse_search(human, "midstance", callback=cb, out=tmp_path, progress=False)
    assert res.interrupted and len(res.rows) == 2 and res.lp is None
    assert res.largest_sustained == pytest.approx(0.4)
    df = pd.read_csv(tmp_path / "collapse.csv")
    assert list(df["factor"]) == pytest.approx([0.2, 0.4])
    assert (tmp_path / "collapse.json").exists()


# ------------------------------------------------------------------------- CLI
def test_cli_collapse(tmp_path, capsys):
    from bonemech.cli import main

    model = str(bundled("gait2392", "subject01_simbody_adjusted.osim"))
    rc = main(["collapse", model, "--pose", "midstance", "--bounds", "constant", "--actuators", str(ACTS),
               "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "LP threshold" in out and "ankle plantarflexors" in out
    assert (tmp_path / "out" / "collapse.csv").exists()
    rc = main(["collapse", model, "--pose", "midstance", "--stance-foot", "nope"])
    assert rc == 2 and "stance foot 'nope'" in capsys.readouterr().err
    rc = main(["collapse", model, "--pose", "midstance", "--step", "0"])
    assert rc == 2 and "step: expected a positive number" in capsys.readouterr().err


def test_root_needs_residual_actuators(human):
    # without actuators the default keeps the pelvis locked ...
    s = collapse_setup(human, "midstance")
    assert "pelvis_tilt" not in s.coordinate_names and "ankle_angle_r" in s.coordinate_names
    # ... and the muscles' answer is the same as with the pelvis free and its residuals
    with_res = collapse_setup(human, "midstance", actuators=ACTS)
    assert collapse_threshold_lp(s).factor == pytest.approx(collapse_threshold_lp(with_res).factor, rel=1e-7)
    # naming a coordinate no muscle or actuator acts on is an error that says what to do
    with pytest.raises(DataError, match="no muscle and no actuator acts on pelvis_tilt.*add residual actuators"):
        collapse_setup(human, "midstance", unlocked=["pelvis_tilt", "ankle_angle_r"])
