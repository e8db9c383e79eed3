"""Extending the modelDescription.xml that pythonfmu generates: units and their definitions."""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from .variables import UNIT_DEFINITIONS


def add_unit_definitions(root: Element, units: dict[str, str]) -> Element:
    """Add ``unit`` attributes to the ``<Real>`` of each variable and a ``<UnitDefinitions>``.

    Parameters
    ----------
    root : Element
        ``fmiModelDescription`` as built by ``Fmi2Slave.to_xml``.
    units : dict
        Variable name -> unit name (a key of :data:`UNIT_DEFINITIONS`).
    """
    used = sorted(set(units.values()))
    variables = root.find("ModelVariables")
    for sv in variables.findall("ScalarVariable"):
        unit = units.get(sv.get("name"))
        if unit:
            sv.find("Real").set("unit", unit)
    if used:
        defs = Element("UnitDefinitions")
        for name in used:
            unit = SubElement(defs, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNIT_DEFINITIONS[name].items()})
        # schema order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, defs)
    return root
