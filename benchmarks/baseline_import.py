"""Import a package from another checkout (e.g. main's code, the baseline of a benchmark) next
to this checkout's, in the same process.

``load(root, "controllers.safety")`` imports the module from ``root`` with every module of its
top-level package (``controllers``) taken from ``root`` too, then restores this checkout's
modules in ``sys.modules``: both versions then live side by side (each bound to its own
imports). Only the modules imported while loading come from ``root``; a function that imports
lazily at call time would get this checkout's module, so use it for modules that import at the
top.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType


def load(root: str | Path, name: str) -> ModuleType:
    """The module ``name`` as ``root``'s checkout has it."""
    top = name.split(".")[0]
    mine = {k: v for k, v in sys.modules.items() if k == top or k.startswith(top + ".")}
    for k in mine:
        del sys.modules[k]
    path = str(Path(root).resolve())
    sys.path.insert(0, path)
    try:
        mod = importlib.import_module(name)
        where = Path(mod.__file__ or "").resolve()
        if not where.is_relative_to(path):
            raise ImportError(f"{name} was imported from {where}, not from {path}")
    finally:
        sys.path.remove(path)
        for k in [k for k in sys.modules if k == top or k.startswith(top + ".")]:
            del sys.modules[k]
        sys.modules.update(mine)
    return mod
