"""The bundled 2D sagittal model of standing (Munih & Kralj 1996) and its scaling to a subject.

The model (``models/standing2d/standing2d.osim`` with its sidecar
``standing2d.sidecar.json``; built by ``scripts/build_standing_model.py``):

- seven segments: HAT (head, arms, trunk and pelvis) as one point mass on the
  ``pelvis`` body; thighs (``femur_r/l``) and shanks (``tibia_r/l``) as truncated
  cones; feet (``calcn_r/l``, talus and toes merged) as point masses;
- a planar root joint (``pelvis_tilt``, ``pelvis_tx``, ``pelvis_ty``), hinges at
  hip and ankle, a knee whose centre moves with flexion (gait2392's knee
  translation splines, Delp et al. 1990 after Yamaguchi & Zajac 1989);
- 28 musculotendon units per leg, paths and Hill parameters from gait2392;
- markers at ankle, knee, greater trochanter and shoulder (in the .osim MarkerSet);
- sidecar: bones (cone radii, attachment regions with their anatomical source)
  and the passive (ligament) joint moments.

Segment masses and centres of mass: Winter (2009, *Biomechanics and Motor Control
of Human Movement*, 4th ed., Table 4.1, after Dempster 1955). Cone radii from the
segment's length, mass, centre-of-mass fraction and Dempster's segment density.

Scaling (:func:`scale_standing_model`): masses are Winter's fractions of the
subject's body mass; lengths of thigh, shank and trunk (greater trochanter to
shoulder) scale every location on their body (joint offsets, path points, moving
path point and knee translation functions, markers); inertias are recomputed
from the cone; optimal fibre length and tendon slack length are multiplied by the
ratio of the musculotendon length in the default pose after and before scaling
(as OpenSim's ScaleTool does). The scaled model is written as .osim, so OpenSim
can open the subject's model too.
"""

from __future__ import annotations

import json
import math
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from bonemech.errors import DataError, ModelError

MODEL_DIR = "standing2d"
MODEL_FILE = "standing2d.osim"


#: Winter (2009), Table 4.1: segment mass / body mass, centre of mass / segment length from the proximal end,
#: and Dempster's segment density (kg/m^3). HAT: from the greater trochanter towards the glenohumeral joint.
WINTER = {
    "foot": dict(mass_fraction=0.0145, com_fraction=0.50, density=1100.0),
    "shank": dict(mass_fraction=0.0465, com_fraction=0.433, density=1090.0),
    "thigh": dict(mass_fraction=0.100, com_fraction=0.433, density=1050.0),
    "hat": dict(mass_fraction=0.678, com_fraction=0.626, density=1042.0),
}
#: Winter (2009), Fig. 4.1: greater trochanter to glenohumeral joint = (0.818 - 0.530) of body height
TRUNK_HEIGHT_FRACTION = 0.288

#: generic subject of gait2392 (Delp et al. 1990; 1.80 m) with Winter's masses for 75 kg
GENERIC_MASS = 75.0
GENERIC_HEIGHT = 1.80

SEGMENT_BODIES = {"thigh": ("femur_r", "femur_l"), "shank": ("tibia_r", "tibia_l"), "foot": ("calcn_r", "calcn_l"),
                  "hat": ("pelvis",)}

MARKERS = ("ankle", "knee", "hip", "shoulder")


def cone_ratio(com_fraction: float) -> float:
    """Distal/proximal radius ratio k of a truncated cone whose centroid lies at
    ``com_fraction`` of its length from the proximal end:
    (1 + 2k + 3k^2) / (4 (1 + k + k^2)) = c."""
    c = float(com_fraction)
    if not 0.25 < c <= 0.5:
        raise ModelError(f"cone centre-of-mass fraction must be in (0.25, 0.5], found {c}")
    a, b, cc = 3 - 4 * c, 2 - 4 * c, 1 - 4 * c
    if abs(a) < 1e-12:
        return -cc / b
    return float((-b + math.sqrt(b * b - 4 * a * cc)) / (2 * a))


