"""Python half of the FMUs' native FMI layer; compiled into the loader library.

The loader (``fmu_loader/*.c``) implements the FMI 2 functions in C over CPython's C API
and calls the slave's pythonfmu methods itself (``get_real``, ``set_real``, ``do_step``, ...):
pythonfmu's C++ export library is never loaded. The steps that are rare and easier to
write in Python are the functions of this module, which the loader compiles from its own
copy of this file (``python_runtime.c``), once per loaded library, into a namespace that is
not in ``sys.modules``; only :data:`REGISTRY` (the live instances of the process) is shared
through ``sys.modules``, so that several copies of the loader (two FMUs, or one FMU unpacked
twice) see each other's instances.

Nothing here may import a third-party package at module level: the module runs before the
FMU's requirements are checked.
"""
import importlib
import os
import sys
import traceback

REGISTRY = "_lic_fmi_live_instances"
"""Name in ``sys.modules`` of the process-wide table of live instances."""

TYPE_CODES = {"Real": 0, "Integer": 1, "Boolean": 2, "String": 3}
CAUSALITY_CODES = {"parameter": 0, "calculatedParameter": 1, "input": 2, "output": 3,
                   "local": 4, "independent": 5}
VARIABILITY_CODES = {"constant": 0, "fixed": 1, "tunable": 2, "discrete": 3, "continuous": 4}


# -- starting: the interpreter the FMU runs in ------------------------------------------------
def configure(sites, venv, system_site, requires):
    """Make the interpreter the loader chose the FMU's environment; import its requirements.

    Parameters
    ----------
    sites : list of str
        site-packages folders to add (``site.addsitedir``: ``.pth`` files work).
    venv : str
        A virtualenv to run as (``""``: none). Like a venv's own interpreter: ``sys.prefix``
        becomes the venv, its site-packages come before the base interpreter's, and without
        ``include-system-site-packages = true`` the base and user site-packages are dropped.
    system_site : bool
        The venv's ``include-system-site-packages``.
    requires : list of str
        Modules the FMU imports that are not inside it (``numpy`` for the controller).

    Returns
    -------
    (str, str)
        What failed to import (``""``: nothing) and a one-line description of the
        interpreter, its ``sys.path`` and the versions of the required modules.
    """
    import site

    if venv:
        base = set()
        for prefix in {sys.base_prefix, sys.base_exec_prefix}:
            base.update(os.path.normpath(p) for p in site.getsitepackages([prefix]))
        user = os.path.normpath(site.getusersitepackages())
        if not system_site:
            base.add(user)
            site.ENABLE_USER_SITE = False
        kept = [p for p in sys.path if os.path.normpath(p) not in base]
        dropped = [p for p in sys.path if os.path.normpath(p) in base]
        sys.path[:] = kept
        sys.prefix = sys.exec_prefix = venv
        for folder in sites:
            site.addsitedir(folder)
        if system_site:  # a venv's interpreter puts the base site-packages after its own
            sys.path.extend(p for p in dropped if p not in sys.path)
    else:
        for folder in sites:
            if folder not in sys.path:
                site.addsitedir(folder)
    missing, found = [], []
    for name in requires:
        try:
            module = importlib.import_module(name)
        except Exception as exc:  # noqa: BLE001 - reported to the host, never raised
            missing.append(f"{name} ({type(exc).__name__}: {exc})")
        else:
            found.append(f"{name} {getattr(module, '__version__', '?')} from "
                         f"{os.path.dirname(getattr(module, '__file__', '') or '?')}")
    modules = ", ".join(found) + ", " if found else ""
    info = (f"Python {sys.version.split()[0]} (executable {sys.executable or '?'}, prefix "
            f"{sys.prefix}), {modules}sys.path = {sys.path!r}")
    return "; ".join(missing), info


