"""Data flows one way (STYLE 9): lower layers never import higher ones; no module-level mutable state in the job layers."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dsguide"

LAYER = {
    "defaults": 0,
    "errors": 0,
    "_names": 0,
    "_version": 0,
    "_threads": 0,
    "_progress": 0,
    "io": 0,
    "filtering": 1,
    "gp": 1,
    "demos": 2,
    "ds": 3,
    "control": 4,
    "scene": 5,
    "task": 5,
    "data": 5,
    "learning": 6,
    "plot": 7,
    "teleop": 7,
    "study": 8,
    "bench": 8,
    "report": 8,
    "rt": 8,
    "devices": 8,
    "export": 8,
    "robots": 8,
    "app": 9,
    "_backend": 0,
    "_core": 0,
    "jobs": 9,
    "cli": 10,
    "__main__": 11,
}
"""The layers, bottom up. A module may import its own layer or lower ones (scene -> control.mapping is
the one downward-looking exception: a scene *has* a mapping; control never imports scene)."""
ALLOWED = {("scene", "control"), ("data", "scene"), ("task", "scene")}


def top(module: Path) -> str:
    rel = module.relative_to(SRC)
    return rel.parts[0].removesuffix(".py")


def imported(module: Path) -> set[str]:
    tree = ast.parse(module.read_text())
    out = set()
    pkg = module.relative_to(SRC).parts[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(pkg[: len(pkg) - (node.level - 1)]) if node.level > 1 else list(pkg)
            target = [*base, *(node.module.split(".") if node.module else [])]
            if target:
                out.add(target[0])
            else:  # "from . import x"
                out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dsguide."):
            out.add(node.module.split(".")[1])
    return out


MODULES = sorted(p for p in SRC.rglob("*.py") if top(p) != "__init__")


@pytest.mark.parametrize("module", MODULES, ids=[str(p.relative_to(SRC)) for p in MODULES])
def test_imports_run_one_way(module):
    here = top(module)
    for other in imported(module) - {here}:
        if other not in LAYER:
            continue
        ok = LAYER[other] <= LAYER[here] or (here, other) in ALLOWED
        assert ok, f"{module.relative_to(SRC)} ({here}, layer {LAYER[here]}) imports {other} (layer {LAYER[other]})"


def test_control_never_imports_the_scene_or_the_teleop_layer():
    for module in (SRC / "control").glob("*.py"):
        assert not imported(module) & {"scene", "teleop", "study", "jobs", "cli"}, module.name


def test_no_module_level_mutable_state_in_the_study_and_job_layers():
    for module in [*(SRC / "study").glob("*.py"), SRC / "jobs.py", SRC / "cli.py"]:
        tree = ast.parse(module.read_text())
        for node in tree.body:
            if isinstance(node, ast.Assign) and isinstance(node.value, (ast.Dict, ast.List, ast.Set)):
                names = [t.id for t in node.targets if isinstance(t, ast.Name)]
                assert all(n.isupper() or n.startswith("__") for n in names), f"{module.name}: module-level mutable {names}"
