"""The FMUs' platform binary for non-Python FMI hosts: a Python-finding loader.

A pythonfmu FMU's ``binaries/linux64/<modelIdentifier>.so`` leaves Python's C API symbols
unresolved, so only a Python process can load it. :func:`embed_loader` rewrites a built FMU:

- ``binaries/linux64/<modelIdentifier>.so`` becomes the loader compiled here from
  ``fmi2_python_loader.c`` with the machine's C compiler (:func:`compile_loader`);
- pythonfmu's original library moves beside it as ``binaries/linux64/pythonfmu-export.so``;
- ``resources/python-build.cfg`` records the interpreter the FMU was built with
  (:func:`build_config`) and the modules it must be able to import;
- ``resources/requirements.txt`` lists the FMU's third-party Python requirements, for
  ``pythonfmu deploy`` or ``pip install -r``.

Where the loader looks for Python, in order, is documented in the README ("Using the FMUs in non-Python tools") and in the
C source. :func:`set_python` writes ``resources/python-library.txt`` into an FMU, the
per-FMU way of pointing it at a virtualenv.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.metadata
import os
from pathlib import Path
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import zipfile

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "fmi2_python_loader.c"
"""C source of the loader."""
HEADERS = (HERE / "fmi2_loader_types.h",)
PYTHONFMU_LIBRARY = "pythonfmu-export.so"
"""Name of pythonfmu's original library inside ``binaries/linux64/``."""
BUILD_FILE = "python-build.cfg"
USER_FILE = "python-library.txt"
ENV_SETTING = "LIC_FMU_PYTHON_LIBRARY"
PLATFORM = "linux64"
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wno-format-truncation",
          "-fvisibility=hidden", "-Wl,-Bsymbolic")
LIBS = ("-ldl", "-lpthread")


