"""Many trials at once: static optimization, bone loads and joint reactions for a whole study.

:func:`batch` (``bm.batch``, ``bonemech batch``) runs every trial of a list as one task on the
Dask layer of :mod:`bonemech.distributed` -- in this process (``scheduler="none"``), on a local
cluster of worker processes (``"local"``, the default, one per core) or on any running Dask
cluster (``"tcp://HOST:8786"`` or a ``distributed.Client``):

1. the trials are read and checked here (:func:`read_trials`); the input files of every trial
   (model, coordinates, external loads and their data file, actuator files) go to the workers as
   bytes (:class:`~bonemech.distributed.FilePayload`), so a worker needs no access to the
   user's paths;
2. on a worker, the model is compiled once per process and reused by every later trial with the
   same model file (:func:`~bonemech.distributed.worker_cache`); the trial then runs
   :func:`bonemech.workflows.static_optimization` exactly as ``bonemech so`` / ``so --setup`` runs
   it (an AnalyzeTool setup through :func:`bonemech.workflows.setup_arguments`), with the section
   loads of ``bones`` and, with ``joint_reactions``, :func:`bonemech.workflows.joint_reaction_files`
   on the forces just written;
3. each trial writes into its own folder ``OUT/<trial>/`` the files and the ``run.json`` manifest
   that ``bonemech so --out OUT/<trial>`` writes (plus ``joint_reactions.sto`` and its
   ``joint_reactions.sto.run.json``); the folders must be reachable from the workers (a local
   cluster, or a shared file system on a remote one);
4. ``OUT/batch_summary.csv`` (:data:`SUMMARY`) has one row per trial, in the order of the input,
   rewritten atomically as trials finish (within a second of each, and at the end of the batch or
   an interrupt): the trial's status (``complete``, ``failed``,
   ``not_run``), its one-line error, frames by status, seconds, peak muscle forces, peak bending
   per bone and diaphysis level (:func:`bonemech.bones.summary.bone_summary`) and peak joint
   reactions in body weights.

A trial that fails (bad input, a defect) is listed with its error and the others go on. On
Ctrl-C the trials finished so far are kept (each is a complete run set) and
:class:`~bonemech.errors.Interrupted` is raised after the summary is written; ``resume=True``
runs again only the trials whose folder does not hold a complete run of the same trial (same
input files by content and same settings: ``spec_sha256`` of the summary).

Input: AnalyzeTool setup files (a glob such as ``"setups/*.xml"``, a path, or a list of them),
or a table with one row per trial (``.csv`` or ``.toml``, :data:`TABLE_COLUMNS`). In a CSV,
lists (``actuators``, ``bones``, ``joints``) are separated by spaces or ``;`` and the time range
is two columns ``t0``, ``t1`` (s) or one ``time_range`` "T0 T1"; in TOML, the rows are
``[[trial]]`` tables with the same keys (lists as arrays, ``time_range = [T0, T1]``). Relative
paths are relative to the table's folder.
"""

from __future__ import annotations

import glob as _glob
import hashlib
import json
import math
import threading
import time as _time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from bonemech.errors import BonemechError, DataError, expect_type

__all__ = ["Trial", "TrialJob", "BatchResult", "read_trials", "batch", "trial_job", "run_trial", "SUMMARY",
           "TABLE_COLUMNS", "TRIAL_STATUSES"]

#: The combined summary table written into the batch folder.
SUMMARY = "batch_summary.csv"
#: Columns (CSV) / keys (TOML) of a trial table.
TABLE_COLUMNS = ("name", "setup", "model", "coordinates", "external_loads", "actuators", "time_range", "t0", "t1",
                 "cost", "bounds", "bones", "joints")
#: Status of a trial in the summary.
TRIAL_STATUSES = ("complete", "failed", "not_run")
#: Modules a trial needs, imported once for all the workers of a local cluster
#: (:func:`bonemech.distributed.start_local_workers`) rather than in each worker's first trial.
#: (A name that no longer imports is skipped by the server; the trial then imports what it needs.)
WORKER_PRELOAD = ("bonemech.batches", "bonemech.workflows", "bonemech.io.osim", "bonemech.io.osim_check",
                  "bonemech.io.motion", "bonemech.io.outputs", "bonemech.model.splines",
                  "bonemech.model.muscle_validation", "bonemech.geometry.paths", "bonemech.geometry.wrap",
                  "bonemech.geometry.sanity", "bonemech.muscle.inverse", "bonemech.muscle.bounds",
                  "bonemech.mechanics.inverse_dynamics", "bonemech.mechanics.actuators", "bonemech.qp.solve",
                  "bonemech.mechanics.joint_reactions", "bonemech.bones.section_loads", "bonemech.bones.summary")
