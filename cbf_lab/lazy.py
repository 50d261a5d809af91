"""Modules imported on first use, so that ``import cbf_lab`` stays quick.

:func:`lazy_import` is the recipe of the Python documentation (``importlib.util.LazyLoader``):
the returned module object stands in for the real one and runs the module's code the first
time one of its attributes is read. shapely (about a tenth of a second) is only needed for
plotting outlines, the exact clearance of touching or overlapping shapes and a few input
checks, so the geometry modules take it this way.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType


def lazy_import(name: str) -> ModuleType:
    """The module ``name``, loaded when first used (the already imported module if it is loaded).

    Parameters
    ----------
    name : str
        Absolute module name, e.g. ``"shapely"``.

    Returns
    -------
    types.ModuleType

    Raises
    ------
    ModuleNotFoundError
        If the module is not installed (checked now, not at first use).
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
