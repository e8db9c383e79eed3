"""The floor's plant: an FMU with the plant FMU's step variables and no model at all.

Inputs ``T[1..3]``, outputs ``X, Xdot, F, Xddot`` (``[1..3]`` each): the names the master
(:data:`lic.master.ORDERINGS`) exchanges, so that a trial of the bare pair makes exactly the
FMI calls of a real trial. ``do_step`` returns at once; the values are entries of one array of
doubles, which the native layer reads and writes itself (``fmu_common.shared``), as it does
the real FMUs'.
Built by ``benchmarks/run.py`` (benchmark 0, the floor) and ``benchmarks/profile_trial.py``.
"""
from pythonfmu import Fmi2Slave

import bare_common
from bare_common import declare
from fmu_common.shared import SharedAttribute


class BarePlant(Fmi2Slave):
    """No arithmetic: the FMI calls' own cost."""

    T, X, Xdot, F, Xddot = (SharedAttribute() for _ in range(5))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, inputs=("T",), outputs=("X", "Xdot", "F", "Xddot"))

    fmi_shared_reals = bare_common.shared_reals
    get_real = bare_common.get_real
    set_real = bare_common.set_real

    def do_step(self, current_time, step_size):
        return True
