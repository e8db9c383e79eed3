"""Variables of the bare FMUs: vectors of three Reals in one flat list, indexed by value reference."""
from pythonfmu import Fmi2Causality, Fmi2Variability, Real


def declare(slave, inputs, outputs):
    """Register ``name[1..3]`` for every input and output vector; ``get_real``/``set_real``
    read and write the values by value reference without any other lookup."""
    values = slave._values = []
    for names, causality in ((inputs, Fmi2Causality.input), (outputs, Fmi2Causality.output)):
        for name in names:
            for i in range(3):
                vr = len(values)
                values.append(0.0)
                slave.register_variable(Real(
                    f"{name}[{i + 1}]", causality=causality,
                    variability=Fmi2Variability.continuous,
                    getter=(lambda vr=vr: values[vr]),
                    setter=(lambda x, vr=vr: values.__setitem__(vr, x))
                    if causality == Fmi2Causality.input else None))
                assert slave.vars[vr].name == f"{name}[{i + 1}]"


def get_real(self, vrs):
    values = self._values
    return [values[vr] for vr in vrs]


def set_real(self, vrs, new):
    values = self._values
    for vr, x in zip(vrs, new):
        values[vr] = x
