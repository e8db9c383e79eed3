"""Import a heavy module on first use (``importlib.util.LazyLoader``).

``lic`` registers every sub-command at start-up, so a module-level import of a large
package by one command (python-control for ``lic analyze`` takes about a second) would be
paid by every command. ``control = lazy_import("control")`` binds the module at once and
runs it when an attribute is first used.
"""
from __future__ import annotations

import importlib.util
import sys


def lazy_import(name: str):
    """The module ``name``, executed on the first attribute access (already imported: as is)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None:
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