class LoaderBuildError(RuntimeError):
    """The loader could not be compiled or embedded."""


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC``, sysconfig's ``CC``, then ``cc`` / ``gcc`` on PATH.

    Returns
    -------
    str or None
        Path of the compiler executable, ``None`` when the machine has none.
    """
    names = [os.environ.get("CC", ""), (sysconfig.get_config_var("CC") or "").split(" ")[0], "cc", "gcc"]
    for name in names:
        if name:
            path = shutil.which(name)
            if path:
                return path
    return None


def source_digest() -> str:
    """sha256 of the loader's C source and header (changes trigger a rebuild of the FMUs)."""
    digest = hashlib.sha256()
    for f in (SOURCE, *HEADERS):
        digest.update(f.name.encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()


def compile_loader(out: str | os.PathLike, compiler: str | None = None) -> Path:
    """Compile the loader into the shared library ``out``.

    Parameters
    ----------
    out : path-like
        The ``.so`` to write.
    compiler : str, optional
        C compiler; default :func:`find_compiler`.

    Raises
    ------
    LoaderBuildError
        No compiler, or the compiler failed (its output is in the message).
    """
    compiler = compiler or find_compiler()
    if compiler is None:
        raise LoaderBuildError("no C compiler found (set CC, or install gcc)")
    out = Path(out)
    cmd = [compiler, *CFLAGS, "-I", str(HERE), "-o", str(out), str(SOURCE), *LIBS]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise LoaderBuildError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
    return out


def python_library() -> str:
    """Path of the running interpreter's shared library, ``""`` when it has none.

    Uses sysconfig's ``LIBDIR`` with ``INSTSONAME`` (``libpython3.X.so.1.0``), then
    ``LDLIBRARY``; a statically linked interpreter (no such file) gives ``""``.
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and ".so" in name:
            path = Path(libdir) / name
            if path.is_file():
                return str(path)
    return ""


def site_directories() -> list[str]:
    """site-packages of the build environment (a virtualenv's own, then user/base ones)."""
    dirs = []
    for d in [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]:
        if d not in dirs and Path(d).is_dir():
            dirs.append(d)
    return dirs


def build_config(requires: tuple[str, ...] = ("numpy",)) -> dict:
    """What ``resources/python-build.cfg`` records about the build interpreter.

    Parameters
    ----------
    requires : tuple of str
        Top-level modules the FMU imports that are not bundled in it; the loader imports
        them before handing over and reports the missing ones.

    Returns
    -------
    dict
        ``executable`` (``sys.executable``), ``library`` (:func:`python_library`), ``home``
        (``sys.base_prefix``, the PYTHONHOME the loader sets), ``version`` (``"3.X"``),
        ``site`` (list, :func:`site_directories`), ``require`` (list).
    """
    return {"executable": sys.executable,
            "library": python_library(),
            "home": sys.base_prefix,
            "version": f"{sys.version_info.major}.{sys.version_info.minor}",
            "site": site_directories(),
            "require": list(requires)}


def format_config(config: dict) -> str:
    """``key=value`` lines of :func:`build_config` (lists give one line per item)."""
    lines = ["# Python the FMU was built with; read by the FMU's loader (README: Using the FMUs in non-Python tools).",
             "# To use another Python, set LIC_FMU_PYTHON_LIBRARY or add resources/python-library.txt."]
    for key, value in config.items():
        for item in (value if isinstance(value, (list, tuple)) else [value]):
            lines.append(f"{key}={item}")
    return "\n".join(lines) + "\n"


def third_party_imports(sources: dict[str, bytes]) -> list[str]:
    """Top-level modules imported by the FMU's Python files that it does not bundle.

    Parameters
    ----------
    sources : dict
        ``{"resources/...py": source bytes}`` of the FMU.

    Returns
    -------
    list of str
        Sorted names that are neither standard library nor a module/package in the
        FMU's resources (e.g. ``["numpy"]`` for the controller, ``[]`` for the plant).
    """
    bundled = set()
    for name in sources:
        parts = Path(name).parts[1:]  # drop "resources"
        if parts:
            bundled.add(Path(parts[0]).stem)
    found = set()
    for src in sources.values():
        try:
            tree = ast.parse(src)
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return sorted(m for m in found - bundled if m not in sys.stdlib_module_names)


def requirements_text(modules: list[str]) -> str:
    """``requirements.txt`` for ``modules`` (distribution names, build versions as comments)."""
    dists = importlib.metadata.packages_distributions()
    lines = ["# Python packages this FMU imports that are not inside it.",
             "# Install into the Python the FMU uses:  <python> -m pip install -r requirements.txt",
             "# or:  pythonfmu deploy -f <the .fmu>   (run with that Python's pythonfmu)"]
    for module in modules:
        for dist in dists.get(module, [module]):
            try:
                version = importlib.metadata.version(dist)
                lines.append(f"# built with {dist} {version}")
            except importlib.metadata.PackageNotFoundError:
                pass
            lines.append(dist)
    return "\n".join(lines) + "\n"


def _model_identifier(names: list[str]) -> str:
    libs = [n for n in names if n.startswith(f"binaries/{PLATFORM}/") and n.endswith(".so")
            and not n.endswith(PYTHONFMU_LIBRARY)]
    if len(libs) != 1:
        raise LoaderBuildError(f"expected one binaries/{PLATFORM}/<modelIdentifier>.so, found {libs}")
    return Path(libs[0]).stem


def _rewrite(fmu: Path, replace: dict[str, bytes]) -> None:
    """Rewrite the zip ``fmu`` with the entries of ``replace`` replaced or added (atomic)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{fmu.name}.", suffix=".partial", dir=fmu.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename not in replace:
                    dst.writestr(info, src.read(info.filename))
            for name, data in replace.items():
                dst.writestr(name, data)
        os.replace(tmp, fmu)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def is_embedded(fmu: str | os.PathLike) -> bool:
    """Does ``fmu`` already carry the loader (``binaries/linux64/pythonfmu-export.so``)?"""
    with zipfile.ZipFile(fmu) as z:
        return f"binaries/{PLATFORM}/{PYTHONFMU_LIBRARY}" in z.namelist()


def embed_loader(fmu: str | os.PathLike, compiler: str | None = None, loader: str | os.PathLike | None = None,
                 requires: tuple[str, ...] | None = None) -> Path:
    """Make a pythonfmu FMU loadable by non-Python FMI hosts (rewrites ``fmu`` in place).

    Parameters
    ----------
    fmu : path-like
        A ``.fmu`` built by ``pythonfmu`` (``FmuBuilder.build_FMU``).
    compiler : str, optional
        C compiler; default :func:`find_compiler`.
    loader : path-like, optional
        An already compiled loader (:func:`compile_loader`) to use instead of compiling.
    requires : tuple of str, optional
        Modules the loader must import before handing over; default: the FMU's
        third-party imports (:func:`third_party_imports`).

    Returns
    -------
    pathlib.Path
        ``fmu``.

    Raises
    ------
    LoaderBuildError
        No compiler / compile error, or the FMU is not a pythonfmu FMU.
    """
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
        ident = _model_identifier(names)
        original_name = f"binaries/{PLATFORM}/{PYTHONFMU_LIBRARY}"
        original = z.read(original_name if original_name in names else f"binaries/{PLATFORM}/{ident}.so")
        sources = {n: z.read(n) for n in names if n.startswith("resources/") and n.endswith(".py")}
    modules = list(requires) if requires is not None else third_party_imports(sources)
    with tempfile.TemporaryDirectory(prefix="lic-loader-") as tmp:
        so = Path(loader) if loader else compile_loader(Path(tmp) / "loader.so", compiler)
        replace = {f"binaries/{PLATFORM}/{ident}.so": so.read_bytes(),
                   original_name: original,
                   f"resources/{BUILD_FILE}": format_config(build_config(tuple(modules))).encode(),
                   "resources/requirements.txt": requirements_text(modules).encode()}
        _rewrite(fmu, replace)
    return fmu


def set_python(fmu: str | os.PathLike, python: str | os.PathLike | None) -> Path:
    """Point an FMU at a Python: write (or, with ``None``, remove) ``resources/python-library.txt``.

    Parameters
    ----------
    fmu : path-like
        An FMU with the loader (:func:`embed_loader`).
    python : path-like or None
        A ``libpython3.X.so`` file, a Python prefix or a virtualenv directory (absolute, or
        relative to the FMU's ``resources`` folder once unpacked).
    """
    fmu = Path(fmu)
    name = f"resources/{USER_FILE}"
    if python is None:
        fd, tmp = tempfile.mkstemp(dir=fmu.parent, suffix=".partial")
        os.close(fd)
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename != name:
                    dst.writestr(info, src.read(info.filename))
        os.replace(tmp, fmu)
        return fmu
    _rewrite(fmu, {name: (f"# Python for this FMU's loader (README: Using the FMUs in non-Python tools)\n{python}\n").encode()})
    return fmu
