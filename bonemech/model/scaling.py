"""Body scale factors and the geometric scaling of a model, as OpenSim's ScaleTool does it.

A scale factor set maps body names to (sx, sy, sz), dimensionless. :func:`scale_model`
applies it the way ``Model::scale`` of OpenSim 4.6 does (opensim-core
``OpenSim/Simulation/Model/Model.cpp`` and the ``extendScale`` methods it calls):

- path points (``PathPoint::extendScale``): location times the factors of their body;
  moving points (``MovingPathPoint``): each coordinate-driven axis function wrapped in
  a ``MultiplierFunction`` of that axis' factor;
- joint frames (``OffsetFrame::extendScale``): translation times the factors of the
  body they are attached to;
- CustomJoint translation functions (``SpatialTransform::scale``): wrapped in a
  ``MultiplierFunction`` of ``|axis| . s_parent``, except the identity
  ``LinearFunction(1, 0)`` of a translational degree of freedom;
- wrap objects (``WrapObject``/``WrapCylinder``/... ``extendScale``): translation times
  the factors; cylinder radius times the mean of ``|x_w * s|`` and ``|y_w * s|``, length
  times ``|z_w * s|`` (x_w, y_w, z_w: the wrap frame's axes in the body); sphere radius
  times the mean factor; ellipsoid dimension i times ``|axis_i * s|``; torus radii times
  the mean of the x and y terms;
- bodies: centre of mass times the factors (``Body::extendScale``), inertia by
  ``Body::scaleInertialProperties`` (exact for equal factors, the cylinder rule
  otherwise), masses times ``|sx sy sz|`` unless ``preserve_mass_distribution``, then
  all masses (and inertias) times one factor so the total is the subject's mass.

Muscle-tendon parameters are not touched here: OpenSim's ``postScale`` of a muscle
needs its path length, so it lives in :mod:`bonemech.muscle.scaling`.
Points and wrap objects on offset frames that are rotated relative to their body are
scaled in the body frame (exact when the frame is not rotated, as in the Rajagopal and
gait2392 models).
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from bonemech.errors import ModelError
from bonemech.model.functions import LinearFunction, MultiplierFunction
from bonemech.model.joints import JOINT_TYPES
from bonemech.model.model import Body, Model, TransformAxis, WrapObject

__all__ = ["scale_factors_from_models", "scale_model", "scale_inertia"]


def _factors(factors: Mapping[str, object], model: Model) -> dict[int, np.ndarray]:
    out = {}
    names = model.body_names
    unknown = [b for b in factors if b not in names]
    if unknown:
        raise ModelError(f"scale factors name bodies that model {model.name!r} lacks: {', '.join(unknown)}")
    for b, s in factors.items():
        s = np.asarray(s, dtype=float).reshape(-1)
        if s.size == 1:
            s = np.repeat(s, 3)
        if s.shape != (3,) or not np.isfinite(s).all() or (s == 0).any():
            raise ModelError(f"scale factors of body {b!r} must be three finite non-zero numbers, found {s}")
        out[names.index(b)] = s
    out.pop(0, None)  # ground is never scaled
    return out


def scale_factors_from_models(generic: Model, scaled: Model, *, tol: float = 1e-8) -> dict[str, np.ndarray]:
    """The body scale factors that turn ``generic`` into ``scaled`` (a ScaleTool output).

    For every body and axis, the ratio of scaled to generic coordinates of its path
    points, of the joint frames attached to it and of its centre of mass (each
    component larger than 0.1 mm). The ratios must agree within ``tol`` (relative);
    an axis with no such component keeps a factor of 1.

    Raises
    ------
    ModelError
        Different bodies, muscles or path points, or ratios that disagree (the models
        are not related by a per-body scaling).
    """
    if generic.body_names != scaled.body_names:
        raise ModelError(f"{scaled.source or scaled.name}: bodies differ from {generic.source or generic.name}; "
                         f"scale factors relate two versions of the same model")
    samples: dict[int, list[list[float]]] = {b: [[], [], []] for b in range(generic.n_bodies)}

    def add(b, g, s):
        for k in range(3):
            if abs(g[k]) > 1e-4:
                samples[b][k].append(s[k] / g[k])

    smus = {m.name: m for m in scaled.muscles}
    for mg in generic.muscles:
        ms = smus.get(mg.name)
        if ms is None or len(ms.points) != len(mg.points):
            continue
        for pg, ps in zip(mg.points, ms.points):
            if pg.kind != "moving" and pg.body == ps.body:
                add(pg.body, pg.location, ps.location)
    sj = {j.name: j for j in scaled.joints}
    for jg in generic.joints:
        js = sj.get(jg.name)
        if js is None:
            continue
        add(jg.parent, jg.parent_p, js.parent_p)
        add(jg.child, jg.child_p, js.child_p)
    for bg, bs in zip(generic.bodies, scaled.bodies):
        add(generic.body_index(bg.name), bg.com, bs.com)
    out = {}
    for b in range(1, generic.n_bodies):
        s = np.ones(3)
        for k in range(3):
            r = np.asarray(samples[b][k])
            if r.size == 0:
                continue
            med = float(np.median(r))
            if np.max(np.abs(r - med)) > tol * abs(med):
                raise ModelError(
                    f"{scaled.source or scaled.name}: body {generic.body_names[b]!r}, axis {'xyz'[k]}: coordinates are "
                    f"not scaled by one factor (ratios {r.min():.9g} to {r.max():.9g}); the models differ by more than "
                    f"a scaling")
            s[k] = med
        out[generic.body_names[b]] = s
    return out


def scale_inertia(inertia: np.ndarray, mass: float, unscaled_mass: float, s: np.ndarray, scale_mass: bool) -> np.ndarray:
    """``Body::scaleInertialProperties`` of OpenSim 4.6: the inertia (3, 3) about the centre
    of mass after scaling by ``s`` (``mass`` is the mass after any mass scaling)."""
    I = np.array(inertia, dtype=float)
    m_factor = abs(s[0] * s[1] * s[2])
    if unscaled_mass <= np.finfo(float).eps:
        return np.zeros((3, 3))
    if np.isclose(s[0], s[1], rtol=1e-12, atol=0) and np.isclose(s[1], s[2], rtol=1e-12, atol=0):
        if scale_mass:
            I = I * m_factor
        return I * s[0] * s[0]
    # a cylinder about its smallest principal term, inertia taken about one end
    d = np.diag(I)
    if d[0] <= d[1]:
        axis = 0 if d[0] <= d[2] else 2
    else:
        axis = 1 if d[1] <= d[2] else 2
    term = 2.0 * I[axis, axis] / unscaled_mass
    radius = np.sqrt(term) if term >= 0 else 0.0
    oa = 1 if axis == 0 else 0
    term = 12.0 * (I[oa, oa] - 0.25 * unscaled_mass * radius * radius) / unscaled_mass
    length = np.sqrt(term) if term >= 0 else 0.0
    length *= s[axis]
    others = [k for k in range(3) if k != axis]
    rad_sqr = radius * s[others[0]] * radius * s[others[1]]
    out = I.copy()
    for k in range(3):
        out[k, k] = 0.5 * mass * rad_sqr if k == axis else mass * (length * length / 12.0 + 0.25 * rad_sqr)
    for i in range(3):
        for j in range(3):
            if i != j:
                out[i, j] = I[i, j] * s[i] * s[j] * (m_factor if scale_mass else 1.0)
    return out


def _scale_function(f, factor: float):
    if isinstance(f, MultiplierFunction):
        return MultiplierFunction(f.function, f.scale * factor)
    return MultiplierFunction(f, factor)


def _scale_wrap(w: WrapObject, s: np.ndarray) -> WrapObject:
    R = np.asarray(w.R, dtype=float)
    loc = [np.linalg.norm(R[:, k] * s) for k in range(3)]
    dims = tuple(float(d) for d in w.dimensions)
    if w.kind == "WrapCylinder":
        dims = (dims[0] * 0.5 * (loc[0] + loc[1]), dims[1] * loc[2]) + dims[2:]
    elif w.kind == "WrapSphere":
        dims = (dims[0] * float(np.sum(s)) / 3.0,) + dims[1:]
    elif w.kind == "WrapEllipsoid":
        dims = tuple(d * loc[k] for k, d in enumerate(dims[:3])) + dims[3:]
    elif w.kind == "WrapTorus":
        f = 0.5 * (loc[0] + loc[1])
        dims = tuple(d * f for d in dims[:2]) + dims[2:]
    else:
        raise ModelError(f"wrap object {w.name!r}: no scaling rule for {w.kind!r}")
    return dataclasses.replace(w, p=np.asarray(w.p, dtype=float) * s, dimensions=dims)


def scale_model(model: Model, factors: Mapping[str, object], *, mass: float | None = None,
                preserve_mass_distribution: bool = True, name: str | None = None) -> Model:
    """A new model scaled by per-body factors, as OpenSim's ``Model::scale``.

    Parameters
    ----------
    model : Model
    factors : mapping of body name -> (3,) or scalar
        Bodies left out are not scaled (OpenSim's "no scale set entry").
    mass : float, optional
        Subject mass, kg: every body's mass (and inertia) is then multiplied by one
        factor so that the total equals it.
    preserve_mass_distribution : bool
        ScaleTool's option: keep the bodies' masses (only the final total-mass
        factor applies); otherwise masses also scale with ``|sx sy sz|``.
    name : str, optional
        Name of the new model.

    Returns
    -------
    Model
        Same structure and muscle parameters; geometry and mass properties scaled.
    """
    sf = _factors(factors, model)
    scale_mass = not preserve_mass_distribution
    # bodies: centre of mass, inertia, mass
    bodies = [model.bodies[0]]
    for b, bd in enumerate(model.bodies[1:], start=1):
        s = sf.get(b)
        if s is None:
            bodies.append(bd)
            continue
        m_new = bd.mass * abs(s[0] * s[1] * s[2]) if scale_mass else bd.mass
        I = scale_inertia(bd.inertia, m_new, bd.mass, s, scale_mass)
        bodies.append(Body(bd.name, float(m_new), np.asarray(bd.com, float) * s, I))
    if mass is not None:
        if not (np.isfinite(mass) and mass > 0):
            raise ModelError(f"scale_model: subject mass must be a positive number of kg, found {mass!r}")
        total = sum(b.mass for b in bodies)
        if total > 0:
            k = float(mass) / total
            bodies = [bodies[0]] + [Body(b.name, b.mass * k, b.com, b.inertia * k) for b in bodies[1:]]
    # joints: frame offsets and CustomJoint translation functions
    joints = []
    for j in model.joints:
        sp, sc = sf.get(j.parent), sf.get(j.child)
        axes = list(j.axes)
        jt = JOINT_TYPES.get(j.kind)
        if sp is not None and jt is not None and jt.scales_translation_functions:
            new = []
            for ax in axes:
                f = ax.function
                if ax.kind == "translation" and not (
                        isinstance(f, LinearFunction) and f.slope == 1.0 and f.intercept == 0.0):
                    factor = float(np.abs(np.asarray(ax.axis, float)) @ sp)
                    ax = TransformAxis(ax.kind, ax.axis, ax.coordinate, _scale_function(f, factor), ax.slot)
                new.append(ax)
            axes = new
        joints.append(dataclasses.replace(
            j, parent_p=np.asarray(j.parent_p, float) * (sp if sp is not None else 1.0),
            child_p=np.asarray(j.child_p, float) * (sc if sc is not None else 1.0), axes=tuple(axes)))
    for c in model.couplers:
        dep = model.coordinates[c.dependent]
        if not dep.is_rotational and sf.get(model.joints[dep.joint].parent) is not None:
            raise ModelError(f"coupler {c.name!r}: scaling a translational dependent coordinate is not supported "
                             f"(OpenSim scales it only for uniform factors)")
    # muscle path points
    muscles = []
    for mu in model.muscles:
        pts = []
        for pt in mu.points:
            s = sf.get(pt.body)
            if s is None:
                pts.append(pt)
            elif pt.kind == "moving":
                fs = tuple(_scale_function(f, s[ax]) if pt.moving_coordinates[ax] >= 0 else f
                           for ax, f in enumerate(pt.moving_functions))
                pts.append(dataclasses.replace(pt, location=np.asarray(pt.location, float) * s, moving_functions=fs))
            else:
                pts.append(dataclasses.replace(pt, location=np.asarray(pt.location, float) * s))
        muscles.append(dataclasses.replace(mu, points=tuple(pts)))
    wraps = tuple(_scale_wrap(w, sf[w.body]) if w.body in sf else w for w in model.wrap_objects)
    extras = {k: v for k, v in model.extras.items() if k != "_cache"}
    extras["scale_factors"] = {model.body_names[b]: s.copy() for b, s in sf.items()}
    return dataclasses.replace(
        model, name=name or model.name, bodies=tuple(bodies), joints=tuple(joints), muscles=tuple(muscles),
        wrap_objects=wraps, extras=extras, source=f"{model.source or model.name} (scaled)")
