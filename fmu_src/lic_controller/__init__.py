"""Learning impedance controller core (Cheah & Wang), numpy only.

This package holds the model math of the controller and nothing of FMI:

* :mod:`lic_controller.parameters` -- target impedance (7), gains (22), trial grid, validation
* :mod:`lic_controller.reference`  -- the reference trajectory (33)
* :mod:`lic_controller.law`        -- intermediate error (15), control law (13),
  compensator (16), impedance error (9)/(36)
* :mod:`lic_controller.learning`   -- the learning update (14) with a lead
* :mod:`lic_controller.memory`     -- where the learned profile ``m_k`` lives between trials
* :mod:`lic_controller.controller` -- one controller instance stepping a trial

The FMU adapter (``fmu_src/LearningImpedanceController.py``), the orchestrator's
in-process reference run and the linear analysis all call this code.
"""
from .parameters import (
    ParameterError,
    TargetImpedance,
    LearningGains,
    TrialGrid,
    paper_target_impedance,
    paper_gains,
    paper_grid,
)
from .reference import ReferenceTrajectory
from .law import (
    compensator_gains,
    intermediate_error,
    control_law,
    compensator_derivative,
    compensator_step,
    impedance_error,
)
from .learning import learning_update
from .memory import LearnedProfile, MemoryStore, MemoryFileError, default_store
from .controller import LearningImpedanceController, SignalError

__all__ = [
    "ParameterError", "TargetImpedance", "LearningGains", "TrialGrid",
    "paper_target_impedance", "paper_gains", "paper_grid", "ReferenceTrajectory",
    "compensator_gains", "intermediate_error", "control_law", "compensator_derivative",
    "compensator_step", "impedance_error", "learning_update", "LearnedProfile",
    "MemoryStore", "MemoryFileError", "default_store", "LearningImpedanceController", "SignalError",
]
