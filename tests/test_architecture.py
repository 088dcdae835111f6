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
    "ros2": 9,
    "native": 0,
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


def _module_state(module: Path) -> list[str]:
    """Module-level names bound to a mutable container (plain or annotated assignment), or to a
    call that is not a :class:`~dsguide.study._cache.ProcessCache` (the one allowed kind of state)."""
    found = []
    for node in ast.parse(module.read_text()).body:
        if isinstance(node, ast.Assign):
            targets, value = [t.id for t in node.targets if isinstance(t, ast.Name)], node.value
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            targets, value = [node.target.id], node.value
        else:
            continue
        mutable = isinstance(value, (ast.Dict, ast.List, ast.Set, ast.DictComp, ast.ListComp, ast.SetComp))
        if isinstance(value, ast.Call) and getattr(value.func, "id", "") in ("dict", "list", "set", "defaultdict"):
            mutable = True
        if isinstance(value, ast.Call) and getattr(value.func, "id", "") == "ProcessCache":
            mutable = False  # bounded, and it never changes an outcome (test_study: equal with and without it)
        if mutable:
            found += [n for n in targets if not (n.isupper() and not isinstance(node, ast.AnnAssign)) and not n.startswith("__")]
    return found


def test_no_module_level_mutable_state_in_the_study_and_job_layers():
    for module in [*(SRC / "study").glob("*.py"), *(SRC / "jobs").glob("*.py"), SRC / "cli.py"]:
        assert not _module_state(module), f"{module.relative_to(SRC)}: module-level mutable {_module_state(module)}"


def test_the_state_check_catches_annotated_caches(tmp_path):
    """The check itself: the annotated caches of the old tree (``_BUILT: dict = {}``) fail it."""
    bad = tmp_path / "m.py"
    bad.write_text("_BUILT: dict = {}\nCACHE: dict[str, int] = {}\nNAMES = ('a',)\nROWS = []\n_x = dict()\n")
    assert _module_state(bad) == ["_BUILT", "CACHE", "_x"]  # an upper-case plain constant is allowed; annotated is not


MAX_MODULE_LINES = 700
"""No module of the package is longer (one room per idea); gp.py, one cohesive class, is the largest."""


@pytest.mark.parametrize("module", MODULES, ids=[str(p.relative_to(SRC)) for p in MODULES])
def test_no_module_is_a_house_of_its_own(module):
    lines = len(module.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{module.relative_to(SRC)} has {lines} lines (at most {MAX_MODULE_LINES}): split it"


def test_the_project_raises_user_errors_not_bare_value_errors():
    """What the user gave is refused with a ``UserError`` (the CLI prints one line); a bare ``ValueError`` is left to
    mean a bug (the CLI shows its traceback). So no module raises ``ValueError(...)`` itself, and every error class of
    the project that is a ``ValueError`` is a ``UserError``."""
    import importlib
    import inspect

    from dsguide.errors import UserError

    bare = []
    for path in sorted(SRC.rglob("*.py")):
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if "raise ValueError(" in line or "return ValueError(" in line:
                bare.append(f"{path.relative_to(SRC)}:{k}")
    assert not bare, f"raise UserError (dsguide.errors) for what the user gave: {bare}"
    for name in ("scene", "ds.store", "teleop.teach", "study.tables", "app.protocol", "app.study"):
        module = importlib.import_module(f"dsguide.{name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, ValueError) and cls.__module__ == module.__name__:
                assert issubclass(cls, UserError), f"{cls.__qualname__} in dsguide.{name} is a ValueError but not a UserError"


TWIN_WORDS = {"native_twin", "native_ready"}
"""A twin's builder, and the real-time loop's question whether a controller has one."""


def test_the_native_boundary_is_one_module():
    """Only ``dsguide.native`` imports the core; a twin is built by a method called ``native_twin`` and nothing
    else (once there were five names: native_core, native_tick, native_hand, native_collision_check, native_config)."""
    importers, other_names = [], []
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and "_core" in {a.name for a in node.names} | {node.module or ""}:
                importers.append(str(path.relative_to(SRC)))
            if isinstance(node, ast.FunctionDef) and node.name.startswith("native_") and node.name not in TWIN_WORDS:
                if path.name != "native.py":  # the boundary's own functions: native_core(), native_config()
                    other_names.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}")
    assert not other_names, f"a twin is built by native_twin(): {other_names}"
    assert importers == ["native.py"], f"the core is imported outside dsguide.native: {importers}"
