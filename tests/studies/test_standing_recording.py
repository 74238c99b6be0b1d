"""Standing recordings: file layouts, the synthetic protocol, 2D inverse kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import DataError
from bonemech.studies.recording import (PROTOCOL_TARGETS, SYNTHETIC_SUBJECTS, Recording, _pose_q, centre_of_mass,
                                        inverse_kinematics, marker_positions, protocol_phases, read_recording,
                                        segment_lengths, synthetic_recording, write_recording)
from bonemech.studies.standing_model import load_standing_model


@pytest.fixture(scope="module")
def sm():
    return load_standing_model()


@pytest.fixture(scope="module")
def clean():
    return synthetic_recording(2, noise=False, rate=50.0)


def test_bundled_recording_is_labelled_synthetic_and_follows_the_protocol():
    rec = read_recording()
    assert rec.synthetic and rec.meta["subject"] == "S1"
    assert rec.time[0] == 0.0 and rec.time[-1] == pytest.approx(40.0)
    ph = protocol_phases(rec.time)
    ankle = rec.markers["ankle"][:, 0]
    for name, tg in PROTOCOL_TARGETS.items():
        sel = ph == name
        # hip within 1 cm of Munih & Kralj's typical position, shoulder and GRV within 2 cm
        assert np.mean(rec.markers["hip"][sel, 0] - ankle[sel]) == pytest.approx(tg["hip"], abs=0.01)
        assert np.mean(rec.markers["shoulder"][sel, 0] - ankle[sel]) == pytest.approx(tg["shoulder"], abs=0.02)
        assert np.mean(rec.cop[sel] - ankle[sel]) == pytest.approx(tg["cop"], abs=0.02)
    # GRV ordering forward > normal > backward, body weight on the plate
    m = {n: rec.cop[ph == n].mean() for n in PROTOCOL_TARGETS}
    assert m["forward"] > m["normal"] > m["backward"]
    # the mean vertical force is the weight, to the force-plate noise (2 N rms over 4001 samples: 0.03 N)
    assert rec.grf[:, 1].mean() == pytest.approx(rec.body_mass() * 9.80665, abs=0.15)


def test_the_ground_reaction_is_consistent_with_the_motion(clean, sm):
    # quasi-static away from the transitions: weight on the plate, CoP near the centre of mass
    ph = protocol_phases(clean.time)
    steady = ph != "transition"
    sub_m = clean.meta["mass_kg"]
    assert clean.grf[steady, 1].mean() == pytest.approx(sub_m * 9.80665, rel=1e-3)
    assert clean.grf[:, 0].std() > 0  # sway and transitions need horizontal force


def test_csv_and_trc_mot_round_trips(clean, tmp_path):
    for name in ("rec.csv", "rec.trc"):
        p = write_recording(clean, tmp_path / name)
        back = read_recording(p)
        assert np.allclose(back.time, clean.time, atol=1e-3)
        for n in clean.markers:
            assert np.allclose(back.markers[n], clean.markers[n], atol=1e-5)
        assert np.allclose(back.grf, clean.grf, atol=0.01)
        assert np.allclose(back.cop, clean.cop, atol=1e-5)
        assert back.synthetic
    assert (tmp_path / "rec.mot").is_file()


def test_read_errors_name_the_problem(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("time,ankle_x,ankle_y\n0,0,0\n0.1,0,0\n")
    with pytest.raises(DataError, match="knee_x"):
        read_recording(p)
    with pytest.raises(DataError, match="not found"):
        read_recording(tmp_path / "none.csv")
    t = np.linspace(0, 1, 5)
    mk = {n: np.zeros((5, 2)) for n in ("ankle", "knee", "hip")}
    with pytest.raises(DataError, match="shoulder"):
        Recording(t, mk, np.ones((5, 2)), np.zeros(5))
    mk["shoulder"] = np.zeros((5, 2))
    g = np.ones((5, 2))
    g[3, 1] = -1
    with pytest.raises(DataError, match="vertical"):
        Recording(t, mk, g, np.zeros(5))


def test_inverse_kinematics_recovers_the_generating_posture(sm, clean):
    from bonemech.studies.standing_model import GENERIC_HEIGHT, scale_standing_model

    subj = SYNTHETIC_SUBJECTS[2]
    L = {k: v * subj["height"] / GENERIC_HEIGHT * subj["factors"][k] for k, v in sm.lengths.items()}
    sub = scale_standing_model(subj["mass"], L, base=sm)
    # lengths from markers are the model's
    seg = segment_lengths(clean)
    for k in ("shank", "thigh", "trunk"):
        assert seg[k] == pytest.approx(L[k], rel=2e-3)
    q = inverse_kinematics(sub, clean)
    mp = marker_positions(sub, q)
    for n in clean.markers:
        assert np.abs(mp[n] - clean.markers[n]).max() < 1e-6
    m = sub.model
    foot = sum(q[:, m.coordinate_index(c)] for c in ("pelvis_tilt", "hip_flexion_r", "knee_angle_r", "ankle_angle_r"))
    assert np.abs(foot).max() < 1e-12  # feet flat
    # a perturbed posture is recovered from its own markers
    q2 = _pose_q(sub, np.full(3, 0.05), np.array([-0.1, 0.0, 0.1]), np.array([-0.05, -0.2, -0.01]))
    mk = marker_positions(sub, q2)
    rec = Recording(np.arange(3.0), mk, np.tile([0.0, 700.0], (3, 1)), np.zeros(3))
    q3 = inverse_kinematics(sub, rec)
    assert np.abs(q3 - q2).max() < 1e-7
    assert centre_of_mass(sub, q3).shape == (3, 2)
