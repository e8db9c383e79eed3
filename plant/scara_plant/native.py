"""The compiled kernels: :func:`~scara_plant.kernels.c_source` built into a shared library.

:func:`build_library` compiles the C kernels into ``_native/`` beside this module (``lic
build`` calls it before it copies the package into the plant FMU, so the FMU and the
in-process run load the same library); :func:`default_kernels` loads it with :mod:`ctypes`
when it is there and matches the package's source, else runs the same kernels as Python.
At run time nothing but CPython's standard library is needed: no compiler, no Python
headers (the library does not link to Python, so it serves any CPython 3 on the platform).

The compiler keeps IEEE semantics (:data:`CFLAGS`: no ``-ffast-math``, no contraction into
fused multiply-adds, no built-in replacements of ``cos``/``sin``/``tanh``), so the library
does the operations of the Python kernels in their order and calls the same ``libm``: both
backends give bit-identical results where CPython's ``math`` uses the system ``libm``
(``tests/test_plant_kernels.py`` checks it).
"""
from __future__ import annotations

import array
from functools import lru_cache
import hashlib
import os
from pathlib import Path
import shutil
import sys

try:
    import ctypes
except ImportError:  # a CPython built without libffi: the Python kernels run
    ctypes = None

from . import kernels
from .integrators import METHODS

LIBRARY_DIR = Path(__file__).resolve().parent / "_native"
"""Where :func:`build_library` puts the library and :func:`default_kernels` looks for it."""
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math",
          "-fno-builtin-cos", "-fno-builtin-sin", "-fno-builtin-tanh", "-Wall",
          "-Wno-unused-but-set-variable")
"""Compiler flags: IEEE double arithmetic exactly as written (see the module's text)."""
BACKEND_SETTING = "SCARA_PLANT_KERNELS"
"""Environment variable: ``python`` runs the Python kernels even where the library is."""


class NativeBuildError(RuntimeError):
    """The C kernels could not be compiled (the compiler's output is in the message)."""


class Kernels:
    """The plant's kernels of one backend (see :mod:`scara_plant.kernels`).

    Attributes
    ----------
    backend : str
        ``"native"`` (the compiled library) or ``"python"``.
    path : Path or None
        The library (native backend).
    acc : callable
        ``acc(arg)``, ``arg`` from :meth:`buffer`.
    steps : dict
        ``{method name: step(arg)}``.
    acc_address : int or None
        The address of the compiled ``acc`` (``int acc(double *buf)``; native backend), for
        callers in C (the FMU's FMI layer computes ``Ẍ`` with it).
    """

    def __init__(self, backend, acc, steps, path=None):
        self.backend, self.acc, self.steps, self.path = backend, acc, steps, path
        self.acc_address = (ctypes.cast(acc, ctypes.c_void_p).value
                            if backend == "native" else None)

    def buffer(self, size: int = kernels.BUFFER_SIZE):
        """A zeroed buffer of ``size`` doubles for the kernels, and the argument passing it.

        Returns
        -------
        (array.array, argument)
            The buffer (``"d"`` items, read and written in place) and what the kernels take:
            the array itself (Python) or a ctypes array over its memory (native).
        """
        buf = array.array("d", bytes(8 * size))
        return buf, self.argument(buf)

    def argument(self, buf):
        """What the kernels take for the buffer ``buf`` (an ``array.array("d")``): the array
        itself (Python) or a ctypes array over its memory (native; ``buf`` cannot be resized
        while it lives)."""
        if self.backend == "python":
            return buf
        return (ctypes.c_double * len(buf)).from_buffer(buf)

    def __repr__(self):
        return f"Kernels({self.backend!r}{'' if self.path is None else f', {str(self.path)!r}'})"


def python_kernels(methods=None) -> Kernels:
    """The kernels run by CPython (:func:`scara_plant.kernels.python_kernels`) for
    ``methods`` (default all of :data:`~scara_plant.integrators.METHODS`)."""
    return _python_kernels(_methods(methods))


@lru_cache(maxsize=8)
def _python_kernels(methods: tuple) -> Kernels:
    fns = kernels.python_kernels(methods)
    return Kernels("python", fns["acc"],
                   {name[len("step_"):]: f for name, f in fns.items() if name.startswith("step_")})


@lru_cache(maxsize=None)
def _digest(methods: tuple) -> str:
    """The kernels' :func:`~scara_plant.kernels.source_digest` with the compiler flags."""
    return hashlib.sha256((kernels.source_digest(methods) + repr(CFLAGS)).encode()).hexdigest()


