"""Meta-tests: every paper constant is documented, every public name has a docstring."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import dsguide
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


def test_public_api_is_documented_with_parameters():
    for name in dsguide.__all__:
        obj = getattr(dsguide, name)
        if inspect.ismodule(obj):
            continue
        doc = inspect.getdoc(obj) or ""
        assert len(doc) > 40, f"dsguide.{name} lacks a docstring"
        if (inspect.isclass(obj) and not issubclass(obj, Exception)) or inspect.isfunction(obj):
            sections = ("Parameters", "Returns", "Attributes")
            assert any(s in doc for s in sections), f"dsguide.{name}: numpydoc sections missing"


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    import re

    text = (Path(__file__).parent.parent / "README.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))
    assert code, "the README has Python examples"
    monkeypatch.chdir(tmp_path)  # the snippets write trial.csv
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["result"].outcome in ("goal", "collision", "timeout")


def test_every_parameter_of_the_public_api_is_documented():
    missing = []
    for name in dsguide.__all__:
        obj = getattr(dsguide, name)
        if inspect.ismodule(obj):
            continue
        doc = inspect.getdoc(obj) or ""
        for target in [obj] + ([obj.__init__] if inspect.isclass(obj) else []):
            try:
                params = inspect.signature(target).parameters
            except (TypeError, ValueError):
                continue
            missing += [f"{name}({p})" for p in params if p not in ("self", "args", "kwargs") and p not in doc]
    assert not missing, f"undocumented parameters: {missing}"
