"""FMI plumbing shared by the controller and plant FMUs (bundled into both).

The models' math lives in their cores (``lic_controller``, ``scara_plant``); the slave
classes only map FMI variables onto them with the helpers here: vector variables with FMI
structured names (``X[1]``), units with ``UnitDefinitions``, and descriptions.
"""
from .variables import VariableTable, UNIT_DEFINITIONS
from .model_description import add_unit_definitions
from .state import restore_variables, variable_values, vector

__all__ = ["VariableTable", "UNIT_DEFINITIONS", "add_unit_definitions", "restore_variables",
           "variable_values", "vector"]
