"""The command line is registered in ``bonemech.cli`` alone: the studies neither parse arguments
nor print, building the parser imports no study (nor the muscle layer), and the values the
parser carries for a study are the study's own."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "bonemech"
STUDIES = sorted((PACKAGE / "studies").glob("*.py"))


def test_there_are_study_modules_to_check():
    assert {"collapse.py", "criteria.py", "montecarlo.py", "passive.py", "standing.py"} <= {p.name for p in STUDIES}


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_a_study_module_has_no_command_line(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert "argparse" not in imported
    names = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    assert "register_cli" not in names and not any(n.startswith("_cmd_") for n in names)
    prints = [n.lineno for n in ast.walk(tree)
              if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print"]
    assert prints == [], f"{path.name} calls print() at lines {prints}"


def _modules_after(code: str) -> set[str]:
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))\n"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_building_the_parser_imports_no_study_and_no_muscle_module():
    loaded = _modules_after("from bonemech.cli import build_parser\nbuild_parser()")
    assert not [m for m in loaded if m.startswith(("bonemech.studies", "bonemech.muscle", "bonemech.workflows"))]
    assert "bonemech.cli.studies" in loaded  # the probe sees the registration itself


def test_the_parser_carries_the_studies_values():
    from bonemech.cli import build_parser
    from bonemech.muscle.bounds import MODES
    from bonemech.studies.collapse import ML_RATIO, NAMED_POSES

    p = build_parser()
    assert p.parse_args(["collapse", "m.osim", "--pose", "midstance"]).ml_ratio == ML_RATIO
    subs = next(a for a in p._actions if a.choices and "so" in a.choices).choices
    pose = next(a for a in subs["collapse"]._actions if a.dest == "pose")
    assert all(name in pose.help for name in NAMED_POSES)
    so_bounds = next(a for a in subs["so"]._actions if a.dest == "bounds")
    assert list(so_bounds.choices) == sorted(MODES)
    mu_bounds = next(a for a in subs["muscles"]._actions if a.dest == "bounds")
    assert list(mu_bounds.choices) == sorted(set(MODES) - {"reachable"})
    assert "reachable" in so_bounds.choices and "reachable" not in mu_bounds.choices


def test_an_unknown_bound_mode_is_refused_with_the_modes_listed(capsys):
    from bonemech.cli import main

    assert main(["so", "m.osim", "q.mot", "--bounds", "stiff"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'stiff'" in err and "'rigid_flv'" in err


@pytest.mark.parametrize("module", ["bonemech.cli"])
def test_python_dash_m_runs_the_program(module):
    done = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True)
    assert done.returncode == 0 and "collapse" in done.stdout and "montecarlo" in done.stdout
