"""SSP 1.0 export of the controller + plant system (``lic export-ssp``).

The ``.ssp`` file is a zip with

* ``SystemStructure.ssd``: one system with the two FMUs as components (``controller``,
  ``plant``), their connectors (inputs, outputs and parameters, with units) and the
  connections of :mod:`lic.master` (the plant's measured outputs ``X_meas, Xdot_meas,
  F_meas`` -> the controller's ``X, Xdot, F``, controller ``T`` -> plant; a robot's plant has
  no sensor models: its ``X, Xdot, F``), the units, and a default experiment of one trial;
* ``resources/LearningImpedanceController.fmu`` and ``resources/ScaraPlant.fmu`` (for a
  robot scenario: the controller of its axes and ``RobotPlant.fmu``, :func:`lic.build.sources_for`);
* ``resources/controller.ssv`` and ``resources/plant.ssv``: the scenario's parameter set
  (System Structure Parameter Values), one file per component, both named after the scenario,
  so that an engine that selects parameter sets by name (ecos: ``init(parameter_set=...)``)
  applies both with one name. The plant's ``environment.contact_height`` in it is that of the
  first trial; the heights of all trials are listed in the SSD's annotation
  ``org.lic.trials`` (an engine sets ``plant.environment.contact_height`` before each trial).
  The plant's ``sensor_trial`` is -1 in it: the plant FMU numbers the trials of an instance
  itself, so an engine that resets it between trials gets every trial's own sensor draws.

The XML uses the prefixes ``ssd:``, ``ssc:``, ``ssv:`` of the standard's examples (ecos
matches element names with these prefixes literally).
"""
from __future__ import annotations

import os
from pathlib import Path
import zipfile
from xml.etree.ElementTree import Element, SubElement, fromstring, register_namespace, tostring

from .master import controller_parameters, plant_parameters
from .scenario import Scenario

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _prefix, _uri in NS.items():
    register_namespace(_prefix, _uri)

CONTROLLER = "controller"
"""Component (instance) name of the controller; its learned profile is kept under it."""
PLANT = "plant"
FMU_TYPE = "application/x-fmu-sharedlibrary"
TRIALS_ANNOTATION = "org.lic.trials"


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _vec(name: str, n: int = 3) -> list[str]:
    return [f"{name}[{i}]" for i in range(1, n + 1)]


def connections(axes: int = 3, measured: bool = True) -> list[tuple[str, str, str, str]]:
    """The connections ``(start element, start connector, end element, end connector)``.

    The same as :class:`lic.master.CoSimulation`: the plant's ``X_meas, Xdot_meas, F_meas``
    (what its sensors measure; the true outputs with the sensor models off) -> the
    controller's ``X, Xdot, F``, controller ``T`` -> plant, each of ``axes`` entries;
    ``measured = False`` (a robot plant, which has no sensor models): the plant's ``X, Xdot, F``.
    """
    suffix = "_meas" if measured else ""
    out = [(PLANT, m, CONTROLLER, v) for name in ("X", "Xdot", "F")
           for m, v in zip(_vec(f"{name}{suffix}", axes), _vec(name, axes))]
    out += [(CONTROLLER, v, PLANT, v) for v in _vec("T", axes)]
    return out


def _read_model_description(fmu: Path):
    from fmpy import read_model_description
    return read_model_description(str(fmu))


def _unit_elements(units: dict[str, dict]) -> Element:
    """``ssd:Units`` from the FMUs' unit definitions (name -> base-unit exponents)."""
    el = Element(_q("ssd", "Units"))
    for name in sorted(units):
        u = SubElement(el, _q("ssc", "Unit"), name=name)
        SubElement(u, _q("ssc", "BaseUnit"), {k: str(v) for k, v in units[name].items()})
    return el


def _fmu_units(md) -> dict[str, dict]:
    units = {}
    for u in md.unitDefinitions:
        b = u.baseUnit
        exps = {k: getattr(b, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                if b is not None and getattr(b, k, 0)}
        units[u.name] = exps
    return units


_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}


