"""Standing recordings: sagittal markers and a force plate, as a lab records them.

Layout
------
A recording holds, over time ``t`` (F,) in s:

- four sagittal markers, ``ankle`` (lateral malleolus), ``knee`` (lateral femoral
  epicondyle), ``hip`` (greater trochanter) and ``shoulder`` (acromion), each (F, 2):
  x anterior, y up, m, in the force plate's frame (origin on the plate surface);
- the ground reaction on both feet together: ``grf`` (F, 2) = antero-posterior and
  vertical force in N (the force the ground applies to the body), and the centre of
  pressure ``cop`` (F,) = its x on the plate, m.

Files (read by :func:`read_recording`, written by :func:`write_recording`):

``.csv``
    ``#``-comment header lines (``# key=value`` lines are metadata: ``subject``,
    ``mass_kg``, ``height_m``, ``synthetic``, ...), then one header row
    ``time,ankle_x,ankle_y,knee_x,knee_y,hip_x,hip_y,shoulder_x,shoulder_y,grf_x,grf_y,cop_x``
    and one row per sample, SI units.
``.trc`` + ``.mot``
    OpenSim's marker file (mm, X anterior, Y up, Z lateral) with markers named as above,
    and a storage file with ``ground_force_vx vy vz px py pz`` (N, m). Give the .trc;
    the .mot of the same stem is found beside it.

Synthetic recordings (:func:`synthetic_recording`) follow Munih & Kralj's (1996)
protocol: 10 s normal standing, 10 s leaning forward, 10 s leaning backward, 10 s
normal, with smooth (minimum-jerk, 1.5 s) transitions. Key postures are solved on the
subject's scaled model so that the hip, the shoulder and the centre of mass (hence the
centre of pressure) are as close as the model allows to the paper's typical values
(GRV 5/11/0 cm, shoulder 0/12/-7 cm, hip 6/12/5 cm anterior of the ankle for normal/
forward/backward). The ground reaction then follows from the model's dynamics (it is
consistent with the kinematics), and realistic noise (marker 0.5 mm, force 1-2 N,
centre of pressure 1 mm) and a small postural sway are added. They are labelled
``synthetic=yes`` in the file: they are **not** measurements.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from bonemech.errors import DataError
from bonemech.io.outputs import write_text as _write_text
from bonemech.io.values import YES_NO_BOOL, bool_value

MARKER_NAMES = ("ankle", "knee", "hip", "shoulder")
CSV_COLUMNS = ("time", "ankle_x", "ankle_y", "knee_x", "knee_y", "hip_x", "hip_y", "shoulder_x", "shoulder_y",
               "grf_x", "grf_y", "cop_x")

#: Munih & Kralj (1996) typical positions anterior of the ankle, m: GRV, shoulder, hip
PROTOCOL_TARGETS = {
    "normal": dict(cop=0.05, shoulder=0.00, hip=0.06),
    "forward": dict(cop=0.11, shoulder=0.12, hip=0.12),
    "backward": dict(cop=0.00, shoulder=-0.07, hip=0.05),
}
#: (start, end, posture): 10 s each
PROTOCOL = ((0.0, 10.0, "normal"), (10.0, 20.0, "forward"), (20.0, 30.0, "backward"), (30.0, 40.0, "normal"))

#: five male subjects of different size (synthetic): id, mass (kg), height (m), segment length factors
SYNTHETIC_SUBJECTS = (
    dict(id="S1", mass=74.0, height=1.78, factors=dict(thigh=1.00, shank=1.00, trunk=1.00), seed=1),
    dict(id="S2", mass=66.0, height=1.71, factors=dict(thigh=0.98, shank=1.01, trunk=0.99), seed=2),
    dict(id="S3", mass=81.0, height=1.83, factors=dict(thigh=1.01, shank=0.99, trunk=1.02), seed=3),
    dict(id="S4", mass=88.0, height=1.87, factors=dict(thigh=1.02, shank=1.00, trunk=0.98), seed=4),
    dict(id="S5", mass=93.0, height=1.93, factors=dict(thigh=0.99, shank=1.02, trunk=1.01), seed=5),
)


@dataclass(frozen=True, eq=False)
class Recording:
    """Markers (name -> (F, 2) m), ground reaction ``grf`` (F, 2) N, ``cop`` (F,) m, ``time`` (F,) s."""

    time: np.ndarray
    markers: Mapping[str, np.ndarray]
    grf: np.ndarray
    cop: np.ndarray
    meta: dict = field(default_factory=dict)
    source: str = ""

    def __post_init__(self):
        t = np.asarray(self.time, float)
        F = t.size
        src = self.source or "recording"
        if t.ndim != 1 or F < 2 or np.any(np.diff(t) <= 0):
            raise DataError(f"{src}: time must be strictly increasing with at least 2 samples")
        mk = {}
        for n in MARKER_NAMES:
            if n not in self.markers:
                raise DataError(f"{src}: marker {n!r} is missing; a standing recording needs {', '.join(MARKER_NAMES)}")
            a = np.asarray(self.markers[n], float)
            if a.shape != (F, 2):
                raise DataError(f"{src}: marker {n!r} must have shape ({F}, 2) (x anterior, y up), found {a.shape}")
            mk[n] = a
        g = np.asarray(self.grf, float)
        c = np.asarray(self.cop, float)
        if g.shape != (F, 2) or c.shape != (F,):
            raise DataError(f"{src}: grf must be ({F}, 2) and cop ({F},), found {g.shape} and {c.shape}")
        for name, arr in [("grf", g), ("cop", c)] + list(mk.items()):
            if not np.isfinite(arr).all():
                k = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise DataError(f"{src}: {name} has a missing or non-finite value at t={t[k]:.4f} s (row {k}); "
                                "fill the gap before the analysis")
        if np.any(g[:, 1] <= 0):
            k = int(np.argmax(g[:, 1] <= 0))
            raise DataError(f"{src}: vertical ground reaction must be > 0 N (subject on the plate), found "
                            f"{g[k, 1]:.1f} N at t={t[k]:.3f} s")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "markers", mk)
        object.__setattr__(self, "grf", g)
        object.__setattr__(self, "cop", c)

    @property
    def n_frames(self) -> int:
        return self.time.size

    @property
    def synthetic(self) -> bool:
        return bool_value(str(self.meta.get("synthetic", "no")), YES_NO_BOOL) is True

    def body_mass(self, gravity: float = 9.80665) -> float:
        """Mass from the mean vertical force, or the file's ``mass_kg``."""
        if "mass_kg" in self.meta:
            return float(self.meta["mass_kg"])
        return float(self.grf[:, 1].mean() / gravity)

    def resample(self, dt: float = 0.05, *, lowpass: float | None = 5.0) -> "Recording":
        """Zero-lag low-pass filtered (4th-order Butterworth, Hz; None: no filter) and
        linearly interpolated at ``dt`` s steps from the first sample."""
        t = self.time
        rate = 1.0 / np.median(np.diff(t))

        def filt(x):
            if lowpass is None or lowpass >= rate / 2:
                return x
            from scipy.signal import butter, filtfilt

            b, a = butter(2, lowpass / (rate / 2))  # filtfilt doubles the order
            return filtfilt(b, a, x, axis=0)

        tn = np.arange(t[0], t[-1] + 1e-9, dt)
        itp = lambda x: np.stack([np.interp(tn, t, x[:, k]) for k in range(x.shape[1])], axis=1)  # noqa: E731
        mk = {n: itp(filt(v)) for n, v in self.markers.items()}
        g = itp(filt(self.grf))
        c = np.interp(tn, t, filt(self.cop))
        return Recording(tn, mk, g, c, dict(self.meta), self.source)


