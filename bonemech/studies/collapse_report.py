"""Limb-collapse study, the report: one row per load step, the :class:`CollapseResult` of a
search (table, summary, files, activation heat map).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from bonemech.studies.collapse_lp import LPThreshold
from bonemech.studies.collapse_setup import CollapseSetup

__all__ = ["CollapseResult", "step_row"]


# ------------------------------------------------------------------- the search
@dataclass
class CollapseResult:
    """Rows of an incremental collapse search and its exact threshold.

    ``rows``: one dict per load step (``factor``, ``force_N``, ``gravity``, ``feasible``,
    ``status``, ``reason``, ``cost``, ``max_activation``, ``top_activations``,
    ``saturated``, ``max_residual_force``, ``max_residual_moment``, ``hicks_ratio``,
    ``residual/<actuator>``, ``activation/<muscle>``); ``activations`` (n, M) (NaN on
    failing steps); ``largest_sustained`` the largest feasible factor (NaN if none);
    ``first_failure`` the first failing factor (NaN if none within ``max_factor``);
    ``lp`` the :class:`LPThreshold`; ``interrupted`` True when stopped by the user.
    """

    setup: CollapseSetup
    rows: list
    activations: np.ndarray
    lp: LPThreshold | None
    interrupted: bool = False
    seconds: float = 0.0
    files: list = field(default_factory=list)

    @property
    def factors(self) -> np.ndarray:
        return np.array([r["factor"] for r in self.rows])

    @property
    def feasible(self) -> np.ndarray:
        return np.array([r["feasible"] for r in self.rows], dtype=bool)

    @property
    def largest_sustained(self) -> float:
        f = self.factors[self.feasible]
        return float(f.max()) if f.size else float("nan")

    @property
    def first_failure(self) -> float:
        f = self.factors[~self.feasible]
        return float(f.min()) if f.size else float("nan")

    @property
    def limiting_muscles(self) -> tuple[str, ...]:
        return self.lp.limiting if self.lp is not None else ()

    @property
    def limiting_groups(self) -> tuple[str, ...]:
        return self.lp.limiting_groups if self.lp is not None else ()

    @property
    def saturated_at_last_feasible(self) -> tuple[str, ...]:
        ok = [r for r in self.rows if r["feasible"]]
        return tuple(ok[-1]["saturated"].split("; ")) if ok and ok[-1]["saturated"] else ()

    def to_dataframe(self, activations: bool = False):
        """One row per load step; ``activations=True`` adds ``activation/<muscle>`` columns."""
        import pandas as pd

        rows = [{k: v for k, v in r.items() if activations or not k.startswith("activation/")} for r in self.rows]
        return pd.DataFrame(rows)

    def summary(self) -> dict:
        lp = self.lp
        return {
            "model": self.setup.model.name, "pose": self.setup.pose_source, "bounds": self.setup.bounds,
            "stance_foot": self.setup.stance_foot, "foot_bodies": list(self.setup.foot_bodies),
            "cop": self.setup.cop.tolist(), "body_weight_N": self.setup.body_weight,
            "unlocked": list(self.setup.coordinate_names),
            "residual_tolerance": self.setup.residual_tolerance,
            "largest_sustained": self.largest_sustained, "first_failure": self.first_failure,
            "lp_threshold": None if lp is None else lp.factor,
            "lp_threshold_N": None if lp is None else lp.force,
            "lp_lower": None if lp is None else lp.lower,
            "limiting_muscles": list(self.limiting_muscles),
            "limiting_sensitivity_BW_per_N": [] if lp is None else list(lp.sensitivity),
            "limiting_groups": list(self.limiting_groups),
            "saturated_at_threshold": [] if lp is None else list(lp.saturated),
            "interrupted": self.interrupted, "seconds": self.seconds, "n_steps": len(self.rows),
        }

    def write(self, out) -> list[Path]:
        """``collapse.csv`` (all columns), ``collapse.json`` (summary and rows) and
        ``collapse_heatmap.png`` under ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        from bonemech.io.outputs import atomic_file, write_text

        df = self.to_dataframe(activations=True)
        files = [out / "collapse.csv", out / "collapse.json"]
        with atomic_file(files[0]) as tmp:
            df.to_csv(tmp, index=False)
        js = {"summary": self.summary(), "rows": [_jsonable(r) for r in self.rows]}
        write_text(files[1], json.dumps(js, indent=1, default=_jsonable))
        if self.rows:
            from bonemech.plots import save

            files.append(save(self.heatmap(), out / "collapse_heatmap.png"))
        self.files = files
        return files

    def heatmap(self, muscles: Sequence[str] | None = None, *, title: str | None = None):
        """Activation of every muscle that crosses an unlocked coordinate against the vGRF
        (muscles sorted by group; failing steps blank), as the paper's Fig. 4."""
        from bonemech.plots import activation_heatmap

        st = self.setup
        if muscles is None:
            idx = [j for j in np.flatnonzero(st.active)]
            idx.sort(key=lambda j: (st.groups[j], st.muscle_names[j]))
        else:
            idx = [st.muscle_names.index(m) for m in muscles]
        labels = [f"{st.muscle_names[j]} ({st.groups[j]})" for j in idx]
        x = self.factors
        vals = self.activations[:, idx]
        # activation_heatmap spans x[0]..x[-1] with its cells: pass the cell edges' ends so that
        # each cell is centred on its load factor
        h = float(np.diff(x).min()) if x.size > 1 else 0.2
        xe = np.linspace(x[0] - h / 2, x[-1] + h / 2, x.size) if x.size > 1 else np.r_[x - h / 2, x + h / 2]
        if x.size == 1:
            vals = np.vstack([vals, vals])
        fig = activation_heatmap(vals, labels, xe,
                                 xlabel="vertical GRF (body weights)",
                                 title=title or f"{st.model.name}: activation vs vGRF ({st.bounds})")
        ax = fig.axes[0]
        if self.lp is not None and np.isfinite(self.lp.factor):
            ax.axvline(self.lp.factor, color="red", lw=1.2, ls="--")
            ax.text(self.lp.factor, len(idx) - 1, f"LP k* = {self.lp.factor:.3f} ", color="red", fontsize=7,
                    va="top", ha="right", backgroundcolor="white")
        return fig


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    return v


