"""groundstation (`gs`): the operator's CLI; talks to any vehicle over MAVLink and zenoh only."""

import importlib.util
import os
import sys

os.environ.setdefault("MAVLINK20", "1")
# Every link here opens with dialect="common"; without this, importing mavutil first loads
# its default "all" dialect too (~0.25 s of CPU per process start, for nothing).
os.environ.setdefault("MAVLINK_DIALECT", "common")


def _import_lazily(name: str) -> None:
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


# pymavlink.mavutil imports mavexpression (log-filter expressions, which gs never evaluates),
# and through it numpy: 0.37 s of CPU of a ~1 s start-up of every gs command. Loaded lazily,
# it costs nothing unless a condition string is evaluated. gs commands that need numpy
# (trajectories, plots) import it themselves.
_import_lazily("pymavlink.mavexpression")
