"""Monte Carlo of Hill parameters for disuse adaptation: which parameters decide feasibility?

After Cowburn et al. (seed 000): the Hill parameters of three muscle groups are perturbed at
random within literature bounds, the muscle redundancy problem of an isokinetic knee extension is
solved for every sample, a sample is feasible when the muscles do the task without more than 9% help
from the knee reserve, and a step-wise logistic regression tells which parameters decide. Where the
seed solved an optimal-control problem per sample, bonemech solves per-frame QPs with Hill bounds
for whole batches of samples at once (:mod:`bonemech.studies.montecarlo_batch`), on Dask
(:mod:`bonemech.distributed`).

The parts: the task (:mod:`~bonemech.studies.montecarlo_task`), the settings, study file and
sampling (:mod:`~bonemech.studies.montecarlo_sampling`), the batch evaluation
(:mod:`~bonemech.studies.montecarlo_batch`), the convergence rule
(:mod:`~bonemech.studies.montecarlo_convergence`), the analysis
(:mod:`~bonemech.studies.montecarlo_analysis`) and the outputs (:mod:`~bonemech.studies.montecarlo_report`).
This module runs a study: :func:`run_montecarlo` and the ``bonemech montecarlo`` command.

Files in ``out``::

    study.json        the settings, the notes (geometry, reference) and the state of the run
    samples.csv       one row per sample: index, batch, the 15 perturbations (% of baseline), feasible,
                      status, knee_reserve_ratio, frames_solved, frames_infeasible, worst_knee_flexion_deg,
                      limiting; streamed batch by batch as batches finish, rewritten in sample order when
                      the study ends (CSV: appendable line by line and readable anywhere, so no Parquet)
    task/             motion.mot, reference.sto, pad_load.xml/.mot, inverse_dynamics.sto, groups.csv
    distribution.csv, feasible_range.csv, regression.csv, regression_steps.csv, kde.png,
    scatter_ofl.png, convergence.png, summary.json, report.md

Stopping and resuming. Batches are numbered; batch b holds samples b * batch_size ... and draws
its own random stream (:func:`~bonemech.studies.montecarlo_sampling.sample_batch`). The
convergence rule is checked in sample order at every batch boundary (from ``min_samples``) as the
contiguous run of finished batches grows; the study ends at the first boundary where it holds (or at
``max_samples``), and its table is the samples before that boundary: batches that finished beyond it
are dropped, so the table is the same with any number of workers. An interrupted study (Ctrl-C)
keeps every finished batch in ``samples.csv``; ``resume=True`` (``--resume``) checks that the
settings are the same, skips the finished batches and continues.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from bonemech.errors import DataError, ModelError

__all__ = ["MonteCarloResult", "prepare_study", "run_montecarlo", "read_samples",
           "SAMPLE_COLUMNS"]

#: Columns of samples.csv after the perturbation columns.
SAMPLE_COLUMNS = ("feasible", "status", "knee_reserve_ratio", "frames_solved", "frames_infeasible",
                  "worst_knee_flexion_deg", "limiting")


@dataclass
class MonteCarloResult:
    """A finished (or interrupted) study.

    ``samples``: the sample table (a DataFrame, sample order); ``converged`` and ``convergence`` (the
    rule at the end); ``history`` (the rule at every batch boundary); ``analysis`` (tables and
    regression, :class:`bonemech.studies.montecarlo_report.Analysis`), None when interrupted;
    ``notes``: model, geometry and reference as written in every output.
    """

    spec: object
    samples: object
    converged: bool
    convergence: object
    history: list
    interrupted: bool
    notes: dict
    out: Path | None = None
    files: list = field(default_factory=list)
    analysis: object = None
    seconds: float = 0.0
    scheduler: str = ""
    task: object = None

    @property
    def n_samples(self) -> int:
        return int(len(self.samples))

    @property
    def feasible_fraction(self) -> float:
        return float(self.samples["feasible"].mean()) if len(self.samples) else math.nan

    def summary(self) -> dict:
        from bonemech.studies.montecarlo_report import summary_dict

        if self.analysis is None:
            return {"n_samples": self.n_samples, "interrupted": self.interrupted}
        return summary_dict(self, self.analysis)

    def _record(self) -> dict:
        """The ``study.json`` of the finished study (the same keys, in the same order, as the run's)."""
        notes = self.notes
        rec = {"study": self.spec.to_dict(), "notes": {k: v for k, v in notes.items() if k != "groups"},
               "groups": notes["groups"], "columns": list(self.spec.space.columns)}
        rec["state"] = "interrupted" if self.interrupted else ("converged" if self.converged else "max_samples")
        rec["scheduler"] = self.scheduler
        rec["n_samples"] = self.n_samples
        rec["convergence_measure"] = None if self.convergence is None else self.convergence.measure
        return rec

    def write(self, out: str | Path, *, figures: bool = True) -> list[Path]:
        """Write the study's results into the folder ``out`` as :func:`run_montecarlo` leaves them:
        ``samples.csv`` (sample order), ``study.json`` and, with an analysis, its tables and
        (with ``figures``) figures (:func:`bonemech.studies.montecarlo_report.write_report`).
        The task files (``task/``) need the model and are written by the run only. An
        interrupted study's ``samples.csv`` holds the samples of its contiguous finished
        batches. Returns the files."""
        columns = self.spec.space.columns
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = [out / "samples.csv", out / "study.json"]
        _write_atomic(files[0], _header(columns) + _table_text(self.samples, columns))
        _write_atomic(files[1], json.dumps(self._record(), indent=1, default=str))
        if self.analysis is not None:
            from bonemech.studies.montecarlo_report import write_report

            files += write_report(out, self, self.analysis, figures=figures)
        return files

    def to_dataframe(self):
        """The sample table (a copy of :attr:`samples`): one row per sample, in sample order, the
        perturbation columns then :data:`SAMPLE_COLUMNS`."""
        return self.samples.copy()


# ------------------------------------------------------------------------------ preparation
@dataclass(frozen=True)
class _Job:
    """What a worker needs for one batch (plain data)."""

    spec: object
    reference: object
    geometry: str
    task_key: str
    batch: int
    size: int
    first: int


def _resolve_spec(study, overrides):
    from bonemech.studies.montecarlo_sampling import StudySpec, read_study_file, study_from_mapping

    ov = {k: v for k, v in overrides.items() if v is not None}
    if study is None:
        return study_from_mapping({}, **ov)
    if isinstance(study, StudySpec):
        if not ov:
            study.check()
            return study
        return study_from_mapping(_spec_to_mapping(study), source=study.source, **ov)
    if isinstance(study, Mapping):
        return study_from_mapping(study, **ov)
    p = Path(study)
    return study_from_mapping(read_study_file(p), source=str(p), base_dir=p.parent, **ov)


def _spec_to_mapping(spec) -> dict:
    from dataclasses import asdict

    from bonemech.studies.montecarlo_batch import PARAMETERS

    d = {}
    d.update({k: v for k, v in asdict(spec.task).items()})
    d.update({k: v for k, v in asdict(spec.settings).items() if k != "tabulate"})
    for k in ("model", "reference", "reference_column", "seed", "batch_size", "max_samples", "min_samples",
              "tolerance", "tail"):
        d[k] = getattr(spec, k)
    if spec.space.members is not None:
        d["groups"] = {g: list(m) for g, m in spec.space.members}
    lo, hi = spec.space.bounds()
    d["perturbations"] = {g: {p: [lo[i, j], hi[i, j]] for j, p in enumerate(PARAMETERS)}
                          for i, g in enumerate(spec.space.groups)}
    return {k: v for k, v in d.items() if v is not None}


def _task_key(spec, reference) -> str:
    h = hashlib.sha256()
    h.update(repr((spec.task, spec.space.members)).encode())
    h.update(np.ascontiguousarray(reference.time, float).tobytes())
    h.update(np.ascontiguousarray(reference.moment, float).tobytes())
    return h.hexdigest()


def _build_task(model, spec, reference, geometry):
    """The task with the study's groups (explicit membership or by knee moment arm)."""
    from bonemech.studies.montecarlo_task import build_task

    task = build_task(model, spec.task, reference, geometry=geometry)
    members = spec.space.membership()
    if members is not None:
        where = spec.source or "study"
        known = set(task.muscle_names)
        named = {m: g for g, ms in members.items() for m in ms}
        extra = sorted(set(named) - known)
        if extra:
            raise DataError(f"{where}: [groups] names muscle(s) {', '.join(extra)} that do not cross the leg "
                            f"coordinates; the leg's muscles: {', '.join(task.muscle_names)}")
        missing = [m for m in task.muscle_names if m not in named]
        if missing:
            raise DataError(f"{where}: [groups] leaves muscle(s) {', '.join(missing)} in no group; give every leg "
                            f"muscle a group")
        task = replace(task, groups=tuple(named[m] for m in task.muscle_names))
    else:
        absent = [g for g in task.groups if g not in spec.space.groups]
        if absent:
            raise DataError(f"the task's muscle groups {sorted(set(absent))} have no perturbation bounds")
    return task


def prepare_study(model=None, study=None, **overrides):
    """Check every input of a study without starting it.

    Returns ``(spec, model, task, reference, notes, model_path)``.

    Raises
    ------
    BonemechError
        The study file (unknown setting, group or parameter, bad or inverted bounds, unknown bounds
        mode), the model (missing file, coordinates, bodies), the reference (missing file or knee
        moment column, too short) or the task.
    """
    from bonemech.studies.montecarlo_task import load_model_noting_geometry, read_reference, synthetic_reference

    spec = _resolve_spec(study, overrides | {"model": model})
    if spec.model is None:
        raise DataError("no model: give the .osim model (e.g. RajagopalLaiUhlrich2023.osim; argument MODEL or "
                        "'model' in the study file)")
    path = Path(spec.model)
    if not path.is_file():
        raise ModelError(f"model file {path} does not exist")
    mdl, geometry = load_model_noting_geometry(path)
    if spec.reference is not None:
        ref = read_reference(spec.reference, spec.reference_column)
    else:
        ref = synthetic_reference(spec.task.speed, knee_start=spec.task.knee_start, knee_end=spec.task.knee_end)
    task = _build_task(mdl, spec, ref, geometry)
    straight = "STRAIGHT" in geometry
    notes = {"model": f"{mdl.name} ({path.name})", "geometry": geometry,
             "geometry_short": "straight muscle paths (wraps not applied)" if straight else geometry.split(";")[0],
             "reference": ref.source, "synthetic": bool(ref.synthetic),
             "groups": {g: [m for m, gg in zip(task.muscle_names, task.groups) if gg == g] for g in spec.space.groups}}
    return spec, mdl, task, ref, notes, path


# ------------------------------------------------------------------------------ the worker
def _batch_job(payload, job: _Job) -> dict:
    """Evaluate one batch on a worker (the task is built once per worker and cached)."""
    from bonemech.distributed import worker_cache
    from bonemech.studies.montecarlo_batch import evaluate_samples
    from bonemech.studies.montecarlo_sampling import sample_batch

    def build():
        from bonemech.studies.montecarlo_task import load_model_noting_geometry

        mdl, _ = load_model_noting_geometry(payload.path())
        return _build_task(mdl, job.spec, job.reference, job.geometry)

    task = worker_cache(("montecarlo-task", payload.digest, job.task_key), build)
    pct = sample_batch(job.spec.space, job.spec.seed, job.batch, job.size)
    out = evaluate_samples(task, pct / 100.0, job.spec.space.groups, job.spec.settings)
    return {"batch": job.batch, "first": job.first, "percent": pct, "outcome": out,
            "worst_knee_flexion_deg": task.knee_flexion_deg[out.worst_frame]}


# ------------------------------------------------------------------------------ files
def _fmt_float(v) -> str:
    return "" if not np.isfinite(v) else f"{v:.10g}"


def _rows(res: dict, columns) -> str:
    pct = res["percent"].reshape(res["percent"].shape[0], -1)
    o = res["outcome"]
    lines = []
    for i in range(pct.shape[0]):
        vals = [str(res["first"] + i), str(res["batch"])] + [repr(float(v)) for v in pct[i]]
        vals += [str(int(o.feasible[i])), str(o.status[i]), _fmt_float(o.reserve_ratio[i]), str(int(o.frames_solved[i])),
                 str(int(o.frames_infeasible[i])), _fmt_float(res["worst_knee_flexion_deg"][i]), str(o.limiting[i])]
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def _header(columns) -> str:
    return ",".join(("sample", "batch") + tuple(columns) + SAMPLE_COLUMNS) + "\n"


def read_samples(path: str | Path, columns=None, batch_sizes=None):
    """Read samples.csv into a DataFrame; rows of incomplete batches (an interrupted write) are dropped
    when ``batch_sizes`` (size of each batch) is given. ``feasible`` becomes bool."""
    import io

    import pandas as pd

    p = Path(path)
    text = p.read_text()
    if text and not text.endswith("\n"):  # a line cut by an interruption
        text = text[: text.rfind("\n") + 1]
    df = pd.read_csv(io.StringIO(text), dtype={"status": str, "limiting": str}, keep_default_na=False,
                     na_values={"knee_reserve_ratio": [""], "worst_knee_flexion_deg": [""]})
    if columns is not None:
        need = ["sample", "batch"] + list(columns) + list(SAMPLE_COLUMNS)
        if list(df.columns) != need:
            raise DataError(f"{p}: columns do not match the study ({', '.join(df.columns[:6])} ...); was it written "
                            f"by another study? Use another --out")
    df["feasible"] = df["feasible"].astype(int).astype(bool)
    if batch_sizes is not None and len(df):
        counts = df.groupby("batch")["sample"].count()
        complete = [b for b, n in counts.items() if b < len(batch_sizes) and n == batch_sizes[b]]
        df = df[df["batch"].isin(complete)]
        df = df.drop_duplicates("sample")
    return df.sort_values("sample").reset_index(drop=True)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ running
def run_montecarlo(model=None, study=None, *, out: str | Path | None = "montecarlo_results", scheduler="local",
                   n_workers: int | None = None, resume: bool = False, progress: bool = True, timeout: float = 5.0,
                   analyse: bool = True, figures: bool = True, on_batch: Callable | None = None,
                   **overrides) -> MonteCarloResult:
    """Run a Monte Carlo study (see the module docstring).

    Parameters
    ----------
    model : path, optional
        The .osim model (else the study file's ``model``).
    study : path (TOML/YAML), mapping or StudySpec, optional
        The study; keyword ``overrides`` (``speed``, ``seed``, ``max_samples``, ``batch_size``, ``bounds``,
        ``reference``, ``threshold``, ``thigh_support``, ... any study-file key) replace its values.
    out : path or None
        Output folder (None: nothing is written; no resume).
    scheduler : None, "none", "local", "tcp://HOST:PORT" or a distributed.Client
    n_workers : int, optional
        Worker processes of a local cluster (default: the cores).
    resume : bool
        Continue the study in ``out``.
    progress : bool
        A progress bar (samples done, feasible fraction, convergence measure).
    timeout : float
        Seconds to wait for a scheduler address.
    analyse, figures : bool
        Compute the analysis and write its tables / figures.
    on_batch : callable, optional
        ``on_batch(n_batches_done)`` after each finished batch (tests use it to interrupt).

    Raises
    ------
    BonemechError
        For any bad input, before anything starts (see :func:`prepare_study`), an unreachable
        scheduler, or an ``out`` that holds another study.
    """
    from bonemech.distributed import BatchProgress, FilePayload, open_executor, parse_scheduler, run_batches
    from bonemech.studies.montecarlo_convergence import convergence
    from bonemech.studies.montecarlo_sampling import batch_sizes

    t0 = _time.perf_counter()
    spec, mdl, task, ref, notes, path = prepare_study(model, study, **overrides)
    parse_scheduler(scheduler)  # the argument itself, before anything else
    columns = spec.space.columns
    sizes = batch_sizes(spec.max_samples, spec.batch_size)
    record = {"study": spec.to_dict(), "notes": {k: v for k, v in notes.items() if k != "groups"},
              "groups": notes["groups"], "columns": list(columns)}
    out_p = Path(out) if out is not None else None
    csv_p = out_p / "samples.csv" if out_p is not None else None
    done = {}
    if out_p is not None:
        sj = out_p / "study.json"
        if resume:
            if not sj.is_file() or not csv_p.is_file():
                raise DataError(f"{out_p}: nothing to resume (no study.json and samples.csv); run without --resume")
            old = json.loads(sj.read_text())
            if old.get("study") != record["study"] or old.get("columns") != record["columns"]:
                diff = sorted(k for k in set(old.get("study", {})) | set(record["study"])
                              if old.get("study", {}).get(k) != record["study"].get(k))
                raise DataError(f"{out_p}: the study there has other settings ({', '.join(diff) or 'columns'}); resume "
                                f"with the same settings or use another --out")
            prev = read_samples(csv_p, columns, sizes)
            for b, grp in prev.groupby("batch"):
                done[int(b)] = grp
        elif sj.exists() or (csv_p is not None and csv_p.exists()):
            raise DataError(f"{out_p} already holds a study; use --resume to continue it or another --out")

    with open_executor(scheduler, n_workers=n_workers, timeout=timeout) as ex:
        # everything is checked: start writing
        files = []
        if out_p is not None:
            out_p.mkdir(parents=True, exist_ok=True)
            from bonemech.studies.montecarlo_task import write_task_files

            files += write_task_files(mdl, task, out_p / "task")
            record["state"] = "running"
            record["scheduler"] = ex.description
            _write_atomic(out_p / "study.json", json.dumps(record, indent=1, default=str))
            if not resume:
                _write_atomic(csv_p, _header(columns))
        payload = ex.share(FilePayload.from_path(path))
        key = _task_key(spec, ref)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        state = {"prefix": 0, "stop": None, "history": [], "batches": 0}
        table_parts = dict(done)

        def prefix_values(upto):
            import pandas as pd

            return pd.concat([table_parts[b] for b in range(upto)])[list(columns)].to_numpy(float)

        def advance_prefix():
            """Grow the contiguous run of finished batches; check the rule at each new boundary."""
            while state["stop"] is None and state["prefix"] < len(sizes) and state["prefix"] in table_parts:
                state["prefix"] += 1
                n = int(starts[state["prefix"]])
                if n >= spec.min_samples or state["prefix"] == len(sizes):
                    chk = convergence(prefix_values(state["prefix"]), tail=spec.tail, tolerance=spec.tolerance)
                    state["history"].append(chk)
                    if chk.converged:
                        state["stop"] = state["prefix"]

        advance_prefix()
        todo = [b for b in range(len(sizes)) if b not in table_parts]

        def jobs():
            for b in todo:
                if state["stop"] is not None and b >= state["stop"]:
                    return
                yield b, (payload, _Job(spec, ref, notes["geometry"], key, b, sizes[b], int(starts[b])))

        n_feas = [sum(int(p["feasible"].sum()) for p in table_parts.values())]
        n_done = [sum(len(p) for p in table_parts.values())]
        with BatchProgress(f"Monte Carlo {spec.task.speed:g} deg/s", spec.max_samples, enabled=progress) as bar:
            def text():
                h = state["history"][-1].measure if state["history"] else math.inf
                f = n_feas[0] / n_done[0] if n_done[0] else math.nan
                return f"feasible {100 * f:.1f}%  convergence {100 * h:.2f}% (rule {100 * spec.tolerance:g}%)"

            bar.update(n_done[0], text())

            def on_result(b, res):
                import io

                import pandas as pd

                rows = _rows(res, columns)
                if csv_p is not None:
                    with open(csv_p, "a") as fh:
                        fh.write(rows)
                        fh.flush()
                        os.fsync(fh.fileno())
                part = pd.read_csv(io.StringIO(_header(columns) + rows), dtype={"status": str, "limiting": str},
                                   keep_default_na=False, na_values={"knee_reserve_ratio": [""],
                                                                      "worst_knee_flexion_deg": [""]})
                part["feasible"] = part["feasible"].astype(bool)
                table_parts[b] = part
                n_feas[0] += int(part["feasible"].sum())
                n_done[0] += len(part)
                state["batches"] += 1
                advance_prefix()
                bar.update(n_done[0], text())
                if on_batch is not None:
                    on_batch(state["batches"])
                return state["stop"] is None

            summary = run_batches(ex, _batch_job, jobs(), on_result=on_result, key_prefix="bonemech-montecarlo")
        scheduler_text = ex.description

    import pandas as pd

    interrupted = summary.interrupted
    stop = state["stop"]
    last = stop if stop is not None else state["prefix"]
    parts = [table_parts[b] for b in range(last) if b in table_parts]
    samples = (pd.concat(parts).sort_values("sample").reset_index(drop=True) if parts
               else pd.DataFrame(columns=["sample", "batch", *columns, *SAMPLE_COLUMNS]))
    converged = stop is not None
    finished = converged or (state["prefix"] == len(sizes))
    result = MonteCarloResult(spec=spec, samples=samples, converged=converged,
                              convergence=state["history"][-1] if state["history"] else None,
                              history=state["history"], interrupted=interrupted or not finished, notes=notes,
                              out=out_p, files=files, seconds=_time.perf_counter() - t0, scheduler=scheduler_text,
                              task=task)
    if out_p is not None:
        record["state"] = ("converged" if converged else "max_samples") if finished else "interrupted"
        record["n_samples"] = int(len(samples)) if finished else int(n_done[0])
        record["convergence_measure"] = None if result.convergence is None else result.convergence.measure
        if finished:
            _write_atomic(csv_p, _header(columns) + _table_text(samples, columns))
        _write_atomic(out_p / "study.json", json.dumps(record, indent=1, default=str))
        files += [csv_p, out_p / "study.json"]
    if finished and analyse and len(samples):
        from bonemech.studies.montecarlo_report import analyse as _analyse, write_report

        result.analysis = _analyse(samples, spec.space)
        if out_p is not None:
            result.files += write_report(out_p, result, result.analysis, figures=figures)
    return result


def _table_text(df, columns) -> str:
    """The rows of ``df`` formatted exactly as :func:`_rows` writes them."""
    n = 2 + len(columns)
    lines = []
    for vals in df.itertuples(index=False, name=None):
        out = [str(int(vals[0])), str(int(vals[1]))] + [repr(float(v)) for v in vals[2:n]]
        feas, status, ratio, solved, infeas, worst, lim = vals[n:]
        lim = "" if lim is None or (isinstance(lim, float) and math.isnan(lim)) else str(lim)
        out += [str(int(bool(feas))), str(status), _fmt_float(float(ratio)), str(int(solved)), str(int(infeas)),
                _fmt_float(float(worst)), lim]
        lines.append(",".join(out))
    return "\n".join(lines) + ("\n" if lines else "")
