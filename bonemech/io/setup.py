"""OpenSim tool setup files: StaticOptimization, InverseDynamics, JointReaction.

Reads the setup XML that OpenSim's AnalyzeTool (with a ``StaticOptimization``
or ``JointReaction`` analysis) and InverseDynamicsTool take, and returns
dataclasses whose file fields are absolute paths. Relative paths are taken
relative to the setup file's folder, as OpenSim's tools do (they change to the
setup file's directory while loading; AbstractTool.cpp / InverseDynamicsTool.cpp).

Defaults for absent properties are OpenSim 4.6's (checked with the Python
bindings): StaticOptimization ``activation_exponent`` 2,
``use_muscle_physiology`` true, ``convergence_criterion`` 1e-4,
``optimizer_max_iterations`` 100, ``step_interval`` 1, ``use_model_force_set``
true; AnalyzeTool ``replace_force_set`` false, ``initial_time`` 0,
``final_time`` 1 (AbstractTool's defaults, used by the StaticOptimization
workflow when the file leaves them out); ``lowpass_cutoff_frequency_for_coordinates`` -1
(no filtering); JointReaction ``joint_names`` ALL, ``apply_on_bodies`` child,
``express_in_frame`` ground; InverseDynamicsTool ``output_gen_force_file``
``inverse_dynamics.sto``. Times are in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from bonemech.errors import DataError
from bonemech.io.values import XML_BOOL, parse_bool
from bonemech.io.xml import Node, parse_xml

__all__ = [
    "AnalyzeSetup",
    "StaticOptimizationSetup",
    "InverseDynamicsSetup",
    "JointReactionSetup",
    "read_static_optimization_setup",
    "read_inverse_dynamics_setup",
    "read_joint_reaction_setup",
    "read_setup",
]


@dataclass(frozen=True)
class AnalyzeSetup:
    """The fields every AnalyzeTool setup has, whichever analysis it runs.

    Paths are absolute; optional inputs are ``None`` when the file leaves them empty.
    ``initial_time``/``final_time`` in s (``None`` if absent: use the data range).
    """

    setup_file: str
    name: str
    model_file: str
    force_set_files: tuple[str, ...]
    replace_force_set: bool
    coordinates_file: str | None
    speeds_file: str | None
    states_file: str | None
    external_loads_file: str | None
    initial_time: float | None
    final_time: float | None
    step_interval: int
    in_degrees: bool
    lowpass_cutoff_frequency_for_coordinates: float
    results_directory: str
    output_precision: int | None


@dataclass(frozen=True)
class StaticOptimizationSetup(AnalyzeSetup):
    """An AnalyzeTool setup running OpenSim's StaticOptimization (fields of :class:`AnalyzeSetup`
    and the analysis' own)."""

    use_model_force_set: bool
    activation_exponent: float
    use_muscle_physiology: bool
    convergence_criterion: float
    max_iterations: int
    start_time: float = -math.inf
    end_time: float = math.inf
    solve_for_equilibrium_for_auxiliary_states: bool = False


