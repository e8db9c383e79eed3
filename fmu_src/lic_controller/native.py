"""The controller's per-sample kernel compiled into a shared library, or run as Python.

:func:`build_library` compiles :func:`lic_controller.step_kernel.c_source` into ``_native/``
beside this module (``lic build`` calls it before it copies the package into the controller
FMU, so the FMU and the in-process run load the same library); :func:`default_kernel` loads
it with :mod:`ctypes` when it is there and was built from the package's sources, else runs
the same kernel as Python. At run time nothing but CPython's standard library is needed (no
compiler, no Python headers: the library does not link to Python).

The flags (:data:`CFLAGS`) keep IEEE semantics: no ``-ffast-math``, no contraction into fused
multiply-adds, so the library does the operations of the Python source in its order and the
two give identical results (``tests/test_controller_kernel.py``).
"""
from __future__ import annotations

from functools import lru_cache
import hashlib
import os
from pathlib import Path
import shutil
import sys

try:
    import ctypes
except ImportError:  # a CPython built without libffi: the Python kernel runs
    ctypes = None

from . import step_kernel

LIBRARY_DIR = Path(__file__).resolve().parent / "_native"
"""Where :func:`build_library` puts the library and :func:`default_kernel` looks for it."""
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-Wall",
          "-Wno-unused-but-set-variable")
"""Compiler flags: IEEE double arithmetic exactly as written."""
BACKEND_SETTING = "LIC_CONTROLLER_KERNELS"
"""Environment variable: ``python`` runs the Python kernel even where the library is."""


class NativeBuildError(RuntimeError):
    """The C kernel could not be compiled (the compiler's output is in the message)."""


class Kernel:
    """The per-sample kernel of one backend.

    Attributes
    ----------
    backend : str
        ``"native"`` (the compiled library) or ``"python"``.
    path : Path or None
        The library (native backend).
    function : callable
        ``function(arrays)``: the kernel on ``arrays`` made by :meth:`arrays`.
    """

    def __init__(self, backend: str, function, path=None, library=None):
        self.backend, self.function, self.path = backend, function, path
        self._library = library  # kept: the library stays loaded while the kernel lives

    def arrays(self, buf, xd, xdd, mk, zrec):
        """What :attr:`function` takes for the five arrays of the kernel.

        ``buf`` is an ``array.array("d")``; the others are C-contiguous float64 numpy arrays
        or, for the reference taken from ``buf``'s inputs, a ``memoryview`` slice of ``buf``.
        The caller keeps them alive (and ``buf`` unresized) while the result is used.
        """
        views = (buf, xd, xdd, mk, zrec)
        if self.backend == "python":
            return tuple(v if isinstance(v, memoryview) or v is buf else _flat(v) for v in views)
        return (ctypes.c_void_p * 5)(*(_address(v) for v in views))

    def __repr__(self):
        return f"Kernel({self.backend!r}{'' if self.path is None else f', {str(self.path)!r}'})"


def _flat(a) -> memoryview:
    """A flat ``"d"`` view of a C-contiguous float64 array."""
    view = memoryview(a)
    if view.format != "d" or not view.c_contiguous:
        raise ValueError("the kernel's arrays must be C-contiguous float64")
    return view.cast("B").cast("d")


def _address(v) -> int:
    if isinstance(v, memoryview):   # a slice of buf: its first byte
        return ctypes.addressof(ctypes.c_double.from_buffer(v))
    if hasattr(v, "buffer_info"):  # array.array
        return v.buffer_info()[0]
    if v.dtype != "float64" or not v.flags["C_CONTIGUOUS"]:
        raise ValueError("the kernel's arrays must be C-contiguous float64")
    return v.ctypes.data


@lru_cache(maxsize=1)
def python_kernel() -> Kernel:
    """The kernel run by CPython (:func:`lic_controller.step_kernel.python_step`)."""
    step = step_kernel.python_step()

    def function(arrays):
        return step(*arrays)
    return Kernel("python", function)


@lru_cache(maxsize=None)
def _digest() -> str:
    """sha256 of the kernel's source, the translator, this module's flags."""
    digest = hashlib.sha256(step_kernel.python_source().encode())
    digest.update((Path(__file__).resolve().parent / "ctranslate.py").read_bytes())
    digest.update(Path(step_kernel.__file__).read_bytes())
    digest.update(repr(CFLAGS).encode())
    return digest.hexdigest()


def _platform() -> str:
    machine = os.uname().machine if hasattr(os, "uname") else os.environ.get("PROCESSOR_ARCHITECTURE", "")
    return f"{sys.platform}_{machine}".replace("-", "_").replace(".", "_")


def library_name() -> str:
    """File name of the library for the current sources, flags and platform."""
    return f"liblic_controller-{_digest()[:16]}-{_platform()}.so"


def find_compiler() -> str | None:
    """``$CC``, then ``cc``, then ``gcc`` on PATH; ``None`` when there is none."""
    for name in (os.environ.get("CC", ""), "cc", "gcc"):
        path = shutil.which(name.split(" ")[0]) if name else None
        if path:
            return path
    return None


def build_library(directory: str | os.PathLike | None = None, compiler: str | None = None) -> Path | None:
    """Compile the C kernel into ``directory`` (default :data:`LIBRARY_DIR`).

    Nothing is compiled when the library for the current sources is there; other versions
    for this platform in ``directory`` are removed. Writing is atomic.

    Returns
    -------
    Path or None
        The library, or ``None`` when no compiler was found (the Python kernel then runs).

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
    target = directory / library_name()
    if not target.exists():
        with tempfile.TemporaryDirectory(prefix="lic-controller-kernel-") as tmp:
            source = Path(tmp) / "lic_controller_kernel.c"
            source.write_text(step_kernel.c_source(_digest()))
            out = Path(tmp) / target.name
            cmd = [compiler, *CFLAGS, "-o", str(out), str(source), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise NativeBuildError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
            partial = directory / f".{target.name}.{os.getpid()}.partial"
            shutil.copyfile(out, partial)
            os.replace(partial, target)
    for old in directory.glob(f"liblic_controller-*-{_platform()}.so"):
        if old != target:
            old.unlink(missing_ok=True)
    return target


def load_library(directory: str | os.PathLike | None = None) -> Kernel | None:
    """The compiled kernel from ``directory`` (default :data:`LIBRARY_DIR`), or ``None`` when
    there is no library for the current sources and platform there, it does not load, or it
    reports another source digest."""
    path = Path(LIBRARY_DIR if directory is None else directory) / library_name()
    if ctypes is None or not path.is_file():
        return None
    try:
        lib = ctypes.CDLL(str(path))
    except OSError:
        return None
    digest = lib.lic_controller_kernel_digest
    digest.restype, digest.argtypes = ctypes.c_char_p, ()
    if digest().decode() != _digest():
        return None
    # int f(void **p): called with the ctypes array of Kernel.arrays only, so without
    # argtypes (ctypes passes an array as its pointer; that is its cheapest call)
    step = lib.lic_controller_step
    step.restype = ctypes.c_int
    return Kernel("native", step, path, lib)


_DEFAULT: dict = {}


def default_kernel() -> Kernel:
    """The library in :data:`LIBRARY_DIR` if it loads, else :func:`python_kernel`
    (``LIC_CONTROLLER_KERNELS=python`` chooses the Python kernel)."""
    choice = os.environ.get(BACKEND_SETTING, "")
    if choice not in _DEFAULT:
        found = None if choice == "python" else load_library()
        _DEFAULT[choice] = found or python_kernel()
    return _DEFAULT[choice]
