"""OpenSim joint types: one registry from the XML element name to how the joint is compiled.

Every joint of a model is a :class:`~bonemech.model.model.Joint` with either a chain of
one-coordinate transform axes (rotations, then translations, as a CustomJoint's
``SpatialTransform``) or a mobilizer of :mod:`bonemech.model.mobilizers` for motions that
are no such chain. :data:`JOINT_TYPES` says, per OpenSim joint type, how its XML element
becomes one; the importer (:mod:`bonemech.io.osim`) refuses any type it does not list,
naming the type and the supported ones (:func:`joint_type`), and the model transforms
(:mod:`bonemech.model.scaling`) ask it how a type scales.

Contract of an entry (:class:`JointType`):

``name``
    The OpenSim class (XML element) name.
``n_coordinates``
    The number of coordinates the type needs (-1: any); a joint with another number is
    refused at import.
``build(node, coordinate_nodes, coordinate_indices, xml) -> (axes, motion, mobilizer)``
    ``node`` is the joint's XML element (:class:`bonemech.io.xml.Node`), its coordinates'
    elements and the indices the model gives them; ``xml`` reads values the importer's way
    (``xml.floats(parent, tag, n, default=None)``, ``xml.float(parent, tag, default=None)``,
    ``xml.function(node)``, each raising :class:`~bonemech.errors.ModelError` naming the file,
    line and element). It returns the transform axes (a list of
    :class:`~bonemech.model.model.TransformAxis`), a dict coordinate index -> ``ROTATIONAL`` /
    ``TRANSLATIONAL``, and None or a mobilizer (then ``axes`` is empty). Bad input raises
    ``ModelError`` naming the element.
``scales_translation_functions``
    Whether scaling a model scales the functions of its translation axes by the parent
    body's scale factor (OpenSim ``SpatialTransform::scale``: CustomJoint only).

To support another OpenSim joint type, add one entry to :data:`JOINT_TYPES` here (and, for a
motion that is not a chain of one-coordinate axes, a mobilizer class in
:mod:`bonemech.model.mobilizers`); nothing else changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from bonemech.errors import ModelError
from bonemech.model.model import ROTATIONAL, TRANSLATIONAL, TransformAxis

__all__ = ["JointType", "JOINT_TYPES", "joint_type", "build_joint_axes"]


@dataclass(frozen=True)
class JointType:
    """One OpenSim joint type; the contract is in the module docstring."""

    name: str
    n_coordinates: int
    build: Callable
    scales_translation_functions: bool = False


def _ident():
    from bonemech.model.functions import LinearFunction

    return LinearFunction(1.0, 0.0)


def _axis_chain(*spec):
    """A builder for fixed axis chains: spec items ("rotation"|"translation", axis (3,))."""

    def build(node, cnodes, cidx, xml):
        axes, motion = [], {}
        for (kind, axis), k in zip(spec, cidx):
            axes.append(TransformAxis(kind, np.asarray(axis, dtype=float), k, _ident()))
            motion[k] = ROTATIONAL if kind == "rotation" else TRANSLATIONAL
        return axes, motion, None

    return build


def _mobilizer_joint(make, kinds):
    """A builder for joints moved by a mobilizer: ``make(joint_node, xml)`` -> mobilizer."""

    def build(node, cnodes, cidx, xml):
        return [], {k: m for k, m in zip(cidx, kinds)}, make(node, xml)

    return build


def _positive3(j, tag: str, xml) -> tuple[float, float, float]:
    v = xml.floats(j, tag, 3)
    if not (v > 0).all():
        raise ModelError(f"{j.find(tag).describe()}: the radii must be positive, found {j.find(tag).text!r}")
    return tuple(float(x) for x in v)


def _ellipsoid(j, xml):
    from bonemech.model.mobilizers import EllipsoidMobilizer

    return EllipsoidMobilizer(_positive3(j, "radii_x_y_z", xml))


def _scapulothoracic(j, xml):
    from bonemech.model.mobilizers import ScapulothoracicMobilizer

    o = xml.floats(j, "scapula_winging_axis_origin", 2, [0.0, 0.0])
    return ScapulothoracicMobilizer(
        _positive3(j, "thoracic_ellipsoid_radii_x_y_z", xml), (float(o[0]), float(o[1])),
        xml.float(j, "scapula_winging_axis_direction", 0.0))


def _ball(j, xml):
    from bonemech.model.mobilizers import BallMobilizer

    return BallMobilizer()


def _free(j, xml):
    from bonemech.model.mobilizers import FreeMobilizer

    return FreeMobilizer()


def _custom_joint(j, cnodes, cidx, xml):
    """CustomJoint: its SpatialTransform's six TransformAxis, each a function of one
    coordinate (or constant); axes that never move are dropped."""
    from bonemech.model.functions import Constant

    ident = _ident()
    motion: dict[int, str] = {}
    st = j.find("SpatialTransform")
    if st is None:
        raise ModelError(f"{j.describe()}: missing <SpatialTransform>")
    axes = []
    names = {c.name: k for c, k in zip(cnodes, cidx)}
    for ta in st.children:
        if ta.tag != "TransformAxis":
            raise ModelError(f"{ta.describe()}: unsupported element in <SpatialTransform>")
        nm = ta.name
        if nm not in ("rotation1", "rotation2", "rotation3", "translation1", "translation2", "translation3"):
            raise ModelError(f"{ta.describe()}: unexpected TransformAxis name {nm!r}")
        axis = xml.floats(ta, "axis", 3)
        cn = (ta.findtext("coordinates") or "").split()
        if len(cn) > 1:
            raise ModelError(
                f"{ta.describe()}: a TransformAxis driven by several coordinates ({', '.join(cn)}) is not supported"
            )
        fnodes = [c for c in ta.children if c.tag not in ("coordinates", "axis")]
        if len(cn) == 1:
            if cn[0] not in names:
                raise ModelError(
                    f"{ta.describe()}: coordinate {cn[0]!r} is not a coordinate of joint {j.name!r}"
                )
            k = names[cn[0]]
            f = xml.function(fnodes[0]) if fnodes else ident
        else:
            k = -1
            f = xml.function(fnodes[0]) if fnodes else Constant(0.0)
        is_rot = nm.startswith("rotation")
        if k < 0 and getattr(f, "is_constant", False) and float(np.asarray(f(0.0))) == 0.0:
            continue  # an axis that never moves: contributes nothing
        nrm = np.linalg.norm(axis)
        if nrm < 1e-12:
            raise ModelError(f"{ta.describe()}: axis is zero but the axis moves")
        if k >= 0:
            if is_rot:
                motion[k] = ROTATIONAL
            else:
                motion.setdefault(k, TRANSLATIONAL)
        axes.append((0 if is_rot else 1, nm, TransformAxis("rotation" if is_rot else "translation", axis / nrm, k, f,
                                                           int(nm[-1]) - 1 if is_rot else -1)))
    axes.sort(key=lambda t: (t[0], t[1]))
    for c, k in zip(cnodes, cidx):
        motion.setdefault(k, ROTATIONAL)
    return [a for _, _, a in axes], motion, None


_EX, _EY, _EZ = np.eye(3)
_R, _T = ROTATIONAL, TRANSLATIONAL

_TYPES = (
    JointType("CustomJoint", -1, _custom_joint, scales_translation_functions=True),
    JointType("WeldJoint", 0, _axis_chain()),
    JointType("PinJoint", 1, _axis_chain(("rotation", _EZ))),
    JointType("SliderJoint", 1, _axis_chain(("translation", _EX))),
    JointType("UniversalJoint", 2, _axis_chain(("rotation", _EX), ("rotation", _EY))),
    # Gimbal: Simbody's Gimbal mobilizer, u = the Euler angle rates
    JointType("GimbalJoint", 3, _axis_chain(("rotation", _EX), ("rotation", _EY), ("rotation", _EZ))),
    JointType("PlanarJoint", 3, _axis_chain(("rotation", _EZ), ("translation", _EX), ("translation", _EY))),
    # Ball, Free, Ellipsoid: the rotational speeds are the angular velocity in F (Simbody u)
    JointType("BallJoint", 3, _mobilizer_joint(_ball, (_R, _R, _R))),
    JointType("FreeJoint", 6, _mobilizer_joint(_free, (_R, _R, _R, _T, _T, _T))),
    JointType("EllipsoidJoint", 3, _mobilizer_joint(_ellipsoid, (_R, _R, _R))),
    JointType("ScapulothoracicJoint", 4, _mobilizer_joint(_scapulothoracic, (_R, _R, _R, _R))),
)

#: OpenSim joint type name -> :class:`JointType` (the registry; its contract is in the module docstring)
JOINT_TYPES: dict[str, JointType] = {t.name: t for t in _TYPES}


def joint_type(name: str, where: str = "") -> JointType:
    """The entry of joint type ``name``; :class:`ModelError` naming it (and ``where``, the
    element) and the supported types when it has none."""
    if name not in JOINT_TYPES:
        raise ModelError(f"{where + ': ' if where else ''}unsupported joint type {name!r}; "
                         f"supported: {', '.join(sorted(JOINT_TYPES))}")
    return JOINT_TYPES[name]


def build_joint_axes(node, coordinate_nodes, coordinate_indices, xml):
    """``(axes, motion, mobilizer)`` of the joint element ``node`` from its type's entry,
    after checking its number of coordinates (see the module docstring for the arguments)."""
    jt = joint_type(node.tag, node.describe())
    if jt.n_coordinates >= 0 and len(coordinate_indices) != jt.n_coordinates:
        raise ModelError(f"{node.describe()}: a {jt.name} needs {jt.n_coordinates} coordinates, "
                         f"found {len(coordinate_indices)}")
    return jt.build(node, coordinate_nodes, coordinate_indices, xml)
