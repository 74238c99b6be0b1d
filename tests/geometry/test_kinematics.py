"""Forward kinematics: closed-form poses of small joints, twists against finite
differences of the poses, shapes and input errors.

(Poses against OpenSim on the gait models are in test_paths_opensim.py.)
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bonemech.errors import DataError
from bonemech.geometry.kinematics import forward_kinematics
from bonemech.io.osim import read_osim
from tests.geometry import test_paths as tiny


def _intrinsic_xyz(o):
    """OpenSim's frame orientation: body-fixed (intrinsic) X-Y-Z rotations."""
    return Rotation.from_euler("XYZ", o).as_matrix()


def _rz(a):
    return Rotation.from_euler("z", a).as_matrix()


@pytest.fixture(scope="module")
def gait2392(gait2392_dir):
    return read_osim(gait2392_dir / "subject01_simbody_adjusted.osim")


@pytest.fixture(scope="module")
def offset_pin(tmp_path_factory):
    """A pin between two offset frames with translations and orientations on both sides."""
    text = tiny.model_xml(
        "offset_pin",
        [tiny.body_xml("link")],
        [tiny.pin_xml("pin", "/ground", "/bodyset/link", "q", parent_t=(0.1, 0.9, -0.2), parent_o=(0.3, -0.4, 0.5),
                      child_t=(0.02, 0.25, -0.01), child_o=(-0.2, 0.1, 0.7))],
    )
    return read_osim(tiny.write_model(tmp_path_factory.mktemp("kin"), "offset_pin", text))


def test_pin_between_offset_frames_has_the_closed_form_pose(offset_pin):
    q = np.linspace(-2.5, 2.5, 11)
    kin = forward_kinematics(offset_pin, q[:, None])
    RF, pF = _intrinsic_xyz([0.3, -0.4, 0.5]), np.array([0.1, 0.9, -0.2])
    RM, pM = _intrinsic_xyz([-0.2, 0.1, 0.7]), np.array([0.02, 0.25, -0.01])
    for i, a in enumerate(q):
        # X_G_body = X_G_F * Rz(q) * inverse(X_body_M)
        R = RF @ _rz(a) @ RM.T
        p = pF - R @ pM
        np.testing.assert_allclose(kin.R[i, 1], R, atol=1e-14)
        np.testing.assert_allclose(kin.p[i, 1], p, atol=1e-14)
    np.testing.assert_array_equal(kin.R[:, 0], np.broadcast_to(np.eye(3), (11, 3, 3)))
    np.testing.assert_array_equal(kin.p[:, 0], 0.0)


def test_pin_twist_is_the_joint_axis_through_the_joint_centre(offset_pin):
    q = np.array([[0.4], [-1.1]])
    kin = forward_kinematics(offset_pin, q)
    RF, pF = _intrinsic_xyz([0.3, -0.4, 0.5]), np.array([0.1, 0.9, -0.2])
    axis = RF[:, 2]
    for f in range(2):
        np.testing.assert_allclose(kin.omega[f, 0], axis, atol=1e-14)
        # velocity of the body point at the ground origin: -axis x joint centre
        np.testing.assert_allclose(kin.vel[f, 0], -np.cross(axis, pF), atol=1e-14)


def _frames(model, n, seed):
    rng = np.random.default_rng(seed)
    lo = np.array([max(c.range[0], -1.5) for c in model.coordinates])
    hi = np.array([min(c.range[1], 1.5) for c in model.coordinates])
    return lo + (hi - lo) * rng.uniform(size=(n, model.n_coordinates))


def test_twists_equal_finite_differences_of_poses_on_gait2392(gait2392):
    """For every coordinate k and every body b it moves: dR/dq_k = [omega_k]x R and
    dp/dq_k = vel_k + omega_k x p (the body-origin velocity); bodies it does not move stay."""
    m = gait2392
    q = _frames(m, 4, 0)
    kin = forward_kinematics(m, q)
    A = m.coordinate_affects_body
    h = 1e-6
    for k in range(m.n_coordinates):
        dq = np.zeros(m.n_coordinates)
        dq[k] = h
        kp, km = forward_kinematics(m, q + dq, twists=False), forward_kinematics(m, q - dq, twists=False)
        dR = (kp.R - km.R) / (2 * h)
        dp = (kp.p - km.p) / (2 * h)
        for b in range(m.n_bodies):
            if A[k, b]:
                W = dR[:, b] @ np.transpose(kin.R[:, b], (0, 2, 1))
                w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
                np.testing.assert_allclose(w, kin.omega[:, k], atol=1e-7, err_msg=f"{m.coordinate_names[k]} / {m.body_names[b]}")
                np.testing.assert_allclose(dp[:, b], kin.vel[:, k] + np.cross(kin.omega[:, k], kin.p[:, b]), atol=1e-7,
                                           err_msg=f"{m.coordinate_names[k]} / {m.body_names[b]}")
            else:
                np.testing.assert_array_equal(dR[:, b], 0.0)
                np.testing.assert_array_equal(dp[:, b], 0.0)


def test_rotations_are_proper_and_shapes_are_time_first(gait2392):
    m = gait2392
    q = _frames(m, 6, 1)
    kin = forward_kinematics(m, q)
    F, B, C = 6, m.n_bodies, m.n_coordinates
    assert kin.R.shape == (F, B, 3, 3) and kin.p.shape == (F, B, 3)
    assert kin.omega.shape == (F, C, 3) and kin.vel.shape == (F, C, 3)
    RtR = np.einsum("fbji,fbjk->fbik", kin.R, kin.R)
    np.testing.assert_allclose(RtR, np.broadcast_to(np.eye(3), RtR.shape), atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(kin.R), 1.0, atol=1e-13)
    one = forward_kinematics(m, q[2])  # 1-D q: one frame
    np.testing.assert_allclose(one.R[0], kin.R[2], atol=1e-15)
    np.testing.assert_allclose(one.p[0], kin.p[2], atol=1e-15)


def test_coordinate_affects_body_follows_the_tree(gait2392):
    m = gait2392
    A = m.coordinate_affects_body
    k = m.coordinate_index("knee_angle_r")
    moved = {m.body_names[b] for b in range(m.n_bodies) if A[k, b]}
    assert moved == {"tibia_r", "talus_r", "calcn_r", "toes_r"}
    k = m.coordinate_index("pelvis_tx")
    assert A[k, 1:].all() and not A[k, 0]


def test_model_is_not_changed_by_kinematics(gait2392):
    m = gait2392
    before = [(j.parent_R.copy(), j.parent_p.copy()) for j in m.joints]
    forward_kinematics(m, _frames(m, 3, 2))
    for (R, p), j in zip(before, m.joints):
        np.testing.assert_array_equal(R, j.parent_R)
        np.testing.assert_array_equal(p, j.parent_p)


def test_bad_coordinates_raise_data_error(gait2392):
    m = gait2392
    with pytest.raises(DataError, match=r"expected shape \(n_frames, 23\).*found \(4, 22\)"):
        forward_kinematics(m, np.zeros((4, 22)))
    q = np.zeros((3, 23))
    q[1, 5] = np.inf
    with pytest.raises(DataError, match="non-finite value at frame 1, coordinate 'pelvis_tz'"):
        forward_kinematics(m, q)