def _component(name: str, source: str, md, ssv_source: str) -> Element:
    comp = Element(_q("ssd", "Component"), name=name, type=FMU_TYPE, source=source,
                   description=md.description or "")
    conns = SubElement(comp, _q("ssd", "Connectors"))
    for v in md.modelVariables:
        if v.causality not in ("input", "output", "parameter"):
            continue
        c = SubElement(conns, _q("ssd", "Connector"), name=v.name, kind=v.causality,
                       description=v.description or "")
        attrs = {"unit": v.unit} if v.type == "Real" and v.unit else {}
        SubElement(c, _q("ssc", _TYPES[v.type]), attrs)
    bindings = SubElement(comp, _q("ssd", "ParameterBindings"))
    SubElement(bindings, _q("ssd", "ParameterBinding"), source=ssv_source)
    return comp


def parameter_set_xml(name: str, values: dict, md) -> bytes:
    """A ``.ssv`` document (``ssv:ParameterSet``) with ``values`` typed after ``md``.

    Parameters
    ----------
    name : str
        Name of the parameter set (the scenario's name).
    values : dict
        Variable name -> value.
    md : fmpy ModelDescription
        Of the component the set binds to (gives each value's FMI type and unit).
    """
    by_name = {v.name: v for v in md.modelVariables}
    root = Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
    params = SubElement(root, _q("ssv", "Parameters"))
    for key, value in values.items():
        var = by_name[key]
        p = SubElement(params, _q("ssv", "Parameter"), name=key)
        if var.type == "Real":
            attrs = {"value": repr(float(value))}
            if var.unit:
                attrs["unit"] = var.unit
            SubElement(p, _q("ssv", "Real"), attrs)
        elif var.type == "Integer":
            SubElement(p, _q("ssv", "Integer"), value=str(int(value)))
        elif var.type == "Boolean":
            SubElement(p, _q("ssv", "Boolean"), value="true" if value else "false")
        else:
            SubElement(p, _q("ssv", "String"), value=str(value))
    return _document(root)


def _document(root: Element) -> bytes:
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8",
                                                                   xml_declaration=False)


def system_structure_xml(scenario: Scenario, controller_md, plant_md,
                         controller_source: str, plant_source: str) -> bytes:
    """``SystemStructure.ssd`` of the controller + plant system for ``scenario``."""
    root = Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=scenario.name,
                   generationTool="lic export-ssp")
    plant = "SCARA plant" if scenario.plant == "scara" else "URDF robot plant"
    system = SubElement(root, _q("ssd", "System"), name=scenario.name,
                        description=f"learning impedance controller (Cheah & Wang) and {plant}")
    elements = SubElement(system, _q("ssd", "Elements"))
    elements.append(_component(CONTROLLER, controller_source, controller_md,
                               "resources/controller.ssv"))
    elements.append(_component(PLANT, plant_source, plant_md, "resources/plant.ssv"))
    conns = SubElement(system, _q("ssd", "Connections"))
    for a, ac, b, bc in connections(scenario.n, measured=scenario.plant == "scara"):
        SubElement(conns, _q("ssd", "Connection"), startElement=a, startConnector=ac,
                   endElement=b, endConnector=bc)
    units = _fmu_units(controller_md)
    units.update(_fmu_units(plant_md))
    root.append(_unit_elements(units))
    SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0",
               stopTime=repr(scenario.grid.duration))
    annotations = SubElement(root, _q("ssd", "Annotations"))
    ann = SubElement(annotations, _q("ssc", "Annotation"), type=TRIALS_ANNOTATION)
    trials = SubElement(ann, "Trials", stepSize=repr(scenario.grid.step_size),
                        samples=str(scenario.grid.samples), count=str(scenario.trials),
                        algorithm=scenario.master)
    for k, height in enumerate(scenario.contact_heights()):
        SubElement(trials, "Trial", index=str(k), contactHeight=repr(float(height)))
    return _document(root)


