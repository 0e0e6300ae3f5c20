"""Shared test helpers: the object-graph walk behind the sealed-ports tests."""

from __future__ import annotations

import gc
import sys
import types
import weakref

import numpy as np
import pytest


def reachable(root: object) -> list[object]:
    """Every object reachable from ``root``, the way a curious agent could walk.

    Follows what ``gc.get_referents`` reports (attributes, ``__slots__``, containers,
    closure cells, bound methods' ``__self__``, suspended generators' frames and their
    locals, hence SimPy environments, their ``_queue`` and every event's ``callbacks``),
    plus what it does not: array bases, object arrays' items, weak references. Stops only
    at modules and module globals (code, not state handed to an object; the import
    tests cover them). Classes are followed (a class attribute could carry state).
    """
    skip = {id(vars(m)) for m in list(sys.modules.values()) if isinstance(m, types.ModuleType)}
    seen: dict[int, object] = {}
    stack = [root]
    while stack:
        obj = stack.pop()
        key = id(obj)
        if key in seen or key in skip or isinstance(obj, types.ModuleType):
            continue
        seen[key] = obj
        if isinstance(obj, np.ndarray):
            if obj.base is not None:
                stack.append(obj.base)
            if obj.dtype == object:
                stack.extend(obj.ravel().tolist())
        elif isinstance(obj, weakref.ref):
            target = obj()
            if target is not None:
                stack.append(target)
        stack.extend(gc.get_referents(obj))
    return list(seen.values())


@pytest.fixture
def walk():
    """The :func:`reachable` walk."""
    return reachable