@dataclass(frozen=True)
class Cone:
    """A segment as a solid truncated cone of uniform density (Munih & Kralj 1996)."""

    mass: float  # kg
    length: float  # m
    r0: float  # proximal radius, m
    r1: float  # distal radius, m
    com_fraction: float
    transverse_inertia: float  # kg m^2 about the centre of mass
    axial_inertia: float  # kg m^2 about the long axis


def truncated_cone(mass: float, length: float, com_fraction: float, density: float) -> Cone:
    """Radii and inertia of the cone with the segment's mass, length, centroid and density."""
    if mass <= 0 or length <= 0 or density <= 0:
        raise ModelError(f"truncated cone: mass, length and density must be > 0, found {mass}, {length}, {density}")
    k = cone_ratio(com_fraction)
    V = mass / density
    r0 = math.sqrt(3.0 * V / (math.pi * length * (1 + k + k * k)))
    r1 = k * r0
    x = (np.arange(2000) + 0.5) / 2000 * length
    r = r0 + (r1 - r0) * x / length
    dm = density * math.pi * r * r * (length / 2000)
    xc = float((dm * x).sum() / dm.sum())
    It = float((dm * (r * r / 4 + (x - xc) ** 2)).sum())
    Ia = float((dm * r * r / 2).sum())
    return Cone(mass, length, r0, r1, xc / length, It, Ia)


# ----------------------------------------------------------------------------------- loading
@dataclass(frozen=True, eq=False)
class StandingModel:
    """The standing model: the compiled :class:`~bonemech.model.model.Model`, its file,
    the sidecar (bones, ligaments), markers and the muscles of each leg."""

    model: object
    path: Path
    sidecar: dict
    markers: Mapping[str, tuple[int, np.ndarray]]  # name -> (body index, location (3,) in the body)
    body_mass: float
    lengths: Mapping[str, float]  # thigh, shank, trunk (m)

    def bones(self, side: str = "r", **kw):
        """Femur and tibia of one side as :class:`~bonemech.bones.definition.Bone` (from the sidecar)."""
        from bonemech.bones.definition import bones_from_sidecar

        return bones_from_sidecar(self.model, self.sidecar, [f"femur_{side}", f"tibia_{side}"], **kw)

    def muscles(self, side: str = "r") -> np.ndarray:
        """Indices of one leg's 28 musculotendon units."""
        return np.array([j for j, n in enumerate(self.model.muscle_names) if n.endswith("_" + side)])

    def coordinates(self, side: str = "r") -> np.ndarray:
        """Indices of hip, knee and ankle coordinates of one side."""
        m = self.model
        return np.array([m.coordinate_index(f"{c}_{side}") for c in ("hip_flexion", "knee_angle", "ankle_angle")])

    def ligament_moments(self, q: np.ndarray) -> np.ndarray:
        """Passive (ligament) joint moments (F, n_coordinates), N m, zero on coordinates without one."""
        from bonemech.io.sidecar import ligament_moments

        return ligament_moments(self.model, self.sidecar, q)


def read_markers(path: str | Path, model) -> dict:
    """Markers of an .osim MarkerSet: name -> (body index, location (3,))."""
    root = ET.parse(path).getroot()
    out = {}
    for mk in root.iter("Marker"):
        frame = (mk.findtext("socket_parent_frame") or mk.findtext("body") or "").strip()
        body = frame.split("/")[-1]
        loc = np.array([float(v) for v in (mk.findtext("location") or "").split()])
        if loc.shape != (3,):
            raise ModelError(f"{path}: marker {mk.get('name')!r} has no 3-vector location")
        out[mk.get("name")] = (model.body_index(body), loc)
    return out


def _lengths_from_model(model, markers) -> dict:
    """Thigh (hip to knee centre), shank (knee to ankle centre) and trunk (hip centre to shoulder marker)."""
    jt = {j.name: j for j in model.joints}
    from bonemech.bones.definition import joint_centre_in_parent

    thigh = float(np.linalg.norm(joint_centre_in_parent(model, model.joint_index("knee_r"))[:2]))
    shank = float(np.linalg.norm(jt["ankle_r"].parent_p[:2]))
    b, sh = markers["shoulder"]
    hip = jt["hip_r"].parent_p
    trunk = float(np.linalg.norm((sh - hip)[:2]))
    return {"thigh": thigh, "shank": shank, "trunk": trunk}