def host_python():
    """``(executable, version, prefix, started)`` of the interpreter of this process (for
    messages); ``started``: one of the layer's libraries started it (:func:`mark_started`),
    so the host is not a Python process but a C host with another of these FMUs."""
    table = sys.modules.get(REGISTRY)
    return (sys.executable or "?", sys.version.split()[0], sys.prefix,
            bool(getattr(table, "started_python", False)))


def mark_started():
    """Record that a library of the layer started this interpreter (a C host): the other
    FMUs' libraries of the process then know that they are not in a Python host (they
    echo errors on stderr and give a C host's advice)."""
    _registry().started_python = True


# -- instances -----------------------------------------------------------------------------
class InstanceNameInUse(RuntimeError):
    """A live instance of the same slave class already has this instance name."""


def _registry():
    table = sys.modules.get(REGISTRY)
    if table is None:
        import types
        table = types.ModuleType(REGISTRY, "live FMU instances of this process, by slave "
                                           "class and instance name (lic native FMI layer)")
        table.names = {}   # (class, instance name) -> token
        table.tokens = {}  # token -> (class, instance name)
        sys.modules[REGISTRY] = table
    return table


def slave_class(resources, base="Fmi2Slave"):
    """The pythonfmu slave class of the FMU unpacked with this ``resources`` folder.

    The folder goes to the *end* of ``sys.path`` (pythonfmu puts it first): the FMU's own
    modules are found, and the host's installed packages are not shadowed by the copies
    inside the FMU. The class is the one of ``resources/slavemodule.txt``'s module that
    derives from ``base`` most deeply (what pythonfmu picks): ``Fmi2Slave`` (pythonfmu, FMI
    2) or ``Fmi3SlaveBase`` (pythonfmu3, FMI 3).
    """
    folder = os.path.normpath(resources)
    if folder not in [os.path.normpath(p) for p in sys.path]:
        sys.path.append(folder)
    with open(os.path.join(folder, "slavemodule.txt"), encoding="utf-8") as fh:
        name = fh.readline().strip()
    module = importlib.import_module(name)
    best, depth = None, 0
    for value in vars(module).values():
        if isinstance(value, type):
            names = [c.__name__ for c in value.__mro__]
            if base in names and names.index(base) > depth:
                best, depth = value, names.index(base)
    if best is None:
        raise LookupError(f"module {name!r} ({getattr(module, '__file__', '?')}) defines no "
                          f"subclass of pythonfmu's {base}")
    return best


def _key(cls, instance_name):
    # a class may name the scope of its instance names (``instance_name_scope``): the FMI 2
    # and FMI 3 controllers keep their profiles in one store, so they share one scope
    scope = getattr(cls, "instance_name_scope", None) or f"{cls.__module__}.{cls.__qualname__}"
    return scope, instance_name


def instantiate(cls, instance_name, resources, visible, token):
    """A new slave object for ``fmi2Instantiate`` (``token`` identifies the C instance).

    A class with ``exclusive_instance_name = True`` keeps process-wide state under its
    instance name (the controller's learned profile): a second live instance with a name in
    use is refused with :class:`InstanceNameInUse`.
    """
    table = _registry()
    key = _key(cls, instance_name)
    if getattr(cls, "exclusive_instance_name", False):
        if key in table.names:
            raise InstanceNameInUse(
                f"an instance named {instance_name!r} of {key[0].rsplit('.', 1)[-1]} is "
                f"already live in this process; its learned profile is kept under its instance "
                f"name, so a second instance with that name would learn on the first one's "
                f"profile. Give every instance its own name (fmpy: "
                f"{'FMU3Slave' if _is_fmi3(cls) else 'FMU2Slave'}(..., instanceName='robot2'); "
                f"ecos, libcosim: the component or "
                f"instance name), or free the first one before instantiating another")
        table.names[key] = token
    table.tokens[token] = key
    try:
        return construct(cls, instance_name, resources, visible)
    except BaseException:
        release(token)
        raise


