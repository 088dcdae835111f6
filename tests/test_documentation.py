"""Meta-tests: every paper constant is documented, every public name has a docstring."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np

from dsguide import defaults


def test_every_default_constant_has_a_docstring():
    tree = ast.parse(Path(defaults.__file__).read_text())
    body = tree.body
    names = []
    for i, node in enumerate(body):
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name) and node.targets[0].id.isupper():
            names.append(node.targets[0].id)
            nxt = body[i + 1] if i + 1 < len(body) else None
            documented = isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)
            assert documented, f"defaults.{node.targets[0].id} has no docstring"
    assert len(names) >= 15


PUBLIC_MODULES = ("dsguide", "dsguide.control", "dsguide.teleop", "dsguide.jobs", "dsguide.io")
"""Modules whose ``__all__`` is the public API the meta-tests check."""


def public_objects():
    import importlib

    for modname in PUBLIC_MODULES:
        mod = importlib.import_module(modname)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.ismodule(obj) or not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            yield f"{modname}.{name}", obj


def documented_parameters(doc: str, sections=("Parameters", "Other Parameters")) -> set[str]:
    """Names listed in the numpydoc ``Parameters`` section(s) of a docstring (``a, b : float`` counts both)."""
    names: set[str] = set()
    lines = doc.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].strip() in sections and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            i += 2
            while i < len(lines):
                line = lines[i]
                if i + 1 < len(lines) and line.strip() and set(lines[i + 1].strip()) == {"-"}:
                    break  # the next section
                if line and not line[0].isspace():
                    head = line.split(" : ")[0].strip()
                    names.update(n.strip().lstrip("*") for n in head.split(","))
                i += 1
            continue
        i += 1
    return names


def test_documented_parameters_parser():
    doc = (
        "Summary.\n\nParameters\n----------\nx, y : float\n    Text mentioning l and t.\nflag\n    On.\n\n"
        "Returns\n-------\nz : int\n"
    )
    assert documented_parameters(doc) == {"x", "y", "flag"}


def test_public_api_is_documented_with_parameters():
    for name, obj in public_objects():
        doc = inspect.getdoc(obj) or ""
        assert len(doc) > 40, f"{name} lacks a docstring"
        if not (inspect.isclass(obj) and issubclass(obj, Exception)):
            sections = ("Parameters", "Returns", "Attributes")
            assert any(s in doc for s in sections), f"{name}: numpydoc sections missing"


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    import re

    text = (Path(__file__).parent.parent / "README.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))
    assert code, "the README has Python examples"
    monkeypatch.chdir(tmp_path)  # the snippets write trial.csv
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    # what the snippets promise: the released master rests at the goal, the guided novice reaches it
    assert np.linalg.norm(namespace["rest"] - namespace["task"].ATTRACTOR) < 0.01
    assert namespace["result"].outcome == "goal"
    assert (tmp_path / "trial.csv").exists()


def test_every_parameter_of_the_public_api_is_documented():
    """Each parameter is *named* in a Parameters section (a substring anywhere in the text does not count)."""
    missing = []
    for name, obj in public_objects():
        doc = inspect.getdoc(obj) or ""
        targets = [obj]
        if inspect.isclass(obj):
            init_doc = inspect.getdoc(obj.__init__) if "__init__" in vars(obj) else None
            doc = doc + "\n" + (init_doc or "")
            targets = [obj.__init__] if "__init__" in vars(obj) else []
            if hasattr(obj, "__dataclass_fields__"):
                targets = [obj]  # fields are documented as Attributes
        dataclass = hasattr(obj, "__dataclass_fields__")
        listed = documented_parameters(doc, ("Parameters", "Other Parameters", "Attributes") if dataclass else ("Parameters",))
        for target in targets:
            try:
                params = inspect.signature(target).parameters
            except (TypeError, ValueError):
                continue
            missing += [
                f"{name}({p})"
                for p, v in params.items()
                if p != "self" and v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD) and p not in listed
            ]
    assert not missing, f"undocumented parameters: {missing}"
