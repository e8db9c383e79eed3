"""FMI 2.0 co-simulation slave of the learning impedance controller (pythonfmu).

The mapping of FMI variables onto the core is :class:`controller_mapping.ControllerMapping`,
shared with the FMI 3.0 slave (``LearningImpedanceController_fmi3.py``); this class only puts
it on pythonfmu with the FMI 2 adapter of :mod:`fmu_common.fmi2`: its vectors are
``X[1] .. X[3]``, one ``Real`` each with its own unit, the step's ``fmi2GetReal`` /
``fmi2SetReal`` of vector entries are served directly, and the units are added to the
``modelDescription.xml``. The learned profile persists across ``fmi2Reset`` and
``fmi2FreeInstance`` + ``fmi2Instantiate`` (the core's process-wide store, keyed by the
instance name; ``memory_file`` across processes).
"""
from pythonfmu import Fmi2Slave

from controller_mapping import ControllerMapping
from fmu_common.fmi2 import Fmi2Adapter


class LearningImpedanceController(Fmi2Adapter, ControllerMapping, Fmi2Slave):
    description = ("Learning impedance controller of Cheah & Wang: law (13), compensator (16), "
                   "learned feedforward (14) that persists across fmi2Reset")
