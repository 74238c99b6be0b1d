"""Which model, scaling and criterion? Estimated excitations against EMG (seed 001).

Lencioni et al. (2022, seed 001) compare generic models x muscle-tendon scaling
variants S1-S4 x performance criteria J2, J3, J5, J10 by how well the estimated
muscle excitations agree with EMG. This study does the same with static
optimization, for every combination and trial:

1. the model's subject-scaled geometry (the ``scaled`` file, or the generic model
   scaled by the body factors of another model's generic/scaled pair, see
   :func:`bonemech.model.scaling.scale_model`), with the muscle-tendon parameters of
   the scaling variant (:data:`bonemech.muscle.scaling.SCALINGS`);
2. static optimization on one leg: the SO coordinates (default: the trial side's
   hip, knee and ankle), the muscles that cross them, the reserve actuators of
   ``actuators`` acting on them, cost ``sum a^P + reserve_weight sum e^reserve_exponent``
   (default 1000 and 2: seed 001's Eq. 3 weighs squared reserve excitations by 1000;
   the weight is folded into the actuators' optimal forces, f / w^(1/q), which is the
   same objective and keeps the interior-point iterations well scaled), muscle force
   ``passive + a * capacity`` (``bounds``, default rigid_flv). The passive fibre force
   is in the equilibrium by default (``include_passive=True``), as a dynamic
   optimization with the model's passive curves has it; **OpenSim's
   StaticOptimization leaves it out** (``include_passive=False`` to compare with it).
   The choice is stated in :attr:`CriteriaResult.notes` and ``criteria_notes.txt``;
3. excitations from the SO activations by inverse first-order activation dynamics
   (:func:`bonemech.muscle.inverse.excitation_from_activation`, the model's time
   constants, OpenSim's Thelen/Millard form);
4. per EMG channel and gait cycle (heel strike to heel strike, force-plate events):
   both curves time-normalised to 0-100 % and divided by their cycle maximum; on/off
   agreement = percent of the cycle where both are on or both off, "on" meaning at
   least ``on_threshold`` (50 %) of the cycle maximum; Pearson r; RMSE;
5. normalised fibre lengths (the SO's rigid-tendon fibre lengths) binned into the
   seed's four regions; reserve use: cycles in which a reserve exceeds
   ``reserve_threshold`` (2.5 N m);
6. with trials at several walking speeds, the excitation/speed increment rate m
   (slope of mean excitation, normalised to its value at the reference speed,
   against speed) for EMG and estimate, and m_d = (m_sim - m_exp) / m_exp x 100 %.

A channel standing for several model muscles (GAS: medial and lateral
gastrocnemius; MH: semimembranosus and semitendinosus; GMAX and GMED: their three
parts) is compared with the MIF-weighted mean of their excitations
(``combine="force_weighted"``: each part counts with its share of force capacity, as
a surface electrode sees the summed activity of the whole muscle); ``"mean"`` and
``"max"`` are the alternatives.

Frames where static optimization has no solution stay NaN: their excitations (and the
steps into and out of them) are missing, and every metric is computed on the
remaining samples; the frames are listed in the result. A combination that fails
altogether is reported with its error and the study goes on.

Combinations run in parallel through the Dask layer the Monte Carlo study uses
(:mod:`bonemech.distributed`): ``scheduler="local"`` (default) starts a local cluster of
``workers`` processes (default: the cores; one worker runs in this process instead),
``"none"`` runs in this process, ``"tcp://HOST:PORT"`` uses a running Dask scheduler
(bonemech importable on its workers). Each combination is one task; results are
collected as they finish, a task that fails is reported and the others go on.

Study files (TOML)::

    name = "rajagopal_walk"
    root = "${BONEMECH_SHARED_DATA}/opensim/rajagopal"   # relative paths start here
    scalings = ["S1", "S2", "S3", "S4"]
    criteria = ["J2", "J3", "J5", "J10"]
    actuators = "walk/so_actuators_walk.xml"
    [subject]
    height = 1.80            # m
    mass = 85.07             # kg
    [[models]]
    name = "Rajagopal2016"
    generic = "Rajagopal2016.osim"
    scaled = "walk/subject_scaled_walk.osim"
    [[models]]
    name = "RajagopalLaiUhlrich2023"
    generic = "RajagopalLaiUhlrich2023.osim"
    scale_factors_from = "Rajagopal2016"
    [[trials]]
    name = "walk"
    coordinates = "walk/ik_output_walk.mot"
    external_loads = "walk/grf_walk.xml"
    emg = "walk/emg_walk_raw.anc"
    side = "r"
    # speed = 1.3            # m/s, for the increment rate
    [emg]
    pipeline = "seed001"     # or "moco_example3dwalking"
    combine = "force_weighted"
    [emg.channels]           # channel = [model muscles without the side suffix]
    SOL = ["soleus"]
    GAS = ["gasmed", "gaslat"]

Optional top-level keys: ``coordinates`` (SO coordinates without side suffix),
``reserve_weight``, ``reserve_exponent``, ``bounds``, ``include_passive``, ``lowpass`` (Hz, default 6),
``event_threshold`` (N, default 20), ``on_threshold``, ``reserve_threshold``,
``n_points``, ``workers``, ``scheduler``, ``reference_trial``; ``[nonlinear]`` options of
:func:`bonemech.muscle.scaling.nonlinear_scaling`.
"""

from __future__ import annotations

import dataclasses
import os
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from bonemech.errors import BonemechError, DataError, ModelError
from bonemech.model.model import Model

__all__ = [
    "CRITERIA", "RAJAGOPAL_EMG_CHANNELS", "ModelSpec", "TrialSpec", "CriteriaStudy", "CriteriaResult",
    "load_study", "run_criteria_study", "cycle_metrics", "increment_rates",
    "combine_channels",
]

#: seed 001's criteria: name -> activation exponent p of sum a^p
CRITERIA: dict[str, float] = {"J2": 2.0, "J3": 3.0, "J5": 5.0, "J10": 10.0}