_JR_FILE = "joint_reactions.sto"
_ERROR = "__bonemech_error__"
_SETUP_ONLY = ("name", "setup", "bones", "joints")


@dataclass(frozen=True)
class Trial:
    """One trial of a batch, as read from the input (paths absolute; see :func:`read_trials`).

    Either ``setup`` (an AnalyzeTool setup file) or ``model`` and ``coordinates``. ``bones`` and
    ``joints`` of a trial (None: the batch's) select its section loads and joint reactions;
    ``time_range`` (t0, t1) s, ``cost`` and ``bounds`` are :func:`bonemech.workflows.static_optimization`'s.
    ``source`` says where the trial was defined (for messages)."""

    name: str
    setup: str | None = None
    model: str | None = None
    coordinates: str | None = None
    external_loads: str | None = None
    actuators: tuple[str, ...] = ()
    time_range: tuple[float, float] | None = None
    cost: str | None = None
    bounds: str | None = None
    bones: tuple[str, ...] | None = None
    joints: tuple[str, ...] | None = None
    source: str = ""


@dataclass(frozen=True)
class TrialJob:
    """What a worker needs to run a trial: plain data and file bytes.

    ``model``, ``coordinates``, ``external_loads`` (the XML), ``external_data`` (its data file)
    and ``actuators`` are :class:`~bonemech.distributed.FilePayload` (or Dask futures of them);
    ``options`` are the keyword arguments of :func:`bonemech.workflows.static_optimization`
    besides the inputs; ``joints`` None: no joint reactions, () the default joints;
    ``spec`` the SHA-256 of everything that decides the result."""

    name: str
    out: str
    model: Any
    coordinates: Any
    external_loads: Any = None
    external_data: Any = None
    actuators: tuple = ()
    options: dict = field(default_factory=dict)
    joints: tuple[str, ...] | None = None
    lenient: bool = False
    spec: str = ""
    origins: dict = field(default_factory=dict)  # payload digest -> the user's path (for messages)


# ------------------------------------------------------------------------------ reading the input
def _split_list(value) -> tuple[str, ...] | None:
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        return tuple(str(v).strip() for v in value if str(v).strip())
    text = str(value).strip()
    if not text or text.lower() == "nan":
        return None
    return tuple(w for w in text.replace(";", " ").split() if w)