# Every element an AnalyzeTool / StaticOptimization setup may hold, and what bonemech's
# static optimization does with it (OpenSim 4.6: AbstractTool.cpp, AnalyzeTool.cpp,
# Analysis.cpp, StaticOptimization.cpp). "use": read and applied; "no effect": OpenSim's
# AnalyzeTool does not use it for StaticOptimization either (so neither do we); anything
# else is refused by :func:`check_static_optimization_setup` with a one-line error.
SO_TOOL_FIELDS = {
    "defaults": "no effect: object templates (OpenSim 2.x/3.x writes them); the actuator files' own "
                "<defaults> apply to them",
    "model_file": "use",
    "replace_force_set": "use: true removes every force of the model (muscles too) before the files' are added",
    "force_set_files": "use: appended to the model's actuators, in order",
    "results_directory": "use",
    "output_precision": "no effect: bonemech writes 17 significant digits, which read back exactly",
    "initial_time": "use: first frame = last one at or before it (Storage::findIndex)",
    "final_time": "use: last frame = last one at or before it",
    "solve_for_equilibrium_for_auxiliary_states": "no effect: SO forces do not depend on muscle states "
                                                  "(rigid-tendon capacity)",
    "maximum_number_of_integrator_steps": "no effect: the AnalyzeTool does not integrate",
    "maximum_integrator_step_size": "no effect: the AnalyzeTool does not integrate",
    "minimum_integrator_step_size": "no effect: the AnalyzeTool does not integrate",
    "integrator_error_tolerance": "no effect: the AnalyzeTool does not integrate",
    "AnalysisSet": "use: its StaticOptimization; any other analysis switched on is refused",
    "ControllerSet": "no effect: StaticOptimization disables all controllers",
    "external_loads_file": "use",
    "states_file": "refused when given (give the coordinates file)",
    "coordinates_file": "use",
    "speeds_file": "refused when given (bonemech differentiates the coordinates)",
    "lowpass_cutoff_frequency_for_coordinates": "use (a negative value: no filtering)",
}
SO_ANALYSIS_FIELDS = {
    "on": "use",
    "start_time": "no effect: OpenSim's AnalyzeTool runs from initial_time to final_time (a warning "
                  "says so when they differ)",
    "end_time": "no effect (see start_time)",
    "step_interval": "use: frames whose index in the (padded) states storage is a multiple of it, "
                     "plus the first and last (Analysis::proceed, AnalyzeTool::run)",
    "in_degrees": "no effect: static optimization writes no angles",
    "use_model_force_set": "use: false replaces the muscles by one coordinate actuator per coordinate "
                           "(optimal force 1), as OpenSim",
    "activation_exponent": "use",
    "use_muscle_physiology": "use: true = force-length-velocity capacity, false = max isometric force",
    "optimizer_convergence_criterion": "use: bonemech's solvers reach the exact optimum (KKT to "
                                       "round-off), which meets any positive criterion",
    "optimizer_max_iterations": "use: must be positive; the exact solvers need no more than they take",
}


def check_static_optimization_setup(s: "StaticOptimizationSetup") -> None:
    """Refuse the setup fields bonemech's static optimization does not run.

    Unknown elements, other analyses switched on, a states or speeds file: each gives a
    one-line :class:`DataError` naming the element and the fix. See
    :data:`SO_TOOL_FIELDS` and :data:`SO_ANALYSIS_FIELDS` for what each field does.
    """
    root = parse_xml(Path(s.setup_file))
    tool = _find_tool(root, "AnalyzeTool", s.setup_file)
    so = _find_analysis(tool, "StaticOptimization", s.setup_file)
    for node, known, where in ((tool, SO_TOOL_FIELDS, "AnalyzeTool"), (so, SO_ANALYSIS_FIELDS, "StaticOptimization")):
        for c in node.children:
            if c.tag not in known:
                raise DataError(
                    f"{c.describe()}: <{c.tag}> is not a field of OpenSim's {where} that bonemech knows; "
                    f"remove it (known: {', '.join(known)})")
    objs = tool.find("AnalysisSet/objects")
    for a in [] if objs is None else objs.children:
        if a is not so and _Fields(a, Path("."), s.setup_file).flag("on", True):
            raise DataError(
                f"{a.describe()}: the {a.tag} analysis is switched on, but bonemech's 'so' runs only "
                f"StaticOptimization; set its <on> to false or run it separately")
    for tag in ("states_file", "speeds_file"):
        if getattr(s, tag) is not None:
            raise DataError(
                f"{tool.find(tag).describe()}: a {tag.replace('_', ' ')} is not supported by bonemech's static "
                f"optimization; leave it empty and give the coordinates_file (speeds and accelerations are "
                f"taken from its splines, as OpenSim does)")
    if s.max_iterations < 1:
        raise DataError(f"{so.find('optimizer_max_iterations').describe()}: must be a positive integer, "
                        f"found {s.max_iterations}")
    if not (s.convergence_criterion > 0):
        raise DataError(f"{so.find('optimizer_convergence_criterion').describe()}: must be positive, "
                        f"found {s.convergence_criterion}")