#: EMG channels of the Rajagopal walk (emg_walk_raw.anc) -> Rajagopal-family muscles (side suffix added)
RAJAGOPAL_EMG_CHANNELS: dict[str, tuple[str, ...]] = {
    "SOL": ("soleus",), "GAS": ("gasmed", "gaslat"), "TA": ("tibant",), "MH": ("semimem", "semiten"),
    "BF": ("bflh",), "VL": ("vaslat",), "VM": ("vasmed",), "RF": ("recfem",),
    "GMAX": ("glmax1", "glmax2", "glmax3"), "GMED": ("glmed1", "glmed2", "glmed3"),
}
#: the leg's coordinates (side suffix added); locked and coupled ones are dropped per model
LEG_COORDINATES = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle",
                   "subtalar_angle", "mtp_angle")
COMBINE = ("force_weighted", "mean", "max")
REGIONS = ("steep_ascending", "shallow_ascending", "plateau", "descending")


# ------------------------------------------------------------------------------ specification
@dataclass(frozen=True)
class ModelSpec:
    """A model of the study: its generic file and how to get the subject's geometry."""

    name: str
    generic: Path
    scaled: Path | None = None
    scale_factors_from: str | None = None


@dataclass(frozen=True)
class TrialSpec:
    """A trial: coordinates, external loads (their data file gives the gait events), EMG."""

    name: str
    coordinates: Path
    external_loads: Path
    emg: Path
    side: str = "r"
    speed: float | None = None


@dataclass(frozen=True)
class CriteriaStudy:
    """Everything a criteria study needs (see the module docstring)."""

    name: str
    models: tuple[ModelSpec, ...]
    trials: tuple[TrialSpec, ...]
    height: float | None = None
    mass: float | None = None
    scalings: tuple[str, ...] = ("S1", "S2", "S3", "S4")
    criteria: tuple[str, ...] = ("J2", "J3", "J5", "J10")
    channels: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: dict(RAJAGOPAL_EMG_CHANNELS))
    combine: str = "force_weighted"
    emg_pipeline: object = "seed001"
    actuators: Path | None = None
    coordinates: tuple[str, ...] = LEG_COORDINATES
    reserve_weight: float = 1000.0
    reserve_exponent: float = 2.0
    bounds: str = "rigid_flv"
    include_passive: bool = True
    lowpass: float | None = 6.0
    event_threshold: float = 20.0
    on_threshold: float = 0.5
    reserve_threshold: float = 2.5
    n_points: int = 101
    nonlinear: Mapping[str, object] = field(default_factory=dict)
    reference_trial: str | None = None
    workers: int | None = None
    scheduler: str = "local"
    source: str = ""

    def __post_init__(self):
        src = self.source or f"study {self.name!r}"
        unknown = [c for c in self.criteria if c not in CRITERIA]
        if unknown:
            raise DataError(f"{src}: unknown criterion {', '.join(map(repr, unknown))}; expected one of "
                            f"{', '.join(CRITERIA)}")
        from bonemech.muscle.scaling import SCALINGS

        unknown = [s for s in self.scalings if s not in SCALINGS]
        if unknown:
            raise DataError(f"{src}: unknown scaling {', '.join(map(repr, unknown))}; expected one of "
                            f"{', '.join(f'{k} ({a} OFL/TSL, {b} MIF)' for k, (a, b) in SCALINGS.items())}")
        if not self.criteria or not self.scalings or not self.models or not self.trials:
            raise DataError(f"{src}: a study needs at least one model, trial, scaling and criterion")
        if self.combine not in COMBINE:
            raise DataError(f"{src}: combine must be one of {', '.join(COMBINE)}, found {self.combine!r}")
        if any(SCALINGS[s][1] == "handsfield" for s in self.scalings) and (self.height is None or self.mass is None):
            raise DataError(f"{src}: scalings {', '.join(s for s in self.scalings if SCALINGS[s][1] == 'handsfield')} "
                            f"scale MIF from the subject's height and mass: add [subject] height (m) and mass (kg)")
        names = [m.name for m in self.models]
        if len(set(names)) != len(names):
            raise DataError(f"{src}: model names must be unique, found {names}")
        for m in self.models:
            if (m.scaled is None) == (m.scale_factors_from is None):
                raise DataError(f"{src}: model {m.name!r} needs exactly one of 'scaled' (a subject-scaled .osim) or "
                                f"'scale_factors_from' (a model whose generic/scaled pair gives the body factors)")
            if m.scale_factors_from is not None:
                ref = next((x for x in self.models if x.name == m.scale_factors_from), None)
                if ref is None or ref.scaled is None:
                    raise DataError(f"{src}: model {m.name!r}: scale_factors_from={m.scale_factors_from!r} must name "
                                    f"another model of the study that has a 'scaled' file")
        tnames = [t.name for t in self.trials]
        if len(set(tnames)) != len(tnames):
            raise DataError(f"{src}: trial names must be unique, found {tnames}")
        if self.reference_trial is not None and self.reference_trial not in tnames:
            raise DataError(f"{src}: reference_trial {self.reference_trial!r} is not one of the trials {tnames}")
        if not self.channels:
            raise DataError(f"{src}: no EMG channels mapped to muscles ([emg.channels])")
        if not (np.isfinite(self.reserve_weight) and self.reserve_weight > 0 and self.reserve_exponent >= 1):
            raise DataError(f"{src}: reserve_weight must be > 0 and reserve_exponent >= 1, found "
                            f"{self.reserve_weight!r} and {self.reserve_exponent!r}")
        if not 0 < self.on_threshold < 1:
            raise DataError(f"{src}: on_threshold must be a fraction of the cycle maximum in (0, 1), found "
                            f"{self.on_threshold!r}")

    @property
    def combinations(self) -> list[tuple[str, str, str]]:
        return [(m.name, s, c) for m in self.models for s in self.scalings for c in self.criteria]


def _expand(root: Path, value) -> Path:
    p = Path(os.path.expanduser(os.path.expandvars(str(value))))
    return p if p.is_absolute() else root / p


