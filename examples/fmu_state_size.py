"""Size of the FMUs' serialized FMU state in the middle of the second trial (docs/interoperability.md).

Run from the repository after ``lic build``: ``.venv/bin/python examples/fmu_state_size.py``.
One full trial, then half of the second one (after one learning update), for 600- and
3600-sample trials; prints the bytes of ``fmi2SerializeFMUstate`` of each FMU.
"""
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

def load(path, name):
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), instanceName=name,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}

for N in (600, 3600):
    ctrl, cv = load("build/LearningImpedanceController.fmu", f"c{N}")
    plant, pv = load("build/ScaraPlant.fmu", f"p{N}")
    h = 1 / 244
    meas = [f"{s}[{i}]" for s in ("X", "Xdot", "F") for i in (1, 2, 3)]
    torque = ["T[1]", "T[2]", "T[3]"]
    for trial in range(2):                       # one trial, then half of the second
        for fmu in (ctrl, plant):
            if trial:
                fmu.reset()
            fmu.setupExperiment(startTime=0.0)
        ctrl.setInteger([cv["samples"]], [N])
        for fmu in (ctrl, plant):
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        for j in range(N if trial == 0 else N // 2):
            ctrl.setReal([cv[n] for n in meas], plant.getReal([pv[n] for n in meas]))
            ctrl.doStep(j * h, h)
            plant.setReal([pv[n] for n in torque], ctrl.getReal([cv[n] for n in torque]))
            plant.doStep(j * h, h)
    for name, fmu in (("controller", ctrl), ("plant", plant)):
        print(N, name, len(fmu.serializeFMUstate(fmu.getFMUstate())), "bytes")