@dataclass(frozen=True)
class InverseDynamicsSetup:
    """An InverseDynamicsTool setup. ``output_file`` is inside ``results_directory``."""

    setup_file: str
    name: str
    model_file: str
    coordinates_file: str
    external_loads_file: str | None
    initial_time: float | None
    final_time: float | None
    excluded_forces: tuple[str, ...]
    lowpass_cutoff_frequency_for_coordinates: float
    results_directory: str
    output_file: str


@dataclass(frozen=True)
class JointReactionSetup(AnalyzeSetup):
    """An AnalyzeTool setup running OpenSim's JointReaction analysis (fields of
    :class:`AnalyzeSetup` and the analysis' own).

    ``on_body`` and ``in_frame`` have one entry per joint (a single entry in the file
    is repeated for every joint, as OpenSim does), unless ``joint_names`` is ``("ALL",)``.
    """

    forces_file: str | None
    joint_names: tuple[str, ...]
    on_body: tuple[str, ...]
    in_frame: tuple[str, ...]


# --- field readers --------------------------------------------------------------------------


class _Fields:
    def __init__(self, node: Node, folder: Path, src: str):
        self.node, self.folder, self.src = node, folder, src

    def text(self, tag: str) -> str | None:
        n = self.node.find(tag)
        return None if n is None else n.text.strip()

    def required_text(self, tag: str, what: str) -> str:
        v = self.text(tag)
        if not v:
            raise DataError(
                f"{self.node.describe()}: <{tag}> is missing or empty; it must name the {what}"
            )
        return v

    def number(self, tag: str, default: float | None) -> float | None:
        n = self.node.find(tag)
        if n is None or not n.text:
            return default
        try:
            return float(n.text)
        except ValueError:
            raise DataError(f"{n.describe()}: expected a number, found {n.text!r}") from None

    def integer(self, tag: str, default: int | None) -> int | None:
        v = self.number(tag, None)
        if v is None:
            return default
        if v != int(v):
            raise DataError(f"{self.node.find(tag).describe()}: expected an integer, found {v}")
        return int(v)

    def flag(self, tag: str, default: bool) -> bool:
        n = self.node.find(tag)
        if n is None or not n.text:
            return default
        return parse_bool(n.text, n.describe(), XML_BOOL)

    def path(self, tag: str, what: str, *, required: bool = False, must_exist: bool = True) -> str | None:
        v = self.text(tag)
        if not v or v.lower() == "unassigned":
            if required:
                raise DataError(
                    f"{self.node.describe()}: <{tag}> is missing or empty; it must name the {what}"
                )
            return None
        return self._resolve(tag, v, what, must_exist)

    def _resolve(self, tag: str, value: str, what: str, must_exist: bool) -> str:
        p = Path(value)
        if not p.is_absolute():
            p = self.folder / p
        p = p.resolve()
        if must_exist and not p.is_file():
            n = self.node.find(tag)
            where = n.describe() if n is not None else self.src
            raise DataError(
                f"{where}: the {what} '{value}' does not exist (looked for {p}); paths are taken "
                f"relative to the setup file's folder {self.folder}"
            )
        return str(p)

    def path_list(self, tag: str, what: str) -> tuple[str, ...]:
        v = self.text(tag) or ""
        return tuple(self._resolve(tag, s, what, True) for s in v.split())

    def words(self, tag: str, default: tuple[str, ...]) -> tuple[str, ...]:
        v = self.text(tag)
        return tuple(v.split()) if v else default


def _find_tool(root: Node, tag: str, src: str) -> Node:
    tool = root if root.tag == tag else next(iter(root.iter(tag)), None)
    if tool is None:
        raise DataError(f"{src}: no <{tag}> element found (root is <{root.tag}>); is this the right setup file?")
    return tool


