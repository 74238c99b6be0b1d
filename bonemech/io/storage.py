"""OpenSim storage files (.sto, .mot): read, write, check.

Shapes: ``time`` is (n_frames,) in s; ``data`` is (n_frames, n_columns), one
column per label, time not included. Values are stored as found in the file;
whether rotational columns are in degrees is recorded in
:attr:`Storage.in_degrees` (``None`` when the file does not say).

Layouts read (following OpenSim's Storage.cpp and STOFileAdapter.cpp, which
accept both):

* version 1 (OpenSim 2.x-4.x)::

      <name>
      version=1
      nRows=1500
      nColumns=24          # counts the time column
      inDegrees=yes
      <free comment lines>
      endheader
      time<TAB>q1<TAB>q2 ...
      0.5<TAB>1.0<TAB>2.0 ...

* the older .mot layout (SIMM / OpenSim 1.x)::

      <name>
      datacolumns 24
      datarows 1500
      range 0.5 2.0
      endheader
      time q1 q2 ...

Columns may be separated by tabs or by spaces.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from bonemech.errors import BonemechWarning, DataError
from bonemech.io.values import YES_NO_BOOL, bool_value

__all__ = [
    "Storage",
    "read_storage",
    "write_storage",
    "format_table",
    "check_rotations_in_degrees",
]


@dataclass(frozen=True, eq=False)
class Storage:
    """A table of time-stamped values read from (or destined for) a .sto/.mot file.

    Attributes
    ----------
    time : ndarray, shape (n_frames,)
        Time stamps in s, strictly increasing.
    labels : tuple of str, length n_columns
        Column labels, without the time column.
    data : ndarray, shape (n_frames, n_columns)
        Values as found in the file (rotations in degrees if ``in_degrees``).
    in_degrees : bool or None
        The file's ``inDegrees`` header (``None`` if it says nothing).
    name : str
        The first header line (OpenSim's storage name).
    header : dict of str to str
        Every ``key=value`` header entry (and the old layout's ``datacolumns``,
        ``datarows``, ``range``), keys as written in the file.
    path : str or None
        The file read, for error messages.
    comments : tuple of str
        Free header lines that are neither the name nor ``key=value``.
    """

    time: np.ndarray
    labels: tuple[str, ...]
    data: np.ndarray
    in_degrees: bool | None = None
    name: str = ""
    header: dict[str, str] = field(default_factory=dict)
    path: str | None = None
    comments: tuple[str, ...] = ()

    def __post_init__(self):
        time = np.array(self.time, dtype=float)
        data = np.array(self.data, dtype=float)
        labels = tuple(str(s) for s in self.labels)
        src = self._source()
        if time.ndim != 1:
            raise DataError(f"{src}: time must be 1-D (n_frames,), found shape {time.shape}")
        if data.ndim != 2 or data.shape != (time.shape[0], len(labels)):
            raise DataError(
                f"{src}: data must have shape (n_frames, n_labels) = "
                f"({time.shape[0]}, {len(labels)}), found {data.shape}"
            )
        dup = _duplicates(labels)
        if dup:
            raise DataError(f"{src}: duplicate column labels {dup}; each label must be unique")
        time.flags.writeable = False
        data.flags.writeable = False
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "header", dict(self.header))
        object.__setattr__(self, "comments", tuple(self.comments))
        object.__setattr__(self, "_index", {lab: i for i, lab in enumerate(labels)})

    # -- helpers -----------------------------------------------------------------
    def _source(self) -> str:
        return self.path if self.path else (f"storage '{self.name}'" if self.name else "storage")

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    def has(self, label: str) -> bool:
        """True if a column with this label exists (time excluded)."""
        return label in self._index

    def index(self, label: str) -> int:
        """Column index of ``label`` in :attr:`data`; DataError if absent."""
        try:
            return self._index[label]
        except KeyError:
            self._missing([label])
            raise  # pragma: no cover (``_missing`` always raises)

    def column(self, label: str) -> np.ndarray:
        """Values of one column, shape (n_frames,); DataError if absent."""
        return self.data[:, self.index(label)]

    def columns(self, labels: Sequence[str]) -> np.ndarray:
        """Values of several columns, shape (n_frames, len(labels)), in the order asked."""
        labels = list(labels)
        missing = [lab for lab in labels if lab not in self._index]
        if missing:
            self._missing(missing)
        return self.data[:, [self._index[lab] for lab in labels]]

    def select(self, labels: Sequence[str]) -> "Storage":
        """A new Storage with only ``labels`` (in that order); DataError names missing labels."""
        labels = list(labels)
        return Storage(
            time=self.time,
            labels=tuple(labels),
            data=self.columns(labels),
            in_degrees=self.in_degrees,
            name=self.name,
            header=self.header,
            path=self.path,
            comments=self.comments,
        )

    def in_radians(self, rotational_labels: Iterable[str]) -> "Storage":
        """A copy with the rotational columns in radians (``in_degrees=False``).

        If :attr:`in_degrees` is True, the listed columns present in the file
        are converted from degrees; other columns (translations, forces) are
        kept. If the file is already in radians (or says nothing) the data are
        returned unchanged, with ``in_degrees=False``.
        """
        data = np.array(self.data)
        if self.in_degrees:
            cols = [self._index[lab] for lab in rotational_labels if lab in self._index]
            data[:, cols] = np.deg2rad(data[:, cols])
        return Storage(
            time=self.time, labels=self.labels, data=data, in_degrees=False, name=self.name,
            header=self.header, path=self.path, comments=self.comments,
        )

    def to_dataframe(self):
        """A pandas DataFrame indexed by time (index name 'time'), one column per label."""
        import pandas as pd

        return pd.DataFrame(
            np.array(self.data), index=pd.Index(np.array(self.time), name="time"), columns=list(self.labels)
        )

    def _missing(self, missing: list[str]):
        shown = ", ".join(repr(m) for m in missing)
        avail = ", ".join(self.labels[:12]) + (" ..." if len(self.labels) > 12 else "")
        raise DataError(
            f"{self._source()}: missing column(s) {shown}; the file has {len(self.labels)} "
            f"columns ({avail}); check the labels or use a file that contains them"
        )

    def __repr__(self) -> str:
        span = f"{self.time[0]:g}-{self.time[-1]:g} s" if self.n_frames else "empty"
        return (
            f"Storage(name={self.name!r}, n_frames={self.n_frames}, n_columns={len(self.labels)}, "
            f"{span}, in_degrees={self.in_degrees}, path={self.path!r})"
        )


def _duplicates(labels: Iterable[str]) -> list[str]:
    seen: set[str] = set()
    dup: list[str] = []
    for lab in labels:
        if lab in seen and lab not in dup:
            dup.append(lab)
        seen.add(lab)
    return dup


_OLD_KEYS = ("datacolumns", "datarows", "range")


def _parse_bool(value: str) -> bool | None:
    return bool_value(value, YES_NO_BOOL)


#: Two time stamps closer than this fraction of the median step are one sample written twice
#: (derivatives across them are meaningless): an error, or merged with ``dedupe_time``.
NEAR_DUPLICATE_STEP = 1e-6


def read_storage(path: str | Path, *, allow_incomplete: bool = False, dedupe_time: bool = False) -> Storage:
    """Read an OpenSim .sto or .mot file.

    Parameters
    ----------
    path : str or Path
        The file.
    allow_incomplete : bool
        Accept a file whose last row is cut or whose row count disagrees with its ``nRows``
        (``datarows``) header -- the marks of a file whose writing was interrupted -- with a
        warning (a cut last row is dropped). By default such a file is refused.
    dedupe_time : bool
        Merge rows whose time stamps are closer than ``NEAR_DUPLICATE_STEP`` times the median
        step (one sample written twice) into one row, their mean, with a warning. By default
        they are refused.

    Returns
    -------
    Storage
        Time (n_frames,), labels and data (n_frames, n_columns) as in the file.

    Raises
    ------
    DataError
        Missing file, no ``endheader``, no label line or a first label other
        than ``time``, duplicate labels, a row with the wrong number of values,
        a non-numeric, NaN or infinite value, time not strictly increasing, time stamps
        closer than ``NEAR_DUPLICATE_STEP`` of the median step, a cut last row or a row
        count that disagrees with ``nRows`` (the last three unless asked to accept them).
    """
    from bonemech.errors import expect_type

    expect_type("path", path, (str, Path), "a path (str or pathlib.Path) of a .sto/.mot file")
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise DataError(f"{src}: file not found (expected an OpenSim .sto or .mot file)")
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DataError(f"{src}: cannot read file: {exc}") from None
    lines = text.splitlines()

    # --- header: everything up to the line 'endheader' --------------------------
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise DataError(
            f"{src}: no 'endheader' line found; an OpenSim storage file needs a header ending "
            f"with a line 'endheader' followed by the column labels (time first)"
        )
    name = ""
    header: dict[str, str] = {}
    comments: list[str] = []
    for i, raw in enumerate(lines[:end]):
        ln = raw.strip()
        if not ln:
            continue
        if "=" in ln:
            key, _, value = ln.partition("=")
            header[key.strip()] = value.strip()
            continue
        first = ln.split()[0].lower()
        if first in _OLD_KEYS and len(ln.split()) >= 2:
            header[first] = " ".join(ln.split()[1:])
            continue
        if i == 0:
            name = ln
        else:
            comments.append(ln)
    in_degrees = None
    for key, value in header.items():
        if key.lower() == "indegrees":
            in_degrees = _parse_bool(value)

    # --- labels: first non-blank line after endheader ---------------------------
    li = end + 1
    while li < len(lines) and not lines[li].strip():
        li += 1
    if li >= len(lines):
        raise DataError(
            f"{src}: no column-label line after 'endheader' (line {end + 1}); expected a line "
            f"'time<TAB>label1<TAB>...'"
        )
    label_line = lines[li].rstrip("\r\n")
    if "\t" in label_line:
        labels = [s.strip() for s in label_line.split("\t")]
        while labels and labels[-1] == "":
            labels.pop()
        while labels and labels[0] == "":
            labels.pop(0)
        if "" in labels:
            raise DataError(
                f"{src}, line {li + 1}: empty column label at column {labels.index('') + 1}; "
                f"every column needs a label"
            )
    else:
        labels = label_line.split()
    if not labels or labels[0].lower() != "time":
        found = labels[0] if labels else "nothing"
        raise DataError(
            f"{src}, line {li + 1}: expected the column labels to start with 'time', found "
            f"{found!r}; the line after 'endheader' must hold the labels, time first"
        )
    labels = labels[1:]
    dup = _duplicates(labels)
    if dup:
        raise DataError(
            f"{src}, line {li + 1}: duplicate column labels {dup}; each label must be unique "
            f"(rename the repeated columns)"
        )
    n_cols = len(labels) + 1

    # --- data rows ---------------------------------------------------------------
    rows: list[list[str]] = []
    row_lines: list[int] = []
    last = max((j for j in range(li + 1, len(lines)) if lines[j].split()), default=-1)
    for j in range(li + 1, len(lines)):
        parts = lines[j].split()
        if not parts:
            continue
        if len(parts) != n_cols:
            if j == last and len(parts) < n_cols:
                # the mark of a file whose writing stopped part-way through a row
                msg = (f"{src}, line {j + 1}: the last row is cut ({len(parts)} of {n_cols} values): the file "
                       f"is incomplete (its writing was interrupted?)")
                if not allow_incomplete:
                    raise DataError(msg + "; write it again, or accept the complete rows with "
                                          "allow_incomplete=True")
                warnings.warn(msg + "; the cut row is dropped", BonemechWarning, stacklevel=2)
                continue
            raise DataError(
                f"{src}, line {j + 1} (data row {len(rows) + 1}): expected {n_cols} values "
                f"(time + {len(labels)} columns), found {len(parts)}; is the row truncated or "
                f"a label missing?"
            )
        rows.append(parts)
        row_lines.append(j + 1)
    if rows:
        try:
            table = np.array(rows, dtype=float)
        except ValueError:
            table = None
        if table is None:
            _raise_non_numeric(src, rows, row_lines, ["time", *labels])
    else:
        table = np.zeros((0, n_cols))

    bad = ~np.isfinite(table)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        col = "time" if c == 0 else labels[c - 1]
        t = table[r, 0]
        raise DataError(
            f"{src}, line {row_lines[r]}: {table[r, c]} in column {col!r} at time {t:g} "
            f"({int(bad.sum())} non-finite value(s) in all); fill or remove the gap before use"
        )
    time = table[:, 0]
    dt = np.diff(time)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0))
        raise DataError(
            f"{src}, line {row_lines[k + 1]}: time must be strictly increasing, found "
            f"{time[k + 1]:.12g} after {time[k]:.12g}; remove duplicated or out-of-order rows"
        )
    # a row count that disagrees with the header means a truncated (or hand-cut) file
    nrows = header.get("nRows", header.get("datarows"))
    if nrows is not None:
        try:
            expected = int(nrows)
        except ValueError:
            expected = None
        if expected is not None and expected != len(rows):
            msg = (f"{src}: the header says nRows={nrows} but the file holds {len(rows)} complete row(s)"
                   f"{' (a truncated file?)' if len(rows) < expected else ''}")
            if not allow_incomplete:
                raise DataError(msg + "; write it again, or correct nRows, or accept it with "
                                      "allow_incomplete=True")
            warnings.warn(msg, BonemechWarning, stacklevel=2)
    time, table = _check_time_spacing(src, time, table, row_lines, dedupe_time)
    return Storage(
        time=time,
        labels=tuple(labels),
        data=table[:, 1:],
        in_degrees=in_degrees,
        name=name,
        header=header,
        path=src,
        comments=tuple(comments),
    )


def _check_time_spacing(src, time, table, row_lines, dedupe):
    """Refuse (or merge) time stamps closer than NEAR_DUPLICATE_STEP of the median step."""
    if time.size < 3:
        return time, table
    dt = np.diff(time)
    from bonemech.model.splines import median

    h = median(dt)
    close = dt < NEAR_DUPLICATE_STEP * h
    if not close.any():
        return time, table
    k = int(np.argmax(close))
    if not dedupe:
        raise DataError(
            f"{src}, line {row_lines[k + 1]}: time {time[k + 1]:.12g} s is only {dt[k]:.3g} s after "
            f"{time[k]:.12g} s, while the median step is {h:.6g} s ({int(close.sum())} such pair(s)): one sample "
            f"written twice; derivatives across it would be meaningless. Remove the duplicated rows, or merge "
            f"them (CLI --dedupe-time, dedupe_time=True)"
        )
    # groups of rows whose successive steps are all near-duplicate: one row each, their mean
    group = np.concatenate([[0], np.cumsum(~close)])
    n = int(group[-1]) + 1
    counts = np.bincount(group, minlength=n).astype(float)
    merged = np.zeros((n, table.shape[1]))
    np.add.at(merged, group, table)
    merged /= counts[:, None]
    warnings.warn(
        f"{src}: merged {int(close.sum())} near-duplicate time stamp(s) (closer than {NEAR_DUPLICATE_STEP:g} of the "
        f"median step {h:.6g} s; first at t = {time[k]:.12g} s) into single rows, their mean",
        BonemechWarning, stacklevel=3,
    )
    return merged[:, 0], merged


def _raise_non_numeric(src, rows, row_lines, all_labels):
    for r, parts in enumerate(rows):
        for c, s in enumerate(parts):
            try:
                float(s)
            except ValueError:
                raise DataError(
                    f"{src}, line {row_lines[r]} (data row {r + 1}), column {c + 1} "
                    f"({all_labels[c]!r}): expected a number, found {s!r}"
                ) from None
    raise DataError(f"{src}: non-numeric data")  # pragma: no cover


def write_storage(
    path: str | Path,
    time,
    labels: Sequence[str],
    data,
    *,
    in_degrees: bool = False,
    name: str | None = None,
    comments: Sequence[str] = (),
) -> Path:
    """Write an OpenSim 4 compatible storage file (.sto or .mot, same layout).

    Parameters
    ----------
    path : str or Path
        Output file; its folder must exist.
    time : array_like, shape (n_frames,)
        Strictly increasing time stamps in s.
    labels : sequence of str, length n_columns
        Column labels (without time); no tabs, no duplicates.
    data : array_like, shape (n_frames, n_columns)
        Finite values.
    in_degrees : bool
        Written as ``inDegrees=yes|no``.
    name : str, optional
        First header line; defaults to the file name without extension.
    comments : sequence of str
        Extra header lines (one line each).

    Returns
    -------
    Path
        The written file.

    Notes
    -----
    Values are written with ``%.17g`` so that a read gives back the same
    doubles. The header follows OpenSim 4's STOFileAdapter: ``version=1``,
    ``nRows``, ``nColumns`` (including time), ``inDegrees``, ``endheader``.
    """
    p = Path(path)
    src = str(p)
    t = np.asarray(time, dtype=float)
    labels = [str(s) for s in labels]
    try:
        d = np.asarray(data, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{src}: data must be numeric, shape (n_frames, n_columns)") from None
    if d.ndim == 1 and len(labels) == 1:
        d = d[:, None]
    if t.ndim != 1:
        raise DataError(f"{src}: time must be 1-D (n_frames,), found shape {t.shape}")
    if d.ndim != 2 or d.shape != (t.shape[0], len(labels)):
        raise DataError(
            f"{src}: data must have shape (n_frames, n_labels) = ({t.shape[0]}, {len(labels)}), "
            f"found {d.shape}"
        )
    for lab in labels:
        if not lab or "\t" in lab or "\n" in lab:
            raise DataError(f"{src}: invalid column label {lab!r} (empty, or contains a tab/newline)")
    dup = _duplicates(labels)
    if dup:
        raise DataError(f"{src}: duplicate column labels {dup}")
    if not np.isfinite(t).all() or not np.isfinite(d).all():
        r, c = np.argwhere(~np.isfinite(np.column_stack([t, d])))[0]
        col = "time" if c == 0 else labels[c - 1]
        raise DataError(f"{src}: non-finite value in column {col!r}, row {r + 1}; only finite values can be written")
    if t.size > 1 and (np.diff(t) <= 0).any():
        k = int(np.argmax(np.diff(t) <= 0))
        raise DataError(f"{src}: time must be strictly increasing, found {t[k + 1]!r} after {t[k]!r} (row {k + 2})")
    if name is None:
        name = p.stem
    name = name.strip() or p.stem
    if "=" in name or name.lower() == "endheader" or "\n" in name:
        raise DataError(f"{src}: storage name {name!r} must be one line without '=' and not 'endheader'")
    for c in comments:
        if "\n" in c or c.strip().lower() == "endheader":
            raise DataError(f"{src}: header comment {c!r} must be one line and not 'endheader'")

    out = [
        name,
        "version=1",
        f"nRows={t.shape[0]}",
        f"nColumns={len(labels) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        *comments,
        "endheader",
        "\t".join(["time", *labels]),
    ]
    table = np.column_stack([t, d]) if d.size or t.size else np.zeros((0, 1 + len(labels)))
    body = format_table(table)
    from bonemech.io.outputs import atomic_file

    # complete or absent: written under a temporary name, renamed when whole
    with atomic_file(p) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(("\n".join(out) + "\n").encode("utf-8"))
            fh.write(body)
    return p


# ------------------------------------------------------------------ %.17g, vectorised
_SPLIT = 134217729.0  # 2**27 + 1: Dekker's split of a double into two 26-bit halves
_POW10 = 10.0 ** np.arange(23)  # exact doubles (5**22 < 2**53)
_LUT4 = np.frombuffer("".join(f"{i:04d}" for i in range(10000)).encode(), np.uint8).reshape(10000, 4)
_TZ4 = np.array([len(f"{i:04d}") - len(f"{i:04d}".rstrip("0")) for i in range(10000)], np.intp)  # trailing zeros


def _two_product(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p, e`` with ``p + e == a * b`` exactly (Dekker 1971, "A floating-point technique for
    extending the available precision"; no overflow or underflow for the values used here)."""
    p = a * b
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _digits17(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decimal exponent X (int64), the 17 correctly rounded significant digits D (int64,
    10**16 <= D < 10**17) of each ``a > 0``, and where they hold (``a`` in [1e-6, 1e17): there
    ``a * 10**(16 - X)`` is one product of two doubles, exact as a double-double)."""
    with np.errstate(all="ignore"):
        X = np.floor(np.log10(a)).astype(np.int64)
        ok = (X >= -6) & (X <= 16)
        for _ in range(3):  # the logarithm may miss the decade by one next to a power of ten
            hi, lo = _two_product(a, _POW10[np.clip(16 - X, 0, 22)])
            below = (hi < 1e16) | ((hi == 1e16) & (lo < 0))
            above = (hi > 1e17) | ((hi == 1e17) & (lo >= 0))
            if not ((below | above) & ok).any():
                break
            X = X - below + above
            ok &= (X >= -6) & (X <= 16)
        ok &= ~(below | above)
        # hi >= 1e16 > 2**53 is an even integer, so lo rounded half to even rounds hi + lo so
        D = np.where(ok, hi, 1e16).astype(np.int64) + np.rint(np.where(ok, lo, 0.0)).astype(np.int64)
    carry = D == 10 ** 17  # 99999999999999999.5 and above: one more decade
    D[carry] = 10 ** 16
    return X + carry, D, ok


def _chars17(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 17 digits of each D (10**16 <= D < 10**17) as ASCII codes, shape (n, 17), and the
    number of trailing zeros among the last 16 (0 to 16). Floor division, not ``np.divmod``
    (which is an order of magnitude slower on int64)."""
    out = np.empty((D.size, 17), np.uint8)
    first = D // 10 ** 16
    out[:, 0] = first + 48
    rest = D - first * 10 ** 16
    tz = np.full(D.size, 16, np.intp)
    found = np.zeros(D.size, bool)
    for col, scale in ((13, 1), (9, 10 ** 4), (5, 10 ** 8), (1, 10 ** 12)):  # last 4 digits first
        q = rest // scale if scale > 1 else rest
        chunk = q - (q // 10 ** 4) * 10 ** 4
        out[:, col: col + 4] = _LUT4[chunk]
        new = ~found & (chunk != 0)
        tz[new] = (16 - col - 3) + _TZ4[chunk[new]]
        found |= new
    return out, tz


def format_table(table: np.ndarray) -> bytes:
    """The rows of ``table`` (finite floats, shape (n_rows, n_columns)) as text: each value as
    ``"%.17g" % value``, tab-separated, each row ending in a newline.

    Byte for byte the same as formatting each value with ``"%.17g"`` in Python, without a
    Python call per value: the 17 digits of a value in [1e-6, 1e17) come from its exact product
    with a power of ten (a double-double, so the rounding is C's: half to even on the exact
    binary value), and the characters are laid out with array operations; other values (and
    zeros) are formatted by Python.

    Parameters
    ----------
    table : array_like, shape (n_rows, n_columns)
        Finite values.

    Returns
    -------
    bytes
        ASCII text; empty for a table without values.
    """
    t = np.asarray(table, dtype=float)
    if t.ndim != 2 or not t.size:
        return b""
    C = t.shape[1]
    x = t.ravel()
    N = x.size
    neg = np.signbit(x)
    a = np.abs(x)
    zero = a == 0
    X, D, fast = _digits17(np.where(zero, 1.0, a))
    fast &= ~zero
    slow = np.flatnonzero(~fast & ~zero)
    texts = ("\n".join(["%.17g"] * slow.size) % tuple(a[slow].tolist())).encode().split(b"\n") if slow.size else []
    Xf = X[fast]
    longest = 22 if Xf.size and (Xf.min() < 0 or Xf.max() > 16) else 18
    width = 2 + max([longest] + [len(s) for s in texts])  # sign, characters, separator
    buf = np.empty((N, width), np.uint8)
    buf[:, 0] = 45  # '-', kept for the negative values only
    length = np.ones(N, np.intp)  # characters after the sign
    Xs = np.where(fast, X + 7, 0)  # decade e (-6 to 17) at e + 7; 0: not formatted here
    for e in (np.flatnonzero(np.bincount(Xs)[1:]) + 1 - 7).tolist():
        rows = np.flatnonzero(Xs == e + 7)
        d, z = _chars17(D[rows])
        if -4 <= e < 17:  # %g: fixed point for the decimal exponents -4 to precision - 1
            if e >= 0:
                buf[rows, 1: e + 2] = d[:, : e + 1]
                buf[rows, e + 2] = 46
                buf[rows, e + 3: 19] = d[:, e + 1:]
                nfrac = np.maximum(16 - e - z, 0)
                length[rows] = e + 1 + np.where(nfrac > 0, 1 + nfrac, 0)
            else:
                buf[rows, 1] = 48
                buf[rows, 2] = 46
                buf[rows, 3: 2 - e] = 48
                buf[rows, 2 - e: 19 - e] = d
                length[rows] = 18 - e - z
        else:  # d.dddde-XX
            ex = np.frombuffer(f"e{'-' if e < 0 else '+'}{abs(e):02d}".encode(), np.uint8)
            buf[rows, 1] = d[:, 0]
            buf[rows, 2] = 46
            buf[rows, 3: 19] = d[:, 1:]
            kept = np.where(z < 16, 18 - z, 1)
            buf[rows[:, None], 1 + kept[:, None] + np.arange(ex.size)] = ex
            length[rows] = kept + ex.size
    buf[zero, 1] = 48
    for i, s in zip(slow.tolist(), texts):
        buf[i, 1: 1 + len(s)] = np.frombuffer(s, np.uint8)
        length[i] = len(s)
    end = 1 + length
    buf[np.arange(N), end] = 9  # tab
    buf[np.arange(C - 1, N, C), end[C - 1:: C]] = 10  # newline after a row's last value
    keep = np.arange(width) <= end[:, None]
    keep[:, 0] = neg
    return buf[keep].tobytes()


def check_rotations_in_degrees(
    storage: Storage,
    rotational_labels: Iterable[str],
    *,
    source: str | None = None,
) -> None:
    """Raise if a file claims radians while its rotational columns are plainly degrees.

    A joint angle in radians stays within about +-pi; degrees of an ordinary
    movement exceed that range. The check fires when ``storage.in_degrees`` is
    not True and either any rotational column exceeds 2*pi in magnitude, or at
    least two exceed pi.

    Parameters
    ----------
    storage : Storage
        The table read from the file.
    rotational_labels : iterable of str
        Labels of rotational coordinates (labels absent from the file are ignored).
    source : str, optional
        Name of the file for the message (defaults to ``storage.path``).

    Raises
    ------
    DataError
        Naming the offending columns with their ranges and the fix.
    """
    if storage.in_degrees:
        return
    src = source or storage.path or storage.name or "storage"
    present = [lab for lab in rotational_labels if storage.has(lab)]
    if not present or storage.n_frames == 0:
        return
    vals = storage.columns(present)
    peak = np.abs(vals).max(axis=0)
    over_pi = [i for i in range(len(present)) if peak[i] > math.pi]
    over_2pi = [i for i in range(len(present)) if peak[i] > 2 * math.pi]
    if not over_2pi and len(over_pi) < 2:
        return
    offenders = over_2pi if over_2pi else over_pi
    shown = ", ".join(
        f"{present[i]} [{vals[:, i].min():.4g}, {vals[:, i].max():.4g}]" for i in offenders[:8]
    )
    more = f" and {len(offenders) - 8} more" if len(offenders) > 8 else ""
    claim = "says inDegrees=no" if storage.in_degrees is False else "has no inDegrees line"
    raise DataError(
        f"{src}: the header {claim} (radians), but rotational columns hold values that can only "
        f"be degrees: {shown}{more}; fix: set 'inDegrees=yes' in the file header (before 'endheader')"
    )
