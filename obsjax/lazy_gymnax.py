"""Import gymnax's environment base class and spaces without loading its environment collection.

obsjax needs two modules of gymnax: ``gymnax.environments.environment`` (the ``Environment`` base
class and ``EnvState``/``EnvParams``) and ``gymnax.environments.spaces``. Importing either the
ordinary way first runs ``gymnax/__init__`` and ``gymnax/environments/__init__``, which import every
environment gymnax ships, and with them seaborn, scipy, pandas and matplotlib's pyplot (through its
Pong and Catch). Measured on this project's 2-core machine: 1.3-1.6 s of the 3.7 s that
``import obsjax.train`` took, and it started JAX's backend at import.

``install()`` puts the two packages into ``sys.modules`` as they are, with their ``__init__`` not
yet run, so the two modules import on their own. The classes are gymnax's own (``isinstance``
against ``gymnax.environments.spaces.Box`` still holds for a gymnax environment's spaces).

- A submodule asked for by name (``from gymnax.environments import spaces``: the import system
  asks the package for the name before it imports the submodule) is imported on its own.
- The first time anything asks either package for another name it does not yet hold
  (``gymnax.make``, ``gymnax.EnvState``), the package's ``__init__`` runs in place, so the rest of
  gymnax works as it would have.
- If gymnax is already imported, or is not an ordinary package on disk, ``install()`` does
  nothing and the ordinary import happens.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
import threading
import types
from typing import Any

PACKAGES = ("gymnax", "gymnax.environments")  # the two packages whose __init__ is put off
_lock = threading.RLock()


def _deferred(module: types.ModuleType, spec: importlib.machinery.ModuleSpec) -> Any:
    """The module-level ``__getattr__`` that runs ``module``'s own ``__init__`` on first need."""
    state = {"loading": False}

    def __getattr__(name: str) -> Any:
        full = f"{module.__name__}.{name}"
        if not name.startswith("__") and importlib.machinery.PathFinder.find_spec(full, list(module.__path__)):
            # a submodule, as ``from gymnax.environments import spaces`` asks before importing it
            return importlib.import_module(full)
        with _lock:
            if state["loading"] or name.startswith("__"):  # dunders: import machinery and pickling probe
                raise AttributeError(f"module {module.__name__!r} has no attribute {name!r}")
            state["loading"] = True
            del module.__dict__["__getattr__"]
            assert spec.loader is not None
            spec.loader.exec_module(module)  # the package's own __init__, into the same module object
        return getattr(module, name)

    return __getattr__


def install() -> bool:
    """Make ``gymnax``'s two packages importable without their ``__init__``; True if it did."""
    with _lock:
        if any(name in sys.modules for name in PACKAGES):
            return False
        parent_spec = importlib.util.find_spec(PACKAGES[0])
        if parent_spec is None or parent_spec.submodule_search_locations is None or parent_spec.loader is None:
            return False
        child_spec = importlib.machinery.PathFinder.find_spec(PACKAGES[1], list(parent_spec.submodule_search_locations))
        if child_spec is None or child_spec.submodule_search_locations is None or child_spec.loader is None:
            return False
        parent = importlib.util.module_from_spec(parent_spec)
        child = importlib.util.module_from_spec(child_spec)
        parent.__dict__["__getattr__"] = _deferred(parent, parent_spec)
        child.__dict__["__getattr__"] = _deferred(child, child_spec)
        sys.modules[PACKAGES[0]] = parent
        sys.modules[PACKAGES[1]] = child
        parent.__dict__["environments"] = child
        return True
