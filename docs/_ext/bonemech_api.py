"""The API reference pages, one per module of the package, generated at every build.

At ``builder-inited`` each module of ``bonemech`` gets ``api/<module>.rst`` (its docstring,
then its public functions, classes and documented constants from autodoc and numpydoc); a
package's page has its docstring and lists its modules. ``api/index.rst`` orders them by
layer. A new module is documented without editing the docs; the generated folder is not kept
in git.
"""

from __future__ import annotations

import pkgutil
from pathlib import Path

#: the public top level first, then the layers of the package bottom up (the developers' guide;
#: tests/test_layering.py checks them)
LAYERS = [
    ("The top level, errors and bundled models", ["bonemech", "bonemech.api", "bonemech.errors", "bonemech._version",
                                                  "bonemech.models"]),
    ("Model", ["bonemech.model"]),
    ("Reading and writing files", ["bonemech.io"]),
    ("Geometry", ["bonemech.geometry"]),
    ("Mechanics and muscles", ["bonemech.mechanics", "bonemech.muscle"]),
    ("Static optimization", ["bonemech.qp"]),
    ("Bones", ["bonemech.bones"]),
    ("Studies, their distributed runs and figures", ["bonemech.studies", "bonemech.distributed", "bonemech.plots"]),
    ("Workflows and command line", ["bonemech.workflows", "bonemech.cli"]),
]


def modules() -> list[tuple[str, bool]]:
    """``(name, is_package)`` of every module of bonemech (the bundled data excluded)."""
    import bonemech

    found = [("bonemech", True)]
    for info in pkgutil.walk_packages(bonemech.__path__, "bonemech."):
        if info.name.startswith("bonemech.bundled") or info.name.endswith(".__main__"):
            continue  # data; the ``python -m`` entry point (no API)
        found.append((info.name, info.ispkg))
    return sorted(found)


def _layer(name: str) -> int:
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    return len(LAYERS) - 1


def module_page(name: str, is_package: bool, children: list[str]) -> str:
    title = f"``{name}``"
    lines = [title, "=" * len(title), "", f".. automodule:: {name}"]
    if is_package:
        lines += ["   :no-members:", ""]
        if children:
            lines += ["Modules", "-------", "", ".. list-table::", ""]
            lines += [f"   * - :doc:`{c} <{c}>`" for c in children]
    else:
        lines += ["   :members:", "   :show-inheritance:"]
    return "\n".join(lines) + "\n"


def write_pages(out: Path) -> list[Path]:
    """Write ``index.rst`` and one page per module into ``out``; returns the files written."""
    mods = modules()
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.rst"):
        old.unlink()
    files = []
    for name, is_pkg in mods:
        children = [m for m, _ in mods if m.rpartition(".")[0] == name and m != name]
        p = out / f"{name}.rst"
        p.write_text(module_page(name, is_pkg, children), encoding="utf-8")
        files.append(p)
    lines = ["API reference", "=============", "",
             "Every public function and class, from its numpydoc docstring. Arrays are time-first "
             "(frames, ...), in SI units; each docstring gives the shapes. The modules are listed by "
             "layer, bottom up: a module imports only from the layers above it in this list.", ""]
    for i, (heading, _) in enumerate(LAYERS):
        names = [m for m, _ in mods if _layer(m) == i]
        if not names:
            continue
        lines += [heading, "-" * len(heading), "", ".. toctree::", "   :maxdepth: 1", "",
                  *(f"   {m}" for m in names), ""]
    (out / "index.rst").write_text("\n".join(lines), encoding="utf-8")
    return [out / "index.rst", *files]


def _generate(app) -> None:
    write_pages(Path(app.srcdir) / "api")


def setup(app):
    app.connect("builder-inited", _generate)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
