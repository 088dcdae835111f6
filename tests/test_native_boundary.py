"""The native boundary (``dsguide.native``): every part with a twin declares what the twin copies and by which
rule a change reaches it, and the rule holds on both backends.

FROZEN (controllers, a Force Dimension device): no copied attribute can be assigned, its arrays are read-only,
after construction, a reset, a regeneration, a copy and a pickle alike. SNAPSHOT (the simulated master, a
model): a twin built after a change sees it, one built before does not.
"""

from __future__ import annotations

import copy
import inspect
import pickle

import numpy as np
import pytest

import dsguide
from dsguide import ModulatedDS
from dsguide.control import VSDS, EnergyTank, FlowController, FreeMode, ImpedanceController
from dsguide.devices import ForceDimensionDevice
from dsguide.native import FROZEN, SNAPSHOT, backend, copies, twin
from dsguide.scene import default_scene
from dsguide.teleop.device import MasterDevice
from dsguide.teleop.operators import Operator

needs_native = pytest.mark.skipif(backend() != "native", reason="needs the native core")


def frozen_parts(learned, native: bool) -> dict:
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    model = learned.model
    return {
        "VSDS": VSDS(model, mapping, native=native),
        "FlowController": FlowController(model, mapping, native=native),
        "ImpedanceController": ImpedanceController(model, mapping, native=native),
        "FreeMode": FreeMode(2, native=native),
        "EnergyTank": EnergyTank(VSDS(model, mapping, native=native)),
        "ForceDimensionDevice": ForceDimensionDevice(),
    }


def assert_sealed(name: str, part) -> None:
    policy, names = copies(part)
    assert policy == FROZEN and names, name
    for attr in names:
        assert hasattr(part, attr), f"{name}.NATIVE_COPIES names {attr!r}, which it does not have"
        value = getattr(part, attr)
        with pytest.raises(AttributeError, match="is fixed once the"):
            setattr(part, attr, value)
        if isinstance(value, np.ndarray) and value.size:
            assert not value.flags.writeable, f"{name}.{attr} can be changed in place"
            with pytest.raises(ValueError):  # nor made writeable again
                value.flags.writeable = True
    if names:
        with pytest.raises(AttributeError, match="is fixed once the"):
            delattr(part, names[0])
    mapping = getattr(part, "mapping", None)
    if mapping is not None:  # the frame it was built in cannot change under it either
        with pytest.raises(AttributeError, match="cannot change"):
            mapping.beta = 0.5
        with pytest.raises(ValueError):
            mapping.x_m0[0] = 1.0


@pytest.mark.parametrize("native", [True, False])
def test_what_a_frozen_twin_copies_cannot_change_behind_its_back(learned, native):
    if native and backend() != "native":
        pytest.skip("needs the native core")
    for name, part in frozen_parts(learned, native).items():
        assert_sealed(name, part)
        if hasattr(part, "reset"):  # re-anchoring rebuilds the twin and seals again
            part.reset(np.array([0.01, -0.02]))
            assert_sealed(f"{name} after reset", part)
        if isinstance(part, VSDS):
            part.regenerate()
            assert_sealed(f"{name} after regenerate", part)
        if name != "ForceDimensionDevice":
            assert_sealed(f"a deep copy of the {name}", copy.deepcopy(part))
            restored = pickle.loads(pickle.dumps(part))
            assert_sealed(f"an unpickled {name}", restored)
            assert (restored.native_twin() is not None) == (part.native_twin() is not None), name


@needs_native
def test_so_both_backends_tick_the_same_on_the_tunnel_edge(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    a, b = VSDS(learned.model, mapping, native=True), VSDS(learned.model, mapping, native=False)
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = a.attractors[rng.integers(a.n_attractors)] + rng.normal(0, 0.02, 2)
        a.reset(mapping.x_m0)
        b.reset(mapping.x_m0)
        fa, fb = a.tick(0.0, x, np.zeros(2)), b.tick(0.0, x, np.zeros(2))
        np.testing.assert_allclose(fa.force, fb.force, rtol=0, atol=1e-9)
        assert fa.active == fb.active


def test_the_mixin_still_lets_the_state_of_a_tick_change(learned):
    """Only the copies are sealed: the Python tick's own state (a tunnel latch, the last force) still moves."""
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    ctrl = VSDS(learned.model, mapping, native=False)
    ctrl.reset(mapping.x_m0)
    far = ctrl.attractors[0] + [0.3, 0.3]
    assert not ctrl.tick(0.0, far, np.zeros(2)).active and not ctrl.active  # left the tunnel: latched off
    ctrl.reset(mapping.x_m0)
    assert ctrl.active


def test_every_part_with_a_twin_declares_its_copies_and_its_rule():
    found = {}
    for module_name in (
        "dsguide.control.base",
        "dsguide.control.vsds",
        "dsguide.control.baselines",
        "dsguide.control.tank",
        "dsguide.teleop.device",
        "dsguide.teleop.operators",
        "dsguide.scene",
        "dsguide.ds.modulated",
        "dsguide.devices.forcedimension",
    ):
        module = __import__(module_name, fromlist=["_"])
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == module_name and callable(getattr(cls, "native_twin", None)):
                found[cls.__name__] = copies(cls)
    expected = {"VSDS", "FlowController", "ImpedanceController", "FreeMode", "EnergyTank", "Controller", "MasterDevice",
                "Operator", "Scene", "ModulatedDS", "ForceDimensionDevice"}  # fmt: skip
    assert expected <= set(found), expected - set(found)
    snapshots = {k for k, (policy, _) in found.items() if policy == SNAPSHOT}
    assert snapshots >= {"MasterDevice", "Operator", "Scene", "ModulatedDS"} and "VSDS" not in snapshots
    for name, (_, names) in found.items():
        assert names, f"{name} copies nothing?"


def test_a_snapshot_twin_sees_the_state_it_was_built_from(learned):
    if backend() != "native":
        pytest.skip("needs the native core")
    dev = MasterDevice(2)
    dev.reset([0.01, 0.02])
    before = twin(dev)
    dev.reset([-0.03, 0.04])
    after = twin(dev)
    for t, x in ((before, [0.01, 0.02]), (after, [-0.03, 0.04])):
        np.testing.assert_array_equal(np.asarray(t.x), x)
    # a model: a twin built after add() answers as the grown model, one built before as the model it was
    model = copy.deepcopy(learned.model)
    demo = learned.demos[0].positions
    x = demo[len(demo) // 3] + [0.01, -0.01]
    was = model(x)
    old = twin(model)
    model.add(x[None] + [[0.0, 0.002]], [[0.05, 0.05]])
    new = twin(model)
    assert np.abs(model(x) - was).max() > 1e-6, "the added point should change the field here"
    np.testing.assert_allclose(np.asarray(new.velocity(x)), model(x), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(old.velocity(x)), was, rtol=0, atol=1e-9)


def test_twin_is_none_on_a_part_without_one_and_every_method_has_one_name():
    assert twin(object()) is None
    # one name for a twin across the package: no native_core/native_hand/native_collision_check/native_config methods
    for cls in (VSDS, MasterDevice, Operator, dsguide.scene.Scene, ModulatedDS, ForceDimensionDevice):
        for old in ("native_core", "native_hand", "native_collision_check", "native_config", "native_tick"):
            assert not hasattr(cls, old), f"{cls.__name__}.{old}: call it native_twin"
