"""The joint-type registry (bonemech.model.joints): its contract, and that the importer uses it."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import ModelError
from bonemech.io.osim import read_osim
from bonemech.model import joints
from bonemech.model.joints import JOINT_TYPES, JointType, joint_type
from tests.geometry import test_paths as tiny


def _model(tmp_path, kind, coords):
    text = tiny.model_xml(
        "joints", [tiny.body_xml("rock", 4.0, (0.01, 0.02, 0.0))],
        [tiny.joint_xml(kind, "j", "/ground", "/bodyset/rock", [tiny.coordinate_xml(n, (-1, 1)) for n in coords])],
        [tiny.muscle_xml("m", [tiny.point_xml("o", "/ground", (0.3, 0.5, 0.1)),
                               tiny.point_xml("i", "/bodyset/rock", (0.02, -0.1, 0.0))])])
    return tiny.write_model(tmp_path, kind, text)


def test_every_entry_keeps_the_contract():
    assert len(JOINT_TYPES) >= 11
    for name, jt in JOINT_TYPES.items():
        assert isinstance(jt, JointType) and jt.name == name and name.endswith("Joint")
        assert callable(jt.build) and jt.n_coordinates >= -1
    # only a CustomJoint's SpatialTransform scales its translation functions (OpenSim SpatialTransform::scale)
    assert [n for n, jt in JOINT_TYPES.items() if jt.scales_translation_functions] == ["CustomJoint"]


def test_an_unknown_type_is_refused_naming_it():
    with pytest.raises(ModelError, match=r"<x>: unsupported joint type 'ScrewJoint'; supported: BallJoint, CustomJoint"):
        joint_type("ScrewJoint", "<x>")


def test_a_wrong_number_of_coordinates_is_refused(tmp_path):
    with pytest.raises(ModelError, match=r"a PinJoint needs 1 coordinates, found 2"):
        read_osim(_model(tmp_path, "PinJoint", ("a", "b")))


def test_a_new_type_is_one_entry(tmp_path, monkeypatch):
    """Registering a type (here a pin about x, as a test of the contract) is all the importer needs."""
    monkeypatch.setitem(JOINT_TYPES, "XPinJoint",
                        JointType("XPinJoint", 1, joints._axis_chain(("rotation", np.eye(3)[0]))))
    m = read_osim(_model(tmp_path, "XPinJoint", ("rx",)))
    (ax,) = m.joints[0].axes
    assert m.joints[0].kind == "XPinJoint" and ax.kind == "rotation" and ax.coordinate == 0
    np.testing.assert_array_equal(ax.axis, [1.0, 0.0, 0.0])
    assert m.coordinates[0].is_rotational
