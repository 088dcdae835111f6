"""Shared fixtures: the learned model of the default task, in 2-D and lifted to 3-D; the fake Force Dimension SDK."""

from __future__ import annotations

import ctypes
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dsguide import Demonstration, LinearDS, ModulatedDS, task
from dsguide.learning import learn

sys.path.insert(0, str(Path(__file__).parent))
import fake_fdsdk

ATTRACTOR_3D = np.array([0.0, 0.40, 0.10])
BUMP_3D = 0.06
"""Out-of-plane excursion [m] of the lifted 3-D demonstration."""


def lift_to_3d(demo: Demonstration) -> Demonstration:
    """The 2-D (y, z) demonstration with an out-of-plane x(s) = BUMP sin(pi s) excursion."""
    p = demo.positions
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    s = arc / arc[-1]
    x = BUMP_3D * np.sin(np.pi * s)
    return Demonstration(demo.times, np.column_stack([x, p]), name=demo.name + "-3d")


@pytest.fixture(scope="session")
def learned():
    """LearnResult of the built-in demonstration (2-D, paper defaults)."""
    return learn()


@pytest.fixture(scope="session")
def learned_3d(learned):
    """(model, processed demonstration) for the lifted 3-D task."""
    raw = lift_to_3d(learned.raw[0])
    demo = raw.preprocess(n_points=200)
    model = ModulatedDS.fit(demo, LinearDS(ATTRACTOR_3D))
    return model, demo


@pytest.fixture(scope="session")
def workspace_grid():
    """20 x 20 starts over the task's workspace (SPEC 13), shape (400, 2)."""
    ys = np.linspace(task.WORKSPACE[0], task.WORKSPACE[1], 20)
    zs = np.linspace(task.WORKSPACE[2], task.WORKSPACE[3], 20)
    return np.array([[y, z] for y in ys for z in zs])


# ---------------------------------------------------------------- the fake Force Dimension SDK (tests/fake_fdsdk)
@pytest.fixture(scope="session")
def fake_lib(tmp_path_factory):
    """The fake SDK, built once and found by the bindings through FDSDK; its test hooks."""
    if importlib.util.find_spec("forcedimension_core") is None:  # found without importing it (that loads the SDK)
        pytest.skip("forcedimension-core (the vendor's Python bindings) is not installed")
    root = tmp_path_factory.mktemp("fdsdk")
    try:
        path = fake_fdsdk.build(root)
    except (RuntimeError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"cannot build the fake SDK: {exc}")
    old = os.environ.get("FDSDK")
    os.environ["FDSDK"] = str(root)
    lib = ctypes.CDLL(str(path))  # the same handle the bindings get (dlopen of the same file)
    lib.fakeSetPosition.argtypes = [ctypes.c_double] * 3
    lib.fakeSetHand.argtypes = [ctypes.c_double] * 5
    lib.fakeFailAfter.argtypes = [ctypes.c_long]
    lib.fakeNanVelocity.argtypes = [ctypes.c_int]
    yield lib
    if old is None:
        os.environ.pop("FDSDK", None)
    else:
        os.environ["FDSDK"] = old


@pytest.fixture
def fake(fake_lib):
    fake_lib.fakeReset(33)
    return fake_lib


def as_from_a_shell() -> None:
    """``preexec_fn`` for a command the tests interrupt: Ctrl-C and SIGTERM as a shell leaves them (default action,
    not blocked), whatever this test process inherited or a library in it set (an ignored signal survives exec)."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT, signal.SIGTERM])


def wait_until(done, seconds: float = 60.0) -> bool:
    """Poll ``done()`` until it holds or ``seconds`` pass: the tests wait on conditions with generous bounds,
    never a fixed sleep (a loaded machine only makes them wait longer)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if done():
            return True
        time.sleep(0.002)
    return bool(done())


def fake_state(lib) -> dict:
    out = (ctypes.c_double * 15)()
    lib.fakeState(out)
    return {"x": np.array(out[0:3]), "v": np.array(out[3:6]), "f": np.array(out[6:9]), "open": out[9], "forces_on": out[10],
            "gravity": out[11], "writes": out[12], "watchdog": out[13], "trips": out[14]}  # fmt: skip