def construct(cls, instance_name, resources, visible):
    """``cls`` built as pythonfmu builds it (also what ``fmi2Reset`` does), told that the
    host's logger receives its messages as text (``log_verbatim``), not as printf formats."""
    slave = cls(instance_name=instance_name, resources=resources, logger=None,
                visible=bool(visible))
    slave.log_verbatim = True
    return slave


def release(token):
    """Forget the instance ``token`` (``fmi2FreeInstance``)."""
    table = _registry()
    key = table.tokens.pop(token, None)
    if key is not None and table.names.get(key) == token:
        del table.names[key]


def variables(slave):
    """``[(value reference, type, causality, variability, name, has a setter), ...]``.

    Types, causalities and variabilities are coded as :data:`TYPE_CODES`,
    :data:`CAUSALITY_CODES`, :data:`VARIABILITY_CODES` (FMI's defaults where pythonfmu
    leaves them unset: local, continuous), for the loader's checks of every get and set.
    """
    out = []
    for vr, var in slave.vars.items():
        kind = next((TYPE_CODES[c.__name__] for c in type(var).__mro__ if c.__name__ in TYPE_CODES), -1)
        causality = getattr(var.causality, "name", None) or "local"
        variability = getattr(var.variability, "name", None) or "continuous"
        out.append((int(vr), kind, CAUSALITY_CODES.get(causality, 4),
                    VARIABILITY_CODES.get(variability, 4), str(var.name),
                    var.setter is not None))
    return out


def shared_reals(slave):
    """``None``, or what the slave's ``fmi_shared_reals()`` declares for the layer to serve in
    C: ``(pins, [(value reference, address, flags)], refresh function's address, its
    argument's address, stale cell's address)`` (``fmu_common.shared.SharedReals.for_layer``;
    addresses as ints, 0 for none). Asked for whenever the instance enters stepping mode."""
    method = getattr(slave, "fmi_shared_reals", None)
    declared = method() if method is not None else None
    return None if declared is None else declared.for_layer()


def _is_fmi3(cls):
    return any(c.__name__ == "Fmi3SlaveBase" for c in cls.__mro__)


# -- FMI 3 ---------------------------------------------------------------------------------
FMI3_TYPE_CODES = {"Float64": 0, "Int32": 1, "UInt64": 2, "Boolean": 3, "String": 4,
                   "Float32": 5, "Int8": 6, "UInt8": 7, "Int16": 8, "UInt16": 9, "UInt32": 10,
                   "Int64": 11, "Enumeration": 11, "Binary": 12, "Clock": 13}
FMI3_CAUSALITY_CODES = dict(CAUSALITY_CODES, structuralParameter=6)


def variables3(slave):
    """``[(value reference, type, causality, variability, name, has a setter, values), ...]``
    of a pythonfmu3 slave, for the FMI 3 functions' checks (:data:`FMI3_TYPE_CODES`,
    :data:`FMI3_CAUSALITY_CODES`, :data:`VARIABILITY_CODES`). ``values`` is the number of
    values the variable has now (1 for a scalar; an array's size follows its structural
    parameters, so the table is read again after they change)."""
    out = []
    for vr, var in slave.vars.items():
        kind = next((FMI3_TYPE_CODES[c.__name__] for c in type(var).__mro__
                     if c.__name__ in FMI3_TYPE_CODES), -1)
        causality = getattr(var.causality, "name", None) or "local"
        variability = getattr(var.variability, "name", None) or "continuous"
        size = int(var.size(slave.vars)) if getattr(var, "dimensions", None) else 1
        out.append((int(vr), kind, FMI3_CAUSALITY_CODES.get(causality, 4),
                    VARIABILITY_CODES.get(variability, 4), str(var.name),
                    var.setter is not None, size))
    return out


def describe(error, tb, debug):
    """One line for an exception the slave raised (with the traceback when ``debug``)."""
    text = f"{type(error).__name__}: {error}"
    if debug and tb is not None:
        text += "\n" + "".join(traceback.format_exception(type(error), error, tb)).rstrip()
    return text