def load_study(path: str | Path) -> CriteriaStudy:
    """Read a study file (TOML, see the module docstring); paths are relative to its
    ``root`` (default: the file's folder). Errors name the file and the key."""
    import tomllib

    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise DataError(f"{src}: study file not found")
    try:
        d = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"{src}: not a valid TOML file ({exc})") from None
    root = p.parent
    if "root" in d:
        root = _expand(p.parent, d.pop("root"))
        if "$" in str(root):
            raise DataError(f"{src}: root {str(root)!r} names an environment variable that is not set")
    known = {"name", "scalings", "criteria", "actuators", "subject", "models", "trials", "emg", "coordinates",
             "reserve_weight", "reserve_exponent", "bounds", "include_passive", "lowpass", "event_threshold",
             "on_threshold", "reserve_threshold", "n_points", "workers", "scheduler", "reference_trial", "nonlinear"}
    extra = sorted(set(d) - known)
    if extra:
        raise DataError(f"{src}: unknown key(s) {', '.join(extra)}; known: {', '.join(sorted(known | {'root'}))}")

    def need(tab, key, where):
        if key not in tab:
            raise DataError(f"{src}: {where} needs '{key}'")
        return tab[key]

    models = []
    for i, m in enumerate(d.get("models", [])):
        where = f"[[models]] #{i + 1}"
        models.append(ModelSpec(
            name=str(need(m, "name", where)), generic=_expand(root, need(m, "generic", where)),
            scaled=_expand(root, m["scaled"]) if "scaled" in m else None,
            scale_factors_from=m.get("scale_factors_from")))
    trials = []
    for i, t in enumerate(d.get("trials", [])):
        where = f"[[trials]] #{i + 1}"
        trials.append(TrialSpec(
            name=str(need(t, "name", where)), coordinates=_expand(root, need(t, "coordinates", where)),
            external_loads=_expand(root, need(t, "external_loads", where)), emg=_expand(root, need(t, "emg", where)),
            side=str(t.get("side", "r")), speed=float(t["speed"]) if "speed" in t else None))
    for spec in models:
        for f in (spec.generic, spec.scaled):
            if f is not None and not f.is_file():
                raise DataError(f"{src}: model {spec.name!r}: file {f} not found")
    for spec in trials:
        for f in (spec.coordinates, spec.external_loads, spec.emg):
            if not f.is_file():
                raise DataError(f"{src}: trial {spec.name!r}: file {f} not found")
    emg = d.get("emg", {})
    chans = emg.get("channels")
    kw = {}
    if chans is not None:
        kw["channels"] = {str(k): tuple(v) if isinstance(v, (list, tuple)) else (str(v),) for k, v in chans.items()}
    subj = d.get("subject", {})
    for key in ("coordinates",):
        if key in d:
            kw[key] = tuple(d[key])
    for key in ("reserve_weight", "reserve_exponent", "bounds", "include_passive", "lowpass", "event_threshold", "on_threshold",
                "reserve_threshold", "n_points", "workers", "scheduler", "reference_trial", "nonlinear"):
        if key in d:
            kw[key] = d[key]
    act = _expand(root, d["actuators"]) if "actuators" in d else None
    if act is not None and not act.is_file():
        raise DataError(f"{src}: actuators file {act} not found")
    return CriteriaStudy(
        name=str(d.get("name", p.stem)), models=tuple(models), trials=tuple(trials),
        height=subj.get("height"), mass=subj.get("mass"),
        scalings=tuple(d.get("scalings", ("S1", "S2", "S3", "S4"))),
        criteria=tuple(d.get("criteria", ("J2", "J3", "J5", "J10"))),
        combine=str(emg.get("combine", "force_weighted")), emg_pipeline=emg.get("pipeline", "seed001"),
        actuators=act, source=src, **kw)


# ------------------------------------------------------------------------------ metrics
def combine_channels(excitation: np.ndarray, groups: Sequence[Sequence[int]], mif: np.ndarray,
                     how: str = "force_weighted") -> np.ndarray:
    """(F, K) channel curves from (F, M) muscle excitations; ``groups[k]`` lists the
    muscles of channel k (see the module docstring for ``how``). NaN propagates."""
    out = np.empty((excitation.shape[0], len(groups)))
    for k, g in enumerate(groups):
        x = excitation[:, list(g)]
        if how == "force_weighted":
            w = np.asarray(mif, float)[list(g)]
            out[:, k] = x @ (w / w.sum())
        elif how == "mean":
            out[:, k] = x.mean(axis=1)
        elif how == "max":
            out[:, k] = x.max(axis=1)
        else:
            raise DataError(f"combine must be one of {', '.join(COMBINE)}, found {how!r}")
    return out


def cycle_metrics(sim: np.ndarray, emg: np.ndarray, on_threshold: float = 0.5) -> dict[str, np.ndarray]:
    """On/off agreement (%), r and RMSE of time-normalised cycles.

    Parameters
    ----------
    sim, emg : ndarray (n_cycles, n_points, K)
        Estimated and measured curves per cycle and channel (NaN = missing sample).
    on_threshold : float
        "On" at or above this fraction of the cycle's maximum.

    Returns
    -------
    dict of (n_cycles, K) arrays: ``on_off`` (percent of the cycle's available samples
    where both curves are on or both off), ``r``, ``rmse`` (of the max-normalised
    curves), ``n_samples``.
    """
    sim = np.asarray(sim, float)
    emg = np.asarray(emg, float)
    if sim.shape != emg.shape or sim.ndim != 3:
        raise DataError(f"cycle_metrics: sim and emg must both be (n_cycles, n_points, K), found {sim.shape} and "
                        f"{emg.shape}")
    ok = np.isfinite(sim) & np.isfinite(emg)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = sim / np.nanmax(np.where(ok, sim, np.nan), axis=1, keepdims=True)
        e = emg / np.nanmax(np.where(ok, emg, np.nan), axis=1, keepdims=True)
        n = ok.sum(axis=1)
        agree = np.where(ok, (s >= on_threshold) == (e >= on_threshold), False).sum(axis=1)
        on_off = np.where(n > 0, 100.0 * agree / n, np.nan)
        s0 = np.where(ok, s, 0.0)
        e0 = np.where(ok, e, 0.0)
        ms = s0.sum(axis=1, keepdims=True) / n[:, None]
        me = e0.sum(axis=1, keepdims=True) / n[:, None]
        ds = np.where(ok, s - ms, 0.0)
        de = np.where(ok, e - me, 0.0)
        r = (ds * de).sum(axis=1) / np.sqrt((ds * ds).sum(axis=1) * (de * de).sum(axis=1))
        rmse = np.sqrt(np.where(ok, (s - e) ** 2, 0.0).sum(axis=1) / n)
    r = np.where(n >= 3, r, np.nan)
    return {"on_off": on_off, "r": r, "rmse": np.where(n > 0, rmse, np.nan), "n_samples": n}