def _blank(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or str(value).strip() == ""


def _path(value, folder: Path, where: str, what: str, required: bool = False) -> str | None:
    if _blank(value):
        if required:
            raise DataError(f"{where}: no {what}; give the column '{what}'")
        return None
    p = Path(str(value).strip()).expanduser()
    if not p.is_absolute():
        p = folder / p
    return str(p)


def _time_range(row: dict, where: str):
    tr = row.get("time_range")
    t0, t1 = row.get("t0"), row.get("t1")
    if not _blank(tr) and not (_blank(t0) and _blank(t1)):
        raise DataError(f"{where}: give time_range or t0/t1, not both")
    if not _blank(tr):
        vals = tr if isinstance(tr, (list, tuple)) else str(tr).replace(";", " ").replace(",", " ").split()
    elif _blank(t0) and _blank(t1):
        return None
    else:
        vals = [t0, t1]
    try:
        a, b = (float(v) for v in vals)
    except (TypeError, ValueError):
        raise DataError(f"{where}: time range {vals!r}: expected two numbers (s), e.g. t0=0.5, t1=1.2") from None
    if not (math.isfinite(a) and math.isfinite(b)) or b < a:
        raise DataError(f"{where}: time range ({a:g}, {b:g}): expected finite times with t0 <= t1")
    return (a, b)


def _trial_from_row(row: dict, folder: Path, where: str, index: int) -> Trial:
    unknown = [k for k in row if k not in TABLE_COLUMNS]
    if unknown:
        raise DataError(f"{where}: unknown column(s) {', '.join(map(repr, unknown))}; a trial table has "
                        f"{', '.join(TABLE_COLUMNS)}")
    name = "" if _blank(row.get("name")) else str(row["name"]).strip()
    setup = _path(row.get("setup"), folder, where, "setup")
    if setup is not None:
        extra = [k for k in row if k not in _SETUP_ONLY and not _blank(row[k])]
        if extra:
            raise DataError(f"{where}: a row with a setup takes its {', '.join(extra)} from the setup file; leave "
                            f"those cells empty (a setup row may set only {', '.join(_SETUP_ONLY)})")
        return Trial(name or Path(setup).stem, setup=setup, bones=_split_list(row.get("bones")),
                     joints=_split_list(row.get("joints")), source=where)
    acts = _split_list(row.get("actuators")) or ()
    return Trial(
        name=name or f"trial_{index + 1:03d}",
        model=_path(row.get("model"), folder, where, "model", required=True),
        coordinates=_path(row.get("coordinates"), folder, where, "coordinates", required=True),
        external_loads=_path(row.get("external_loads"), folder, where, "external_loads"),
        actuators=tuple(_path(a, folder, where, "actuators") for a in acts),
        time_range=_time_range(row, where),
        cost=None if _blank(row.get("cost")) else str(row["cost"]).strip(),
        bounds=None if _blank(row.get("bounds")) else str(row["bounds"]).strip(),
        bones=_split_list(row.get("bones")),
        joints=_split_list(row.get("joints")),
        source=where,
    )


def _read_table(path: Path) -> list[Trial]:
    if path.suffix.lower() == ".toml":
        import tomllib

        try:
            doc = tomllib.loads(path.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise DataError(f"{path}: cannot read the trial table: {exc}") from None
        rows = doc.get("trial")
        other = [k for k in doc if k != "trial"]
        if other or not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise DataError(f"{path}: expected [[trial]] tables only (one per trial), found "
                            f"{', '.join(other) or type(rows).__name__}")
        where = [f"{path}, trial {i + 1}" for i in range(len(rows))]
    else:
        import pandas as pd

        try:
            df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True, comment=None)
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            raise DataError(f"{path}: cannot read the trial table: {exc}") from None
        df.columns = [str(c).strip() for c in df.columns]
        rows = [{k: (v.strip() or None) for k, v in r.items()} for r in df.to_dict("records")]
        where = [f"{path}, row {i + 2}" for i in range(len(rows))]  # row 1 is the header
    if not rows:
        raise DataError(f"{path}: the trial table has no trials")
    return [_trial_from_row(r, path.parent, w, i) for i, (r, w) in enumerate(zip(rows, where))]


def read_trials(trials) -> list[Trial]:
    """The trials of a batch input (see the module docstring).

    Parameters
    ----------
    trials : str, Path, Trial or a sequence of them
        A glob or path of AnalyzeTool setup files (``.xml``), a trial table (``.csv``, ``.toml``),
        :class:`Trial` objects, or a list mixing them.

    Returns
    -------
    list of Trial
        In input order (a glob's matches sorted by name).

    Raises
    ------
    DataError
        A glob without matches, a file of another kind, a table that cannot be read, or two trials
        with the same name (each trial has its own folder).
    """
    items = list(trials) if isinstance(trials, (list, tuple)) else [trials]
    if not items:
        raise DataError("trials: the list is empty; give setup files (a glob such as 'setups/*.xml') or a table")
    out: list[Trial] = []
    for item in items:
        if isinstance(item, Trial):
            out.append(item)
            continue
        expect_type("trials", item, (str, Path), "a glob or path of setup files (.xml), a trial table (.csv, "
                                                ".toml), a Trial, or a list of them")
        text = str(item)
        paths = sorted(_glob.glob(text, recursive=True)) if _glob.has_magic(text) else [text]
        if not paths:
            raise DataError(f"trials: no file matches {text!r}")
        for p in map(Path, paths):
            suffix = p.suffix.lower()
            if suffix in (".csv", ".toml"):
                if not p.is_file():
                    raise DataError(f"{p}: no such trial table")
                out.extend(_read_table(p))
            elif suffix == ".xml":
                # a missing or broken setup is the trial's failure (reported in the summary), not the batch's
                out.append(Trial(p.stem, setup=str(p.absolute()), source=str(p)))
            else:
                raise DataError(f"{p}: expected an AnalyzeTool setup (.xml) or a trial table (.csv, .toml)")
    seen: dict[str, str] = {}
    for t in out:
        if not t.name or t.name in (".", "..") or "/" in t.name or "\\" in t.name:
            raise DataError(f"{t.source}: trial name {t.name!r} cannot be a folder name; give another 'name'")
        if t.name in seen:
            raise DataError(f"trial name {t.name!r} is used twice ({seen[t.name]} and {t.source}); each trial writes "
                            f"into its own folder: give the rows distinct 'name's")
        seen[t.name] = t.source
    return out


# ------------------------------------------------------------------------------ one trial
def _payload(path: str | None, what: str, trial: Trial, cache: dict):
    from bonemech.distributed import FilePayload

    if path is None:
        return None
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        st = None
    if st is None or not p.is_file():
        raise DataError(f"{trial.source}: {what} file {path} does not exist")
    key = ("payload", str(p.absolute()), st.st_size, st.st_mtime_ns)  # a batch reads a shared file once
    if key not in cache:
        cache[key] = FilePayload.from_path(p)
    return cache[key]


def _datafile(ext: str, cache: dict) -> str:
    """The data file an ExternalLoads XML names (read once per batch)."""
    from bonemech.io.external_loads import read_external_loads

    key = ("datafile", str(Path(ext).absolute()))
    if key not in cache:
        cache[key] = str(read_external_loads(ext).datafile)
    return cache[key]


def trial_job(trial: Trial, out: str | Path, *, bones: Sequence[str] | None = None, joints=None,
              solver: str = "auto", stations: int = 21, bone_stations: int = 51, lenient: bool = False,
              dedupe_time: bool = False, _cache: dict | None = None) -> TrialJob:
    """Read a trial's files and settings into a :class:`TrialJob` (in the client process).

    A setup goes through :func:`bonemech.workflows.setup_arguments` (the same path as
    ``bonemech so --setup``); ``bones`` and ``joints`` are the batch's defaults (a trial's own
    take precedence). Raises a :class:`~bonemech.errors.BonemechError` naming the trial's file
    for input that cannot run."""
    cache = {} if _cache is None else _cache

    if trial.setup is not None:
        from bonemech.workflows import setup_arguments

        if not Path(trial.setup).is_file():
            raise DataError(f"{trial.setup}: no such setup file")
        kw = setup_arguments(trial.setup)
        kw.pop("out")  # the trial's folder instead of the setup's results directory
        model, coords = kw.pop("model"), kw.pop("coordinates")
        ext, acts = kw.pop("external_loads"), tuple(kw.pop("actuators"))
    else:
        model, coords, ext, acts = trial.model, trial.coordinates, trial.external_loads, trial.actuators
        kw = {"time_range": trial.time_range, "cost": trial.cost}
        if trial.bounds is not None:
            kw["bounds"] = trial.bounds
    tb = trial.bones if trial.bones is not None else (tuple(bones) if bones else None)
    tj = trial.joints if trial.joints is not None else (None if joints is None else tuple(joints))
    kw.update(solver=solver, bones=list(tb) if tb else None, stations=stations, bone_stations=bone_stations,
              dedupe_time=dedupe_time, progress=False)
    mp = _payload(model, "model", trial, cache)
    cp = _payload(coords, "coordinates", trial, cache)
    ep = dp = None
    if ext is not None:
        ep = _payload(ext, "external loads", trial, cache)
        dp = _payload(_datafile(ext, cache), "external loads data", trial, cache)
    ap = tuple(_payload(a, "actuators", trial, cache) for a in acts)
    spec = {"model": mp.digest, "coordinates": cp.digest, "external_loads": ep and ep.digest,
            "external_data": dp and dp.digest, "actuators": [a.digest for a in ap],
            "options": {k: v for k, v in kw.items() if k != "progress"}, "joints": tj, "lenient": bool(lenient)}
    digest = hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()
    pairs = ((mp, model), (cp, coords), (ep, ext), *zip(ap, acts))
    origins = {p.digest: str(path) for p, path in pairs if p is not None}
    if dp is not None:
        origins[dp.digest] = _datafile(ext, cache)
    # absolute: a local worker's working directory is the one its fork server started in
    folder = str(Path(out).absolute() / trial.name)
    return TrialJob(trial.name, folder, mp, cp, ep, dp, ap, kw, tj, bool(lenient), digest, origins)


def _peak(v: np.ndarray) -> float:
    return float(np.nanmax(v)) if np.isfinite(v).any() else math.nan


def run_trial(job: TrialJob, *files) -> dict:
    """Run one trial (on a worker; see the module docstring) and return its summary row.

    ``files``, if given, replace the job's payloads (model, coordinates, external loads, their
    data, actuators...): Dask hands a task its top-level arguments' shared values, not those
    inside a dataclass. The model is compiled once per process for each model file (by content)
    and lenient flag; the trial's files and manifest go to ``job.out``. A
    :class:`~bonemech.errors.BonemechError` (the trial's bad input) is returned as
    ``{"__bonemech_error__": message}``, its message naming the user's files rather than the
    worker's copies; other exceptions (defects) are raised."""
    from bonemech.errors import BonemechError

    if files:
        job = replace(job, model=files[0], coordinates=files[1], external_loads=files[2], external_data=files[3],
                      actuators=tuple(files[4:]))
    try:
        return _run_trial(job)
    except BonemechError as exc:
        # the trial's bad input is its result (a one-line error for the summary), not a task
        # failure that the cluster would log with a traceback
        msg = str(exc)
        for p in (job.model, job.coordinates, job.external_loads, job.external_data, *job.actuators):
            if p is not None and p.digest in job.origins:
                msg = msg.replace(str(p.path()), job.origins[p.digest])
        return {_ERROR: " ".join(msg.split())}


def _run_trial(job: TrialJob) -> dict:
    from bonemech.distributed import worker_cache
    from bonemech.io.external_loads import read_external_loads
    from bonemech.workflows import joint_reaction_files, load_model, static_optimization

    t0 = _time.perf_counter()
    model = worker_cache(("batch-model", job.model.digest, job.lenient),
                         lambda: load_model(job.model.path(), lenient=job.lenient))
    el = None
    if job.external_loads is not None:
        el = read_external_loads(job.external_loads.path(), datafile=job.external_data.path())
    coords = str(job.coordinates.path())
    acts = [str(a.path()) for a in job.actuators] or None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = static_optimization(model, coords, external_loads=el, actuators=acts, out=job.out, **job.options)
        res = run.result
        row: dict = {}
        st = np.asarray(res.status).astype(str)
        row["frames"] = int(st.size)
        from bonemech.qp.results import STATUSES

        for s in STATUSES:
            row[f"frames_{s}"] = int((st == s).sum())
        bw = model.total_mass * float(np.linalg.norm(model.gravity))
        jr_rows = {}
        if job.joints is not None:
            forces = [f for f in run.files if f.name.endswith("_StaticOptimization_force.sto")]
            t, jr = joint_reaction_files(model, coords, str(forces[0]), actuators=acts, external_loads=el,
                                         joints=list(job.joints) or None, lowpass=job.options.get("lowpass"),
                                         time_range=job.options.get("time_range"), out=Path(job.out) / _JR_FILE,
                                         dedupe_time=job.options.get("dedupe_time", False), lenient=job.lenient)
            row["jr_frames_missing"] = int((~np.isfinite(jr[0].force).all(axis=1)).sum()) if jr else 0
            for r in jr:
                jr_rows[f"{r.joint} peak reaction [BW]"] = _peak(np.linalg.norm(r.force, axis=1)) / bw
    row["seconds"] = round(_time.perf_counter() - t0, 3)
    row["warnings"] = " | ".join(dict.fromkeys(" ".join(str(w.message).split()) for w in caught))[:500]
    for j, mu in enumerate(res.muscle_names):
        row[f"{mu} peak force [N]"] = _peak(res.forces[:, j])
    if run.summary is not None:
        df = run.summary
        for r in df[df["quantity"].astype(str).str.startswith("bending")].itertuples():
            row[f"{r.bone} {100 * r.level:g}% {r.quantity} peak [{r.unit}]"] = float(r.peak)
    row.update(jr_rows)
    return row


def _trial_complete(job: TrialJob, previous: dict) -> bool:
    """The trial's folder holds a complete run of this very trial (resume)."""
    from bonemech.io.outputs import MANIFEST

    prev = previous.get(job.name)
    if prev is None or prev.get("status") != "complete" or prev.get("spec_sha256") != job.spec:
        return False
    manifests = [Path(job.out) / MANIFEST]
    if job.joints is not None:
        manifests.append(Path(job.out) / f"{_JR_FILE}.run.json")
    for m in manifests:
        try:
            if json.loads(m.read_text()).get("status") != "complete":
                return False
        except (OSError, ValueError):
            return False
    return True


# ------------------------------------------------------------------------------ the batch
@dataclass
class BatchResult:
    """What :func:`batch` did.

    Attributes
    ----------
    summary : pandas.DataFrame
        One row per trial (input order), as written to ``OUT/batch_summary.csv``.
    out : Path
    ran, skipped : list of str
        Trials run now, and trials a resume found complete.
    interrupted : bool
    seconds : float
        Wall time of the whole batch.
    scheduler : str
        Where it ran.
    """

    summary: Any
    out: Path
    ran: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    interrupted: bool = False
    seconds: float = 0.0
    scheduler: str = ""

    @property
    def failed(self) -> list[str]:
        """Trials that failed (their error is in the summary's ``error`` column)."""
        return [str(n) for n in self.summary.loc[self.summary["status"] == "failed", "trial"]]

    @property
    def unsolved(self) -> list[str]:
        """Complete trials with frames without a solution (or joint reactions without forces)."""
        s = self.summary
        if "frames_optimal" not in s:
            return []
        ok = s["status"] == "complete"
        bad = (s["frames_optimal"].fillna(0) < s["frames"].fillna(0))
        if "jr_frames_missing" in s:
            bad = bad | (s["jr_frames_missing"].fillna(0) > 0)
        return [str(n) for n in s.loc[ok & bad, "trial"]]

    @property
    def exit_status(self) -> int:
        """130 interrupted, 3 when a trial failed or has unsolved frames, else 0."""
        if self.interrupted:
            return 130
        return 3 if (self.failed or self.unsolved) else 0

    def write(self, out: str | Path) -> list[Path]:
        """Write ``batch_summary.csv`` (:attr:`summary`, as :func:`batch` writes it) into the folder
        ``out``. Each trial's own files are written by its worker into ``<out>/<trial>/``.
        Returns ``[file]``."""
        from bonemech.io.outputs import write_table

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        return [write_table(out / SUMMARY, self.summary, float_format="%.10g", na_rep="")]

    def to_dataframe(self):
        """The per-trial summary (a copy of :attr:`summary`): one row per trial, input order."""
        return self.summary.copy()


_FIRST = ["trial", "status", "error", "frames", "frames_optimal", "frames_infeasible", "frames_solver_failed",
          "frames_interrupted", "jr_frames_missing", "seconds", "folder", "source", "spec_sha256", "warnings"]


def _summary_frame(rows: list[dict]):
    import pandas as pd

    cols = [c for c in _FIRST if any(c in r for r in rows)]
    for r in rows:
        cols += [c for c in r if c not in cols]
    return pd.DataFrame(rows, columns=cols)


def _longest_first(names: list[str], jobs: dict) -> list[str]:
    """Trials by decreasing time range (a trial over the whole recording first), else in input order."""
    def span(n):
        tr = jobs[n].options.get("time_range")
        return math.inf if tr is None else round(float(tr[1]) - float(tr[0]), 6)  # equal spans: ties

    return sorted(names, key=lambda n: -span(n))


class _SummaryWriter:
    """Rewrites ``OUT/batch_summary.csv`` (the whole table) as trials finish, without making a batch
    quadratic in its trials.

    A rewrite costs time in proportion to the trials (about 90 ms for 200 rows of the gait2392 walk),
    so rewriting after every trial would cost O(trials^2) in this process, which shares the cores
    with the workers. :meth:`update` rewrites at once when the last rewrite is at least ``interval``
    seconds old (and at least 20 times the last rewrite's duration, to keep this under 5 % of the
    time), else a timer rewrites when that time is up: the file lags the finished trials by at most
    that interval. :meth:`close` rewrites it a last time (the end of the batch or an interrupt)."""

    def __init__(self, path: Path, rows: dict, order: list, interval: float = 1.0):
        self.path, self.rows, self.order, self.interval = path, rows, order, float(interval)
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._last, self._cost, self._dirty = -math.inf, 0.0, False

    def _wait(self) -> float:
        return max(self.interval, 20.0 * self._cost)

    def _write(self):
        from bonemech.io.outputs import write_table

        t = _time.perf_counter()
        df = _summary_frame([self.rows[n] for n in self.order])
        write_table(self.path, df, float_format="%.10g", na_rep="")
        self._last = _time.perf_counter()
        self._cost, self._dirty = self._last - t, False
        return df

    def update(self, name: str, row: dict) -> None:
        with self._lock:
            self.rows[name] = row
            self._dirty = True
            late = _time.perf_counter() - self._last
            if late >= self._wait():
                self._write()
            elif self._timer is None:
                self._timer = threading.Timer(self._wait() - late, self._flush)
                self._timer.daemon = True
                self._timer.start()

    def _flush(self) -> None:
        with self._lock:
            self._timer = None
            if self._dirty:
                self._write()

    def close(self):
        """Rewrite the table now (cancelling a pending rewrite); returns it as a DataFrame."""
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            return self._write()


def _read_previous(path: Path) -> dict:
    """The rows of a previous summary by trial name ({} when there is none or it cannot be read)."""
    if not path.is_file():
        return {}
    import pandas as pd

    text_cols = ("trial", "status", "error", "spec_sha256", "warnings", "source", "folder")
    try:
        df = pd.read_csv(path, dtype={c: str for c in text_cols})
    except (OSError, ValueError):
        return {}
    for c in text_cols:
        if c in df:
            df[c] = df[c].fillna("")
    return {str(r["trial"]): r for r in df.to_dict("records")}


def batch(trials, *, out: str | Path = "batch_results", scheduler="local", n_workers: int | None = None,
          resume: bool = False, bones: Sequence[str] | None = None, joint_reactions: bool = False,
          joints: Sequence[str] | None = None, solver: str = "auto", stations: int = 21, bone_stations: int = 51,
          lenient: bool = False, dedupe_time: bool = False, progress: bool = True, timeout: float = 5.0,
          on_trial: Callable[[str, dict], None] | None = None) -> BatchResult:
    """Run static optimization (and bone loads, joint reactions) for every trial of a study.

    Parameters
    ----------
    trials : str, Path, Trial or a list of them
        Setup files (a glob) or a trial table (see :func:`read_trials`).
    out : path
        The batch folder: ``OUT/<trial>/`` per trial and ``OUT/batch_summary.csv``.
    scheduler : None, "none", "local", "tcp://HOST:PORT" or a distributed.Client
        Where the trials run (:func:`bonemech.distributed.open_executor`).
    n_workers : int, optional
        Worker processes of a local cluster (default: the cores).
    resume : bool
        Skip the trials whose folder already holds a complete run of the same trial.
    bones : sequence of str, optional
        Bones for the section loads of every trial (a table's ``bones`` column overrides it).
    joint_reactions : bool
        Also joint reactions from each trial's forces (``joints``, default hip, knee and ankle
        of the right leg when the model has them).
    solver, stations, bone_stations, lenient, dedupe_time
        As in :func:`bonemech.workflows.static_optimization`.
    progress : bool
        A progress bar: trials done, failed and running, with the time left.
    timeout : float
        Seconds to wait for a scheduler address.
    on_trial : callable, optional
        ``on_trial(name, row)`` in this process after each trial (tests use it to interrupt).

    Returns
    -------
    BatchResult
        Its ``exit_status`` is 3 when a trial failed or has frames without a solution.

    Raises
    ------
    BonemechError
        Bad arguments, an input that cannot be read as trials, or an unreachable scheduler
        (before any trial runs). A single trial's bad input is not raised: it is that trial's
        ``failed`` row.
    Interrupted
        On Ctrl-C / SIGTERM, after the summary of the trials finished so far is written.
    """
    from bonemech.distributed import BatchProgress, open_executor, parse_scheduler, run_batches
    from bonemech.errors import Interrupted
    from bonemech.qp.solvers import check_solver

    t_start = _time.perf_counter()
    expect_type("out", out, (str, Path), "a folder path (str or pathlib.Path)")
    if parse_scheduler(scheduler).kind == "local":
        # the workers' imports run in the background while the trials are read here
        from bonemech.distributed import start_local_workers

        start_local_workers(WORKER_PRELOAD)
    check_solver(solver)
    from bonemech.workflows import unique_names

    bones = unique_names("bones", bones, "bone") or None
    joints = unique_names("joints", joints, "joint") or None
    trial_list = read_trials(trials)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataError(f"out {str(out)!r} is a file; give a folder for the batch")
    summary_path = out / SUMMARY
    previous = _read_previous(summary_path) if resume else {}
    jr = tuple(joints) if joint_reactions and joints else (() if joint_reactions else None)

    rows: dict[str, dict] = {}
    jobs: dict[str, TrialJob] = {}
    base = {}
    cache: dict = {}
    for t in trial_list:
        base[t.name] = {"trial": t.name, "folder": str(out / t.name), "source": t.source, "error": ""}
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                jobs[t.name] = trial_job(t, out, bones=bones, joints=jr, solver=solver, stations=stations,
                                         bone_stations=bone_stations, lenient=lenient, dedupe_time=dedupe_time,
                                         _cache=cache)
            if caught:
                base[t.name]["warnings"] = " | ".join(dict.fromkeys(" ".join(str(w.message).split()) for w in caught))
        except BonemechError as exc:
            rows[t.name] = base[t.name] | {"status": "failed", "error": " ".join(str(exc).split())}
    skipped = []
    for name, job in jobs.items():
        if resume and _trial_complete(job, previous):
            rows[name] = dict(previous[name]) | {"trial": name}
            skipped.append(name)
        else:
            rows[name] = base[name] | {"status": "not_run", "spec_sha256": job.spec}
    todo = [n for n in jobs if n not in skipped]
    order = [t.name for t in trial_list]
    out.mkdir(parents=True, exist_ok=True)

    summary = _SummaryWriter(summary_path, rows, order)
    summary.close()  # every trial listed (not_run) before any runs
    ran: list[str] = []
    state = {"submitted": 0, "done": 0, "failed": sum(r["status"] == "failed" for r in rows.values())}
    interrupted, where = False, parse_scheduler(scheduler).describe()
    total = len(order)
    try:
        with open_executor(scheduler, n_workers=n_workers, timeout=timeout, preload=WORKER_PRELOAD) as ex:
            shared: dict[str, Any] = {}

            def share(p):  # each distinct file goes to the workers once
                if p is None:
                    return None
                if p.digest not in shared:
                    shared[p.digest] = ex.share(p)
                return shared[p.digest]

            def tasks():
                # on several workers the longest trials go first, so that no long one is left
                # running alone at the end (longest-processing-time order; outputs do not depend on it)
                for n in (_longest_first(todo, jobs) if ex.n_workers > 1 else todo):
                    j = jobs[n]
                    light = replace(j, model=None, coordinates=None, external_loads=None, external_data=None,
                                    actuators=())
                    yield n, (light, share(j.model), share(j.coordinates), share(j.external_loads),
                              share(j.external_data), *(share(a) for a in j.actuators))

            with BatchProgress(f"batch of {total} trials", total, enabled=progress, unit="trials") as bar:
                def text():
                    running = min(state["submitted"] - state["done"], ex.n_workers)
                    return f"failed {state['failed']}  running {running}"

                def finished():
                    return len(skipped) + state["done"] + (total - len(jobs))

                bar.update(finished(), text())

                def on_submit(name):
                    state["submitted"] += 1
                    bar.update(finished(), text())

                def record(name, row):  # a finished trial: its summary row, the file, the bar
                    summary.update(name, base[name] | {"spec_sha256": jobs[name].spec} | row)
                    state["done"] += 1
                    state["failed"] += row["status"] == "failed"
                    ran.append(name)
                    bar.update(finished(), text())
                    if on_trial is not None:
                        on_trial(name, rows[name])
                    return True

                def on_result(name, row):
                    if _ERROR in row:
                        return on_error(name, BonemechError(row[_ERROR]))
                    return record(name, {"status": "complete"} | row)

                def on_error(name, exc):
                    kind = "" if isinstance(exc, BonemechError) else f"{type(exc).__name__}: "
                    return record(name, {"status": "failed", "error": " ".join(f"{kind}{exc}".split())})

                res = run_batches(ex, run_trial, tasks(), on_result=on_result, on_error=on_error,
                                  key_prefix="bonemech-batch", on_submit=on_submit)
            where = ex.description
        interrupted = res.interrupted
    except KeyboardInterrupt:  # while the cluster starts or closes
        interrupted = True
    df = summary.close()
    result = BatchResult(df, out, ran, skipped, interrupted, _time.perf_counter() - t_start, where)
    if interrupted:
        n_done = sum(rows[n]["status"] == "complete" for n in order)
        exc = Interrupted("batch interrupted")
        exc.partial = result
        exc.__dict__.setdefault("bonemech_outputs", []).append(
            f"{n_done} of {total} trials complete in {out} ({SUMMARY} lists them); 'bonemech batch ... --resume' "
            f"runs the others")
        raise exc
    return result