FMI3_ENGINES = (
    "no engine here that reads SSP runs the FMI 3.0 FMUs: SSP 1.0 connects scalar variables "
    "and the FMI 3.0 FMUs exchange arrays (X, Xdot, F, T of three values); ecos (ecospy 0.7.2) "
    "reads SSP and loads FMI 3.0 FMUs but reads and writes every variable as one value "
    "(fmi3GetFloat64 with nValues = 1, which the FMUs refuse for an array); libcosim "
    "(libcosimpy 0.0.6) and fmpy.ssp import FMI 2.0 FMUs only. fmpy imports the FMI 3.0 FMUs "
    "(lic run --fmi 3, fmpy.fmi3.FMU3Slave, fmpy simulate); export the FMI 2.0 system with "
    "lic export-ssp (docs/fmi3.md)")
"""Why there is no SSP of the FMI 3.0 FMUs, and which engines import them."""


class SspNotAvailable(ValueError):
    """The system cannot be exported for the FMUs asked for (see :data:`FMI3_ENGINES`)."""


def export_ssp(scenario: Scenario, out: str | os.PathLike, fmus: dict | None = None,
               build_dir: str | os.PathLike = "build", memory_file: str = "",
               learning: bool | None = None, fmi_version: int = 2) -> Path:
    """Write the ``.ssp`` of the controller + plant system for ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        Gives the parameter sets (the first trial's contact height) and the default experiment.
    out : path
        The ``.ssp`` file to write (atomically: temporary file, fsync, rename; created with
        the user's umask, like any file a tool writes for another).
    fmus : dict, optional
        ``{"controller": path, "plant": path}``; default: :func:`lic.build.build_for`
        (the scenario's two FMUs).
    build_dir : path
        Where the FMUs are built when ``fmus`` is not given.
    memory_file : str
        Value of the controller's ``memory_file`` parameter in the set ("" for none).
    learning : bool, optional
        Value of the controller's ``learning`` parameter (default: the scenario's).
    fmi_version : {2, 3}
        2: the FMI 2.0 FMUs. 3 raises :class:`SspNotAvailable` (:data:`FMI3_ENGINES`).

    Returns
    -------
    Path of the written file.
    """
    if fmi_version == 3:
        raise SspNotAvailable(FMI3_ENGINES)
    if fmi_version != 2:
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if fmus is None:
        from .build import build_for
        fmus = build_for(scenario, build_dir)
    controller_fmu, plant_fmu = Path(fmus["controller"]), Path(fmus["plant"])
    cmd, pmd = _read_model_description(controller_fmu), _read_model_description(plant_fmu)
    learning = scenario.learning if learning is None else learning
    c_src = f"resources/{controller_fmu.name}"
    p_src = f"resources/{plant_fmu.name}"
    ssd = system_structure_xml(scenario, cmd, pmd, c_src, p_src)
    c_ssv = parameter_set_xml(scenario.name, controller_parameters(scenario, learning, memory_file), cmd)
    p_ssv = parameter_set_xml(scenario.name,
                              plant_parameters(scenario, float(scenario.contact_heights()[0])), pmd)
    from .results import write_atomic   # (h5py is imported with it: not at module level)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp):
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", ssd)
            zf.write(controller_fmu, c_src)
            zf.write(plant_fmu, p_src)
            zf.writestr("resources/controller.ssv", c_ssv)
            zf.writestr("resources/plant.ssv", p_ssv)

    write_atomic(out, write, suffix=".ssp")   # with the user's umask, as open() would
    return out


def trial_schedule(ssp_path: str | os.PathLike) -> list[float]:
    """Contact heights ``X_s`` of the trials recorded in an exported ``.ssp``."""
    with zipfile.ZipFile(ssp_path) as zf:
        root = fromstring(zf.read("SystemStructure.ssd"))
    for ann in root.iter(_q("ssc", "Annotation")):
        if ann.get("type") == TRIALS_ANNOTATION:
            return [float(t.get("contactHeight")) for t in ann.iter("Trial")]
    return []
