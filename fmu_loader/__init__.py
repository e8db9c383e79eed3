"""The FMUs' platform binary: a native FMI 2 layer over CPython (no pythonfmu C++ library).

A pythonfmu FMU's ``binaries/linux64/<modelIdentifier>.so`` is pythonfmu's C++ export
library: it leaves Python's C API symbols unresolved (only a Python process can load it),
finalizes Python from a static destructor at process exit (reads of freed memory), cannot
be unloaded (C++ ``STB_GNU_UNIQUE`` symbols), does not percent-decode the resource URI, and
turns a Python exception into fmi2Fatal after releasing the slave twice. :func:`embed_loader`
rewrites a built FMU:

- ``binaries/linux64/<modelIdentifier>.so`` becomes this package's C library, compiled with
  the machine's C compiler (:func:`compile_loader`) from ``python_runtime.c`` (finds or
  takes a Python, see docs/hosts.md), ``fmi2_functions.c`` (the FMI 2 functions, calling
  the slave's pythonfmu methods through the CPython API) and ``bridge.py`` (its Python
  helper, compiled into the library); pythonfmu's library is not in the FMU;
- ``resources/python-build.cfg`` records the interpreter the FMU was built with
  (:func:`build_config`) and the modules it must be able to import;
- ``resources/requirements.txt`` lists the FMU's third-party Python requirements, for
  ``pythonfmu deploy`` or ``pip install -r``.

pythonfmu stays the framework the slaves are written in and builds the FMU and its
modelDescription.xml. :func:`set_python` writes ``resources/python-library.txt`` into an
FMU, the per-FMU way of pointing it at a virtualenv.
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
SOURCES = (HERE / "python_runtime.c", HERE / "fmi2_functions.c")
"""C sources of the native layer (FMI 2)."""
SOURCES_FMI3 = (HERE / "python_runtime.c", HERE / "fmi3_functions.c")
"""C sources of the native layer of the FMI 3 FMUs (the same runtime, FMI 3 functions)."""
HEADERS = (HERE / "fmi2_loader_types.h", HERE / "fmi3_loader_types.h", HERE / "python_runtime.h")
BRIDGE = HERE / "bridge.py"
"""The layer's Python helper, compiled into the library (``lic_bridge_source.h``)."""
PYTHONFMU_LIBRARY = "pythonfmu-export.so"
"""Name under which older builds kept pythonfmu's library beside the loader (no longer shipped)."""
BUILD_FILE = "python-build.cfg"
USER_FILE = "python-library.txt"
ENV_SETTING = "LIC_FMU_PYTHON_LIBRARY"
PLATFORM = "linux64"
PLATFORM_FMI3 = "x86_64-linux"
"""The binaries folder of FMI 3 (platform tuple) for Linux x86-64."""
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wno-format-truncation",
          "-fvisibility=hidden", "-Wl,-Bsymbolic")
