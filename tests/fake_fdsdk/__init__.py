"""Build the fake Force Dimension SDK (``fake_drd.c`` + generated stubs) into an SDK folder layout."""

from __future__ import annotations

import importlib.util
import platform
import re
import shutil
import subprocess
from pathlib import Path

HERE = Path(__file__).parent
SDK_VERSION = "3.16.0"


def bound_symbols() -> set[str]:
    """Every SDK symbol the installed ``forcedimension_core`` binds (it needs them all at import)."""
    spec = importlib.util.find_spec("forcedimension_core")
    if spec is None or spec.origin is None:
        raise ImportError("forcedimension_core is not installed")
    root = Path(spec.origin).parent
    names: set[str] = set()
    for path in root.rglob("*.py"):
        names |= set(re.findall(r"_lib(?:dhd|drd)\.((?:dhd|drd)\w+)", path.read_text(encoding="utf-8")))
    return names


def build(root: Path) -> Path:
    """Compile the fake ``libdrd`` under ``root`` as the SDK lays it out (``FDSDK=root``); returns the library."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        raise RuntimeError("no C compiler (cc, gcc or clang) to build the fake SDK")
    source = (HERE / "fake_drd.c").read_text()
    defined = set(re.findall(r"^[\w\s\*]*?\b((?:dhd|drd)\w+)\s*\(", source, flags=re.M))
    stubs = sorted(bound_symbols() - defined)
    (root / "stubs.c").write_text(
        "int fake_stub(const char* name);\n" + "".join(f'int {n}() {{ return fake_stub("{n}"); }}\n' for n in stubs)
    )
    libdir = root / "lib" / "release" / f"lin-{platform.machine()}-gcc"
    libdir.mkdir(parents=True, exist_ok=True)
    lib = libdir / f"libdrd.so.{SDK_VERSION}"
    subprocess.run(
        [cc, "-shared", "-fPIC", "-O1", "-o", str(lib), str(HERE / "fake_drd.c"), str(root / "stubs.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    return lib
