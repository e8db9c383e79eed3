"""The floor's controller: an FMU with the controller FMU's step variables and no model.

Inputs ``X, Xdot, F``, outputs ``T, z, m`` (``[1..3]`` each), the names the master exchanges;
``do_step`` returns at once. See ``BarePlant.py``.
"""
from pythonfmu import Fmi2Slave

import bare_common
from bare_common import declare
from fmu_common.shared import SharedAttribute


class BareController(Fmi2Slave):
    """No arithmetic: the FMI calls' own cost."""

    X, Xdot, F, T, z, m = (SharedAttribute() for _ in range(6))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, inputs=("X", "Xdot", "F"), outputs=("T", "z", "m"))

    fmi_shared_reals = bare_common.shared_reals
    get_real = bare_common.get_real
    set_real = bare_common.set_real

    def do_step(self, current_time, step_size):
        return True