def _find_analysis(tool: Node, kind: str, src: str) -> Node:
    aset = tool.find("AnalysisSet/objects")
    found = [] if aset is None else [a for a in aset.children if a.tag == kind]
    if not found:
        have = [] if aset is None else [a.tag for a in aset.children]
        raise DataError(
            f"{tool.describe()}: no <{kind}> analysis in <AnalysisSet><objects> (found {have or 'none'}); "
            f"this setup does not run {kind}"
        )
    on = [a for a in found if _Fields(a, Path("."), src).flag("on", True)]
    if not on:
        raise DataError(f"{found[0].describe()}: the {kind} analysis is switched off (<on>false</on>)")
    return on[0]


def _analyze_common(path: str | Path):
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of an XML file")
    p = Path(path)
    root = parse_xml(p)
    src = str(p)
    tool = _find_tool(root, "AnalyzeTool", src)
    folder = p.resolve().parent
    f = _Fields(tool, folder, src)
    results = f.text("results_directory") or "."
    common = dict(
        setup_file=str(p.resolve()),
        name=tool.name,
        model_file=f.path("model_file", "model file (.osim)", required=True),
        force_set_files=f.path_list("force_set_files", "actuator (force set) file"),
        replace_force_set=f.flag("replace_force_set", False),
        coordinates_file=f.path("coordinates_file", "coordinates file (.mot/.sto)"),
        speeds_file=f.path("speeds_file", "speeds file"),
        states_file=f.path("states_file", "states file"),
        external_loads_file=f.path("external_loads_file", "external loads file (.xml)"),
        initial_time=f.number("initial_time", None),
        final_time=f.number("final_time", None),
        lowpass_cutoff_frequency_for_coordinates=f.number("lowpass_cutoff_frequency_for_coordinates", -1.0),
        results_directory=str((folder / results).resolve()),
        output_precision=f.integer("output_precision", None),
    )
    if common["coordinates_file"] is None and common["states_file"] is None:
        raise DataError(
            f"{tool.describe()}: neither <coordinates_file> nor <states_file> is given; name the "
            f"motion to analyse"
        )
    _check_times(tool, common["initial_time"], common["final_time"])
    return tool, folder, src, common


def _check_times(node: Node, t0, t1):
    if t0 is not None and t1 is not None and t1 < t0:
        raise DataError(f"{node.describe()}: final time {t1} is before initial time {t0}; swap them")


def read_static_optimization_setup(path: str | Path) -> StaticOptimizationSetup:
    """Read an AnalyzeTool setup containing a StaticOptimization analysis.

    Raises
    ------
    DataError
        Missing or malformed file, no AnalyzeTool or StaticOptimization element,
        a missing required field (model_file, coordinates or states file), a
        named input file that does not exist, a malformed number.
    """
    tool, folder, src, common = _analyze_common(path)
    so = _find_analysis(tool, "StaticOptimization", src)
    f = _Fields(so, folder, src)
    step = f.integer("step_interval", 1)
    if step < 1:
        raise DataError(f"{so.find('step_interval').describe()}: step_interval must be a positive integer, found {step}")
    exponent = f.number("activation_exponent", 2.0)
    if not (exponent > 0 and math.isfinite(exponent)):
        raise DataError(f"{so.describe()}: activation_exponent must be positive, found {exponent}")
    return StaticOptimizationSetup(
        **common,
        step_interval=step,
        in_degrees=f.flag("in_degrees", True),
        use_model_force_set=f.flag("use_model_force_set", True),
        activation_exponent=exponent,
        use_muscle_physiology=f.flag("use_muscle_physiology", True),
        convergence_criterion=f.number("optimizer_convergence_criterion", 1e-4),
        max_iterations=f.integer("optimizer_max_iterations", 100),
        start_time=f.number("start_time", -math.inf),
        end_time=f.number("end_time", math.inf),
        solve_for_equilibrium_for_auxiliary_states=_Fields(tool, folder, src).flag(
            "solve_for_equilibrium_for_auxiliary_states", False),
    )


