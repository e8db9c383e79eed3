"""An fmpy host that loads both FMUs, steps them and frees them, several times.

    python load_and_free.py CONTROLLER.fmu PLANT.fmu [ROUNDS=3] [STEPS=20] [LIVE=0]

Needs only fmpy (and numpy for the controller). After every ``freeInstance`` (fmpy unloads
the FMU's library there) it checks ``/proc/self/maps``: neither the FMU's binary nor any
pythonfmu library may still be mapped. Prints ``freed all`` at the end. With ``LIVE=1`` it
then instantiates and steps both FMUs once more and exits with them live (neither
terminated nor freed: a script that ends or fails half-way), printing ``left live``. Used
by ``tests/test_host_exit.py`` and ``benchmarks/host_exit_check.py``.
"""
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def mapped(fragment):
    with open("/proc/self/maps") as fh:
        return sorted({line.split()[-1] for line in fh if fragment in line})


def start_and_step(controller, plant, name, steps):
    slaves = []
    for path in (controller, plant):
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), instanceName=f"{name}-{md.modelName}",
                        modelIdentifier=md.coSimulation.modelIdentifier)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        slaves.append((fmu, md.coSimulation.modelIdentifier))
    for j in range(steps):
        for fmu, _ in slaves:
            fmu.doStep(j / 244, 1 / 244)
    return slaves


def load_and_free(controller, plant, rounds=3, steps=20, live=0):
    for k in range(rounds):
        slaves = start_and_step(controller, plant, f"exit-{k}", steps)
        for fmu, ident in slaves:
            fmu.terminate()
            fmu.freeInstance()
            assert not mapped(f"{ident}.so"), mapped(f"{ident}.so")
        assert not mapped("pythonfmu"), mapped("pythonfmu")
    print("freed all", flush=True)
    if live:
        start_and_step(controller, plant, "live", steps)
        print("left live", flush=True)


if __name__ == "__main__":
    load_and_free(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:]))