LIBS = ("-ldl", "-lpthread", "-lm")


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
    """sha256 of the layer's sources (changes trigger a rebuild of the FMUs)."""
    digest = hashlib.sha256()
    for f in (*dict.fromkeys((*SOURCES, *SOURCES_FMI3)), *HEADERS, BRIDGE):
        digest.update(f.name.encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()


def compile_loader(out: str | os.PathLike, compiler: str | None = None, fmi_version: int = 2,
                   extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile the loader into the shared library ``out``.

    Parameters
    ----------
    out : path-like
        The ``.so`` to write.
    compiler : str, optional
        C compiler; default :func:`find_compiler`.
    fmi_version : {2, 3}
        The FMI functions it exports (``fmi2_functions.c`` or ``fmi3_functions.c``).
    extra_flags : tuple of str
        More compiler arguments (the tests compile the FMI 3 functions once against the
        standard's headers: ``-DLIC_FMI3_STANDARD_HEADERS -I <fmpy/c-code> -Werror``).

    Raises
    ------
    LoaderBuildError
        No compiler, or the compiler failed (its output is in the message).
    """
    compiler = compiler or find_compiler()
    if compiler is None:
        raise LoaderBuildError("no C compiler found (set CC, or install gcc)")
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="lic-loader-src-") as gen:
        (Path(gen) / "lic_bridge_source.h").write_text(bridge_header())
        sources = SOURCES_FMI3 if fmi_version == 3 else SOURCES
        cmd = [compiler, *CFLAGS, *extra_flags, "-I", str(HERE), "-I", gen, "-o", str(out),
               *(str(f) for f in sources), *LIBS]
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise LoaderBuildError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
    return out


def bridge_header() -> str:
    """``bridge.py`` as the C array ``LIC_BRIDGE_SOURCE`` (NUL-terminated)."""
    data = BRIDGE.read_bytes()
    rows = [", ".join(str(b) for b in data[i:i + 24]) for i in range(0, len(data), 24)]
    return ("/* generated by fmu_loader.bridge_header() from bridge.py: do not edit */\n"
            "static const char LIC_BRIDGE_SOURCE[] = {\n" + ",\n".join(rows) + ", 0};\n")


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
        (``sys.base_prefix``, the PYTHONHOME the loader sets), ``venv`` (``sys.prefix`` of a
        virtualenv, which the loader then runs as a venv; ``""`` outside one), ``version``
        (``"3.X"``), ``site`` (list, :func:`site_directories`), ``require`` (list).
    """
    return {"executable": sys.executable,
            "library": python_library(),
            "home": sys.base_prefix,
            "venv": sys.prefix if sys.prefix != sys.base_prefix else "",
            "version": f"{sys.version_info.major}.{sys.version_info.minor}",
            "site": site_directories(),
            "require": list(requires)}


def format_config(config: dict) -> str:
    """``key=value`` lines of :func:`build_config` (lists give one line per item)."""
    lines = ["# Python the FMU was built with; read by the FMU's native layer (docs/hosts.md).",
             "# To use another Python, set LIC_FMU_PYTHON_LIBRARY or add resources/python-library.txt."]
    for key, value in config.items():
        for item in (value if isinstance(value, (list, tuple)) else [value]):
            if item != "":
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
        FMU's resources (e.g. ``["numpy"]`` for both FMUs: the cores and the sensor models use numpy).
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


def _model_identifier(names: list[str], platform: str = PLATFORM) -> str:
    libs = [n for n in names if n.startswith(f"binaries/{platform}/") and n.endswith(".so")
            and not n.endswith(PYTHONFMU_LIBRARY)]
    if len(libs) != 1:
        raise LoaderBuildError(f"expected one binaries/{platform}/<modelIdentifier>.so, found {libs}")
    return Path(libs[0]).stem


def fmi_version(fmu: str | os.PathLike) -> int:
    """The FMI major version of ``fmu`` (2 or 3), from its ``modelDescription.xml``."""
    from xml.etree.ElementTree import fromstring
    with zipfile.ZipFile(fmu) as z:
        version = fromstring(z.read("modelDescription.xml")).get("fmiVersion", "")
    return 3 if version.startswith("3") else 2


def _new_file_mode() -> int:
    """The mode ``open()`` gives a new file: 0666 less the process's umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _rewrite(fmu: Path, replace: dict[str, bytes], remove: tuple[str, ...] = ()) -> None:
    """Rewrite the zip ``fmu`` with the entries of ``replace`` replaced or added and those of
    ``remove`` left out (atomic; the new file gets the user's umask, as ``open`` would)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{fmu.name}.", suffix=".partial", dir=fmu.parent)
    os.fchmod(fd, _new_file_mode())  # mkstemp creates 0600
    os.close(fd)
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename not in replace and info.filename not in remove:
                    dst.writestr(info, src.read(info.filename))
            for name, data in replace.items():
                dst.writestr(name, data)
        os.replace(tmp, fmu)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def is_embedded(fmu: str | os.PathLike) -> bool:
    """Does ``fmu`` carry the native layer (``resources/python-build.cfg``)?"""
    with zipfile.ZipFile(fmu) as z:
        return f"resources/{BUILD_FILE}" in z.namelist()


def embed_loader(fmu: str | os.PathLike, compiler: str | None = None, loader: str | os.PathLike | None = None,
                 requires: tuple[str, ...] | None = None) -> Path:
    """Make the native layer the platform binary of a pythonfmu FMU (rewrites ``fmu`` in place).

    Parameters
    ----------
    fmu : path-like
        A ``.fmu`` built by ``pythonfmu`` (``FmuBuilder.build_FMU``).
    compiler : str, optional
        C compiler; default :func:`find_compiler`.
    loader : path-like, optional
        An already compiled library (:func:`compile_loader`) to use instead of compiling.
    requires : tuple of str, optional
        Modules the layer must import before instantiating; default: the FMU's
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
    version = fmi_version(fmu)
    platform = PLATFORM_FMI3 if version == 3 else PLATFORM
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
        ident = _model_identifier(names, platform)
        sources = {n: z.read(n) for n in names if n.startswith("resources/") and n.endswith(".py")}
    modules = list(requires) if requires is not None else third_party_imports(sources)
    if version == 3 and requires is None and "numpy" not in modules:
        modules = sorted([*modules, "numpy"])  # pythonfmu3 imports it for array variables
    with tempfile.TemporaryDirectory(prefix="lic-loader-") as tmp:
        so = Path(loader) if loader else compile_loader(Path(tmp) / "loader.so", compiler, version)
        replace = {f"binaries/{platform}/{ident}.so": so.read_bytes(),
                   f"resources/{BUILD_FILE}": format_config(build_config(tuple(modules))).encode(),
                   "resources/requirements.txt": requirements_text(modules).encode()}
        # pythonfmu3 also ships the C++ sources of its own binary, which this binary is not
        # built from: an importer that compiles sources/ would build pythonfmu3's library
        stale = tuple(n for n in names if version == 3 and n.startswith("sources/"))
        _rewrite(fmu, replace, remove=(f"binaries/{PLATFORM}/{PYTHONFMU_LIBRARY}",) + stale)
    return fmu


def set_python(fmu: str | os.PathLike, python: str | os.PathLike | None) -> Path:
    """Point an FMU at a Python: write (or, with ``None``, remove) ``resources/python-library.txt``.

    Parameters
    ----------
    fmu : path-like
        An FMU with the native layer (:func:`embed_loader`).
    python : path-like or None
        A ``libpython3.X.so`` file, a Python prefix or a virtualenv directory (absolute, or
        relative to the FMU's ``resources`` folder once unpacked).
    """
    fmu = Path(fmu)
    name = f"resources/{USER_FILE}"
    if python is None:
        _rewrite(fmu, {}, remove=(name,))
        return fmu
    _rewrite(fmu, {name: (f"# Python for this FMU (docs/hosts.md)\n{python}\n").encode()})
    return fmu
