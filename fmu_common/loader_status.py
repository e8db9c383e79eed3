"""Telling the FMU's loader (``fmu_loader``) that initialisation failed.

pythonfmu 0.7 cannot return fmi2Error from ``fmi2ExitInitializationMode``: an exception
becomes fmi2Fatal and later crashes the host. The slaves therefore validate without raising
and, when initialisation fails, call the loader's ``lic_loader_initialization_failed`` with
their instance name; the loader's ``fmi2ExitInitializationMode`` then returns fmi2Error.
An FMU without the loader (pythonfmu's own binary) has no such function: nothing happens.
"""
from __future__ import annotations

import ctypes
import os
import sys
from urllib.parse import unquote, urlparse

_PLATFORM = {"linux": ("linux64", ".so"), "darwin": ("darwin64", ".dylib"),
             "win32": ("win64", ".dll")}


def loader_library(resources: str, model_identifier: str) -> str | None:
    """Path of the FMU's platform binary, from its ``resources`` folder (path or URI)."""
    if not resources:
        return None
    if resources.startswith("file:"):
        resources = unquote(urlparse(resources).path)
    folder, ext = _PLATFORM.get(sys.platform, ("linux64", ".so"))
    return os.path.join(os.path.dirname(os.path.normpath(resources)), "binaries", folder,
                        model_identifier + ext)


def initialization_failed(slave) -> bool:
    """Flag ``slave``'s failed initialisation to the loader; ``True`` if a loader took it."""
    path = loader_library(getattr(slave, "resources", None) or "", slave.modelName)
    if path is None or not os.path.exists(path):
        return False
    try:
        flag = ctypes.CDLL(path).lic_loader_initialization_failed
    except (OSError, AttributeError):
        return False
    flag.argtypes = [ctypes.c_char_p]
    flag.restype = None
    flag(str(slave.instance_name).encode("utf-8"))
    return True
