"""Modules bound now and loaded on first use (importlib.util.LazyLoader).

pymavlink.mavutil imports modules at its top that these programs never use (log-expression
evaluation, and numpy through it; the MAVLink 1 "all" dialect). Each process that imports
mavutil pays for them at start-up, and the CLI starts once per command.
"""

from __future__ import annotations

import importlib.util
import sys


def import_lazily(name: str) -> None:
    """Bind `name` in sys.modules to a module that loads on first attribute access
    (importlib.util.LazyLoader): an import of it costs nothing until it is used."""
    if name in sys.modules:
        return
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        return
    spec.loader = importlib.util.LazyLoader(spec.loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    # `from package import name` then finds it as the package's attribute; through
    # sys.modules alone, Python 3.11's import reads its __spec__, which loads it at once.
    parent, _, child = name.rpartition(".")
    if parent:
        setattr(sys.modules[parent], child, module)