def load_standing_model(path: str | Path | None = None, sidecar: str | Path | None = None) -> StandingModel:
    """Read the bundled standing model (default) or a scaled one written by :func:`scale_standing_model`."""
    from bonemech.io.osim import read_osim
    from bonemech.io.sidecar import read_sidecar, sidecar_path_for

    if path is None:
        from bonemech.models import bundled

        path = bundled(MODEL_DIR, MODEL_FILE)
    path = Path(path)
    sc_path = Path(sidecar) if sidecar is not None else sidecar_path_for(path)
    model = read_osim(path)
    sc = read_sidecar(sc_path, model=model)
    markers = read_markers(path, model)
    missing = [m for m in MARKERS if m not in markers]
    if missing:
        raise ModelError(f"{path}: the standing model needs markers {', '.join(MARKERS)}; missing {', '.join(missing)}")
    return StandingModel(model, path, sc, markers, float(sc.get("body_mass", model.total_mass)),
                         _lengths_from_model(model, markers))


# ----------------------------------------------------------------------------------- scaling
def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.atleast_1d(v))


def segment_parameters(body_mass: float, lengths: Mapping[str, float], foot_com: np.ndarray) -> dict:
    """Mass, centre of mass (body frame) and inertia (Ixx Iyy Izz) of every body.

    Thigh and shank are cones along the body's -y axis from the proximal joint
    centre; HAT and feet are point masses. ``foot_com`` is the foot's centre of mass
    in the foot frame; the HAT point's location is set by the model file.
    """
    out = {}
    for seg, bodies in SEGMENT_BODIES.items():
        w = WINTER[seg]
        m = w["mass_fraction"] * body_mass
        for b in bodies:
            if seg in ("thigh", "shank"):
                c = truncated_cone(m, lengths[seg], w["com_fraction"], w["density"])
                out[b] = dict(mass=m, cone=c, inertia=(c.transverse_inertia, c.axial_inertia, c.transverse_inertia))
            else:
                out[b] = dict(mass=m, cone=None, inertia=(0.0, 0.0, 0.0))
    return out