def step_row(setup: CollapseSetup, k: float, res, top: int = 5) -> dict:
    M = len(setup.muscle_names)
    ok = bool(res.status[0] == "optimal")
    a = res.activations[0] if ok else np.full(M, np.nan)
    row = {"factor": float(k), "force_N": float(k * setup.body_weight), "gravity": float(k * setup.gravity),
           "feasible": ok, "status": str(res.status[0]), "reason": str(res.status_reason[0]),
           "cost": float(res.cost[0]) if ok else float("nan"),
           "activation_cost": float(np.sum(a[setup.active] ** 2)) if ok else float("nan")}
    act = np.where(setup.active, a, np.nan)
    if ok:
        order = [j for j in np.argsort(-np.nan_to_num(act, nan=-1.0))[:top]]
        row["max_activation"] = float(np.nanmax(act)) if np.isfinite(act).any() else 0.0
        row["top_activations"] = "; ".join(f"{setup.muscle_names[j]} {a[j]:.3f}" for j in order)
        sat = np.flatnonzero(setup.active & (a >= setup.max_activation - 1e-4))
        row["saturated"] = "; ".join(setup.muscle_names[j] for j in sat)
    else:
        row["max_activation"], row["top_activations"], row["saturated"] = float("nan"), "", ""
    A = len(setup.actuator_names)
    if A:
        rf = res.reserve_forces[0] if ok else np.full(A, np.nan)
        kinds = np.array(setup.actuator_kind)
        fmask, mmask = kinds == "force", kinds == "moment"
        row["max_residual_force"] = float(np.abs(rf[fmask]).max()) if fmask.any() and ok else float("nan")
        row["max_residual_moment"] = float(np.abs(rf[mmask]).max()) if mmask.any() and ok else float("nan")
        h = setup.hicks_limits(k)
        row["hicks_ratio"] = float(np.max(np.abs(rf) / np.maximum(h, 1e-12))) if ok else float("nan")
        for r, n in enumerate(setup.actuator_names):
            row[f"residual/{n}"] = float(rf[r])
        lim = setup.residual_limits(k)
        if ok and (np.abs(rf) > lim * (1 + 1e-6) + 1e-9).any():
            r = int(np.argmax(np.abs(rf) - lim))
            row["feasible"], row["status"] = False, "residual_exceeded"
            row["reason"] = (f"residual {setup.actuator_names[r]} = {rf[r]:.4g} exceeds the tolerance "
                             f"{lim[r]:.4g}")
    for j, n in enumerate(setup.muscle_names):
        row[f"activation/{n}"] = float(a[j])
    return row