def increment_rates(speeds: Sequence[float], mean_emg: np.ndarray, mean_sim: np.ndarray,
                    reference: int) -> dict[str, np.ndarray]:
    """Excitation/speed increment rates (seed 001, Eq. 4).

    Parameters
    ----------
    speeds : (T,) m/s
    mean_emg, mean_sim : (T, K)
        Mean excitation per trial and channel (any common scale per channel).
    reference : int
        Index of the reference (preferred-speed) trial: both are normalised to it.

    Returns
    -------
    dict of (K,): ``m_exp``, ``m_sim`` (slopes per m/s of the normalised means),
    ``m_d`` (percent), ``r2_exp``, ``r2_sim`` (coefficients of determination).
    """
    v = np.asarray(speeds, float)
    if v.ndim != 1 or v.size < 2 or np.ptp(v) <= 0:
        raise DataError(f"increment rates need at least two trials at different speeds, found {v.tolist()}")
    out = {}
    for key, x in (("exp", mean_emg), ("sim", mean_sim)):
        x = np.asarray(x, float) / np.asarray(x, float)[reference]
        A = np.stack([v, np.ones_like(v)], axis=1)
        coef, *_ = np.linalg.lstsq(A, x, rcond=None)
        fit = A @ coef
        ss_res = ((x - fit) ** 2).sum(axis=0)
        ss_tot = ((x - x.mean(axis=0)) ** 2).sum(axis=0)
        out[f"m_{key}"] = coef[0]
        with np.errstate(invalid="ignore", divide="ignore"):
            out[f"r2_{key}"] = np.where(ss_tot > 0, 1 - ss_res / ss_tot, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["m_d"] = (out["m_sim"] - out["m_exp"]) / out["m_exp"] * 100.0
    return out


# ------------------------------------------------------------------------------ parallel layer
def _run_tasks(tasks: Sequence, scheduler, workers: int | None, timeout: float, progress: bool,
               label: str) -> tuple[list, str]:
    """``[_solve_combination(t) for t in tasks]`` through :mod:`bonemech.distributed`,
    in task order; a task that raises becomes ``{"key", "error"}`` and the rest go on.
    Returns the outputs and a description of where they ran."""
    from bonemech.distributed import BatchProgress, default_workers, open_executor, parse_scheduler, run_batches

    spec = parse_scheduler(scheduler)
    n = len(tasks)
    if spec.kind == "local":
        workers = max(1, min(int(workers) if workers else default_workers(), n))
        if workers == 1:  # a cluster of one worker would only add its start-up
            scheduler = "none"
    outs: list = [None] * n

    def on_result(i, value):
        outs[i] = value
        bar.update(sum(o is not None for o in outs), "/".join(tasks[i].key[:3]))

    def on_error(i, exc):
        outs[i] = {"key": tasks[i].key, "error": f"{type(exc).__name__}: {exc}"}
        bar.update(sum(o is not None for o in outs), "/".join(tasks[i].key[:3]))
        return True

    with open_executor(scheduler, n_workers=workers, timeout=timeout) as ex, \
            BatchProgress(label, n, enabled=progress, unit="combinations") as bar:
        summary = run_batches(ex, _solve_combination, ((i, (t,)) for i, t in enumerate(tasks)),
                              on_result=on_result, on_error=on_error, key_prefix="bonemech-criteria")
        where = ex.description
    if summary.interrupted:
        raise KeyboardInterrupt
    return outs, where


# ------------------------------------------------------------------------------ preparation
@dataclass
class _Prepared:
    """Per model x trial: what every scaling and criterion shares."""

    model: str
    trial: str
    time: np.ndarray
    cycles: list
    muscles: list  # indices into the model's muscles
    muscle_names: tuple
    coordinates: tuple
    moment_arms: np.ndarray  # (F, M_sub, C_sub)
    tau: np.ndarray  # (F, C_sub)
    length: np.ndarray  # (F, M_sub)
    speed: np.ndarray
    actuator_map: np.ndarray | None
    actuator_names: tuple
    optimal_force: np.ndarray | None
    min_control: np.ndarray | None
    max_control: np.ndarray | None
    channel_groups: list  # per channel, indices into the sub-muscles
    reserve_coordinate: list  # per actuator, index into coordinates (or -1)


def _scaled_geometry_models(study: CriteriaStudy) -> dict[str, tuple[Model, Model]]:
    """name -> (generic, subject-scaled geometry) for every model of the study."""
    from bonemech.io.osim import read_osim
    from bonemech.model.scaling import scale_factors_from_models, scale_model

    out = {}
    loaded = {m.name: (read_osim(m.generic), read_osim(m.scaled) if m.scaled is not None else None)
              for m in study.models}
    for m in study.models:
        g, s = loaded[m.name]
        if s is None:
            rg, rs = loaded[m.scale_factors_from]
            f = scale_factors_from_models(rg, rs)
            s = scale_model(g, f, mass=rs.total_mass, name=f"{g.name} scaled like {rs.name}")
        out[m.name] = (g, s)
    return out


def _sided(names: Iterable[str], side: str) -> list[str]:
    return [n if n.endswith(f"_{side}") else f"{n}_{side}" for n in names]


def _prepare(study: CriteriaStudy, name: str, model: Model, trial: TrialSpec, events) -> _Prepared:
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.actuators import ActuatorSet, read_actuators
    from bonemech.io.external_loads import read_external_loads
    from bonemech.io.motion import read_motion
    from bonemech.io.storage import read_storage
    from bonemech.mechanics.actuators import actuator_map, enabled_arrays
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics
    from bonemech.muscle.scaling import muscle_coordinates

    side = trial.side
    cnames = [c for c in _sided(study.coordinates, side) if c in model.coordinate_names]
    ci = [model.coordinate_index(c) for c in cnames]
    ci = [k for k in ci if k in model.unlocked_coordinates]
    if not ci:
        raise ModelError(f"model {name!r}: none of the SO coordinates {_sided(study.coordinates, side)} is an unlocked "
                         f"coordinate of the model")
    cnames = [model.coordinate_names[k] for k in ci]
    crosses = muscle_coordinates(model)
    mus = [j for j, ks in enumerate(crosses) if set(ks) & set(ci)]
    # every mapped muscle must exist and be part of the problem
    mnames = [model.muscle_names[j] for j in mus]
    groups = []
    for ch, members in study.channels.items():
        g = []
        for mname in _sided(members, side):
            if mname not in model.muscle_names:
                raise ModelError(f"{study.source or 'study'}: EMG channel {ch!r} is mapped to muscle {mname!r}, which "
                                 f"model {name!r} lacks; map the channel to muscles of the model ([emg.channels])")
            if mname not in mnames:
                raise ModelError(f"{study.source or 'study'}: EMG channel {ch!r}: muscle {mname!r} of model {name!r} "
                                 f"crosses none of the SO coordinates {cnames}")
            g.append(mnames.index(mname))
        groups.append(g)
    # the trial's frames: the complete cycles, with the frames bracketing them
    st = read_storage(trial.coordinates)
    c0, c1 = events[0][0], events[-1][1]
    t = st.time
    i0 = int(np.searchsorted(t, c0 + 1e-9, side="right") - 1)
    i1 = int(np.searchsorted(t, c1 - 1e-9, side="left"))
    if i0 < 0 or i1 >= t.size:
        raise DataError(f"{trial.coordinates}: the gait cycles {c0:.6g}-{c1:.6g} s are not covered by the coordinates "
                        f"({t[0]:.6g}-{t[-1]:.6g} s)")
    mo = read_motion(model, st, lowpass=study.lowpass, time_range=(t[i0], t[i1]), method="analyze")
    el = read_external_loads(trial.external_loads)
    geo = muscle_geometry(model, mo.q, mo.qdot)
    tau = inverse_dynamics(model, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=el)
    S = fopt = cmin = cmax = None
    anames: tuple = ()
    rc = []
    if study.actuators is not None:
        from bonemech.io.actuators import actuator_defaults

        aset = read_actuators(study.actuators, actuator_defaults(model))
        acts = [a for a in aset.actuators if getattr(a, "coordinate", None) in cnames and a.enabled]
        if acts:
            sub = ActuatorSet(tuple(acts), name=aset.name)
            anames, fopt, cmin, cmax = enabled_arrays(sub)
            S = actuator_map(model, sub, geo.kinematics)[:, :, ci]
            rc = [cnames.index(a.coordinate) for a in acts]
    return _Prepared(name, trial.name, mo.time, events, mus, tuple(mnames), tuple(cnames),
                     geo.moment_arms[:, mus][:, :, ci], tau[:, ci], geo.length[:, mus], geo.speed[:, mus],
                     S, anames, fopt, cmin, cmax, groups, rc)


@dataclass
class _Task:
    key: tuple  # (model, scaling, criterion, trial)
    problem: object
    cost: str
    params: object  # MuscleParameters of the sub-muscles
    norm_fiber_length: np.ndarray
    channel_groups: list
    channels: tuple
    combine: str
    cycles: list
    emg_cycles: np.ndarray  # (n_cycles, n_points, K)
    n_points: int
    on_threshold: float
    reserve_threshold: float
    reserve_coordinate: list
    side: str = "r"


def _solve_combination(task: _Task) -> dict:
    """One combination: SO, excitations, metrics (runs in a worker process)."""
    from bonemech.mechanics.gait import time_normalise
    from bonemech.muscle.activation import time_constants
    from bonemech.muscle.inverse import excitation_from_activation
    from bonemech.qp import solve_static_optimization

    t0 = _time.perf_counter()
    cpu0 = _time.process_time()
    out = {"key": task.key, "error": None}
    try:
        res = solve_static_optimization(task.problem, task.cost, progress=False)
    except BonemechError as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["seconds"] = _time.perf_counter() - t0
        out["cpu_seconds"] = _time.process_time() - cpu0
        return out
    t = res.time
    a = res.activations  # NaN on frames without a solution
    p = task.params
    ta, td = time_constants(p)
    u = np.full_like(a, np.nan)
    u[:-1], feas = excitation_from_activation(np.maximum(a[:-1], p.minimum_activation), a[1:],
                                              np.diff(t)[:, None], ta, td, "thelen", p.minimum_activation)
    u[-1] = u[-2]
    u[:-1] = np.where(np.isfinite(a[:-1]) & np.isfinite(a[1:]), u[:-1], np.nan)
    ch = combine_channels(u, task.channel_groups, p.max_isometric_force, task.combine)
    sim = np.stack([time_normalise(t, ch, c0, c1, task.n_points) for c0, c1 in task.cycles])
    met = cycle_metrics(sim, task.emg_cycles, task.on_threshold)
    # reserves: generalized force of each actuator; cycles in which any exceeds the threshold
    RF = res.reserve_forces
    over = np.zeros((len(task.cycles), RF.shape[1]), dtype=bool)
    peak = np.full((len(task.cycles), RF.shape[1]), np.nan)
    for i, (c0, c1) in enumerate(task.cycles):
        sel = (t >= c0 - 1e-9) & (t <= c1 + 1e-9)
        if RF.shape[1] and sel.any():
            pk = np.nanmax(np.abs(RF[sel]), axis=0)
            peak[i] = pk
            over[i] = pk > task.reserve_threshold
    # fibre regions over each cycle (rigid tendon: independent of the criterion)
    from bonemech.muscle.diagnostics import operating_region

    ln = task.norm_fiber_length
    regions = np.zeros((len(task.cycles), ln.shape[1], 4))
    for i, (c0, c1) in enumerate(task.cycles):
        sel = (t >= c0 - 1e-9) & (t <= c1 + 1e-9)
        code = operating_region(ln[sel])
        for r in range(4):
            regions[i, :, r] = 100.0 * (code == r).mean(axis=0)
    from bonemech.studies.passive import coactivation_index

    co = coactivation_index(res, task.problem, side=task.side)
    out["coactivation"] = {r.coordinate: float(r.index) for r in co.itertuples()}
    bad = res.status != "optimal"
    out.update(
        time=t, activation=a, excitation=u, excitation_feasible=feas, channel_cycles=sim, metrics=met,
        mean_excitation=np.nanmean(sim, axis=(0, 1)), reserve_over=over, reserve_peak=peak, regions=regions,
        failed_times=t[bad], failed_status=[f"{s}: {r}" for s, r in zip(res.status[bad], res.status_reason[bad])],
        reserve_names=res.actuator_names, seconds=_time.perf_counter() - t0, cpu_seconds=_time.process_time() - cpu0,
    )
    return out


# ------------------------------------------------------------------------------ result
@dataclass
class CriteriaResult:
    """The study's outputs.

    Attributes
    ----------
    table : DataFrame
        One row per model x scaling x criterion x trial x EMG channel: ``on_off`` (%),
        ``r``, ``rmse`` (means over the trial's cycles), ``n_cycles``, ``muscles``,
        ``reserve_cycles`` (cycles with a reserve above the threshold), ``peak_reserve``
        (N m), ``failed_frames``, ``coactivation_knee`` and ``coactivation_hip`` (co-activation
        index of the SO solution, :func:`bonemech.studies.passive.coactivation_index`).
    fibres : DataFrame
        One row per model x scaling x criterion x trial x muscle: percent of the cycle in
        each of the seed's regions, and the channel the muscle belongs to.
    reserves : DataFrame
        One row per model x scaling x criterion x trial x reserve actuator.
    increments : DataFrame
        Excitation/speed increment rates (empty unless trials at several speeds).
    failures : DataFrame
        Frames without a solution (and combinations that failed), with the reason.
    curves : dict
        (model, scaling, criterion, trial) -> (n_cycles, n_points, K) estimated channel curves.
    emg_curves : dict
        trial -> (n_cycles, n_points, K) EMG curves.
    channels : tuple of str
    seconds : dict
        Wall time of the preparation, each combination and the whole study (s);
        ``per_combination_cpu``: CPU time of each combination in its worker (s).
    notes : list of str
        The settings behind the numbers (passive forces in the equilibrium or not, SO
        coordinates and reserves, EMG processing, channel combination, thresholds) and
        what was not computed; printed by the CLI and written to ``criteria_notes.txt``.
    frames : dict
        SO frames over all combinations: ``solved`` and ``failed`` (no solution, or the
        combination failed altogether).
    """

    study: CriteriaStudy
    table: object
    fibres: object
    reserves: object
    increments: object
    failures: object
    curves: dict
    emg_curves: dict
    channels: tuple
    seconds: dict
    notes: list = field(default_factory=list)
    frames: dict = field(default_factory=dict)

    def summary_table(self):
        """Mean on/off agreement, r and RMSE over channels, per model x scaling x criterion."""
        t = self.table
        return (t.groupby(["model", "scaling", "criterion"], sort=False)[["on_off", "r", "rmse"]].mean()
                .reset_index())

    def figures(self, out: str | Path | None = None) -> dict:
        """The seed's figures: on/off bars against EMG, r against RMSE, fibre-length
        categories (see :mod:`bonemech.studies.plots`); saved as PNG in ``out`` if given."""
        from bonemech import plots
        from bonemech.studies import plots as sp

        figs = {"on_off": sp.on_off_bars(self), "r_rmse": sp.r_rmse_scatter(self), "fibres": sp.fibre_regions(self)}
        if out is not None:
            for k, f in figs.items():
                plots.save(f, Path(out) / f"criteria_{k}.png")
        return figs

    def write(self, out: str | Path, *, figures: bool = True) -> list[Path]:
        """CSV tables, ``criteria_notes.txt`` (the settings behind the numbers, e.g. whether
        passive fibre forces enter the equilibrium) and figures into ``out``, committed as
        one run (:func:`bonemech.io.outputs.run_outputs`: every file complete or absent, the
        manifest ``run.json`` last, the previous run's files replaced as a set). The manifest
        counts the study's frames: ``solved`` and ``failed`` (frames without an SO solution,
        summed over combinations)."""
        from bonemech.io.outputs import run_outputs, write_table, write_text

        out = Path(out)
        st = self.study
        inputs = {f"model {m.name}": m.generic for m in st.models}
        inputs.update({f"scaled {m.name}": m.scaled for m in st.models if m.scaled is not None})
        for t in st.trials:
            inputs.update({f"{t.name} coordinates": t.coordinates, f"{t.name} external_loads": t.external_loads,
                           f"{t.name} emg": t.emg})
        inputs["actuators"] = st.actuators
        if st.source:
            inputs["study"] = st.source
        options = dict(name=st.name, scalings=list(st.scalings), criteria=list(st.criteria), bounds=st.bounds,
                       include_passive=st.include_passive, reserve_weight=st.reserve_weight,
                       reserve_exponent=st.reserve_exponent, combine=st.combine, height=st.height, mass=st.mass)
        files = []
        with run_outputs(out, "criteria", inputs=inputs, options=options) as run:
            for name in ("table", "fibres", "reserves", "increments", "failures"):
                files.append(write_table(out / f"criteria_{name}.csv", getattr(self, name), float_format="%.6g"))
            files.append(write_text(out / "criteria_notes.txt", "".join(f"{n}\n" for n in self.notes)))
            if figures:
                self.figures(out)
                files += [out / f"criteria_{k}.png" for k in ("on_off", "r_rmse", "fibres")]
            run.set_frames(**self.frames)
            for n in self.notes:
                run.note(n)
        return files

    def to_dataframe(self):
        """The main table (a copy of :attr:`table`): one row per model x scaling x criterion x
        trial x EMG channel, with the agreement measures (``criteria_table.csv``)."""
        return self.table.copy()


def run_criteria_study(study: CriteriaStudy | str | Path, *, scheduler=None, workers: int | None = None,
                       timeout: float = 5.0, progress: bool = True) -> CriteriaResult:
    """Run every combination of the study (see the module docstring).

    Parameters
    ----------
    study : CriteriaStudy or path of a study file
    scheduler : None, "none", "local", "tcp://HOST:PORT" or a distributed.Client
        Where the combinations run (default: the study's ``scheduler``, "local"); checked
        before any work.
    workers : int, optional
        Worker processes of a local cluster (default: the study's ``workers``, else the
        cores; 1 runs in this process).
    timeout : float
        Seconds to wait for a scheduler address.
    progress : bool
        A progress bar over the combinations.

    Raises
    ------
    BonemechError
        Bad study file or settings, an EMG file without a consistent sampling rate, a
        channel mapped to a muscle a model lacks, a trial without a complete gait cycle
        (:class:`~bonemech.errors.DataError` / :class:`~bonemech.errors.ModelError`); an
        unknown or unreachable scheduler (:class:`~bonemech.errors.SchedulerError`).
        A combination whose SO fails on some frames (or altogether) does not raise: it
        is in :attr:`CriteriaResult.failures`.
    """
    from bonemech.distributed import parse_scheduler
    import pandas as pd

    from bonemech.io.emg import read_analog
    from bonemech.mechanics.gait import gait_events_from_grf, time_normalise
    from bonemech.muscle.bounds import force_bounds
    from bonemech.muscle.emg import PIPELINES, EMGPipeline, process_emg
    from bonemech.muscle.scaling import SCALINGS, handsfield_max_isometric_force, linear_scaling, nonlinear_scaling
    from bonemech.qp import StaticOptimizationProblem

    if not isinstance(study, CriteriaStudy):
        study = load_study(study)
    scheduler = study.scheduler if scheduler is None else scheduler
    parse_scheduler(scheduler)  # the argument itself, before any work
    T0 = _time.perf_counter()
    seconds: dict = {}
    notes: list[str] = []
    channels = tuple(study.channels)
    pipe = study.emg_pipeline
    if isinstance(pipe, str):
        if pipe not in PIPELINES:
            raise DataError(f"{study.source or 'study'}: unknown EMG pipeline {pipe!r}; expected one of "
                            f"{', '.join(PIPELINES)}")
        pipe = PIPELINES[pipe]
    elif not isinstance(pipe, EMGPipeline):
        raise DataError("emg_pipeline must be a pipeline name or an EMGPipeline")
    # trials: events and EMG (raw envelope kept for the increment rates)
    from bonemech.io.external_loads import read_external_loads

    trial_events, emg_curves, emg_means = {}, {}, {}
    for tr in study.trials:
        el = read_external_loads(tr.external_loads)
        ev = gait_events_from_grf(el.data, side=tr.side, threshold=study.event_threshold)
        cyc = ev.require_cycles()
        raw = read_analog(tr.emg, channels=channels)
        env = process_emg(raw, dataclasses.replace(pipe, normalise=False))
        trial_events[tr.name] = cyc
        emg_curves[tr.name] = np.stack([time_normalise(env.time, env.data, a, b, study.n_points) for a, b in cyc])
        emg_means[tr.name] = np.mean([env.data[(env.time >= a) & (env.time <= b)].mean(axis=0) for a, b in cyc], axis=0)
    seconds["emg_and_events"] = _time.perf_counter() - T0
    # models: geometry, scaling variants, per-trial preparation
    t1 = _time.perf_counter()
    geo_models = _scaled_geometry_models(study)
    for name, (g, _) in geo_models.items():  # refuse a bad channel map before any heavy work
        for tr in study.trials:
            for ch, members in study.channels.items():
                for mname in _sided(members, tr.side):
                    if mname not in g.muscle_names:
                        raise ModelError(f"{study.source or 'study'}: EMG channel {ch!r} is mapped to muscle {mname!r}, "
                                         f"which model {name!r} lacks; map the channel to muscles of the model "
                                         f"([emg.channels])")
    seconds["models"] = _time.perf_counter() - t1
    t1 = _time.perf_counter()
    variants: dict[tuple[str, str], object] = {}
    for m in study.models:
        g, s = geo_models[m.name]
        cache = {}
        for sc in study.scalings:
            method, strength = SCALINGS[sc]
            if method not in cache:
                cache[method] = (linear_scaling(g, s) if method == "linear"
                                 else nonlinear_scaling(g, s, **dict(study.nonlinear)))
            p = cache[method]
            if strength == "handsfield":
                p = dataclasses.replace(p, max_isometric_force=handsfield_max_isometric_force(
                    p, study.height, study.mass, reference=g.muscle_parameters))
            variants[(m.name, sc)] = p
    seconds["scaling"] = _time.perf_counter() - t1
    t1 = _time.perf_counter()
    tasks = []
    prepared = {}
    for m in study.models:
        g, s = geo_models[m.name]
        for tr in study.trials:
            pr = _prepare(study, m.name, s, tr, trial_events[tr.name])
            prepared[(m.name, tr.name)] = pr
            for sc in study.scalings:
                p = variants[(m.name, sc)].subset(pr.muscles)
                fb = force_bounds(p, pr.length, pr.speed, pr.time, study.bounds, include_passive=study.include_passive)
                ln = fb.extras.get("norm_fiber_length")
                if ln is None:
                    from bonemech.muscle.contraction import rigid_tendon_fiber_kinematics

                    ln = rigid_tendon_fiber_kinematics(p, pr.length)[0] / p.optimal_fiber_length
                q = study.reserve_exponent
                fopt = None if pr.optimal_force is None else pr.optimal_force / study.reserve_weight ** (1.0 / q)
                prob = StaticOptimizationProblem(
                    time=pr.time, moment_arms=pr.moment_arms, passive=fb.passive, capacity=fb.active_capacity,
                    tau=pr.tau, actuator_map=pr.actuator_map, optimal_force=fopt,
                    min_control=pr.min_control, max_control=pr.max_control,
                    min_activation=np.asarray(p.minimum_activation, float), max_activation=np.ones(p.n_muscles),
                    max_isometric_force=np.asarray(p.max_isometric_force, float), muscle_names=pr.muscle_names,
                    coordinate_names=pr.coordinates, actuator_names=pr.actuator_names)
                for cr in study.criteria:
                    P = CRITERIA[cr]
                    cost = f"activation:p={P:g}" + (f" reserves:p={q:g}" if pr.actuator_names else "")
                    tasks.append(_Task((m.name, sc, cr, tr.name), prob, cost, p, ln, pr.channel_groups, channels,
                                       study.combine, pr.cycles, emg_curves[tr.name], study.n_points,
                                       study.on_threshold, study.reserve_threshold, pr.reserve_coordinate, tr.side))
    seconds["preparation"] = _time.perf_counter() - t1
    t1 = _time.perf_counter()
    w = workers if workers is not None else study.workers
    outs, where = _run_tasks(tasks, scheduler, w, timeout, progress, f"{study.name}: {len(tasks)} combinations")
    notes.append(f"combinations ran on {where}")
    seconds["combinations"] = _time.perf_counter() - t1
    seconds["per_combination"] = {"/".join(o["key"]): o.get("seconds", np.nan) for o in outs}
    seconds["per_combination_cpu"] = {"/".join(o["key"]): o.get("cpu_seconds", np.nan) for o in outs}
    # tables
    rows, frows, rrows, fail_rows = [], [], [], []
    curves = {}
    frames = {"solved": 0, "failed": 0}  # SO frames over all combinations
    for task, o in zip(tasks, outs):
        mname, sc, cr, tn = o["key"]
        base = dict(model=mname, scaling=sc, criterion=cr, trial=tn)
        if o["error"]:
            frames["failed"] += task.problem.n_frames
            fail_rows.append(dict(base, time=np.nan, reason=o["error"]))
            for k, ch in enumerate(channels):
                rows.append(dict(base, channel=ch, muscles=", ".join(task.problem.muscle_names[j]
                                                                    for j in task.channel_groups[k]),
                                 on_off=np.nan, r=np.nan, rmse=np.nan, n_cycles=0, reserve_cycles=np.nan,
                                 peak_reserve=np.nan, failed_frames=task.problem.n_frames))
            continue
        curves[o["key"]] = o["channel_cycles"]
        met = o["metrics"]
        n_fail = int(o["failed_times"].size)
        frames["failed"] += n_fail
        frames["solved"] += task.problem.n_frames - n_fail
        for t_, why in zip(o["failed_times"], o["failed_status"]):
            fail_rows.append(dict(base, time=float(t_), reason=why))
        res_cyc = int(o["reserve_over"].any(axis=1).sum()) if o["reserve_over"].size else 0
        peak_res = float(np.nanmax(o["reserve_peak"])) if o["reserve_peak"].size else np.nan
        for k, ch in enumerate(channels):
            rows.append(dict(
                base, channel=ch, muscles=", ".join(task.problem.muscle_names[j] for j in task.channel_groups[k]),
                on_off=_nanmean(met["on_off"][:, k]), r=_nanmean(met["r"][:, k]),
                rmse=_nanmean(met["rmse"][:, k]), n_cycles=int(np.isfinite(met["r"][:, k]).sum()),
                reserve_cycles=res_cyc, peak_reserve=peak_res, failed_frames=n_fail,
                coactivation_knee=o["coactivation"].get(f"knee_angle_{task.side}", np.nan),
                coactivation_hip=o["coactivation"].get(f"hip_flexion_{task.side}", np.nan),
                mean_excitation=float(o["mean_excitation"][k])))
        chan_of = {}
        for k, ch in enumerate(channels):
            for j in task.channel_groups[k]:
                chan_of[j] = ch
        reg = o["regions"].mean(axis=0)  # (M, 4) percent, mean over cycles
        for j, mu in enumerate(task.problem.muscle_names):
            frows.append(dict(base, muscle=mu, channel=chan_of.get(j, ""),
                              **{r: float(reg[j, i]) for i, r in enumerate(REGIONS)}))
        for r_, an in enumerate(o["reserve_names"]):
            rrows.append(dict(base, actuator=an, coordinate=task.problem.coordinate_names[task.reserve_coordinate[r_]],
                              peak=float(np.nanmax(o["reserve_peak"][:, r_])),
                              cycles_over=int(o["reserve_over"][:, r_].sum()), n_cycles=len(task.cycles)))
    table = pd.DataFrame(rows)
    fibres = pd.DataFrame(frows)
    reserves = pd.DataFrame(rrows)
    failures = pd.DataFrame(fail_rows, columns=["model", "scaling", "criterion", "trial", "time", "reason"])
    # increment rates across speeds
    inc_rows = []
    speeds = {t.name: t.speed for t in study.trials if t.speed is not None}
    if len(speeds) >= 2:
        names = list(speeds)
        v = [speeds[n] for n in names]
        ref = names.index(study.reference_trial) if study.reference_trial in names else int(np.argsort(v)[len(v) // 2])
        E = np.stack([emg_means[n] for n in names])
        means = {o["key"]: o["mean_excitation"] for o in outs if not o["error"]}
        for m in study.models:
            for sc in study.scalings:
                for cr in study.criteria:
                    keys = [(m.name, sc, cr, n) for n in names]
                    if not all(k in means for k in keys):
                        continue  # a failed combination has no rate
                    inc = increment_rates(v, E, np.stack([means[k] for k in keys]), ref)
                    for k, ch in enumerate(channels):
                        inc_rows.append(dict(model=m.name, scaling=sc, criterion=cr, channel=ch,
                                             **{key: float(val[k]) for key, val in inc.items()}))
    else:
        notes.append("increment rates need trials at two or more speeds (speed = ... in [[trials]]); none computed")
    increments = pd.DataFrame(inc_rows)
    notes = _settings_notes(study, pipe) + notes
    seconds["total"] = _time.perf_counter() - T0
    return CriteriaResult(study, table, fibres, reserves, increments, failures, curves, emg_curves, channels,
                          seconds, notes, frames)


def _nanmean(x: np.ndarray) -> float:
    """Mean over the cycles that have a value; NaN (no warning) when none has."""
    x = np.asarray(x, float)
    ok = np.isfinite(x)
    return float(x[ok].mean()) if ok.any() else np.nan


def _settings_notes(study: CriteriaStudy, pipeline) -> list[str]:
    """The choices behind the numbers, stated in every output."""
    chans = "; ".join(f"{ch} = {' + '.join(m)}" for ch, m in study.channels.items() if len(m) > 1)
    return [
        ("passive fibre forces are part of the muscle force in the static optimization's equilibrium "
         "(include_passive = true: F = passive + a * capacity); OpenSim's StaticOptimization leaves them out"
         if study.include_passive else
         "passive fibre forces are left out of the static optimization (include_passive = false), as in "
         "OpenSim's StaticOptimization"),
        f"static optimization on the {', '.join(study.coordinates)} coordinates of the trial's side; bounds "
        f"{study.bounds}; cost sum a^p + {study.reserve_weight:g} sum e^{study.reserve_exponent:g} over the reserves "
        f"of {study.actuators.name if study.actuators else '(none)'}",
        f"EMG: {pipeline.describe()}; channels of several muscles ({chans or 'none'}) combined as {study.combine}",
        f"on/off at {study.on_threshold:.0%} of each cycle's maximum; reserve use: cycles with a reserve above "
        f"{study.reserve_threshold:g} N m",
    ]
