"""OpenSim ExternalLoads files: read, sample in time, write.

An ExternalLoads XML lists ``ExternalForce`` elements and names one data file
(.mot/.sto) holding their columns. Each force reads three columns for the force
vector, optionally three for the application point and three for a torque.
Shapes of sampled values: (n_times, 3) each, SI units (N, m, N m), expressed in
the bodies the file names (``force_expressed_in_body``, ``point_expressed_in_body``).

Conventions carried over from OpenSim (ExternalForce.cpp and Storage.cpp in
opensim-core):

* An identifier is a column-label *prefix*: every column whose label starts
  with it belongs to the vector, in file order, and there must be exactly
  three (``ground_force_v`` -> ``ground_force_vx``, ``_vy``, ``_vz``).
* An empty point identifier means the force acts at the origin of the applied
  body; an empty torque identifier means no torque.
* Time interpolation: with 4 or more rows OpenSim fits a ``GCVSpline`` of
  degree 3 with zero error variance, i.e. no smoothing; Woltring's GCVSPL with
  zero smoothing is the *natural* interpolating cubic spline (second
  derivative zero at both ends). We use
  :class:`bonemech.model.splines.NaturalCubicSpline`, which is that spline; it agrees with
  ``ExternalForce.getForceAtTime`` to ~1e-13 relative. With 2 or 3 rows OpenSim
  interpolates linearly, with 1 row it is constant; we do the same.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonemech.errors import DataError
from bonemech.io.storage import Storage, read_storage, write_storage
from bonemech.io.values import YES_NO_BOOL, parse_bool
from bonemech.io.xml import Node, parse_xml

__all__ = [
    "ExternalForce",
    "ExternalLoads",
    "ExternalForceSample",
    "read_external_loads",
    "write_external_loads",
]


@dataclass(frozen=True)
class ExternalForce:
    """One ``<ExternalForce>`` element.

    Attributes
    ----------
    name : str
    applied_to_body : str
        Body the force and torque act on.
    force_expressed_in_body : str
        Frame of the force and torque vectors (usually ``ground``).
    point_expressed_in_body : str
        Frame of the application point (usually ``ground``).
    force_identifier, point_identifier, torque_identifier : str
        Column-label prefixes; empty means "not given".
    data_source_name : str
        As in the file (OpenSim 4 ignores it when ``datafile`` is set).
    enabled : bool
        False if the file says ``appliesForce=false`` (4.x) or
        ``isDisabled=true`` (3.x).
    line : int
        Line of the element in its file (0 when built in code).
    """

    name: str
    applied_to_body: str
    force_expressed_in_body: str = "ground"
    point_expressed_in_body: str = "ground"
    force_identifier: str = ""
    point_identifier: str = ""
    torque_identifier: str = ""
    data_source_name: str = "Unassigned"
    enabled: bool = True
    line: int = 0

    @property
    def applies_force(self) -> bool:
        return bool(self.force_identifier)

    @property
    def specifies_point(self) -> bool:
        return bool(self.point_identifier)

    @property
    def applies_torque(self) -> bool:
        return bool(self.torque_identifier)


@dataclass(frozen=True, eq=False)
class ExternalForceSample:
    """Values of one external force at requested times.

    Attributes
    ----------
    name, applied_to_body, force_expressed_in_body, point_expressed_in_body : str
        Copied from the :class:`ExternalForce`.
    time : ndarray, shape (n,)
        Requested times, s.
    force : ndarray, shape (n, 3)
        Force, N, in ``force_expressed_in_body`` (zeros if no force identifier).
    point : ndarray, shape (n, 3)
        Application point, m, in ``point_expressed_in_body``; zeros if no point
        identifier (OpenSim then applies the force at the applied body's origin).
    torque : ndarray, shape (n, 3)
        Free torque, N m, in ``force_expressed_in_body`` (zeros if none).
    specifies_point : bool
        Whether ``point`` came from data.
    """

    name: str
    applied_to_body: str
    force_expressed_in_body: str
    point_expressed_in_body: str
    time: np.ndarray
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray
    specifies_point: bool


def _columns_for_identifier(data: Storage, identifier: str) -> list[int]:
    # Prefix match in file order, as Storage::getColumnIndicesForIdentifier.
    return [i for i, lab in enumerate(data.labels) if lab.startswith(identifier)]


@dataclass(frozen=True, eq=False)
class ExternalLoads:
    """An ExternalLoads set with its data.

    Attributes
    ----------
    forces : tuple of ExternalForce
        In file order (disabled ones included; :meth:`sample` skips them).
    data : Storage
        The data file's table.
    datafile : str or None
        Absolute path of the data file (``None`` if built in code and not yet written).
    kinematics_file : str or None
        ``external_loads_model_kinematics_file`` resolved to an absolute path (OpenSim
        3.x used it to re-express points; OpenSim 4 ignores it).
    lowpass_cutoff_frequency_for_load_kinematics : float
        Hz; negative means no filtering (OpenSim's default -1).
    name : str
    path : str or None
        The XML file read.
    """

    forces: tuple[ExternalForce, ...]
    data: Storage
    datafile: str | None = None
    kinematics_file: str | None = None
    lowpass_cutoff_frequency_for_load_kinematics: float = -1.0
    name: str = "externalloads"
    path: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "forces", tuple(self.forces))
        names = [f.name for f in self.forces]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DataError(f"{self._source()}: duplicate ExternalForce names {dup}; names must be unique")
        cols: dict[str, dict[str, list[int]]] = {}
        for f in self.forces:
            cols[f.name] = self._resolve(f)
        object.__setattr__(self, "_cols", cols)
        object.__setattr__(self, "_spline", None)

    def _source(self) -> str:
        return self.path or self.datafile or self.data.path or "ExternalLoads"

    def _resolve(self, f: ExternalForce) -> dict[str, list[int]]:
        where = f"{self.path}, line {f.line}" if (self.path and f.line) else self._source()
        datasrc = self.datafile or self.data.path or "the data table"
        if not f.force_identifier and not f.torque_identifier:
            raise DataError(
                f"{where}: ExternalForce '{f.name}' has neither a force_identifier nor a "
                f"torque_identifier; give at least one"
            )
        if f.point_identifier and not f.force_identifier:
            raise DataError(
                f"{where}: ExternalForce '{f.name}' gives a point_identifier "
                f"'{f.point_identifier}' but no force_identifier; a point needs a force"
            )
        out: dict[str, list[int]] = {}
        for kind, ident in (
            ("force", f.force_identifier),
            ("point", f.point_identifier),
            ("torque", f.torque_identifier),
        ):
            if not ident:
                continue
            idx = _columns_for_identifier(self.data, ident)
            if len(idx) != 3:
                found = [self.data.labels[i] for i in idx]
                raise DataError(
                    f"{where}: ExternalForce '{f.name}': {kind}_identifier '{ident}' must match "
                    f"exactly 3 columns of {datasrc} (labels starting with '{ident}', e.g. "
                    f"'{ident}x', '{ident}y', '{ident}z'), found {len(idx)}"
                    + (f" {found}" if found else "")
                    + "; fix the identifier or the column labels"
                )
            out[kind] = idx
        return out

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.forces)

    def force(self, name: str) -> ExternalForce:
        """The ExternalForce called ``name``; DataError if absent."""
        for f in self.forces:
            if f.name == name:
                return f
        raise DataError(f"{self._source()}: no ExternalForce named '{name}'; have {list(self.names)}")

    @property
    def time_range(self) -> tuple[float, float]:
        return float(self.data.time[0]), float(self.data.time[-1])

    def _interpolant(self):
        if self._spline is None:
            t = self.data.time
            y = self.data.data
            n = t.shape[0]
            if n == 0:
                raise DataError(f"{self._source()}: the data file has no rows")
            if n == 1:
                fn = lambda x: np.repeat(y[:1], np.size(x), axis=0)  # noqa: E731
            elif n <= 3:
                def fn(x):
                    return np.column_stack([np.interp(x, t, y[:, j]) for j in range(y.shape[1])])
            else:
                from bonemech.model.splines import NaturalCubicSpline

                fn = NaturalCubicSpline(t, y)  # callers clip the times to the data range
            object.__setattr__(self, "_spline", fn)
        return self._spline

    def sample(self, time, *, include_disabled: bool = False) -> tuple[ExternalForceSample, ...]:
        """Force, point and torque of every (enabled) force at the given times.

        Parameters
        ----------
        time : float or array_like, shape (n,)
            Times in s, within the data's time range.
        include_disabled : bool
            Also sample forces the file disables.

        Returns
        -------
        tuple of ExternalForceSample
            One per force, in file order.

        Raises
        ------
        DataError
            If a requested time lies outside the data range.
        """
        t = np.atleast_1d(np.asarray(time, dtype=float))
        if t.ndim != 1:
            raise DataError(f"time must be a scalar or 1-D array (n,), found shape {t.shape}")
        if not np.isfinite(t).all():
            raise DataError(f"{self._source()}: requested times must be finite")
        t0, t1 = self.time_range
        # A relative slack of 1e-12 absorbs round-off in times computed by callers.
        tol = 1e-12 * max(1.0, abs(t0), abs(t1))
        outside = (t < t0 - tol) | (t > t1 + tol)
        if outside.any():
            bad = t[outside]
            raise DataError(
                f"{self._source()}: requested time(s) {bad.min():.9g}..{bad.max():.9g} s lie "
                f"outside the data of {self.datafile or self.data.path or 'the loads'} "
                f"({t0:.9g} to {t1:.9g} s); ask only for times inside the recorded range"
            )
        tc = np.clip(t, t0, t1)
        values = np.asarray(self._interpolant()(tc)) if tc.size else np.zeros((0, len(self.data.labels)))
        out = []
        for f in self.forces:
            if not f.enabled and not include_disabled:
                continue
            cols = self._cols[f.name]
            zero = np.zeros((t.shape[0], 3))
            out.append(
                ExternalForceSample(
                    name=f.name,
                    applied_to_body=f.applied_to_body,
                    force_expressed_in_body=f.force_expressed_in_body,
                    point_expressed_in_body=f.point_expressed_in_body,
                    time=t,
                    force=values[:, cols["force"]] if "force" in cols else zero,
                    point=values[:, cols["point"]] if "point" in cols else zero.copy(),
                    torque=values[:, cols["torque"]] if "torque" in cols else zero.copy(),
                    specifies_point="point" in cols,
                )
            )
        return tuple(out)


# Characters OpenSim's Component::finalizeFromProperties refuses in a name.
_INVALID_NAME_CHARS = "\\*+ \t\n/"


def check_opensim_name(name: str, what: str) -> None:
    """DataError if ``name`` is empty or holds a character OpenSim rejects in component names."""
    bad = sorted({c for c in name if c in _INVALID_NAME_CHARS})
    if not name or bad:
        raise DataError(
            f"{what} name {name!r} is not a valid OpenSim name"
            + (f" (contains {bad})" if bad else " (empty)")
            + "; OpenSim rejects spaces, tabs, newlines and the characters \\ * + /; use e.g. underscores"
        )


def _text(node: Node, tag: str, default: str = "") -> str:
    v = node.findtext(tag)
    return default if v is None else v.strip()


def _bool(node: Node, tag: str, default: bool) -> bool:
    n = node.find(tag)
    if n is None:
        return default
    return parse_bool(n.text, n.describe(), YES_NO_BOOL)


def _resolve_path(folder: Path, value: str) -> Path:
    p = Path(value)
    return p if p.is_absolute() else (folder / p)


def read_external_loads(path: str | Path, *, datafile: str | Path | None = None) -> ExternalLoads:
    """Read an OpenSim ExternalLoads XML (3.x or 4.x layout) and its data file.

    Parameters
    ----------
    path : str or Path
        The XML file.
    datafile : str or Path, optional
        Use this data file instead of the one the XML names (as OpenSim's tools do
        when a setup overrides it).

    Returns
    -------
    ExternalLoads

    Raises
    ------
    DataError
        Missing XML or data file, no ``<ExternalLoads>`` element, an
        ``ExternalForce`` without a name or applied body, identifiers that do not
        match exactly three columns of the data file.
    """
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of an XML file")
    p = Path(path)
    root = parse_xml(p)
    src = str(p)
    el = root if root.tag == "ExternalLoads" else next(iter(root.iter("ExternalLoads")), None)
    if el is None:
        raise DataError(
            f"{src}: no <ExternalLoads> element found (root is <{root.tag}>); expected an "
            f"OpenSim ExternalLoads file"
        )
    objects = el.find("objects")
    nodes = [] if objects is None else objects.children
    forces = []
    for n in nodes:
        if n.tag != "ExternalForce":
            raise DataError(
                f"{n.describe()}: unsupported element in ExternalLoads; only <ExternalForce> "
                f"is supported (found <{n.tag}>)"
            )
        if not n.name:
            raise DataError(f"{n.describe()}: ExternalForce needs a name attribute")
        body = _text(n, "applied_to_body")
        if not body:
            raise DataError(f"{n.describe()}: <applied_to_body> is missing or empty; name the body the force acts on")
        enabled = _bool(n, "appliesForce", True) and not _bool(n, "isDisabled", False)
        forces.append(
            ExternalForce(
                name=n.name,
                applied_to_body=body,
                # OpenSim's documented default for both frames is ground.
                force_expressed_in_body=_text(n, "force_expressed_in_body") or "ground",
                point_expressed_in_body=_text(n, "point_expressed_in_body") or "ground",
                force_identifier=_text(n, "force_identifier"),
                point_identifier=_text(n, "point_identifier"),
                torque_identifier=_text(n, "torque_identifier"),
                data_source_name=_text(n, "data_source_name", "Unassigned"),
                enabled=enabled,
                line=n.line,
            )
        )
    folder = p.parent
    if datafile is not None:
        dpath = Path(datafile)
    else:
        df = _text(el, "datafile")
        if not df:
            raise DataError(
                f"{el.describe()}: <datafile> is missing or empty; name the .mot/.sto file "
                f"holding the force columns (relative to {folder})"
            )
        dpath = _resolve_path(folder, df)
    if not dpath.is_file():
        raise DataError(
            f"{src}: the data file '{dpath}' named by <datafile> does not exist; the path is "
            f"taken relative to the XML file's folder {folder}"
        )
    data = read_storage(dpath)
    kin = _text(el, "external_loads_model_kinematics_file")
    cutoff_txt = _text(el, "lowpass_cutoff_frequency_for_load_kinematics", "-1")
    try:
        cutoff = float(cutoff_txt)
    except ValueError:
        raise DataError(
            f"{src}: <lowpass_cutoff_frequency_for_load_kinematics> must be a number, found {cutoff_txt!r}"
        ) from None
    return ExternalLoads(
        forces=tuple(forces),
        data=data,
        datafile=str(dpath.resolve()),
        kinematics_file=str(_resolve_path(folder, kin).resolve()) if kin else None,
        lowpass_cutoff_frequency_for_load_kinematics=cutoff,
        name=el.name or p.stem,
        path=src,
    )


def write_external_loads(
    path: str | Path,
    loads: ExternalLoads,
    *,
    datafile: str | Path | None = None,
) -> Path:
    """Write an ExternalLoads XML (OpenSim 4 layout) that OpenSim reads.

    Parameters
    ----------
    path : str or Path
        The XML file to write.
    loads : ExternalLoads
        Forces and data.
    datafile : str or Path, optional
        Write ``loads.data`` to this .mot/.sto file and reference it. If omitted,
        the existing ``loads.datafile`` is referenced; if that is ``None`` the data
        are written beside the XML as ``<xml stem>_data.mot``.

    Returns
    -------
    Path
        The XML file. The data file path is written relative to the XML's folder
        when possible (OpenSim resolves it that way).
    """
    p = Path(path)
    folder = p.parent
    for f in loads.forces:
        check_opensim_name(f.name, f"{p}: ExternalForce")
    if datafile is None and loads.datafile is None:
        datafile = folder / f"{p.stem}_data.mot"
    if datafile is not None:
        dpath = Path(datafile)
        if not dpath.is_absolute():
            dpath = folder / dpath
        d = loads.data
        write_storage(dpath, d.time, d.labels, d.data, in_degrees=bool(d.in_degrees), name=d.name or None)
    else:
        dpath = Path(loads.datafile)
        if not dpath.is_file():
            raise DataError(f"{p}: the loads' data file {dpath} does not exist; pass datafile= to write the data")
    # Relative when the data sit at or below the XML's folder (portable), else absolute.
    try:
        ref = os.path.relpath(dpath.resolve(), folder.resolve())
    except ValueError:  # different drives on Windows
        ref = str(dpath.resolve())
    if ref.startswith(".."):
        ref = str(dpath.resolve())
    from xml.sax.saxutils import escape, quoteattr  # deferred: it imports urllib, http, email

    def tag(name, value):
        return f"\t\t\t\t<{name}>{escape(str(value))}</{name}>"

    lines = [
        '<?xml version="1.0" encoding="UTF-8" ?>',
        '<OpenSimDocument Version="40000">',
        f"\t<ExternalLoads name={quoteattr(loads.name)}>",
        "\t\t<objects>",
    ]
    for f in loads.forces:
        lines += [
            f"\t\t\t<ExternalForce name={quoteattr(f.name)}>",
            tag("appliesForce", "true" if f.enabled else "false"),
            tag("applied_to_body", f.applied_to_body),
            tag("force_expressed_in_body", f.force_expressed_in_body),
            tag("point_expressed_in_body", f.point_expressed_in_body),
            tag("force_identifier", f.force_identifier),
            tag("point_identifier", f.point_identifier),
            tag("torque_identifier", f.torque_identifier),
            tag("data_source_name", f.data_source_name),
            "\t\t\t</ExternalForce>",
        ]
    lines += ["\t\t</objects>", "\t\t<groups />", f"\t\t<datafile>{escape(ref)}</datafile>"]
    if loads.kinematics_file:
        lines.append(f"\t\t<external_loads_model_kinematics_file>{escape(loads.kinematics_file)}</external_loads_model_kinematics_file>")
    cutoff = loads.lowpass_cutoff_frequency_for_load_kinematics
    # Written only when set: OpenSim 4 ignores both and its own writer omits them.
    if cutoff is not None and math.isfinite(cutoff) and cutoff > 0:
        lines.append(
            f"\t\t<lowpass_cutoff_frequency_for_load_kinematics>{cutoff!r}</lowpass_cutoff_frequency_for_load_kinematics>"
        )
    lines += ["\t</ExternalLoads>", "</OpenSimDocument>", ""]
    from bonemech.io.outputs import write_text

    write_text(p, "\n".join(lines))
    return p
