"""FMU state of a pythonfmu slave as plain JSON data (``fmi2GetFMUstate`` and friends).

pythonfmu keeps the object returned by ``_get_fmu_state`` as the FMU state and serialises
it with ``json`` (``_fmu_state_to_bytes``), so a state must hold only JSON types: these
helpers turn the variables' values into plain Python numbers and set them back.
"""
from __future__ import annotations

import numbers


def plain(value):
    """``value`` as a JSON type (numpy scalars become ``float``/``int``/``bool``)."""
    if isinstance(value, (bool, str)) or value is None:
        return value
    if hasattr(value, "dtype") and value.dtype.kind == "b":
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return value


def variable_values(slave) -> dict:
    """``{name: value}`` of every registered variable of ``slave`` (an array as a list, a
    copy), except those the slave derives from its core (``in_state = False``: the FMI 3
    controller's ``m_profile``, which the core's own state holds)."""
    out = {}
    for v in slave.vars.values():
        if getattr(v, "in_state", True):
            value = v.getter()
            out[v.name] = [plain(x) for x in value] if isinstance(value, (list, tuple)) else plain(value)
    return out


def restore_variables(slave, values: dict) -> None:
    """Set every variable of ``values`` that has a setter (parameters and inputs)."""
    by_name = {v.name: v for v in slave.vars.values()}
    for name, value in values.items():
        var = by_name.get(name)
        if var is not None and var.setter is not None:
            var.setter(value)


def vector(values: dict, name: str, n: int = 3) -> list:
    """``[values["name[1]"], ..., values["name[n]"]]`` (FMI 2), or the array ``values["name"]``
    (FMI 3)."""
    if name in values:
        return list(values[name])
    return [values[f"{name}[{i}]"] for i in range(1, n + 1)]


def set_state_or_refuse(slave, state: dict):
    """``fmi2SetFMUstate`` of a slave: ``slave._restore_state(state)``, never raising.

    Returns ``None`` (fmi2OK) or, when the state cannot be restored,
    :data:`fmu_common.protocol.ERROR` (fmi2Error under the native FMI layer) after logging
    why; the slave is then left uninitialised (``core = None``), so its next ``doStep`` is
    refused with the message. An exception would reach pythonfmu 0.7 when the FMU runs on
    pythonfmu's own binary (built without a C compiler), which answers fmi2Fatal and
    releases the slave twice (the host crashes after a few).
    """
    from .protocol import ERROR, Status

    try:
        slave._restore_state(state)
    except Exception as exc:  # noqa: BLE001 - see above
        slave.core = None
        function = "fmi3SetFMUState" if getattr(slave, "fmi_version", 2) == 3 else "fmi2SetFMUstate"
        slave.init_error = (f"{function}: the state cannot be restored: "
                            f"{type(exc).__name__}: {exc}")
        slave.log(slave.init_error, Status.error)
        return ERROR
    return None
