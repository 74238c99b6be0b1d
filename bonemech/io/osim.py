"""Import OpenSim .osim models (4.x, and the 3.x layout OpenSim 4 upgrades on load).

What is read: bodies (mass, centre of mass, inertia), joints (CustomJoint with
its SpatialTransform, PinJoint, SliderJoint, WeldJoint, UniversalJoint,
GimbalJoint, PlanarJoint, FreeJoint, BallJoint), coordinates,
CoordinateCouplerConstraints, muscle paths (PathPoint, ConditionalPathPoint,
MovingPathPoint, and the PathWrapSet of each path), the wrap objects of every
body, ground and physical offset frame (WrapCylinder, WrapSphere,
WrapEllipsoid, WrapTorus) and the Hill parameters of the muscle classes of
:data:`bonemech.model.muscle_classes.MUSCLE_CLASSES` (Thelen2003Muscle,
Millard2012EquilibriumMuscle, Millard2012AccelerationMuscle,
DeGrooteFregly2016Muscle). The deprecated classes (Thelen2003Muscle_Deprecated,
Schutte1993Muscle, Delp1990Muscle) are refused at import with the reason and the fix
(:data:`~bonemech.model.muscle_classes.REFUSED_MUSCLE_CLASSES`). Joint types come
from :data:`bonemech.model.joints.JOINT_TYPES`.
Actuators in the model's ForceSet (CoordinateActuator, PointActuator,
TorqueActuator, and their legacy names) are read as
:class:`~bonemech.io.actuators.ActuatorSet` into ``model.extras["actuators"]``
(see :func:`bonemech.io.actuators.model_actuators`): OpenSim's
StaticOptimization uses them beside the muscles. Markers of the
MarkerSet are kept in ``model.extras["markers"]``: a tuple of :class:`Marker`
(name, body index, location in the body frame), for anatomical bone axes.

A wrap object with a zero or negative size, an unknown quadrant, a PathWrap
naming a wrap object the model does not have, an unknown wrap method or a
range beyond the path's points is refused. Any element the importer does not
understand raises :class:`~bonemech.errors.ModelError` naming the element, its
name, the file and the line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonemech.errors import BonemechError, ModelError
from bonemech.io.actuators import actuator_type, defaults_templates
from bonemech.io.xml import Node, parse_xml
from bonemech.io.values import XML_BOOL, parse_bool
from bonemech.model.model import (
    ROTATIONAL,
    Body,
    Coordinate,
    CoordinateCoupler,
    Joint,
    Model,
    Muscle,
    PathPoint,
    PathWrap,
    WrapObject,
)
from bonemech.model.joints import build_joint_axes, joint_type
from bonemech.model.muscle_classes import MUSCLE_CLASSES, REFUSED_MUSCLE_CLASSES, muscle_class
from bonemech.model.muscle_parameters import MuscleParameters

# wrap class -> its size properties with OpenSim's defaults (constructProperties
# of WrapCylinder.cpp, WrapSphere.cpp, WrapEllipsoid.cpp, WrapTorus.cpp); every
# size must be > 0 (OpenSim itself accepts a zero cylinder radius or length)
WRAP_CLASSES = {
    "WrapCylinder": (("radius", 1.0), ("length", 1.0)),
    "WrapSphere": (("radius", 0.05),),
    "WrapEllipsoid": (("dimensions", (0.05, 0.05, 0.05)),),
    "WrapTorus": (("inner_radius", 0.01), ("outer_radius", 0.05)),
}
# WrapObject::extendFinalizeFromProperties: accepted spellings of each quadrant
_QUADRANTS = {
    "-x": "-x", "-X": "-x", "x": "+x", "+x": "+x", "X": "+x", "+X": "+x",
    "-y": "-y", "-Y": "-y", "y": "+y", "+y": "+y", "Y": "+y", "+Y": "+y",
    "-z": "-z", "-Z": "-z", "z": "+z", "+z": "+z", "Z": "+z", "+Z": "+z",
    "all": "all", "ALL": "all", "All": "all", "Unassigned": "all",
}
# PathWrap::extendConnectToModel: accepted spellings of each method
_METHODS = {
    "hybrid": "hybrid", "Hybrid": "hybrid", "HYBRID": "hybrid",
    "midpoint": "midpoint", "Midpoint": "midpoint", "MIDPOINT": "midpoint",
    "axial": "axial", "Axial": "axial", "AXIAL": "axial",
    "Unassigned": "hybrid",
}



def _floats(node: Node | None, n: int | None, what: str, default=None) -> np.ndarray:
    if node is None:
        if default is not None:
            return np.array(default, dtype=float)
        raise ModelError(f"missing <{what}>")
    try:
        vals = np.array([float(v) for v in node.text.split()], dtype=float)
    except ValueError:
        raise ModelError(
            f"{node.describe()}: expected numbers, found {node.text[:60]!r}"
        ) from None
    if n is not None and vals.size != n:
        raise ModelError(f"{node.describe()}: expected {n} numbers, found {vals.size}")
    if not np.all(np.isfinite(vals)):
        raise ModelError(f"{node.describe()}: values must be finite, found {node.text[:60]!r}")
    return vals


def _child_floats(parent: Node, tag: str, n: int | None, default=None) -> np.ndarray:
    node = parent.find(tag)
    if node is None:
        if default is not None:
            return np.array(default, dtype=float)
        raise ModelError(f"{parent.describe()}: missing <{tag}>")
    return _floats(node, n, tag)


def _child_float(parent: Node, tag: str, default: float | None = None) -> float:
    node = parent.find(tag)
    if node is None or node.text == "":
        if default is not None:
            return float(default)
        raise ModelError(f"{parent.describe()}: missing <{tag}>; add it to the file")
    return float(_floats(node, 1, tag)[0])


def _child_bool(parent: Node, tag: str, default: bool = False) -> bool:
    t = parent.findtext(tag)
    if t is None or t == "":
        return default
    return parse_bool(t, parent.find(tag).describe(), XML_BOOL, error=ModelError)


def _as_opensim_upgrade_writes(v: np.ndarray) -> np.ndarray:
    """Values as OpenSim's 3.x -> 4 upgrade writes them back into the XML before reading:
    ``std::ostringstream << double``, i.e. 6 significant digits (%g). Joint frames
    (XMLDocument::addPhysicalOffsetFrame30505_30517) and body inertias
    (Body::updateFromXMLNode) of files older than 30505 / 30500 go through it."""
    return np.array([float(f"{x:.6g}") for x in np.asarray(v, dtype=float)])


def rotation_body_xyz(angles: np.ndarray) -> np.ndarray:
    """Rotation matrix of a body-fixed x-y-z sequence (OpenSim frame orientation)."""
    a, b, c = angles
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _last(path: str) -> str:
    parts = [p for p in path.strip().split("/") if p and p not in (".", "..")]
    return parts[-1] if parts else ""


def _function(node: Node):
    from bonemech.model.functions import function_from_xml

    try:
        return function_from_xml(node)
    except BonemechError:
        raise
    except Exception as exc:  # never let a parsing detail escape as a traceback
        raise ModelError(f"{node.describe()}: cannot read function: {exc}") from None


class _XML_VALUES:
    """The importer's value readers, for the joint builders of :mod:`bonemech.model.joints`."""

    floats = staticmethod(_child_floats)
    float = staticmethod(_child_float)
    function = staticmethod(_function)