def read_joint_reaction_setup(path: str | Path) -> JointReactionSetup:
    """Read an AnalyzeTool setup containing a JointReaction analysis.

    ``forces_file`` is resolved like the other paths and must exist when given.
    """
    tool, folder, src, common = _analyze_common(path)
    jr = _find_analysis(tool, "JointReaction", src)
    f = _Fields(jr, folder, src)
    joints = f.words("joint_names", ("ALL",))
    on_body = f.words("apply_on_bodies", ("child",))
    in_frame = f.words("express_in_frame", ("ground",))
    all_joints = len(joints) == 1 and joints[0].upper() == "ALL"
    if not all_joints:
        n = len(joints)
        for tag, vals in (("apply_on_bodies", on_body), ("express_in_frame", in_frame)):
            if len(vals) not in (1, n):
                raise DataError(
                    f"{jr.find(tag).describe()}: expected 1 or {n} entries (one per joint "
                    f"{list(joints)}), found {len(vals)}: {list(vals)}"
                )
        on_body = on_body * n if len(on_body) == 1 else on_body
        in_frame = in_frame * n if len(in_frame) == 1 else in_frame
    for b in on_body:
        if b.lower() not in ("child", "parent"):
            raise DataError(f"{jr.find('apply_on_bodies').describe()}: entries must be 'child' or 'parent', found {b!r}")
    return JointReactionSetup(
        **common,
        step_interval=f.integer("step_interval", 1),
        in_degrees=f.flag("in_degrees", True),
        forces_file=f.path("forces_file", "forces file (.sto)"),
        joint_names=joints,
        on_body=tuple(b.lower() for b in on_body),
        in_frame=in_frame,
    )


def read_inverse_dynamics_setup(path: str | Path) -> InverseDynamicsSetup:
    """Read an InverseDynamicsTool setup.

    ``time_range`` gives ``initial_time`` and ``final_time``; ``output_file`` is
    ``output_gen_force_file`` inside ``results_directory``.
    """
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of an XML file")
    p = Path(path)
    root = parse_xml(p)
    src = str(p)
    tool = _find_tool(root, "InverseDynamicsTool", src)
    folder = p.resolve().parent
    f = _Fields(tool, folder, src)
    t0 = t1 = None
    tr = f.text("time_range")
    if tr:
        parts = tr.split()
        try:
            t0, t1 = (float(x) for x in parts)
        except ValueError:
            raise DataError(
                f"{tool.find('time_range').describe()}: expected two numbers 'start end', found {tr!r}"
            ) from None
        # OpenSim writes +-Inf for "whole range"
        t0 = None if math.isinf(t0) else t0
        t1 = None if math.isinf(t1) else t1
    _check_times(tool, t0, t1)
    results = Path(folder / (f.text("results_directory") or ".")).resolve()
    out = f.text("output_gen_force_file") or "inverse_dynamics.sto"
    return InverseDynamicsSetup(
        setup_file=str(p.resolve()),
        name=tool.name,
        model_file=f.path("model_file", "model file (.osim)", required=True),
        coordinates_file=f.path("coordinates_file", "coordinates file (.mot/.sto)", required=True),
        external_loads_file=f.path("external_loads_file", "external loads file (.xml)"),
        initial_time=t0,
        final_time=t1,
        excluded_forces=f.words("forces_to_exclude", ()),
        lowpass_cutoff_frequency_for_coordinates=f.number("lowpass_cutoff_frequency_for_coordinates", -1.0),
        results_directory=str(results),
        output_file=str(results / out),
    )


def read_setup(path: str | Path):
    """Read any of the three setups, choosing by content.

    Returns a :class:`StaticOptimizationSetup`, :class:`JointReactionSetup` or
    :class:`InverseDynamicsSetup`; DataError if the file is none of them.
    """
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of an XML file")
    p = Path(path)
    root = parse_xml(p)
    if next(iter(root.iter("InverseDynamicsTool")), None) is not None:
        return read_inverse_dynamics_setup(p)
    if next(iter(root.iter("StaticOptimization")), None) is not None:
        return read_static_optimization_setup(p)
    if next(iter(root.iter("JointReaction")), None) is not None:
        return read_joint_reaction_setup(p)
    raise DataError(
        f"{p}: not a StaticOptimization, JointReaction or InverseDynamicsTool setup (root <{root.tag}>)"
    )
