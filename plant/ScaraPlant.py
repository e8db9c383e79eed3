"""FMI 2.0 co-simulation slave of the SCARA plant, its environment and its sensors (pythonfmu).

The mapping of FMI variables onto the cores is :class:`scara_plant_mapping.ScaraPlantMapping`,
shared with the FMI 3.0 slave (``ScaraPlant_fmi3.py``); this class only puts it on pythonfmu
with the FMI 2 adapter of :mod:`fmu_common.fmi2`: its vectors are ``X[1] .. X[3]``, one
``Real`` each with its own unit, the step's ``fmi2GetReal`` / ``fmi2SetReal`` of vector
entries are served directly, and the units are added to the ``modelDescription.xml``.
"""
from pythonfmu import Fmi2Slave

from fmu_common.fmi2 import Fmi2Adapter
from scara_plant_mapping import ScaraPlantMapping


class ScaraPlant(Fmi2Adapter, ScaraPlantMapping, Fmi2Slave):
    pass
