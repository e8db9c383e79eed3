"""A pythonfmu FMU that does nothing: the fixed cost of an FMI call through pythonfmu.

9 Real inputs ``u0..u8`` and 9 Real outputs ``y0..y8``; ``doStep`` returns at once,
``get_real`` returns stored values without looking variables up and ``set_real`` stores
nothing, so a call costs only fmpy's ctypes call, pythonfmu's C++ wrapper (GIL, argument
lists, status) and one Python method call. Built by ``benchmarks/run.py``.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class BareSlave(Fmi2Slave):
    """No model at all."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = [0.0] * 9
        self.y = [0.0] * 9
        for i in range(9):
            self.register_variable(Real(f"u{i}", causality=Fmi2Causality.input,
                                        getter=(lambda i=i: self.u[i]),
                                        setter=(lambda v, i=i: self.u.__setitem__(i, v))))
        for i in range(9):
            self.register_variable(Real(f"y{i}", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=(lambda i=i: self.y[i])))

    def get_real(self, vrs):
        return self.y[:len(vrs)]

    def set_real(self, vrs, values):
        pass

    def do_step(self, current_time, step_size):
        return True
