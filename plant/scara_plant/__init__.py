"""SCARA robot (SEIKO TT3000, 3 DOF) and its compliant environment; numpy only.

* :mod:`scara_plant.parameters` -- masses, lengths, friction, environment, integration
* :mod:`scara_plant.dynamics`   -- inertia (29), Coriolis/gravity (30), friction, contact (6)
* :mod:`scara_plant.integrators` -- the explicit Runge-Kutta methods (Butcher tableaus)
* :mod:`scara_plant.kernels`    -- the template and a method generated into Python and C
* :mod:`scara_plant.native`     -- the C kernels compiled (at build time) and loaded (ctypes)
* :mod:`scara_plant.plant`      -- the plant stepped over a sample with the torque held
"""
from .parameters import ScaraParameters, EnvironmentParameters
from .dynamics import inertia_matrix, bias_forces, contact_force, accelerations
from .plant import PlantStateError, ScaraPlant

__all__ = ["ScaraParameters", "EnvironmentParameters", "inertia_matrix", "bias_forces",
           "contact_force", "accelerations", "ScaraPlant", "PlantStateError"]
