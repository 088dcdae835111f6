"""The one kind of module-level state the study layer keeps: a bounded per-process cache of built objects.

A worker process runs many blocks of trials of one study; the controller of a condition depends only
on the model, the scene and the start, so it is built once per process (the open-loop reference alone
takes ~0.3 s) and reused — ``run_trial`` resets it. What is cached never changes an outcome: a value
rebuilt after a clear equals the cached one (``tests/test_architecture.py`` and the study tests hold
the results equal with and without it).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable

__all__ = ["ProcessCache"]


class ProcessCache:
    """At most ``maximum`` values by key; full, it is cleared (a study uses a handful at a time)."""

    def __init__(self, maximum: int):
        self.maximum = int(maximum)
        self._items: dict = {}

    def get(self, key: Hashable, build: Callable[[], object]):
        """The value of ``key``, built by ``build()`` the first time."""
        value = self._items.get(key)
        if value is None:
            if len(self._items) >= self.maximum:
                self._items.clear()
            value = self._items[key] = build()
        return value

    def put(self, key: Hashable, value) -> None:
        """Hold ``value`` under ``key`` (a value shared with this process's tasks)."""
        if key not in self._items and len(self._items) >= self.maximum:
            self._items.clear()
        self._items[key] = value

    def discard(self, key: Hashable) -> None:
        self._items.pop(key, None)

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
