"""FMI 3.0 co-simulation slave of the SCARA plant and its environment (pythonfmu3).

The mapping of FMI variables onto the core is :class:`scara_plant_mapping.ScaraPlantMapping`,
shared with the FMI 2.0 slave (``ScaraPlant.py``); this class only puts it on pythonfmu3
with the FMI 3 adapter of :mod:`fmu_common.fmi3` (its vectors are arrays: ``X`` of three
values). The module has its own name so that both FMUs' slave classes can live in one
process (the model identifier is the class name).
"""
from pythonfmu3 import Fmi3Slave

from fmu_common.fmi3 import Fmi3Adapter
from scara_plant_mapping import ScaraPlantMapping


class ScaraPlant(Fmi3Adapter, ScaraPlantMapping, Fmi3Slave):
    pass