@dataclass(frozen=True)
class Marker:
    """A model marker: ``body`` index and ``location`` (3,) in that body's frame, m."""

    name: str
    body: int
    location: np.ndarray


class _Importer:
    def __init__(self, root: Node, source: str, lenient: bool = False):
        from bonemech.io.osim_check import UnknownElements

        self.source = source
        # elements OpenSim models do not have, collected per element, refused at the end
        self.unknown = UnknownElements(source, lenient)
        self.root = root
        model = root.find("Model") if root.tag == "OpenSimDocument" else root
        if model is None or model.tag != "Model":
            raise ModelError(
                f"{source}: not an OpenSim model file (expected <OpenSimDocument><Model>, found <{root.tag}>)"
            )
        self.m = model
        try:
            self.version = int(root.attrib.get("Version", "40000"))
        except ValueError:
            self.version = 40000
        self.bodies: list[Body] = [Body("ground", 0.0, np.zeros(3), np.zeros((3, 3)))]
        self.body_idx: dict[str, int] = {}
        self.frames: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.global_frames: dict[str, Node] = {}
        self.coords: list[Coordinate] = []
        self.wraps: list[WrapObject] = []
        self.wrap_nodes: list[Node] = []
        self.wrap_sets: list[tuple[Node, str, dict]] = []  # (owner, frame path, joint-local frames)
        self.coord_idx: dict[str, int] = {}
        self.joints_raw: list[dict] = []

    # ---- bodies ------------------------------------------------------------
    def read_bodies(self):
        ground = self.m.find("Ground")
        gname = ground.name if ground is not None and ground.name else "ground"
        self.body_idx[gname] = 0
        self.body_idx["ground"] = 0
        self.bodies[0] = Body(gname, 0.0, np.zeros(3), np.zeros((3, 3)))
        bs = self.m.find("BodySet")
        if bs is None:
            raise ModelError(f"{self.m.describe()}: missing <BodySet>")
        objs = bs.find("objects") or bs
        for b in objs.children:
            if b.tag != "Body":
                raise ModelError(f"{b.describe()}: unsupported element in <BodySet> (expected <Body>)")
            if b.name in ("ground",) and self.version < 40000:
                self.body_idx["ground"] = 0
                self.bodies[0] = Body(b.name, 0.0, np.zeros(3), np.zeros((3, 3)))
                self._collect_frames(b, 0, f"/bodyset/{b.name}")
                self.wrap_sets.append((b, b.name, {}))
                continue
            if b.name in self.body_idx:
                raise ModelError(f"{b.describe()}: duplicate body name {b.name!r}")
            self._check_wrap_classes(b)
            self.unknown.check(b)
            # OpenSim refuses a body without a mass ("unspecified mass"): never assume 0 kg
            if b.find("mass") is None:
                odd = [c for c, parent in self.unknown.found if parent is b]
                hint = "".join(f"; <{c.tag}> (line {c.line}) is not an OpenSim element: misspelled?" for c in odd[:3])
                raise ModelError(f"{b.describe()}: missing <mass> (kg){hint}; add it to the file")
            mass = _child_float(b, "mass")
            com = _child_floats(b, "mass_center", 3, [0, 0, 0])
            if b.find("inertia") is not None:
                iv = _child_floats(b, "inertia", 6)
            else:  # 3.x layout: Body::updateFromXMLNode, missing components 1, 1, 1, 0, 0, 0
                if mass > 0 and not any(b.find(t) is not None for t in ("inertia_xx", "inertia_yy", "inertia_zz")):
                    raise ModelError(f"{b.describe()}: missing <inertia> (Ixx Iyy Izz Ixy Ixz Iyz, kg m^2) of a "
                                     f"body of {mass} kg; add it to the file")
                iv = np.array(
                    [_child_float(b, t, d) for t, d in zip(
                        ("inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz"),
                        (1.0, 1.0, 1.0, 0.0, 0.0, 0.0))]
                )
                if self.version < 30500:
                    iv = _as_opensim_upgrade_writes(iv)
            if mass < 0:
                raise ModelError(f"{b.describe()}: mass must be >= 0, found {mass}")
            inertia = np.array(
                [[iv[0], iv[3], iv[4]], [iv[3], iv[1], iv[5]], [iv[4], iv[5], iv[2]]], dtype=float
            )
            self.body_idx[b.name] = len(self.bodies)
            self.bodies.append(Body(b.name, mass, com, inertia))
            self._collect_frames(b, len(self.bodies) - 1, f"/bodyset/{b.name}")
            self.wrap_sets.append((b, b.name, {}))
        if ground is not None:
            self._check_wrap_classes(ground)
            self.unknown.check(ground)
            self._collect_frames(ground, 0, "/ground")
            self.wrap_sets.append((ground, gname, {}))

    def _collect_frames(self, owner: Node, body: int, prefix: str):
        comps = owner.find("components")
        if comps is None:
            return
        for f in comps.children:
            if f.tag == "PhysicalOffsetFrame":
                self.global_frames[f"{prefix}/{f.name}"] = f
                self.global_frames.setdefault(f.name, f)
                self.wrap_sets.append((f, f"{prefix}/{f.name}", {}))

    # ---- frames ------------------------------------------------------------
    def resolve_frame(self, path: str, local: dict[str, Node], where: Node, depth: int = 0):
        """(body index, R (3,3), p (3,)) of a frame path in OpenSim 4 syntax."""
        if depth > 20:
            raise ModelError(f"{where.describe()}: frame path {path!r} is circular")
        path = path.strip()
        name = _last(path)
        if path.startswith("/jointset/") or (not path.startswith("/") and name in local):
            node = local.get(name)
            if node is None:
                raise ModelError(f"{where.describe()}: frame {path!r} not found")
            return self._offset_frame(node, local, depth)
        if path in self.global_frames:
            return self._offset_frame(self.global_frames[path], local, depth)
        if name in self.body_idx:
            return self.body_idx[name], np.eye(3), np.zeros(3)
        if name in self.global_frames:
            return self._offset_frame(self.global_frames[name], local, depth)
        raise ModelError(
            f"{where.describe()}: frame {path!r} is not a body, ground or a PhysicalOffsetFrame of the model"
        )

    def _offset_frame(self, node: Node, local: dict[str, Node], depth: int):
        parent = node.findtext("socket_parent")
        if parent is None:
            raise ModelError(f"{node.describe()}: missing <socket_parent>")
        b, R0, p0 = self.resolve_frame(parent, local, node, depth + 1)
        t = _child_floats(node, "translation", 3, [0, 0, 0])
        o = _child_floats(node, "orientation", 3, [0, 0, 0])
        R = rotation_body_xyz(o)
        return b, R0 @ R, R0 @ t + p0

    # ---- joints ------------------------------------------------------------
    def read_joints(self):
        raw = []
        if self.version >= 30000 and self.m.find("JointSet") is not None:
            js = self.m.find("JointSet")
            objs = js.find("objects") or js
            for j in objs.children:
                raw.append(self._joint_v4(j))
        # 3.x: joints live inside bodies
        bs = self.m.find("BodySet")
        objs = bs.find("objects") or bs
        for b in objs.children:
            jn = b.find("Joint")
            if jn is None:
                continue
            for j in jn.children:
                raw.append(self._joint_v3(j, b))
        # topological order
        placed = {0}
        ordered = []
        pending = list(raw)
        while pending:
            progress = False
            for r in list(pending):
                if r["parent"] in placed:
                    ordered.append(r)
                    placed.add(r["child"])
                    pending.remove(r)
                    progress = True
            if not progress:
                names = ", ".join(r["name"] for r in pending)
                raise ModelError(f"{self.source}: joints not connected to ground: {names}")
        self.joints_raw = ordered

    def _check_joint_tag(self, j: Node):
        joint_type(j.tag, j.describe())

    def _joint_v4(self, j: Node) -> dict:
        self._check_joint_tag(j)
        self.unknown.check(j)
        local: dict[str, Node] = {}
        frames = j.find("frames")
        if frames is not None:
            for f in frames.children:
                if f.tag != "PhysicalOffsetFrame":
                    raise ModelError(f"{f.describe()}: unsupported frame type in a joint's <frames>")
                local[f.name] = f
        for f in local.values():
            self.wrap_sets.append((f, f.name, local))
        pf = j.findtext("socket_parent_frame")
        cf = j.findtext("socket_child_frame")
        if not pf or not cf:
            raise ModelError(f"{j.describe()}: missing <socket_parent_frame> or <socket_child_frame>")
        pb, pR, pp = self.resolve_frame(pf, local, j)
        cb, cR, cp = self.resolve_frame(cf, local, j)
        coords = j.find("coordinates")
        cnodes = coords.findall("Coordinate") if coords is not None else []
        if coords is not None:
            for c in coords.children:
                if c.tag != "Coordinate":
                    raise ModelError(f"{c.describe()}: unsupported element in <coordinates>")
        return dict(
            node=j, name=j.name, kind=j.tag, parent=pb, child=cb, pR=pR, pp=pp, cR=cR, cp=cp,
            coord_nodes=cnodes, st=j.find("SpatialTransform"),
        )

    def _joint_v3(self, j: Node, body: Node) -> dict:
        self._check_joint_tag(j)
        self.unknown.check(j)
        parent = j.findtext("parent_body")
        if parent is None:
            raise ModelError(f"{j.describe()}: missing <parent_body>")
        if _last(parent) not in self.body_idx:
            raise ModelError(f"{j.describe()}: parent body {parent!r} does not exist")
        pb = self.body_idx[_last(parent)]
        cb = self.body_idx[body.name]
        po = _child_floats(j, "orientation_in_parent", 3, [0, 0, 0])
        pp = _child_floats(j, "location_in_parent", 3, [0, 0, 0])
        co = _child_floats(j, "orientation", 3, [0, 0, 0])
        cp = _child_floats(j, "location", 3, [0, 0, 0])
        if self.version < 30505:  # the upgrade writes them into offset frames at 6 digits
            po, pp, co, cp = (_as_opensim_upgrade_writes(v) for v in (po, pp, co, cp))
        pR, cR = rotation_body_xyz(po), rotation_body_xyz(co)
        cs = j.find("CoordinateSet")
        cnodes = []
        if cs is not None:
            objs = cs.find("objects") or cs
            cnodes = [c for c in objs.children if c.tag == "Coordinate"]
        return dict(
            node=j, name=j.name, kind=j.tag, parent=pb, child=cb, pR=pR, pp=pp, cR=cR, cp=cp,
            coord_nodes=cnodes, st=j.find("SpatialTransform"),
        )

    def build_joints(self) -> list[Joint]:
        joints = []
        for ji, r in enumerate(self.joints_raw):
            cidx = []
            cnodes = r["coord_nodes"]
            for c in cnodes:
                if c.name in self.coord_idx:
                    raise ModelError(f"{c.describe()}: duplicate coordinate name {c.name!r}")
                self.coord_idx[c.name] = len(self.coords)
                cidx.append(len(self.coords))
                self.coords.append(None)  # placeholder, filled below
            axes, motion, mobilizer = self._axes(r, cnodes, cidx)
            for c, k in zip(cnodes, cidx):
                rng = _child_floats(c, "range", 2, [-np.inf, np.inf])
                self.coords[k] = Coordinate(
                    name=c.name,
                    joint=ji,
                    motion_type=motion.get(k, ROTATIONAL),
                    range=(float(rng[0]), float(rng[1])),
                    default_value=_child_float(c, "default_value", 0.0),
                    locked=_child_bool(c, "locked", False),
                    clamped=_child_bool(c, "clamped", False),
                )
            joints.append(
                Joint(
                    name=r["name"], kind=r["kind"], parent=r["parent"], child=r["child"],
                    parent_R=r["pR"], parent_p=r["pp"], child_R=r["cR"], child_p=r["cp"],
                    axes=tuple(axes), coordinates=tuple(cidx), mobilizer=mobilizer,
                )
            )
        return joints

    def _axes(self, r: dict, cnodes: list[Node], cidx: list[int]):
        """Transform axes, motion type of each coordinate and mobilizer of a joint,
        from its type's entry in :data:`bonemech.model.joints.JOINT_TYPES`."""
        return build_joint_axes(r["node"], cnodes, cidx, _XML_VALUES)

    # ---- constraints -------------------------------------------------------
    def read_constraints(self) -> list[CoordinateCoupler]:
        out = []
        cs = self.m.find("ConstraintSet")
        if cs is None:
            return out
        objs = cs.find("objects") or cs
        for c in objs.children:
            if c.tag != "CoordinateCouplerConstraint":
                raise ModelError(
                    f"{c.describe()}: unsupported constraint type {c.tag!r}; supported: CoordinateCouplerConstraint"
                )
            self.unknown.check(c)
            if not _child_bool(c, "isEnforced", True) if c.find("isEnforced") is not None else False:
                continue
            indep = (c.findtext("independent_coordinate_names") or "").split()
            dep = (c.findtext("dependent_coordinate_name") or "").strip()
            if len(indep) != 1:
                raise ModelError(
                    f"{c.describe()}: expected one independent coordinate, found {len(indep)} ({' '.join(indep)})"
                )
            for nm in indep + [dep]:
                if nm not in self.coord_idx:
                    raise ModelError(f"{c.describe()}: coordinate {nm!r} does not exist in the model")
            fn = c.find("coupled_coordinates_function")
            if fn is None:
                raise ModelError(f"{c.describe()}: missing <coupled_coordinates_function>")
            out.append(
                CoordinateCoupler(
                    name=c.name, dependent=self.coord_idx[dep], independent=self.coord_idx[indep[0]],
                    function=_function(fn), scale_factor=_child_float(c, "scale_factor", 1.0),
                )
            )
        return out

    # ---- wrap objects --------------------------------------------------------
    def read_wrap_objects(self):
        """Every WrapObjectSet of a body, ground or physical offset frame."""
        for owner, frame, local in self.wrap_sets:
            ws = owner.find("WrapObjectSet")
            if ws is None:
                continue
            objs = ws.find("objects") if ws.find("objects") is not None else ws
            if owner.tag == "PhysicalOffsetFrame":
                body, R0, p0 = self._offset_frame(owner, local, 0)
            else:
                body, R0, p0 = self.body_idx[frame] if frame in self.body_idx else 0, np.eye(3), np.zeros(3)
            for w in objs.children:
                if w.tag == "groups":
                    continue
                self.wraps.append(self._wrap_object(w, body, R0, p0))
                self.wrap_nodes.append(w)

    @staticmethod
    def _check_wrap_class(w: Node) -> None:
        if w.tag not in WRAP_CLASSES:
            raise ModelError(
                f"{w.describe()}: unsupported wrap object type {w.tag!r}; supported: {', '.join(WRAP_CLASSES)}"
            )

    def _check_wrap_classes(self, owner: Node) -> None:
        """The wrap object types of ``owner``'s WrapObjectSet and of its offset frames' sets, before
        the element check (which would call an unknown type merely an unknown element)."""
        owners = [owner]
        comps = owner.find("components")
        if comps is not None:
            owners += [f for f in comps.children if f.tag == "PhysicalOffsetFrame"]
        for o in owners:
            ws = o.find("WrapObjectSet")
            if ws is None:
                continue
            objs = ws.find("objects") if ws.find("objects") is not None else ws
            for w in objs.children:
                if w.tag != "groups":
                    self._check_wrap_class(w)

    def _wrap_object(self, w: Node, body: int, R0: np.ndarray, p0: np.ndarray) -> WrapObject:
        self._check_wrap_class(w)
        if not w.name:
            raise ModelError(f"{w.describe()}: a wrap object needs a name (PathWraps refer to it by name)")
        rot = _child_floats(w, "xyz_body_rotation", 3, [0, 0, 0])
        tr = _child_floats(w, "translation", 3, [0, 0, 0])
        qn = w.find("quadrant")
        qtext = qn.text if qn is not None and qn.text else "Unassigned"
        if qtext not in _QUADRANTS:
            raise ModelError(
                f"{qn.describe()}: unknown quadrant {qtext!r} of wrap object {w.name!r}; "
                "use all, +x, -x, +y, -y, +z or -z"
            )
        dims = []
        for prop, default in WRAP_CLASSES[w.tag]:
            n = 3 if prop == "dimensions" else 1
            vals = _child_floats(w, prop, n, np.atleast_1d(default))
            node = w.find(prop) or w
            if not np.all(vals > 0):
                raise ModelError(
                    f"{node.describe()}: {w.tag} {w.name!r}: <{prop}> must be greater than zero, found "
                    f"{' '.join(repr(float(v)) for v in vals)}"
                )
            dims.extend(float(v) for v in vals)
        if w.tag == "WrapTorus" and not dims[1] > dims[0]:
            raise ModelError(
                f"{w.describe()}: WrapTorus {w.name!r}: <outer_radius> ({dims[1]!r}) must be greater than "
                f"<inner_radius> ({dims[0]!r})"
            )
        return WrapObject(
            name=w.name, kind=w.tag, body=body, R=R0 @ rotation_body_xyz(rot), p=R0 @ tr + p0,
            dimensions=tuple(dims), quadrant=_QUADRANTS[qtext], active=_child_bool(w, "active", True),
        )

    def _path_wraps(self, f: Node, gp: Node, n_points: int) -> tuple[PathWrap, ...]:
        pws = gp.find("PathWrapSet")
        if pws is None:
            return ()
        wobjs = pws.find("objects") if pws.find("objects") is not None else pws
        index: dict[str, list[int]] = {}
        for i, w in enumerate(self.wraps):
            index.setdefault(w.name, []).append(i)
        out = []
        for w in wobjs.children:
            if w.tag == "groups":
                continue
            if w.tag != "PathWrap":
                raise ModelError(f"{w.describe()}: unsupported element in <PathWrapSet> (expected <PathWrap>)")
            name = (w.findtext("wrap_object") or "").strip()
            if name not in index:
                have = ", ".join(sorted(index)) or "none"
                raise ModelError(
                    f"{w.describe()}: muscle {f.name!r}: wrap object {name!r} does not exist in the model; "
                    f"its wrap objects are: {have}"
                )
            if len(index[name]) > 1:
                where = "; ".join(self.wrap_nodes[i].describe() for i in index[name])
                raise ModelError(
                    f"{w.describe()}: muscle {f.name!r}: several wrap objects are named {name!r} ({where}); "
                    "rename them so the PathWrap names one"
                )
            mn = w.find("method")
            mtext = mn.text if mn is not None and mn.text else "Unassigned"
            if mtext not in _METHODS:
                raise ModelError(
                    f"{mn.describe()}: muscle {f.name!r}: unknown wrap method {mtext!r}; use hybrid, midpoint or axial"
                )
            rng = _child_floats(w, "range", 2, [-1, -1])
            if not np.all(rng == np.round(rng)):
                raise ModelError(f"{w.find('range').describe()}: muscle {f.name!r}: range must be two integers")
            r0, r1 = int(rng[0]), int(rng[1])
            if r0 > n_points or r1 > n_points:
                raise ModelError(
                    f"{w.find('range').describe()}: muscle {f.name!r}: range {r0} {r1} names a path point "
                    f"beyond its {n_points} points (1-based; -1 means first / last)"
                )
            out.append(PathWrap(wrap_object=index[name][0], method=_METHODS[mtext], range=(r0, r1)))
        return tuple(out)

    # ---- forces ------------------------------------------------------------
    def read_forces(self):
        muscles, params, actuators = [], [], []
        fs = self.m.find("ForceSet")
        if fs is None:
            from bonemech.io.actuators import ActuatorSet

            return muscles, params, ActuatorSet((), name="model", path=self.source)
        objs = fs.find("objects") or fs
        for f in objs.children:
            if f.tag in REFUSED_MUSCLE_CLASSES:
                raise ModelError(f"{f.describe()}: muscle class {f.tag!r} is not supported: "
                                 f"{REFUSED_MUSCLE_CLASSES[f.tag]}")
            self.unknown.check(f)
            if f.tag in MUSCLE_CLASSES:
                mu, par = self._muscle(f)
                muscles.append(mu)
                params.append(par)
            elif actuator_type(f.tag) is not None:
                actuators.append(f)
            else:
                raise ModelError(
                    f"{f.describe()}: unsupported force type {f.tag!r}; supported muscles: "
                    f"{', '.join(sorted(MUSCLE_CLASSES))}; actuators: CoordinateActuator, PointActuator, TorqueActuator"
                )
        return muscles, params, self._actuators(actuators, fs)

    def _actuators(self, nodes: list[Node], fs: Node):
        """The ForceSet's actuators, their coordinates and bodies checked against the model."""
        from bonemech.io.actuators import ActuatorSet, CoordinateActuator, PointActuator, parse_actuator_elements

        try:
            # the model document's <defaults> (Object::updateDefaultObjectsFromXMLNode reads the root
            # element's only: a <defaults> inside the ForceSet is not used by OpenSim)
            acts = parse_actuator_elements(nodes, self.m.find("defaults"), self.version, self.source)
        except BonemechError as exc:
            raise ModelError(str(exc)) from None
        for n, a in zip(nodes, acts):
            if isinstance(a, CoordinateActuator):
                if a.coordinate not in self.coord_idx:
                    raise ModelError(f"{n.describe()}: coordinate {a.coordinate!r} does not exist in the model")
                continue
            bodies = (a.body,) if isinstance(a, PointActuator) else (a.bodyA, a.bodyB)
            for b in bodies:
                if b is not None and _last(b) not in self.body_idx:
                    raise ModelError(f"{n.describe()}: body {b!r} does not exist in the model")
        return ActuatorSet(acts, name=fs.name or "model", path=self.source)

    def _coord_ref(self, node: Node | None, where: Node) -> int:
        if node is None or not node.text:
            raise ModelError(f"{where.describe()}: missing coordinate reference")
        nm = _last(node.text)
        if nm not in self.coord_idx:
            raise ModelError(f"{where.describe()}: coordinate {node.text!r} does not exist in the model")
        return self.coord_idx[nm]

    def _point(self, p: Node) -> PathPoint:
        if p.tag not in ("PathPoint", "ConditionalPathPoint", "MovingPathPoint"):
            raise ModelError(
                f"{p.describe()}: unsupported path point type {p.tag!r}; supported: PathPoint, ConditionalPathPoint, MovingPathPoint"
            )
        frame = p.findtext("socket_parent_frame")
        if frame is None:
            frame = p.findtext("body")  # 3.x
        if frame is None:
            raise ModelError(f"{p.describe()}: missing <socket_parent_frame>")
        b, R, t = self.resolve_frame(frame, {}, p)
        loc = _child_floats(p, "location", 3, [0, 0, 0])
        loc_b = R @ loc + t
        if p.tag == "PathPoint":
            return PathPoint(p.name, b, loc_b)
        if p.tag == "ConditionalPathPoint":
            cn = p.find("socket_coordinate") or p.find("coordinate")
            k = self._coord_ref(cn, p)
            rng = _child_floats(p, "range", 2)
            return PathPoint(p.name, b, loc_b, kind="conditional", coordinate=k, range=(float(rng[0]), float(rng[1])))
        # MovingPathPoint
        if not (np.allclose(R, np.eye(3)) and np.allclose(t, 0)):
            raise ModelError(f"{p.describe()}: a MovingPathPoint on an offset frame is not supported; attach it to the body")
        ks, fs = [], []
        from bonemech.model.functions import Constant

        for ax in "xyz":
            # 4.x: <x_location> and <socket_x_coordinate>; before 30505 (3.x) the coordinate is
            # <x_coordinate>, before 30000 the function <XAttachment>
            # (MovingPathPoint::updateFromXMLNode)
            fn = p.find(f"{ax}_location")
            if fn is None:
                fn = p.find(f"{ax.upper()}Attachment")
            cn = next((n for n in (p.find(t) for t in (f"socket_{ax}_coordinate", f"{ax}_coordinate",
                                                          f"{ax}Coordinate")) if n is not None), None)
            i = "xyz".index(ax)
            if fn is None or not fn.children:
                # OpenSim 4 ignores <location> on a MovingPathPoint: a missing function is 0
                ks.append(-1)
                fs.append(Constant(0.0))
                continue
            fs.append(_function(fn))
            ks.append(self._coord_ref(cn, p) if cn is not None and cn.text else -1)
        return PathPoint(p.name, b, loc_b, kind="moving", moving_coordinates=tuple(ks), moving_functions=tuple(fs))

    def _muscle(self, f: Node):
        gp = f.find("GeometryPath")
        if gp is None:
            raise ModelError(f"{f.describe()}: missing <GeometryPath>")
        pps = gp.find("PathPointSet")
        if pps is None:
            raise ModelError(f"{gp.describe()}: missing <PathPointSet>")
        objs = pps.find("objects") or pps
        pts = tuple(self._point(p) for p in objs.children)
        if len(pts) < 2:
            raise ModelError(f"{f.describe()}: a muscle path needs at least two points, found {len(pts)}")
        wraps = self._path_wraps(f, gp, len(pts))
        par = self._hill(f)
        return Muscle(f.name, f.tag, pts, wraps=wraps), par

    def _hill(self, f: Node) -> dict:
        cls = f.tag
        mc = muscle_class(cls)
        ta, td, amin = mc.activation_time_constant, mc.deactivation_time_constant, mc.minimum_activation
        # <pennation_angle> belonged to the deprecated Schutte/Delp muscles; OpenSim 4 ignores
        # it on the classes read here
        pen_tag = "pennation_angle_at_optimal"
        d = dict(
            model_class=cls,
            max_isometric_force=_child_float(f, "max_isometric_force"),
            optimal_fiber_length=_child_float(f, "optimal_fiber_length"),
            tendon_slack_length=_child_float(f, "tendon_slack_length"),
            pennation_angle_at_optimal=_child_float(f, pen_tag, 0.0),
            max_contraction_velocity=_child_float(f, "max_contraction_velocity", 10.0),
            activation_time_constant=_child_float(f, "activation_time_constant", ta),
            deactivation_time_constant=_child_float(f, "deactivation_time_constant", td),
            minimum_activation=_child_float(f, "minimum_activation", amin),
        )
        from bonemech.io.muscle_curves_xml import curve_parameters_from_xml

        try:
            d["curves"] = curve_parameters_from_xml(f)
        except BonemechError:
            raise
        except Exception as exc:
            raise ModelError(f"{f.describe()}: cannot read the muscle's curve parameters: {exc}") from None
        return d

    # ---- markers -----------------------------------------------------------
    def read_markers(self) -> tuple["Marker", ...]:
        """The MarkerSet: each marker's body and its location in that body's frame
        (4.x ``socket_parent_frame``, which may be an offset frame, or 3.x ``body``)."""
        ms = self.m.find("MarkerSet")
        if ms is None:
            return ()
        objs = ms.find("objects") or ms
        out, seen = [], set()
        for mk in objs.children:
            if mk.tag == "groups":
                continue
            if mk.tag != "Marker":
                raise ModelError(f"{mk.describe()}: unsupported element in <MarkerSet> (expected <Marker>)")
            self.unknown.check(mk)
            if mk.name in seen:
                raise ModelError(f"{mk.describe()}: duplicate marker name {mk.name!r}")
            seen.add(mk.name)
            frame = mk.findtext("socket_parent_frame") or mk.findtext("body")
            if not frame:
                raise ModelError(f"{mk.describe()}: missing <socket_parent_frame>")
            b, R, t = self.resolve_frame(frame, {}, mk)
            loc = _child_floats(mk, "location", 3, [0, 0, 0])
            out.append(Marker(mk.name, b, R @ loc + t))
        return tuple(out)

    # ---- all ---------------------------------------------------------------
    def build(self) -> Model:
        self.read_bodies()
        self.read_joints()
        joints = self.build_joints()
        couplers = self.read_constraints()
        self.read_wrap_objects()
        muscles, params, actuators = self.read_forces()
        markers = self.read_markers()
        self.unknown.finish()
        mp = MuscleParameters(
            names=tuple(m.name for m in muscles),
            model_class=tuple(p["model_class"] for p in params),
            max_isometric_force=np.array([p["max_isometric_force"] for p in params], dtype=float),
            optimal_fiber_length=np.array([p["optimal_fiber_length"] for p in params], dtype=float),
            tendon_slack_length=np.array([p["tendon_slack_length"] for p in params], dtype=float),
            pennation_angle_at_optimal=np.array([p["pennation_angle_at_optimal"] for p in params], dtype=float),
            max_contraction_velocity=np.array([p["max_contraction_velocity"] for p in params], dtype=float),
            activation_time_constant=np.array([p["activation_time_constant"] for p in params], dtype=float),
            deactivation_time_constant=np.array([p["deactivation_time_constant"] for p in params], dtype=float),
            minimum_activation=np.array([p["minimum_activation"] for p in params], dtype=float),
            curve_parameters=tuple(p["curves"] for p in params),
        )
        g = self.m.find("gravity")
        gravity = _floats(g, 3, "gravity") if g is not None else np.array([0, -9.80665, 0])
        credits = self.m.findtext("credits") or ""
        return Model(
            name=self.m.name or Path(self.source).stem,
            bodies=tuple(self.bodies),
            joints=tuple(joints),
            coordinates=tuple(self.coords),
            muscles=tuple(muscles),
            muscle_parameters=mp,
            gravity=np.array(gravity, dtype=float),
            couplers=tuple(couplers),
            wrap_objects=tuple(self.wraps),
            source=self.source,
            credits=credits,
            extras={"actuators": actuators, "opensim_version": self.version, "markers": markers,
                    "actuator_defaults": defaults_templates(self.m.find("defaults"))},
        )



