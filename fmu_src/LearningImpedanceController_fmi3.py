"""FMI 3.0 co-simulation slave of the learning impedance controller (pythonfmu3).

The mapping of FMI variables onto the core is :class:`controller_mapping.ControllerMapping`,
shared with the FMI 2.0 slave (``LearningImpedanceController.py``); this class only puts it
on pythonfmu3 with the FMI 3 adapter of :mod:`fmu_common.fmi3`. Its vectors are arrays
(``X`` of three values), the learned profile is the output array ``m_profile[3][N]`` and a
warm start the parameters ``warm_start`` and ``m_initial[3][N]`` (``N``: the structural
parameter ``samples``, set in Configuration Mode). The module has its own name so that both
FMUs' slave classes can live in one process (the model identifier is the class name).
"""
from pythonfmu3 import Fmi3Slave

from controller_mapping import ControllerMapping
from fmu_common.fmi3 import Fmi3Adapter


class LearningImpedanceController(Fmi3Adapter, ControllerMapping, Fmi3Slave):
    description = ("Learning impedance controller of Cheah & Wang: law (13), compensator (16), "
                   "learned feedforward (14) that persists across fmi3Reset")
