"""Variables of the bare FMUs: vectors of three Reals in one array of doubles, indexed by
value reference, which the slave shares with the native FMI layer (``fmu_common.shared``)
as the real FMUs share their kernels' buffers; under pythonfmu's own library (which cannot
read it) ``get_real``/``set_real`` read and write the array by value reference."""
from pythonfmu import Fmi2Causality, Fmi2Variability, Real

from fmu_common import shared


def declare(slave, inputs, outputs):
    """Register ``name[1..3]`` for every input and output vector, all in ``slave._values``."""
    names = tuple(inputs) + tuple(outputs)
    values = slave._values = shared.new_array(3 * len(names))
    slave._inputs, slave._outputs = tuple(inputs), tuple(outputs)
    for names_, causality in ((inputs, Fmi2Causality.input), (outputs, Fmi2Causality.output)):
        for name in names_:
            for i in range(3):
                vr = len(slave.vars)
                slave.register_variable(Real(
                    f"{name}[{i + 1}]", causality=causality,
                    variability=Fmi2Variability.continuous,
                    getter=(lambda vr=vr: values[vr]),
                    setter=(lambda x, vr=vr: values.__setitem__(vr, x))
                    if causality == Fmi2Causality.input else None))
                assert slave.vars[vr].name == f"{name}[{i + 1}]"
            shared.bind(slave, name, shared.SharedVector.of(values, vr - 2, 3))


def shared_reals(slave):
    """Every variable served by the native layer: the inputs written, all read."""
    return shared.declare(slave, read=slave._inputs + slave._outputs, write=slave._inputs)


def get_real(self, vrs):
    values = self._values
    return [values[vr] for vr in vrs]


def set_real(self, vrs, new):
    values = self._values
    for vr, x in zip(vrs, new):
        values[vr] = x