def read_osim(path: str | Path, *, validate_muscles: bool = True, lenient: bool = False) -> Model:
    """Read an OpenSim model file into a compiled :class:`Model`.

    Parameters
    ----------
    path : str or Path
        An OpenSim 4.x (or 3.x) ``.osim`` file.
    validate_muscles : bool
        Check that every muscle's Hill parameters make physical sense.
    lenient : bool
        Elements that OpenSim models do not have (in a Body, Joint, Frame, Constraint or Force,
        at any depth) are refused by default, naming the element and its line; ``lenient``
        ignores them with one warning each instead. Required elements (a body's mass, the
        inertia of a body with mass, a muscle's max_isometric_force, optimal_fiber_length
        and tendon_slack_length) are required either way.

    Raises
    ------
    DataError
        Missing file or malformed XML.
    ModelError
        An element the importer does not support, or an invalid value; the
        message names the element, its name, the file and the line.
    """
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of an .osim file")
    p = Path(path)
    if p.suffix.lower() not in (".osim", ".xml"):
        raise ModelError(f"{p}: expected an OpenSim model file (.osim), found a {p.suffix or 'no'} extension")
    root = parse_xml(p)
    model = _Importer(root, str(p), lenient=bool(lenient)).build()
    if validate_muscles and model.n_muscles:
        from bonemech.model.muscle_validation import validate_muscle_parameters

        try:
            validate_muscle_parameters(model.muscle_parameters)
        except ModelError as exc:
            raise ModelError(f"{p}: {exc}") from None
    return model
