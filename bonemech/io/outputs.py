"""Atomic, self-describing outputs: every file complete or absent, a run's files as one set.

Two layers:

* :func:`atomic_file` -- every writer in bonemech writes through it: the content goes to a
  temporary name in the destination folder (``.<name>.<pid>.part``) and is renamed into place
  (``os.replace``, atomic on POSIX and Windows) only once it is complete and flushed. An
  interrupted or failing write leaves no file, never a header-only or truncated one.
* :class:`RunOutputs` -- a run's files are committed together. While a run is open, completed
  files stay under their temporary names; at the end the run's files are renamed into place,
  the previous run's files that this run does not write again are removed, and the manifest
  ``run.json`` (for a single-file output ``<file>.run.json``) is written **last**: the inputs
  with their sha256, the options, the bonemech version, frame counts by status and the files
  written (with their sha256). A folder without a ``run.json`` whose ``status`` is
  ``"complete"`` is visibly incomplete.

Re-run policy: **a new run replaces the previous run's files as a set.** The previous result
stays untouched until the new run is complete; then, in one commit during which SIGINT and
SIGTERM are held back, the new files replace it and the files the previous manifest lists but
the new run does not write (a bone table no longer asked for, a figure) are deleted. Files
that no manifest lists (the user's own) are never touched. Two runs writing into one target
at the same time are refused: a lock file (``.bonemech.lock``) holds the target while a run
is open; a lock left by a process that no longer exists is taken over.

Interrupted runs (Ctrl-C, SIGTERM): what is complete is kept and said so. If the target holds
no complete previous run, the files finished so far (for static optimization, the frames
solved so far) are committed with ``status: "interrupted"`` in the manifest. If it holds a
complete previous run, that run is left as it was and the partial files are discarded: the
good result is never replaced by an incomplete one.

Runs nest: a workflow that calls other workflows (``bonemech run``) opens one run; the inner
workflows' files join it.
"""

from __future__ import annotations

import contextlib
import contextvars
import datetime as _dt
import hashlib
import json
import os
import signal
import socket
import sys
from pathlib import Path
from typing import Iterator, Mapping

from bonemech.errors import DataError

__all__ = ["atomic_file", "write_text", "write_table", "write_csv", "RunOutputs", "run_outputs", "sha256", "MANIFEST", "active_run", "check_target"]

MANIFEST = "run.json"
LOCK = ".bonemech.lock"
_PART = ".part"

_active: contextvars.ContextVar["RunOutputs | None"] = contextvars.ContextVar("bonemech_run", default=None)