def scale_standing_model(
    body_mass: float,
    lengths: Mapping[str, float] | None = None,
    *,
    out: str | Path | None = None,
    base: StandingModel | None = None,
    name: str | None = None,
) -> StandingModel:
    """The standing model scaled to a subject.

    Parameters
    ----------
    body_mass : float
        kg.
    lengths : mapping with ``thigh``, ``shank``, ``trunk`` (m), optional
        Segment lengths (e.g. from :func:`bonemech.studies.recording.segment_lengths`);
        missing ones keep the generic length.
    out : path of the scaled .osim (its sidecar is written beside it); default: a
        temporary folder.
    base : the model to scale (default: the bundled generic model).
    """
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.osim import read_osim
    from bonemech.io.sidecar import sidecar_path_for, write_sidecar

    if not (np.isfinite(body_mass) and 20.0 <= body_mass <= 250.0):
        raise DataError(f"scale_standing_model: body mass must be 20-250 kg, found {body_mass!r}")
    base = base or load_standing_model()
    L = dict(base.lengths)
    for k, v in (lengths or {}).items():
        if k not in L:
            raise DataError(f"scale_standing_model: unknown segment length {k!r}; expected thigh, shank, trunk")
        if not (np.isfinite(v) and 0.2 * L[k] < v < 5 * L[k]):
            raise DataError(f"scale_standing_model: {k} length {v!r} m is implausible (generic {L[k]:.3f} m)")
        L[k] = float(v)
    f = {"thigh": L["thigh"] / base.lengths["thigh"], "shank": L["shank"] / base.lengths["shank"],
         "trunk": L["trunk"] / base.lengths["trunk"]}
    body_factor = {"pelvis": f["trunk"], "femur_r": f["thigh"], "femur_l": f["thigh"], "tibia_r": f["shank"],
                   "tibia_l": f["shank"], "calcn_r": f["shank"], "calcn_l": f["shank"]}
    tree = ET.parse(base.path)
    root = tree.getroot()

    def body_of(text):
        return (text or "").strip().split("/")[-1]

    # joint frames and the knee's translation functions
    for pof in root.iter("PhysicalOffsetFrame"):
        b = body_of(pof.findtext("socket_parent"))
        if b in body_factor:
            tr = pof.find("translation")
            tr.text = _fmt(np.array(tr.text.split(), float) * body_factor[b])
    for j in root.iter("CustomJoint"):
        if not j.get("name", "").startswith("knee"):
            continue
        for ta in j.iter("TransformAxis"):
            if ta.get("name", "").startswith("translation"):
                for sp in ta.iter("SimmSpline"):
                    y = sp.find("y")
                    y.text = _fmt(np.array(y.text.split(), float) * f["thigh"])
    # path points, moving path points, markers
    for tag in ("PathPoint", "ConditionalPathPoint", "Marker"):
        for p in root.iter(tag):
            b = body_of(p.findtext("socket_parent_frame"))
            loc = p.find("location")
            if b in body_factor and loc is not None:
                loc.text = _fmt(np.array(loc.text.split(), float) * body_factor[b])
    for p in root.iter("MovingPathPoint"):
        b = body_of(p.findtext("socket_parent_frame"))
        for comp in ("x_location", "y_location", "z_location"):
            node = p.find(comp)
            if node is None:
                continue
            for sp in node.iter("SimmSpline"):
                y = sp.find("y")
                y.text = _fmt(np.array(y.text.split(), float) * body_factor[b])
            for c in node.iter("Constant"):
                v = c.find("value")
                v.text = _fmt(float(v.text) * body_factor[b])
    # masses and inertias
    foot = root.find(".//Body[@name='calcn_r']")
    foot_com = np.array(foot.findtext("mass_center").split(), float) * f["shank"]
    seg = segment_parameters(body_mass, L, foot_com)
    for b in root.iter("Body"):
        nm = b.get("name")
        if nm not in seg:
            continue
        b.find("mass").text = repr(seg[nm]["mass"])
        mc = b.find("mass_center")
        mc.text = _fmt(np.array(mc.text.split(), float) * body_factor[nm])
        Ix, Iy, Iz = seg[nm]["inertia"]
        b.find("inertia").text = _fmt([Ix, Iy, Iz, 0, 0, 0])
    out = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="bonemech_standing_")) / "standing2d_scaled.osim"
    out.parent.mkdir(parents=True, exist_ok=True)
    m_name = name or out.stem
    root.find("Model").set("name", m_name)
    tree.write(out, encoding="UTF-8", xml_declaration=True)
    # muscle lengths: keep lopt/lts in proportion to the musculotendon length at the default pose
    scaled = read_osim(out)
    q0 = np.array([[c.default_value for c in base.model.coordinates]])
    l0 = muscle_geometry(base.model, q0, moment_arms=False).length[0]
    l1 = muscle_geometry(scaled, q0, moment_arms=False).length[0]
    ratio = dict(zip(base.model.muscle_names, l1 / l0))
    for mus in root.iter("Thelen2003Muscle"):
        r = ratio[mus.get("name")]
        for tag in ("optimal_fiber_length", "tendon_slack_length"):
            node = mus.find(tag)
            node.text = repr(float(float(node.text) * r))
    tree.write(out, encoding="UTF-8", xml_declaration=True)
    sc = json.loads(json.dumps(base.sidecar))
    sc["body_mass"] = float(body_mass)
    sc["scaled_from"] = str(base.path.name)
    sc["segment_lengths"] = L
    for bname, bd in sc.get("bones", {}).items():
        seg_name = "thigh" if bname.startswith("femur") else "shank"
        c = seg[bd["body"]]["cone"]
        bd["radii"] = [c.r0, c.r1]
    write_sidecar(sidecar_path_for(out), sc)
    return load_standing_model(out)