# --------------------------------------------------------------------------------- files
def write_recording(rec: Recording, path: str | Path) -> Path:
    """Write a recording as .csv, or as .trc + .mot (give the .trc path)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        lines = ["# bonemech standing recording (layout: bonemech.studies.recording)",
                 "# units: s, m (x anterior, y up, force-plate frame), N; grf = force of the ground on the body"]
        if rec.synthetic:
            lines.append("# SYNTHETIC DATA generated by bonemech.studies.recording.synthetic_recording: not a measurement")
        lines += [f"# {k}={v}" for k, v in rec.meta.items()]
        lines.append(",".join(CSV_COLUMNS))
        cols = [rec.time] + [rec.markers[n][:, i] for n in MARKER_NAMES for i in (0, 1)] + [rec.grf[:, 0], rec.grf[:, 1], rec.cop]
        data = np.column_stack(cols)
        fmt = ["%.3f"] + ["%.5f"] * 8 + ["%.2f", "%.2f", "%.5f"]
        body = "\n".join(",".join(f % v for f, v in zip(fmt, row)) for row in data)
        _write_text(path, "\n".join(lines) + "\n" + body + "\n")
        return path
    if path.suffix.lower() == ".trc":
        F = rec.n_frames
        rate = 1.0 / np.median(np.diff(rec.time))
        hdr = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
               "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
               f"{rate:g}\t{rate:g}\t{F}\t4\tmm\t{rate:g}\t1\t{F}",
               "Frame#\tTime\t" + "\t\t\t".join(MARKER_NAMES) + "\t\t",
               "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(4))]
        rows = []
        for k in range(F):
            vals = []
            for n in MARKER_NAMES:
                x, y = rec.markers[n][k] * 1000.0
                vals += [f"{x:.2f}", f"{y:.2f}", "0.00"]
            rows.append(f"{k + 1}\t{rec.time[k]:.4f}\t" + "\t".join(vals))
        _write_text(path, "\n".join(hdr) + "\n\n" + "\n".join(rows) + "\n")
        from bonemech.io.storage import write_storage

        z = np.zeros(F)
        comments = [f"{k}={v}" for k, v in rec.meta.items()]
        write_storage(path.with_suffix(".mot"), rec.time,
                      ["ground_force_vx", "ground_force_vy", "ground_force_vz", "ground_force_px", "ground_force_py",
                       "ground_force_pz"],
                      np.column_stack([rec.grf[:, 0], rec.grf[:, 1], z, rec.cop, z, z]), name="standing_grf",
                      comments=comments)
        return path
    raise DataError(f"{path}: recordings are written as .csv or .trc (+ .mot); found suffix {path.suffix!r}")


def _read_csv(path: Path) -> Recording:
    meta, header, rows = {}, None, []
    for ln, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if "=" in body and " " not in body.split("=", 1)[0]:
                k, v = body.split("=", 1)
                meta[k.strip()] = v.strip()
            continue
        if header is None:
            header = [c.strip() for c in s.split(",")]
            missing = [c for c in CSV_COLUMNS if c not in header]
            if missing:
                raise DataError(f"{path}, line {ln}: columns {', '.join(missing)} are missing; expected "
                                f"{','.join(CSV_COLUMNS)}")
            continue
        try:
            rows.append([float(v) for v in s.split(",")])
        except ValueError:
            raise DataError(f"{path}, line {ln}: expected {len(header)} numbers, found {s[:60]!r}") from None
        if len(rows[-1]) != len(header):
            raise DataError(f"{path}, line {ln}: expected {len(header)} values, found {len(rows[-1])}")
    if header is None or len(rows) < 2:
        raise DataError(f"{path}: no data rows; expected a header row {','.join(CSV_COLUMNS)} and samples")
    d = np.array(rows)
    col = {c: d[:, header.index(c)] for c in CSV_COLUMNS}
    mk = {n: np.column_stack([col[f"{n}_x"], col[f"{n}_y"]]) for n in MARKER_NAMES}
    return Recording(col["time"], mk, np.column_stack([col["grf_x"], col["grf_y"]]), col["cop_x"], meta, str(path))


def _read_trc(path: Path) -> Recording:
    from bonemech.io.storage import read_storage

    lines = path.read_text().splitlines()
    if len(lines) < 6:
        raise DataError(f"{path}: not a .trc file (too short)")
    keys, vals = lines[1].split("\t"), lines[2].split("\t")
    info = dict(zip(keys, vals))
    scale = {"mm": 1e-3, "m": 1.0, "cm": 1e-2}.get(info.get("Units", "mm").strip(), None)
    if scale is None:
        raise DataError(f"{path}: unknown marker units {info.get('Units')!r}; expected mm, cm or m")
    names = [n for n in lines[3].split("\t")[2:] if n.strip()]
    data = np.array([[float(v) for v in ln.split("\t")[:2 + 3 * len(names)]] for ln in lines[5:] if ln.strip()])
    mk = {}
    for n in MARKER_NAMES:
        if n not in names:
            raise DataError(f"{path}: marker {n!r} not found; the file has {', '.join(names)}")
        i = 2 + 3 * names.index(n)
        mk[n] = data[:, i:i + 2] * scale
    mot = path.with_suffix(".mot")
    if not mot.is_file():
        raise DataError(f"{path}: the force plate file {mot.name} (ground_force_vx vy px) was not found beside it")
    st = read_storage(mot)
    for lab in ("ground_force_vx", "ground_force_vy", "ground_force_px"):
        if not st.has(lab):
            raise DataError(f"{mot}: column {lab!r} is missing")
    t = data[:, 1]
    g = np.column_stack([np.interp(t, st.time, st.column("ground_force_vx")), np.interp(t, st.time, st.column("ground_force_vy"))])
    cop = np.interp(t, st.time, st.column("ground_force_px"))
    meta = {}
    for c in st.comments:
        if "=" in c:
            k, v = c.split("=", 1)
            meta[k.strip()] = v.strip()
    meta.update({k: v for k, v in st.header.items() if k in ("subject", "mass_kg", "height_m", "synthetic")})
    return Recording(t, mk, g, cop, meta, str(path))


def read_recording(path: str | Path | None = None) -> Recording:
    """Read a standing recording (.csv, or .trc with its .mot); default: the bundled synthetic subject 1."""
    if path is None:
        from bonemech.models import bundled

        path = bundled("standing2d", "subject1_synthetic.csv")
    path = Path(path)
    if not path.is_file():
        raise DataError(f"recording {path} not found")
    if path.suffix.lower() == ".csv":
        return _read_csv(path)
    if path.suffix.lower() == ".trc":
        return _read_trc(path)
    raise DataError(f"{path}: expected a .csv recording or a .trc marker file (with its .mot), found {path.suffix!r}")


# --------------------------------------------------------------------------------- posture
def segment_lengths(rec: Recording) -> dict:
    """Median marker distances: shank (ankle-knee), thigh (knee-hip), trunk (hip-shoulder), m."""
    d = lambda a, b: float(np.median(np.linalg.norm(rec.markers[a] - rec.markers[b], axis=1)))  # noqa: E731
    return {"shank": d("ankle", "knee"), "thigh": d("knee", "hip"), "trunk": d("hip", "shoulder")}


def _pose_q(sm, tilt, hip, knee, ankle_xy=(0.0, None)):
    """Full coordinate arrays for joint angles with the right foot flat on the floor and the ankle
    centre at x = ankle_xy[0]; both legs alike (symmetric standing)."""
    from bonemech.geometry.kinematics import forward_kinematics

    m = sm.model
    F = np.size(tilt)
    q = np.zeros((F, m.n_coordinates))
    ank = -(tilt + hip + knee)
    for side in ("r", "l"):
        q[:, m.coordinate_index(f"hip_flexion_{side}")] = hip
        q[:, m.coordinate_index(f"knee_angle_{side}")] = knee
        q[:, m.coordinate_index(f"ankle_angle_{side}")] = ank
    q[:, m.coordinate_index("pelvis_tilt")] = tilt
    kin = forward_kinematics(m, q, twists=False)
    b = m.body_index("calcn_r")
    # the foot's origin (heel, on the sole) goes to the floor (y = 0), its ankle marker to x = ankle_xy[0]
    ab, aloc = sm.markers["ankle"]
    ank_pos = np.einsum("fij,j->fi", kin.R[:, ab], aloc) + kin.p[:, ab]
    q[:, m.coordinate_index("pelvis_tx")] = ankle_xy[0] - ank_pos[:, 0]
    q[:, m.coordinate_index("pelvis_ty")] = -kin.p[:, b, 1]
    return q


def marker_positions(sm, q) -> dict:
    """Model marker positions (F, 2) (sagittal x, y) at coordinates q (F, C)."""
    from bonemech.geometry.kinematics import forward_kinematics

    kin = forward_kinematics(sm.model, q, twists=False)
    return {n: (np.einsum("fij,j->fi", kin.R[:, b], loc) + kin.p[:, b])[:, :2] for n, (b, loc) in sm.markers.items()}


def centre_of_mass(sm, q) -> np.ndarray:
    """Whole-body centre of mass (F, 2)."""
    from bonemech.geometry.kinematics import forward_kinematics

    m = sm.model
    kin = forward_kinematics(m, q, twists=False)
    com = np.array([b.com for b in m.bodies])
    mass = np.array([b.mass for b in m.bodies])
    c = np.einsum("fbij,bj->fbi", kin.R, com) + kin.p
    return (np.einsum("b,fbi->fi", mass, c) / mass.sum())[:, :2]


def segment_mass_positions(sm, q) -> dict:
    """Positions (F, 2) of the segment masses (HAT, thigh, shank, foot of the right leg)."""
    from bonemech.geometry.kinematics import forward_kinematics

    m = sm.model
    kin = forward_kinematics(m, q, twists=False)
    out = {}
    for lab, body in (("hat", "pelvis"), ("thigh", "femur_r"), ("shank", "tibia_r"), ("foot", "calcn_r")):
        b = m.body_index(body)
        out[lab] = (np.einsum("fij,j->fi", kin.R[:, b], m.bodies[b].com) + kin.p[:, b])[:, :2]
    return out


def inverse_kinematics(sm, rec: Recording, *, iterations: int = 8) -> np.ndarray:
    """2D inverse kinematics: coordinates (F, C) that fit the four markers (least squares),
    with the feet flat on the floor and both legs alike (the subject stands symmetrically).

    Unknowns per frame: pelvis tilt, tx, ty, hip and knee angle (the ankle follows from the flat
    foot). Starts from the segment angles of the marker lines, then Gauss-Newton.
    """
    m = sm.model
    mk = rec.markers
    a, k, h, s = (mk[n] for n in MARKER_NAMES)
    ang = lambda d: np.arctan2(d[:, 0], -d[:, 1])  # noqa: E731  (rotation of a downward segment)
    th_f = ang(k - h)
    th_t = ang(a - k)
    tilt = -np.arctan2((s - h)[:, 0], (s - h)[:, 1])
    x = np.column_stack([tilt, th_f - tilt, th_t - th_f])  # tilt, hip, knee
    target = np.concatenate([mk[n] for n in MARKER_NAMES], axis=1)  # (F, 8)
    ci = [m.coordinate_index(c) for c in ("pelvis_tx", "pelvis_ty")]

    def model_markers(xx, txy):
        q = _pose_q(sm, xx[:, 0], xx[:, 1], xx[:, 2])
        q[:, ci] = txy
        mp = marker_positions(sm, q)
        return np.concatenate([mp[n] for n in MARKER_NAMES], axis=1), q

    q0 = _pose_q(sm, x[:, 0], x[:, 1], x[:, 2], (float(np.median(a[:, 0])), None))
    txy = q0[:, ci] + (a - marker_positions(sm, q0)["ankle"])
    z = np.column_stack([x, txy])  # (F, 5)
    h_fd = 1e-6
    for _ in range(iterations):
        r0, _ = model_markers(z[:, :3], z[:, 3:])
        res = r0 - target
        J = np.empty((z.shape[0], 8, 5))
        for j in range(5):
            zp = z.copy()
            zp[:, j] += h_fd
            rp, _ = model_markers(zp[:, :3], zp[:, 3:])
            J[:, :, j] = (rp - r0) / h_fd
        dz = -np.linalg.solve(np.einsum("fij,fik->fjk", J, J) + 1e-12 * np.eye(5), np.einsum("fij,fi->fj", J, res)[..., None])[..., 0]
        z = z + dz
        if np.abs(dz).max() < 1e-10:
            break
    _, q = model_markers(z[:, :3], z[:, 3:])
    return q


# --------------------------------------------------------------------------------- synthetic data
def _key_posture(sm, targets, knee_pref):
    from scipy.optimize import least_squares

    def res(x):
        q = _pose_q(sm, np.array([x[0]]), np.array([x[1]]), np.array([x[2]]))
        mp = marker_positions(sm, q)
        com = centre_of_mass(sm, q)[0, 0]
        ax = mp["ankle"][0, 0]
        return np.array([(mp["hip"][0, 0] - ax - targets["hip"]) / 0.005,
                         (mp["shoulder"][0, 0] - ax - targets["shoulder"]) / 0.02,
                         (com - ax - targets["cop"]) / 0.02, (x[2] - knee_pref) / 0.15])

    return least_squares(res, np.array([0.0, 0.0, knee_pref])).x


def _min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


def protocol_phases(time: np.ndarray, transition: float = 1.5) -> np.ndarray:
    """Posture label of each time (``normal``, ``forward``, ``backward`` or ``transition``)."""
    lab = np.empty(time.size, dtype=object)
    for t0, t1, name in PROTOCOL:
        lab[(time >= t0) & (time <= t1 + 1e-9)] = name
    for t0, _, _ in PROTOCOL[1:]:
        lab[np.abs(time - t0) < transition / 2 + 0.25] = "transition"
    return lab.astype(str)


def synthetic_recording(subject: Mapping | int = 0, *, rate: float = 100.0, model_path=None,
                        transition: float = 1.5, noise: bool = True) -> Recording:
    """A synthetic (clearly labelled) recording of Munih & Kralj's protocol for one subject.

    ``subject``: an entry of :data:`SYNTHETIC_SUBJECTS` or its index.
    """
    from bonemech.mechanics.inverse_dynamics import body_motion
    from bonemech.studies.standing_model import GENERIC_HEIGHT, load_standing_model, scale_standing_model

    subj = SYNTHETIC_SUBJECTS[subject] if isinstance(subject, int) else dict(subject)
    base = load_standing_model(model_path)
    L = {k: v * subj["height"] / GENERIC_HEIGHT * subj["factors"].get(k, 1.0) for k, v in base.lengths.items()}
    sm = scale_standing_model(subj["mass"], L, base=base)
    rng = np.random.default_rng(subj.get("seed", 0))
    keys = {name: _key_posture(sm, tg, knee_pref=-0.05) for name, tg in PROTOCOL_TARGETS.items()}
    t = np.arange(0.0, PROTOCOL[-1][1] + 1e-9, 1.0 / rate)
    x = np.tile(keys[PROTOCOL[0][2]], (t.size, 1))
    for (t0, _, prev), (t1, _, nxt) in zip(PROTOCOL[:-1], PROTOCOL[1:]):
        s = _min_jerk((t - (t1 - transition / 2)) / transition)
        x = np.where((t >= t1 - transition / 2)[:, None], keys[prev] + s[:, None] * (keys[nxt] - keys[prev]), x)
    # postural sway: the whole body about the ankle (ankle strategy), 0.1-0.4 deg at 0.2-0.6 Hz
    sway = sum(np.deg2rad(a) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
               for a, f in ((0.25, 0.21), (0.12, 0.43), (0.06, 0.61)))
    # sway rotates the whole body over the flat foot (joint angles kept, the ankle absorbs it)
    q = _pose_q(sm, x[:, 0] + sway, x[:, 1], x[:, 2])
    dt = 1.0 / rate
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    bm, kin = body_motion(sm.model, q, qd, qdd)
    m = sm.model
    mass = np.array([b.mass for b in m.bodies])
    g = m.gravity
    lin = np.einsum("b,fbi->fi", mass, bm.com_acc - g)  # ground force on the body
    ang = np.einsum("b,fbi->fi", mass, np.cross(bm.com, bm.com_acc - g))
    for bi, b in enumerate(m.bodies):
        if bi == 0:
            continue
        IG = kin.R[:, bi] @ b.inertia @ np.transpose(kin.R[:, bi], (0, 2, 1))
        w = bm.omega[:, bi]
        ang += np.einsum("fij,fj->fi", IG, bm.alpha[:, bi]) + np.cross(w, np.einsum("fij,fj->fi", IG, w))
    grf = lin[:, :2]
    cop = ang[:, 2] / lin[:, 1]
    mk = marker_positions(sm, q)
    if noise:
        mk = {n: v + rng.normal(0, 0.0005, v.shape) for n, v in mk.items()}
        grf = grf + rng.normal(0, 1.0, grf.shape) * np.array([1.0, 2.0])
        cop = cop + rng.normal(0, 0.001, cop.shape)
    meta = dict(subject=subj["id"], mass_kg=subj["mass"], height_m=subj["height"], synthetic="yes",
                protocol="Munih & Kralj 1996: 10 s normal, 10 s forward, 10 s backward, 10 s normal",
                model="standing2d scaled", rate_hz=rate)
    return Recording(t, mk, grf, cop, meta, f"synthetic:{subj['id']}")