def sha256(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _temp_name(final: Path) -> Path:
    return final.with_name(f".{final.name}.{os.getpid()}{_PART}")


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM back for a short critical section (delivered after it)."""
    held = False
    if hasattr(signal, "pthread_sigmask"):
        try:
            old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
            held = True
        except (ValueError, OSError):  # not the main thread, or unsupported
            pass
    try:
        yield
    finally:
        if held:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Context manager giving a temporary path to write ``path`` to.

    On a normal exit the temporary file is fsync'ed and renamed to ``path`` (or, inside an
    open :class:`RunOutputs` covering ``path``, handed to the run, which renames it when the
    run commits). On any exception the temporary file is removed and the exception goes on.
    The folder of ``path`` must exist.

    Raises
    ------
    DataError
        If the folder does not exist or the file cannot be written (naming the file).
    """
    final = Path(path)
    if not final.parent.is_dir():
        raise DataError(f"{final}: cannot write file: folder {final.parent} does not exist")
    if final.is_dir():
        raise DataError(f"{final}: cannot write file: a folder of that name exists; choose another name")
    tmp = _temp_name(final)
    try:
        yield tmp
        if not tmp.exists():
            raise DataError(f"{final}: nothing was written")  # pragma: no cover - writer bug
        try:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        except OSError:
            pass
        run = _active.get()
        if run is not None and run.covers(final):
            run._stage(tmp, final)
        else:
            with _signals_held():
                os.replace(tmp, final)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise DataError(f"{final}: cannot write file: {exc.strerror or exc}") from None
        raise


def write_text(path: str | Path, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` through :func:`atomic_file`; returns the path."""
    path = Path(path)
    with atomic_file(path) as tmp:
        with open(tmp, "w", encoding=encoding, newline="") as fh:
            fh.write(text)
    return path


def write_table(path: str | Path, df, **to_csv) -> Path:
    """``df.to_csv(path, index=False, **to_csv)`` (a pandas DataFrame) through :func:`atomic_file`;
    returns the path."""
    path = Path(path)
    to_csv.setdefault("index", False)
    with atomic_file(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            df.to_csv(fh, **to_csv)
    return path


def write_csv(df, path, float_format: str = "%.9g") -> None:
    """``df.to_csv(path, index=False, float_format=..., na_rep="")``, about 10x faster on the long
    section tables: one %-format per row (numbers as ``float_format``, NaN as an empty cell)."""
    import numpy as np
    import pandas as pd

    cols = list(df.columns)
    is_num = [pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c]) for c in cols]
    for c, num in zip(cols, is_num):
        if not num and df[c].astype(str).str.contains(r'[,"\n]').any():
            with open(path, "w", newline="") as fh:  # text that needs quoting: pandas' writer
                df.to_csv(fh, index=False, float_format=float_format, na_rep="")
            return
    fmt = ",".join(float_format if num else "%s" for num in is_num)
    rows = df.to_numpy(dtype=object).tolist()
    num_cols = [c for c, num in zip(cols, is_num) if num]
    bad = df[num_cols].isna().any(axis=1).to_numpy() if num_cols else np.zeros(len(df), bool)
    lines = []
    for r, has_nan in zip(rows, bad):
        if has_nan:
            lines.append(",".join("" if (num and v != v) else ((float_format % v) if num else str(v))
                                  for v, num in zip(r, is_num)))
        else:
            lines.append(fmt % tuple(r))
    with open(path, "w", newline="") as fh:
        fh.write(",".join(cols) + "\n")
        if lines:
            fh.write("\n".join(lines) + "\n")


def active_run() -> "RunOutputs | None":
    """The run currently open in this context (None outside any)."""
    return _active.get()


def check_target(target: str | Path, *, kind: str = "folder", argument: str = "out") -> Path:
    """Refuse an output target that cannot be written, before any work is done.

    ``kind="folder"``: ``target`` must be a folder or not exist yet (its nearest existing
    parent writable); ``kind="file"``: ``target`` must not be a folder and its folder must be
    writable (or creatable).

    Raises
    ------
    DataError
        Naming the argument, the path and the fix.
    """
    p = Path(target)
    if kind == "folder":
        if p.exists() and not p.is_dir():
            raise DataError(f"{argument} {str(p)!r}: an existing file, not a folder; give a folder to write the "
                            f"results into (it is created if missing)")
        probe = p
    else:
        if p.is_dir():
            raise DataError(f"{argument} {str(p)!r}: an existing folder; give a file name (e.g. {p / 'out.sto'})")
        probe = p.parent
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise DataError(f"{argument} {str(p)!r}: {str(probe)!r} is a file, so the folder cannot be created; "
                        f"choose another path")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise DataError(f"{argument} {str(p)!r}: no permission to write in {str(probe)!r}; choose a writable "
                        f"folder")
    try:  # the real test (permissions say yes to root everywhere, even where nothing can be written)
        import tempfile

        with tempfile.TemporaryFile(dir=probe, prefix=".bonemech-probe-"):
            pass
    except OSError as exc:
        raise DataError(f"{argument} {str(p)!r}: cannot write in {str(probe)!r} ({exc.strerror or exc}); choose a "
                        f"writable folder") from None
    return p


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def _jsonable(v):
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, set, frozenset)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, float):
        return v if v == v and abs(v) != float("inf") else None
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    try:
        import numpy as np

        if isinstance(v, np.generic):
            return _jsonable(v.item())
        if isinstance(v, np.ndarray):
            return _jsonable(v.tolist())
    except ImportError:  # pragma: no cover
        pass
    return repr(v)


class RunOutputs:
    """One run's output files, committed together with a manifest written last.

    Parameters
    ----------
    target : path
        The output folder (``kind="folder"``) or file (``kind="file"``).
    command : str
        What produced the run (``"so"``, ``"run"``, a function name), for the manifest.
    inputs : mapping of str to path or None
        Input files (hashed with sha256 into the manifest); None entries are skipped.
    options : mapping
        Options of the run (JSON-serialisable values; others are written with ``repr``).
    kind : {"folder", "file"}
    argument : str
        Name of the argument for error messages (``--out`` on the command line).

    Use as a context manager (or through :func:`run_outputs`). Inside it, every file written
    through :func:`atomic_file` under the target joins the run. Set frame counts with
    :meth:`set_frames` and add notes with :meth:`note`. On exit: see the module docstring.
    After exit, :attr:`status` is ``"complete"``, ``"interrupted"`` (partial files committed),
    ``"discarded"`` (interrupted over a complete previous run, or failed) and :attr:`files` lists
    the files committed.
    """

    def __init__(self, target, command: str, *, inputs: Mapping | None = None, options: Mapping | None = None,
                 kind: str = "folder", argument: str = "out"):
        if kind not in ("folder", "file"):
            raise DataError(f"kind: expected 'folder' or 'file', found {kind!r}")
        self.kind = kind
        self.target = Path(target)
        self.argument = argument
        self.root = self.target if kind == "folder" else self.target.parent
        self.manifest_path = (self.target / MANIFEST if kind == "folder"
                              else self.target.with_name(self.target.name + ".run.json"))
        self.lock_path = (self.root / LOCK if kind == "folder" else self.target.with_name(f".{self.target.name}.lock"))
        self.command = command
        self.inputs = dict(inputs or {})
        self.options = dict(options or {})
        self.frames: dict[str, int] = {}
        self.notes: list[str] = []
        self.staged: dict[Path, Path] = {}  # final -> temp
        self.files: list[Path] = []
        self.status = "open"
        #: the status the manifest gets on a normal exit ("interrupted" for a run that stopped early
        #: by itself and keeps its partial result)
        self.final_status = "complete"
        self.previous: dict | None = None
        self._joined: RunOutputs | None = None
        self._token = None
        self._created: list[Path] = []
        self._dirs_before: set[Path] = set()
        self._started = None

    # -- scope ------------------------------------------------------------------------------
    def covers(self, path: Path) -> bool:
        p = Path(path).absolute()
        if self.kind == "file":
            return p == self.target.absolute()
        root = self.root.absolute()
        return p == root or root in p.parents

    def _stage(self, tmp: Path, final: Path) -> None:
        final = Path(final)
        old = self.staged.pop(final, None)
        if old is not None and old != tmp:
            with contextlib.suppress(OSError):
                old.unlink()
        self.staged[final] = tmp

    @property
    def joined(self) -> bool:
        """True when this run is part of an enclosing run (which writes the manifest)."""
        return self._joined is not None

    def set_frames(self, **counts: int) -> None:
        """Frame counts by status for the manifest (e.g. optimal=1450, infeasible=50)."""
        owner = self._joined or self
        owner.frames.update({k: int(v) for k, v in counts.items()})

    def note(self, text: str) -> None:
        owner = self._joined or self
        owner.notes.append(str(text))

    # -- enter / exit -----------------------------------------------------------------------
    def __enter__(self) -> "RunOutputs":
        outer = _active.get()
        if outer is not None and outer.covers(self.target if self.kind == "file" else self.root):
            self._joined = outer  # part of the enclosing run (which removes the folder if nothing is kept)
            if self.kind == "folder":
                check_target(self.target, kind="folder", argument=self.argument)
                self.root.mkdir(parents=True, exist_ok=True)
            return self
        check_target(self.target, kind=self.kind, argument=self.argument)
        self._started = _dt.datetime.now(_dt.timezone.utc)
        # create the folder (remembering what we created, to remove it if nothing is kept)
        missing = []
        d = self.root
        while not d.exists():
            missing.append(d)
            d = d.parent
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DataError(f"{self.argument} {str(self.target)!r}: cannot create the folder: "
                            f"{exc.strerror or exc}; choose a writable folder") from None
        self._created = missing
        self._lock()
        self._clean_stale_parts()
        self._dirs_before = {p for p in self.root.rglob("*") if p.is_dir()} if self.kind == "folder" else set()
        self.previous = self._read_manifest()
        self._token = _active.set(self)
        return self

    def __exit__(self, exc_type, exc, tb):
        if self._joined is not None:
            return False
        try:
            # the commit (hashing, renames, the manifest) or the discard runs with SIGINT/SIGTERM
            # held back: a signal that arrives meanwhile is delivered once the folder is
            # consistent, never in between (which left staged .part files and no manifest)
            with _signals_held():
                _active.reset(self._token)
                if exc_type is None:
                    self._commit(self.final_status)
                elif issubclass(exc_type, KeyboardInterrupt):
                    prev_ok = bool(self.previous) and self.previous.get("status") == "complete"
                    if prev_ok:
                        self._discard()
                        said = (f"the previous result in {self.target} (run of {self.previous.get('finished', '?')}) is "
                                f"unchanged; this run's files were discarded")
                    elif not self.staged:
                        self._discard()
                        said = f"nothing of this run was written to {self.target}"
                    else:
                        self._commit("interrupted")
                        fr = ", ".join(f"{k} {v}" for k, v in self.frames.items())
                        said = (f"kept {len(self.files)} complete file(s) in {self.target}"
                                f"{' (frames: ' + fr + ')' if fr else ''}; {self.manifest_path.name} says "
                                f"status 'interrupted'")
                    if exc is not None:
                        exc.__dict__.setdefault("bonemech_outputs", []).append(said)
                else:
                    self._discard()
        finally:
            self._unlock()
        return False

    # -- lock -------------------------------------------------------------------------------
    def _lock(self) -> None:
        info = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                           "started": self._started.isoformat(timespec="seconds")})
        for _ in range(2):
            try:
                fd = os.open(self.lock_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    other = json.loads(self.lock_path.read_text() or "{}")
                except (OSError, ValueError):
                    other = {}
                pid = int(other.get("pid", -1)) if str(other.get("pid", "")).lstrip("-").isdigit() else -1
                same_host = other.get("host") in (None, socket.gethostname())
                if same_host and not _pid_alive(pid):
                    with contextlib.suppress(OSError):
                        self.lock_path.unlink()  # left by a process that no longer exists
                    continue
                raise DataError(
                    f"{self.argument} {str(self.target)!r}: another bonemech run (pid {pid}, started "
                    f"{other.get('started', '?')}) is writing there; wait for it to finish or choose another "
                    f"{self.argument}") from None
            except OSError as exc:
                raise DataError(f"{self.argument} {str(self.target)!r}: cannot write there: "
                                f"{exc.strerror or exc}; choose a writable folder") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(info)
            return
        raise DataError(f"{self.argument} {str(self.target)!r}: cannot take the lock {self.lock_path}")  # pragma: no cover

    def _unlock(self) -> None:
        with contextlib.suppress(OSError):
            self.lock_path.unlink()

    def _clean_stale_parts(self) -> None:
        """Remove temporary files that processes no longer running left behind."""
        pattern = "**/.*" + _PART if self.kind == "folder" else f".{self.target.name}.*{_PART}"
        for p in self.root.glob(pattern):
            parts = p.name[: -len(_PART)].rsplit(".", 1)
            if len(parts) == 2 and parts[1].isdigit() and not _pid_alive(int(parts[1])):
                with contextlib.suppress(OSError):
                    p.unlink()

    def _read_manifest(self) -> dict | None:
        if not self.manifest_path.is_file():
            return None
        try:
            return json.loads(self.manifest_path.read_text())
        except (OSError, ValueError):
            return None

    # -- commit / discard ---------------------------------------------------------------------
    def _rel(self, p: Path) -> str:
        try:
            return Path(p).absolute().relative_to(self.root.absolute()).as_posix()
        except ValueError:  # pragma: no cover
            return str(p)

    def _commit(self, status: str) -> None:
        from bonemech._version import __version__

        finals = sorted(self.staged)
        records = []
        for final in finals:
            tmp = self.staged[final]
            records.append({"path": self._rel(final), "bytes": tmp.stat().st_size, "sha256": sha256(tmp)})
        inputs = {}
        for key, val in self.inputs.items():
            vals = val if isinstance(val, (list, tuple)) else [val]
            entry = []
            for v in vals:
                if v is None:
                    continue
                p = Path(v)
                entry.append({"path": str(p.resolve()), "sha256": sha256(p)} if p.is_file() else {"value": str(v)})
            if entry:
                inputs[key] = entry if isinstance(val, (list, tuple)) else entry[0]
        manifest = {
            "status": status,
            "command": self.command,
            "bonemech_version": __version__,
            "python": sys.version.split()[0],
            "started": self._started.isoformat(timespec="seconds"),
            "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "inputs": inputs,
            "options": _jsonable(self.options),
            "frames": self.frames,
            "notes": self.notes,
            "files": records,
            "replaced_previous_run": bool(self.previous),
        }
        text = json.dumps(manifest, indent=1) + "\n"
        old_files = set()
        if self.previous:
            old_files = {f.get("path") for f in self.previous.get("files", []) if isinstance(f, dict)}
        new_files = {r["path"] for r in records}
        mtmp = _temp_name(self.manifest_path)
        mtmp.write_text(text)
        with _signals_held():
            # 1. the folder stops claiming to be complete, 2. new files in place,
            # 3. the previous run's leftovers go, 4. the manifest, last
            with contextlib.suppress(FileNotFoundError):
                self.manifest_path.unlink()
            for final in finals:
                os.replace(self.staged[final], final)
            for rel in sorted(old_files - new_files):
                p = self.root / rel
                if rel and self.covers(p) and p.is_file() and p != self.manifest_path:
                    with contextlib.suppress(OSError):
                        p.unlink()
                    self._remove_empty_dirs(p.parent)
            os.replace(mtmp, self.manifest_path)
        self.files = finals
        self.status = status

    def _remove_empty_dirs(self, d: Path) -> None:
        root = self.root.absolute()
        d = d.absolute()
        while d != root and root in d.parents:
            try:
                d.rmdir()
            except OSError:
                return
            d = d.parent

    def _discard(self) -> None:
        for tmp in self.staged.values():
            with contextlib.suppress(OSError):
                tmp.unlink()
        self.staged.clear()
        if self.kind == "folder":
            for d in sorted((p for p in self.root.rglob("*") if p.is_dir() and p not in self._dirs_before),
                            key=lambda p: -len(p.parts)):
                with contextlib.suppress(OSError):
                    d.rmdir()
        self._unlock()
        for d in self._created:
            with contextlib.suppress(OSError):
                d.rmdir()
        self.status = "discarded"


def run_outputs(target, command: str, **kw) -> contextlib.AbstractContextManager:
    """:class:`RunOutputs` for ``target``, or a do-nothing context when ``target`` is None."""
    if target is None:
        return contextlib.nullcontext(None)
    return RunOutputs(target, command, **kw)
