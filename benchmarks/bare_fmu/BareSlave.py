from pythonfmu import Fmi2Slave, Real, Fmi2Causality, Fmi2Variability


class BareSlave(Fmi2Slave):
    """No model: 9 Real inputs, 9 Real outputs, doStep does nothing."""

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

    def do_step(self, current_time, step_size):
        return True
