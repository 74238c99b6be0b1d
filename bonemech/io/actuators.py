"""OpenSim actuator sets (ForceSet files of reserve and residual actuators).

Reads and writes ``<ForceSet>`` files holding ``CoordinateActuator``,
``PointActuator`` and ``TorqueActuator`` elements, as used by OpenSim's
StaticOptimization, CMC and RRA setups (``force_set_files``).

Semantics carried over from OpenSim 4.6 (checked against ``opensim.ForceSet``):

* A ``<defaults>`` block holds one template per type (``name="default"``);
  properties an object omits take the template's value, then OpenSim's own
  default. OpenSim's own defaults: ``optimal_force`` 1, ``min_control`` -inf,
  ``max_control`` +inf; PointActuator ``point`` (0, 0, 0),
  ``point_is_global`` false, ``direction`` (1, 0, 0), ``force_is_global``
  false; TorqueActuator ``axis`` (0, 0, 1), ``torque_is_global`` true,
  ``bodyB`` optional.
  OpenSim keeps the templates in process-global state (Object::registerType, called by
  Object::updateDefaultObjectsFromXMLNode for the ``<defaults>`` of a document's root
  element): a template a document defines replaces the one registered before,
  property by property, and stays for every document read later. An AnalyzeTool
  reads the model file first and then its ``force_set_files``, so the actuators of
  those files take the *model's* templates (``<Model><defaults>``, kept by the importer
  in ``model.extras["actuator_defaults"]``) where their own file has none: pass
  ``defaults=actuator_defaults(model)`` to :func:`read_actuators` /
  :func:`read_actuator_files` for that. (The Rajagopal models' templates make
  PointActuators ``force_is_global``: residual forces along ground axes.) Without
  ``defaults`` a file is read on its own, as a fresh OpenSim process reads it.
* ``isDisabled=true`` (3.x) or ``appliesForce=false`` (4.x) disables an actuator.
* The actuator's force is ``control * optimal_force`` (N or N m).
* Legacy files (OpenSim 1.x/2.x): the root may be ``<ActuatorSet>`` (renamed
  ``ForceSet``) and the elements ``GeneralizedForce``, ``Force`` and ``Torque``
  (renamed ``CoordinateActuator``, ``PointActuator``, ``TorqueActuator``;
  RegisterTypes_osimActuators.cpp / RegisterTypes_osimSimulation.cpp). A
  document older than version 10905 (a file without an ``<OpenSimDocument>``
  root counts as 10500, XMLDocument.cpp) is upgraded as
  PointActuator::updateFromXMLNode and TorqueActuator::updateFromXMLNode do:
  PointActuator ``body_B`` -> ``body``, ``point_B`` -> ``point``,
  ``direction_A`` -> ``direction``, ``force_is_global`` true unless given, and
  the direction negated; TorqueActuator ``body_B`` -> ``bodyA``, ``body_A`` ->
  ``bodyB``, ``direction_A`` -> ``axis``, the axis negated. The negation applies
  to every Point/TorqueActuator of such a document, renamed or not, as in
  OpenSim 4.6. Old-style ``<defaults>`` templates (``<Force name="default">``
  and the like) are not applied, and ``min_force``/``max_force``/``point_A``
  are not read: OpenSim 4.6 does neither (checked with ``opensim.ForceSet``);
  a warning names the legacy properties dropped.

Array shapes: ``ActuatorSet.optimal_force`` etc. are (n_actuators,), file order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np

from bonemech.errors import DataError
from bonemech.io.external_loads import check_opensim_name
from bonemech.io.values import XML_BOOL, parse_bool
from bonemech.io.xml import Node, parse_xml

__all__ = [
    "CoordinateActuator",
    "PointActuator",
    "TorqueActuator",
    "Actuator",
    "ActuatorSet",
    "read_actuators",
    "write_actuators",
]

_INF = math.inf


@dataclass(frozen=True)
class CoordinateActuator:
    """A generalised force on one coordinate: ``tau = control * optimal_force``.

    ``optimal_force`` in N m (rotational) or N (translational).
    """

    name: str
    coordinate: str
    optimal_force: float = 1.0
    min_control: float = -_INF
    max_control: float = _INF
    enabled: bool = True
    line: int = 0


@dataclass(frozen=True)
class PointActuator:
    """A force ``control * optimal_force`` (N) along ``direction`` at ``point`` of ``body``.

    ``point`` (3,) m is in the body frame unless ``point_is_global``; ``direction``
    (3,) is in the body frame unless ``force_is_global`` (OpenSim normalises it).
    """

    name: str
    body: str
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    point_is_global: bool = False
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    force_is_global: bool = False
    optimal_force: float = 1.0
    min_control: float = -_INF
    max_control: float = _INF
    enabled: bool = True
    line: int = 0


@dataclass(frozen=True)
class TorqueActuator:
    """A torque ``control * optimal_force`` (N m) about ``axis`` on ``bodyA``, opposite on ``bodyB``.

    ``axis`` (3,) is in ground if ``torque_is_global`` else in bodyA's frame.
    ``bodyB`` is ``None`` when the file gives none.
    """

    name: str
    bodyA: str
    bodyB: str | None = None
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    torque_is_global: bool = True
    optimal_force: float = 1.0
    min_control: float = -_INF
    max_control: float = _INF
    enabled: bool = True
    line: int = 0


Actuator = Union[CoordinateActuator, PointActuator, TorqueActuator]
_TYPES = {"CoordinateActuator": CoordinateActuator, "PointActuator": PointActuator, "TorqueActuator": TorqueActuator}
#: OpenSim's renamed actuator types (Object::renameType in RegisterTypes_osimActuators.cpp).
LEGACY_TYPE_NAMES = {"GeneralizedForce": "CoordinateActuator", "Force": "PointActuator", "Torque": "TorqueActuator"}
#: Documents older than this get the 1.x -> 2.x actuator upgrade (PointActuator.cpp, TorqueActuator.cpp).
_LEGACY_ACTUATOR_VERSION = 10905
# property renames of that upgrade: new name -> old name
_LEGACY_RENAMES = {
    "PointActuator": {"body": "body_B", "point": "point_B", "direction": "direction_A"},
    "TorqueActuator": {"bodyA": "body_B", "bodyB": "body_A", "axis": "direction_A"},
}
# legacy properties that OpenSim 4.6 no longer reads
_LEGACY_DROPPED = ("min_force", "max_force", "point_A")


def actuator_type(tag: str) -> str | None:
    """The OpenSim 4 actuator class an element tag stands for (legacy names
    included), or None if it is not one of the three actuator types."""
    tag = LEGACY_TYPE_NAMES.get(tag, tag)
    return tag if tag in _TYPES else None


def document_version(root: Node) -> int:
    """OpenSim's document version: the ``Version`` attribute of ``<OpenSimDocument>``,
    10500 for a file without that root (XMLDocument::updateDocumentVersion)."""
    if root.tag != "OpenSimDocument":
        return 10500
    try:
        return int(root.attrib.get("Version", "10500"))
    except ValueError:
        raise DataError(f"{root.describe()}: Version attribute must be an integer, found "
                        f"{root.attrib.get('Version')!r}") from None


@dataclass(frozen=True, eq=False)
class ActuatorSet:
    """Actuators in file order, with per-type views and bound arrays.

    Attributes
    ----------
    actuators : tuple of Actuator
        All actuators in file order (disabled ones included).
    name : str
        The ForceSet's name.
    path : str or None
        The file read.
    """

    actuators: tuple[Actuator, ...]
    name: str = "actuators"
    path: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "actuators", tuple(self.actuators))
        names = [a.name for a in self.actuators]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DataError(f"{self.path or 'ActuatorSet'}: duplicate actuator names {dup}; names must be unique")

    def __len__(self) -> int:
        return len(self.actuators)

    def __iter__(self):
        return iter(self.actuators)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actuators)

    def get(self, name: str) -> Actuator:
        """The actuator called ``name``; DataError if absent."""
        for a in self.actuators:
            if a.name == name:
                return a
        raise DataError(f"{self.path or 'ActuatorSet'}: no actuator named '{name}'; have {list(self.names)}")

    def _column(self, attr: str, dtype=float) -> np.ndarray:
        return np.array([getattr(a, attr) for a in self.actuators], dtype=dtype)

    @property
    def optimal_force(self) -> np.ndarray:
        """(n_actuators,) optimal forces, N or N m."""
        return self._column("optimal_force")

    @property
    def min_control(self) -> np.ndarray:
        """(n_actuators,) lower control bounds (-inf if unbounded)."""
        return self._column("min_control")

    @property
    def max_control(self) -> np.ndarray:
        """(n_actuators,) upper control bounds (+inf if unbounded)."""
        return self._column("max_control")

    @property
    def enabled(self) -> np.ndarray:
        """(n_actuators,) bool."""
        return self._column("enabled", bool)

    def _of_type(self, kind: type) -> list:
        return [a for a in self.actuators if isinstance(a, kind)]

    @property
    def coordinate_actuators(self) -> list[CoordinateActuator]:
        return self._of_type(CoordinateActuator)

    @property
    def point_actuators(self) -> list[PointActuator]:
        return self._of_type(PointActuator)

    @property
    def torque_actuators(self) -> list[TorqueActuator]:
        return self._of_type(TorqueActuator)


# --- reading ---------------------------------------------------------------------------------


class _Props:
    """Property lookup on an object element, falling back to its type's <defaults>
    templates (the latest registered first).

    ``renames`` maps a property to its legacy name, looked up first (OpenSim's
    XMLDocument::renameChildNode renames the old element when it is there)."""

    def __init__(self, node: Node, template, renames: dict[str, str] | None = None):
        self.node = node
        self.templates = () if template is None else (template,) if isinstance(template, Node) else tuple(template)
        self.renames = renames or {}

    def own(self, tag: str) -> Node | None:
        """The element's own property (legacy name first), no template."""
        old = self.renames.get(tag)
        n = self.node.find(old) if old else None
        return self.node.find(tag) if n is None else n

    def raw(self, tag: str) -> Node | None:
        n = self.own(tag)
        for t in self.templates:
            if n is not None:
                break
            n = t.find(tag)
        return n

    def text(self, tag: str, default: str | None = None) -> str | None:
        n = self.raw(tag)
        return default if n is None else n.text

    def number(self, tag: str, default: float) -> float:
        n = self.raw(tag)
        if n is None:
            return default
        try:
            return float(n.text)  # accepts 'inf', '-Inf', '-infinity'
        except ValueError:
            raise DataError(
                f"{n.describe()} in {self.node.describe()}: expected a number, found {n.text!r}"
            ) from None

    def flag(self, tag: str, default: bool) -> bool:
        n = self.raw(tag)
        if n is None:
            return default
        return parse_bool(n.text, f"{n.describe()} in {self.node.describe()}", XML_BOOL)

    def vec3(self, tag: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        n = self.raw(tag)
        if n is None:
            return default
        parts = n.text.split()
        try:
            vals = tuple(float(s) for s in parts)
        except ValueError:
            vals = ()
        if len(vals) != 3:
            raise DataError(
                f"{n.describe()} in {self.node.describe()}: expected 3 numbers, found {n.text.strip()!r}"
            )
        return vals  # type: ignore[return-value]


def _required(props: _Props, tag: str, what: str) -> str:
    v = (props.text(tag) or "").strip()
    if not v:
        raise DataError(f"{props.node.describe()}: <{tag}> is missing or empty; name the {what}")
    return v


def _parse_one(node: Node, template: Node | None, version: int = 40000):
    kind = actuator_type(node.tag)
    legacy = version < _LEGACY_ACTUATOR_VERSION and kind in _LEGACY_RENAMES
    pr = _Props(node, template, _LEGACY_RENAMES[kind] if legacy else None)
    if not node.name:
        raise DataError(f"{node.describe()}: actuator without a name attribute")
    enabled = pr.flag("appliesForce", True) and not pr.flag("isDisabled", False)
    common = dict(
        name=node.name,
        optimal_force=pr.number("optimal_force", 1.0),
        min_control=pr.number("min_control", -_INF),
        max_control=pr.number("max_control", _INF),
        enabled=enabled,
        line=node.line,
    )
    if common["min_control"] > common["max_control"]:
        raise DataError(
            f"{node.describe()}: min_control {common['min_control']} exceeds max_control "
            f"{common['max_control']}; swap or fix the bounds"
        )
    # the 1.x upgrade negates the direction / axis after reading it (default included)
    sign = -1.0 if legacy else 1.0
    if kind == "CoordinateActuator":
        return CoordinateActuator(coordinate=_required(pr, "coordinate", "coordinate it drives"), **common)
    if kind == "PointActuator":
        d = pr.vec3("direction", (1.0, 0.0, 0.0))
        return PointActuator(
            body=_required(pr, "body", "body it pushes on"),
            point=pr.vec3("point", (0.0, 0.0, 0.0)),
            point_is_global=pr.flag("point_is_global", False),
            direction=tuple(sign * x for x in d),
            # the upgrade sets force_is_global after the template was copied: only the element's own value beats it
            force_is_global=(_Props(node, None).flag("force_is_global", True) if legacy
                             else pr.flag("force_is_global", False)),
            **common,
        )
    body_b = (pr.text("bodyB") or "").strip() or None
    ax = pr.vec3("axis", (0.0, 0.0, 1.0))
    return TorqueActuator(
        bodyA=_required(pr, "bodyA", "body it acts on"),
        bodyB=body_b,
        axis=tuple(sign * x for x in ax),
        torque_is_global=pr.flag("torque_is_global", True),
        **common,
    )


def _detached(n: Node) -> Node:
    """A copy of an element and its children without the rest of its document."""
    c = Node(n.tag, dict(n.attrib), n.line, n.source, [], None, list(n._text))
    for ch in n.children:
        cc = _detached(ch)
        cc.parent = c
        c.children.append(cc)
    return c


def defaults_templates(defaults: Node | None, inherited: dict | None = None) -> dict[str, tuple[Node, ...]]:
    """OpenSim's registry of actuator templates after a document's ``<defaults>`` block.

    Parameters
    ----------
    defaults : Node or None
        A ``<defaults>`` element: its templates under the OpenSim 4 actuator type names
        apply; legacy-named ones do not (as in OpenSim 4.6); other types are ignored.
    inherited : dict, optional
        The registry before this document (e.g. :func:`actuator_defaults` of the model).

    Returns
    -------
    dict
        Type name -> templates, the latest first (a property missing from one is looked
        up in the next, as OpenSim builds each new template from the previous one).
    """
    out = dict(inherited or {})
    if defaults is not None:
        for t in defaults.children:
            if t.tag in _TYPES:
                out[t.tag] = (_detached(t),) + tuple(out.get(t.tag, ()))
    return out


def actuator_defaults(model) -> dict[str, tuple[Node, ...]]:
    """The actuator templates of a model file's ``<defaults>`` (read by
    :func:`bonemech.io.osim.read_osim`); empty for a model built in code."""
    d = model.extras.get("actuator_defaults") if isinstance(getattr(model, "extras", None), dict) else None
    return dict(d or {})


def parse_actuator_elements(elements, defaults: Node | None, version: int, source: str,
                            inherited: dict | None = None) -> tuple:
    """Actuators from ForceSet ``<objects>`` elements of the three actuator types.

    Parameters
    ----------
    elements : iterable of Node
        Elements whose tag is an actuator type (legacy names included).
    defaults : Node or None
        The document's ``<defaults>`` block (see :func:`defaults_templates`).
    version : int
        The document version (:func:`document_version`).
    source : str
        File name, for the warning about dropped legacy properties.
    inherited : dict, optional
        Templates registered before this document (:func:`defaults_templates`).
    """
    import warnings

    templates = defaults_templates(defaults, inherited)
    acts, dropped = [], set()
    for n in elements:
        kind = actuator_type(n.tag)
        if kind is None:
            raise DataError(f"{n.describe()}: <{n.tag}> is not an actuator type; expected one of {', '.join(_TYPES)}")
        acts.append(_parse_one(n, templates.get(kind), version))
        if n.tag in LEGACY_TYPE_NAMES or version < _LEGACY_ACTUATOR_VERSION:
            dropped.update(t for t in _LEGACY_DROPPED if n.find(t) is not None and n.find(t).text.strip())
    if dropped:
        warnings.warn(
            f"{source}: legacy actuator properties {', '.join(sorted(dropped))} are not used, as OpenSim 4 "
            f"does not use them (control bounds are min_control/max_control, default unbounded)",
            UserWarning, stacklevel=3)
    return tuple(acts)


def read_actuators(path: str | Path, defaults: dict | None = None) -> ActuatorSet:
    """Read an OpenSim ForceSet file of Coordinate-, Point- and TorqueActuators.

    Parameters
    ----------
    path : str or Path
    defaults : dict, optional
        Templates registered before this file (:func:`actuator_defaults` of the model
        an OpenSim tool loaded first); the file's own ``<defaults>`` come before them.

    Returns
    -------
    ActuatorSet
        Actuators in file order; omitted properties follow the file's
        ``<defaults>``, then ``defaults``, then OpenSim's defaults.

    Raises
    ------
    DataError
        Missing file, no ``<ForceSet>``, an element type other than the three
        supported (named with its name and line), a missing coordinate/body, a
        malformed number or vector.
    """
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of a ForceSet .xml file")
    return _read_file(path, defaults)[0]


def _read_file(path, inherited: dict | None):
    """(the file's ActuatorSet, the template registry after reading it)."""
    p = Path(path)
    root = parse_xml(p)
    sets = ("ForceSet", "ActuatorSet")  # ActuatorSet: the 1.x/2.x name (renamed ForceSet)
    fs = root if root.tag in sets else next((n for n in root.iter() if n.tag in sets), None)
    if fs is None:
        raise DataError(f"{p}: no <ForceSet> element found (root is <{root.tag}>); expected an OpenSim ForceSet file")
    objects = fs.find("objects")
    elements = [] if objects is None else objects.children
    for n in elements:
        if actuator_type(n.tag) is None:
            raise DataError(
                f"{n.describe()}: unsupported element type <{n.tag}> named '{n.name}'; an "
                f"actuator file may hold only {', '.join(_TYPES)} (or their legacy names "
                f"{', '.join(LEGACY_TYPE_NAMES)}); remove it or move it to the model"
            )
    acts = parse_actuator_elements(elements, fs.find("defaults"), document_version(root), str(p), inherited)
    return ActuatorSet(actuators=acts, name=fs.name or p.stem, path=str(p)), defaults_templates(fs.find("defaults"), inherited)


# --- writing ---------------------------------------------------------------------------------


def _num(x: float) -> str:
    if math.isinf(x):
        return "Inf" if x > 0 else "-Inf"
    if math.isnan(x):
        raise DataError("cannot write NaN as an actuator property")
    return repr(float(x))


def _vec(v) -> str:
    return " ".join(_num(float(x)) for x in v)


def write_actuators(path: str | Path, actuator_set: ActuatorSet) -> Path:
    """Write a ForceSet file (OpenSim 4 layout) that OpenSim reads back.

    Every property is written explicitly (no ``<defaults>``), with full precision.

    Parameters
    ----------
    path : str or Path
    actuator_set : ActuatorSet

    Returns
    -------
    Path
    """
    from xml.sax.saxutils import escape, quoteattr  # deferred: it imports urllib, http, email

    p = Path(path)
    lines = [
        '<?xml version="1.0" encoding="UTF-8" ?>',
        '<OpenSimDocument Version="40000">',
        f"\t<ForceSet name={quoteattr(actuator_set.name or 'actuators')}>",
        "\t\t<objects>",
    ]

    def tag(name, value):
        return f"\t\t\t\t<{name}>{escape(str(value))}</{name}>"

    for a in actuator_set.actuators:
        check_opensim_name(a.name, f"{p}: actuator")
        kind = type(a).__name__
        lines.append(f"\t\t\t<{kind} name={quoteattr(a.name)}>")
        lines.append(tag("appliesForce", "true" if a.enabled else "false"))
        lines.append(tag("min_control", _num(a.min_control)))
        lines.append(tag("max_control", _num(a.max_control)))
        if isinstance(a, CoordinateActuator):
            lines.append(tag("coordinate", a.coordinate))
        elif isinstance(a, PointActuator):
            lines += [
                tag("body", a.body),
                tag("point", _vec(a.point)),
                tag("point_is_global", str(a.point_is_global).lower()),
                tag("direction", _vec(a.direction)),
                tag("force_is_global", str(a.force_is_global).lower()),
            ]
        elif isinstance(a, TorqueActuator):
            lines.append(tag("bodyA", a.bodyA))
            if a.bodyB:
                lines.append(tag("bodyB", a.bodyB))
            lines += [tag("torque_is_global", str(a.torque_is_global).lower()), tag("axis", _vec(a.axis))]
        else:
            raise DataError(f"{p}: cannot write actuator of type {kind}; expected one of {', '.join(_TYPES)}")
        lines.append(tag("optimal_force", _num(a.optimal_force)))
        lines.append(f"\t\t\t</{kind}>")
    lines += ["\t\t</objects>", "\t\t<groups />", "\t</ForceSet>", "</OpenSimDocument>", ""]
    from bonemech.io.outputs import write_text

    write_text(p, "\n".join(lines))
    return p


def model_actuators(model) -> ActuatorSet:
    """The actuators of a model's own ForceSet (read by :func:`bonemech.io.osim.read_osim`);
    an empty set for a model built in code without them."""
    a = model.extras.get("actuators") if isinstance(getattr(model, "extras", None), dict) else None
    if a is None:
        return ActuatorSet((), name="model", path=getattr(model, "source", None) or None)
    if not isinstance(a, ActuatorSet):
        raise DataError(f"model {model.name!r}: extras['actuators'] must be an ActuatorSet, found {type(a).__name__}")
    return a


def combine_actuator_sets(*sets: ActuatorSet | None) -> ActuatorSet:
    """One set from several, in order (OpenSim appends force set files to the model's
    ForceSet); duplicate names are refused by :class:`ActuatorSet`."""
    acts = [a for s in sets if s is not None for a in s.actuators]
    paths = [s.path for s in sets if s is not None and s.path and len(s)]
    return ActuatorSet(tuple(acts), name="actuators", path=", ".join(paths) or None)


def read_actuator_files(actuators, defaults: dict | None = None) -> ActuatorSet | None:
    """One :class:`ActuatorSet` from a ForceSet file, several files (in order), or an
    ActuatorSet already read; None stays None.

    ``defaults``: templates registered before the first file (:func:`actuator_defaults`
    of the model); each file's ``<defaults>`` stay registered for the files after it,
    as in one OpenSim process."""
    if actuators is None:
        return None
    if isinstance(actuators, ActuatorSet):
        return actuators
    from bonemech.errors import expect_type

    accepted = "a path (str or Path) of a ForceSet .xml file, a list of them, or an ActuatorSet"
    if not isinstance(actuators, (str, Path)):
        expect_type("actuators", actuators, (list, tuple), accepted)
        for a in actuators:
            expect_type("actuators", a, (str, Path), accepted)
    files = [actuators] if isinstance(actuators, (str, Path)) else list(actuators)
    if not files:
        return None
    acts, reg = [], dict(defaults or {})
    for f in files:
        one, reg = _read_file(f, reg)
        acts.extend(one.actuators)
    return ActuatorSet(tuple(acts), name="actuators", path=", ".join(str(f) for f in files))