def _platform() -> str:
    machine = os.uname().machine if hasattr(os, "uname") else os.environ.get("PROCESSOR_ARCHITECTURE", "")
    return f"{sys.platform}_{machine}".replace("-", "_").replace(".", "_")


def library_name(methods=None) -> str:
    """File name of the library for the current sources (with ``methods``, default all of
    :data:`~scara_plant.integrators.METHODS`), flags and platform."""
    return f"libscara_kernels-{_digest(_methods(methods))[:16]}-{_platform()}.so"


def _methods(methods) -> tuple:
    return tuple(METHODS.values() if methods is None else methods)


def find_compiler() -> str | None:
    """``$CC``, then ``cc``, then ``gcc`` on PATH; ``None`` when there is none."""
    for name in (os.environ.get("CC", ""), "cc", "gcc"):
        path = shutil.which(name.split(" ")[0]) if name else None
        if path:
            return path
    return None


def build_library(directory: str | os.PathLike | None = None, compiler: str | None = None,
                  methods=None) -> Path | None:
    """Compile the C kernels into ``directory`` (default :data:`LIBRARY_DIR`).

    Nothing is compiled when the library for the current sources is there already; other
    versions for this platform in ``directory`` are removed. Writing is atomic (concurrent
    builds are safe).

    Parameters
    ----------
    directory : path-like, optional
        Where the library goes (a package folder's ``_native``).
    compiler : str, optional
        The C compiler; default :func:`find_compiler`.
    methods : sequence of Tableau, optional
        The integrators to compile (default: all of :data:`~scara_plant.integrators.METHODS`).

    Returns
    -------
    Path or None
        The library, or ``None`` when no compiler was found (the Python kernels then run).

    Raises
    ------
    NativeBuildError
        The compiler failed.
    """
    import subprocess
    import tempfile
    directory = Path(LIBRARY_DIR if directory is None else directory)
    compiler = compiler or find_compiler()
    if compiler is None:
        return None
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / library_name(methods)
    if not target.exists():
        with tempfile.TemporaryDirectory(prefix="scara-kernels-") as tmp:
            source = Path(tmp) / "scara_kernels.c"
            source.write_text(kernels.c_source(methods, _digest(_methods(methods))))
            out = Path(tmp) / target.name
            cmd = [compiler, *CFLAGS, "-o", str(out), str(source), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise NativeBuildError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
            partial = directory / f".{target.name}.{os.getpid()}.partial"
            shutil.copyfile(out, partial)
            os.replace(partial, target)
    for old in directory.glob(f"libscara_kernels-*-{_platform()}.so"):
        if old != target:
            old.unlink(missing_ok=True)
    return target


def load_library(directory: str | os.PathLike | None = None, methods=None) -> Kernels | None:
    """The compiled kernels from ``directory`` (default :data:`LIBRARY_DIR`), built with
    ``methods`` (default all of :data:`~scara_plant.integrators.METHODS`).

    Returns
    -------
    Kernels or None
        ``None`` when there is no library for the current sources and platform there, or
        it does not load (another platform), or it reports another source digest.
    """
    methods = _methods(methods)
    path = Path(LIBRARY_DIR if directory is None else directory) / library_name(methods)
    if ctypes is None or not path.is_file():
        return None
    try:
        lib = ctypes.CDLL(str(path))
    except OSError:
        return None
    digest = lib.scara_kernels_digest
    digest.restype, digest.argtypes = ctypes.c_char_p, ()
    if digest().decode() != _digest(methods):
        return None
    # int f(double *buf): called with the ctypes array of Kernels.buffer only, so without
    # argtypes (ctypes passes an array as its pointer; that is its cheapest call)
    acc = lib.scara_acc
    acc.restype = ctypes.c_int
    steps = {}
    for t in methods:
        f = getattr(lib, f"scara_step_{t.name}")
        f.restype = ctypes.c_int
        steps[t.name] = f
    return Kernels("native", acc, steps, path)


_DEFAULT: dict = {}


def default_kernels() -> Kernels:
    """The library in :data:`LIBRARY_DIR` if it loads, else :func:`python_kernels`.

    ``SCARA_PLANT_KERNELS=python`` in the environment chooses the Python kernels.
    """
    choice = os.environ.get(BACKEND_SETTING, "")
    if choice not in _DEFAULT:
        found = None if choice == "python" else load_library()
        _DEFAULT[choice] = found or python_kernels()
    return _DEFAULT[choice]
