"""The standing pipeline on the bundled (synthetic) recording: the study's findings
(Munih & Kralj 1996), equilibrium, the bending linear form and the command line."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.bones.section_loads import COMPONENTS, section_loads
from bonemech.cli import main
from bonemech.errors import DataError
from bonemech.studies.standing import ground_reaction_loads, standing_analysis

POSTURES = ("normal", "forward", "backward")


@pytest.fixture(scope="module")
def bending():
    return standing_analysis(criterion="bending")


@pytest.fixture(scope="module")
def activation():
    return standing_analysis(criterion="activation:p=2")


def _zone(r, bone, lo, hi, phase):
    s = r.stations
    sel = (s >= lo - 1e-9) & (s <= hi + 1e-9)
    return np.abs(r.bending[r.frames(phase)][:, bone][:, sel]).mean()


def test_equilibrium_holds_at_every_frame(bending, activation):
    for r in (bending, activation):
        assert r.n_frames == 801 and (r.status == "optimal").all()
        assert np.abs(r.residual).max() < 1e-6 * max(1.0, np.abs(r.tau).max())
        assert (r.force >= r.force_min - 1e-6).all() and (r.force <= r.force_max + 1e-6).all()


def test_femur_profile_is_u_shaped_in_normal_standing(bending):
    # larger near both ends than at mid-shaft (the joint centres themselves carry only the ligament moment)
    mid = _zone(bending, 0, 0.35, 0.65, "normal")
    prox = _zone(bending, 0, 0.05, 0.30, "normal")
    dist = _zone(bending, 0, 0.70, 0.95, "normal")
    assert prox > mid and dist > mid, (prox, mid, dist)


def test_minimum_bending_beats_minimum_activation_in_every_posture(bending, activation):
    for ph in POSTURES:
        pb, pa = bending.peak_bending(ph), activation.peak_bending(ph)
        for bone in ("femur", "tibia"):
            assert pb[bone] < pa[bone], (ph, bone, pb[bone], pa[bone])
        # and the criterion it minimises is lower on every frame
        sel = bending.frames(ph)
        jb = (bending.bending[sel] ** 2).sum(axis=(1, 2))
        ja = (activation.bending[sel] ** 2).sum(axis=(1, 2))
        assert (jb <= ja + 1e-6).all()


def test_synergy_several_muscles_modulated_together_at_each_joint(bending):
    r = bending
    mean = {ph: r.force[r.frames(ph)].mean(axis=0) for ph in POSTURES}
    change = mean["forward"] - mean["normal"]  # leaning forward against normal standing
    for i, joint in enumerate(("hip", "knee", "ankle")):
        crosses = np.abs(r.moment_arms[:, :, i]).max(axis=0) > 0.005
        up = np.flatnonzero(crosses & (change > 25.0))
        # co-activation: two or more muscles at the joint raise their force together
        assert up.size >= 2, (joint, [r.muscles[j] for j in up])
        # and their forces rise and fall together over the protocol
        c = np.corrcoef(r.force[:, up].T)
        assert c[np.triu_indices(up.size, 1)].max() > 0.5, joint


def test_force_bounds_change_with_posture(bending):
    r = bending
    fwd = r.force_max[r.frames("forward")].mean(axis=0)
    bwd = r.force_max[r.frames("backward")].mean(axis=0)
    rel = np.abs(fwd - bwd) / np.maximum(fwd, bwd)
    assert (rel > 0.05).sum() >= 5, dict(zip(r.muscles, np.round(rel, 3)))
    # the modulation follows the musculotendon length (Munih & Kralj's explanation): leaning forward
    # dorsiflexes the ankle, stretching soleus towards its optimum and shortening tibialis anterior
    nrm = r.force_max[r.frames("normal")].mean(axis=0)
    sol, ta = r.muscle("soleus_med"), r.muscle("tib_ant")
    assert fwd[sol] > nrm[sol] > bwd[sol] and fwd[ta] < nrm[ta] < bwd[ta]
    assert (r.force_min < 0.1 * r.force_max).all()  # F_Tmin small (u = 0)


def test_bending_is_the_section_load_of_the_solved_forces(bending):
    # M_n = M~_mn F_T + M_g against the section loads computed from the forces
    from bonemech.studies.recording import read_recording
    from bonemech.studies.standing_model import load_standing_model, scale_standing_model
    from bonemech.studies.recording import segment_lengths

    r = bending
    rec = read_recording()
    sm = scale_standing_model(r.body_mass, segment_lengths(rec), base=load_standing_model())
    k = np.array([40, 300, 500])
    frames = rec.resample(0.05)
    sub = type(frames)(frames.time[k], {n: v[k] for n, v in frames.markers.items()}, frames.grf[k], frames.cop[k])
    el = ground_reaction_loads(sm, sub, r.q[k])
    Fm = np.zeros((k.size, sm.model.n_muscles))
    Fm[:, sm.muscles("r")] = r.force[k]
    z = np.zeros_like(r.q[k])
    sl = section_loads(sm.model, r.q[k], z, z, sub.time, Fm, sm.bones("r"), stations=r.stations, external_loads=el)
    assert np.allclose(sl.loads[..., COMPONENTS.index("bending_y")], r.bending[k], atol=1e-8)


def test_excitations_from_inverse_activation(bending):
    r = bending
    assert r.excitation.shape == r.force.shape
    assert (r.excitation >= 0).all() and (r.excitation <= 1).all()
    # standing with 20/200 ms: the excitation follows the force (Munih & Kralj)
    j = int(np.argmax(r.force.max(axis=0)))
    assert np.corrcoef(r.excitation[:, j], r.force[:, j])[0, 1] > 0.8


def test_bad_arguments_raise_clear_errors(tmp_path):
    with pytest.raises(DataError, match="criterion"):
        standing_analysis(criterion="fatigue")
    with pytest.raises(DataError, match="dynamics"):
        standing_analysis(dynamics="quasi")
    with pytest.raises(DataError, match="not found"):
        standing_analysis(tmp_path / "missing.csv")


def test_cli_standing_runs_the_bundled_recording(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["standing", "--criterion", "activation:p=2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SYNTHETIC" in text and "femur" in text and "801/801" in text
    from bonemech.io.storage import read_storage

    st = read_storage(out / "standing_forces.sto")
    assert st.n_frames == 801 and st.has("soleus_med_r_max")
    assert (out / "standing_bending_femur.sto").is_file() and (out / "standing_summary.csv").is_file()
    assert main(["standing", str(tmp_path / "nope.csv")]) == 2
    assert "not found" in capsys.readouterr().err
