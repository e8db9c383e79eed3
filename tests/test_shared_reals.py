"""Real variables served by the native FMI layer from arrays the slaves share with it.

``fmu_common.shared`` holds the slave's side (views of cells, the declaration); the layer
(``fmu_loader/fmi2_functions.c``) reads and writes the declared cells in C while an instance
is stepping. Through a real importer (fmpy): the values are those of the slave's own
``get_real``/``set_real``, no Python runs for a served request, a change of the plant's
torque gives the new ``Xddot`` (computed in C by the compiled kernel), a declaration the
layer cannot use is reported and everything still works through Python, and FMUs without
the layer (pythonfmu's own binary) give the same trial as the in-process run.
"""
from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmu_common import shared


# -- the slave's side ------------------------------------------------------------------------
def test_a_shared_vector_reads_and_writes_its_cells():
    a, b = shared.new_array(4), shared.new_array(1)
    v = shared.SharedVector([(a, 2), (a, 0), (b, 0)])
    v[0], v[1] = 1.5, -2.0
    v[2:] = [7]
    assert (a.tolist(), b.tolist()) == ([-2.0, 0.0, 1.5, 0.0], [7.0])
    assert v.tolist() == [1.5, -2.0, 7.0] == list(v) and v == [1.5, -2.0, 7.0] and len(v) == 3
    assert v[0:2] == [1.5, -2.0]
    with pytest.raises(ValueError):
        v[0:2] = [1.0]
    with pytest.raises(ValueError):
        shared.SharedVector([(a, 4)])


def test_a_change_of_an_invalidating_vector_sets_its_stale_cell():
    buf = shared.new_array(5)
    v = shared.SharedVector.of(buf, 0, 3, stale=(buf, 4))
    v[1] = 0.0                  # no change
    assert buf[4] == 0.0
    v[1] = 2.0
    assert buf[4] == 1.0
    buf[4] = 0.0
    v[1] = math.nan             # NaN is never equal: a change
    assert buf[4] == 1.0


def test_a_shared_attribute_copies_into_its_cells():
    class Slave:
        X = shared.SharedAttribute()

    s, buf = Slave(), shared.new_array(3)
    with pytest.raises(AttributeError, match="not bound"):
        s.X
    view = shared.bind(s, "X", shared.SharedVector.of(buf, 0, 3))
    s.X = [1.0, 2.0, 3.0]       # a copy into the cells, the view stays
    assert s.X is view and buf.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(TypeError):
        shared.bind(s, "Y", view)


def test_a_declaration_needs_its_stale_cell_and_refresh():
    buf = shared.new_array(4)
    with pytest.raises(ValueError, match="stale"):
        shared.SharedReals([(0, buf, 0, shared.WRITE | shared.INVALIDATES)])
    with pytest.raises(ValueError, match="refresh"):
        shared.SharedReals([(0, buf, 0, shared.READ | shared.REFRESH)], stale=(buf, 3))
    pins, entries, refresh, argument, stale = shared.SharedReals(
        [(5, buf, 2, shared.READ)], stale=(buf, 3)).for_layer()
    assert entries == [(5, buf.buffer_info()[0] + 16, shared.READ)]
    assert (refresh, argument, stale) == (0, 0, buf.buffer_info()[0] + 24)
    with pytest.raises(BufferError):  # pinned: the layer's addresses stay valid
        buf.append(1.0)
    del pins


# -- through fmpy ------------------------------------------------------------------------------
class _Spy:
    """Counts the calls of a slave class's get_real/set_real (they run only for requests the
    layer does not serve itself)."""

    def __init__(self, module_name, class_name, monkeypatch):
        cls = getattr(sys.modules[module_name], class_name)
        self.calls = []
        for method in ("get_real", "set_real"):
            original = getattr(cls, method)

            def spy(slave, *args, _original=original, _method=method):
                self.calls.append(_method)
                return _original(slave, *args)
            monkeypatch.setattr(cls, method, spy)


def _open(path, name, module, cls, monkeypatch):
    """An instance in initialization mode whose slave's get_real/set_real are spied on (the
    layer looks a slave's methods up when it builds the slave: fmi2Reset after the spy)."""
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    spy = _Spy(module, cls, monkeypatch)
    s.reset()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    return s, {v.name: v.valueReference for v in md.modelVariables}, spy


@pytest.mark.parametrize("role, module, cls, names", [
    ("controller", "LearningImpedanceController", "LearningImpedanceController",
     ["X", "Xdot", "F", "X_d", "Xdot_d", "T", "z", "m"]),
    ("plant", "ScaraPlant", "ScaraPlant", ["X", "Xdot", "F", "T", "Xddot"])])
def test_served_values_are_the_slaves_values(fmus, monkeypatch, role, module, cls, names):
    s, vr, spy = _open(fmus[role], f"shared-{role}", module, cls, monkeypatch)
    try:
        inputs = [n for n in names if n in (("X", "Xdot", "F", "X_d", "Xdot_d") if role == "controller" else ("T",))]
        before = s.getReal([vr["X[1]"]])                  # initialization mode: Python
        assert spy.calls == ["get_real"]
        s.exitInitializationMode()
        spy.calls.clear()
        refs = [vr[f"{n}[{i}]"] for n in inputs for i in (1, 2, 3)]
        values = [0.125 * (k + 1) for k in range(len(refs))]
        s.setReal(refs, values)
        served = s.getReal([vr[f"{n}[{i}]"] for n in names for i in (1, 2, 3)])
        assert spy.calls == []                             # neither call entered Python
        assert s.getReal(refs) == values
        # the same variables with a parameter: the slave's own get_real reads the same cells
        parameter = vr["step_size"]
        through_python = s.getReal([vr[f"{n}[{i}]"] for n in names for i in (1, 2, 3)] + [parameter])
        assert spy.calls == ["get_real"] and through_python[:-1] == served
        assert before[0] == s.getReal([vr["X[1]"]])[0] or role == "controller"
    finally:
        s.freeInstance()


def test_a_new_torque_gives_the_new_acceleration_computed_in_c(fmus, monkeypatch):
    from scara_plant.parameters import EnvironmentParameters, ScaraParameters
    from scara_plant.plant import ScaraPlant
    s, vr, spy = _open(fmus["plant"], "shared-plant-xddot", "ScaraPlant", "ScaraPlant", monkeypatch)
    try:
        s.exitInitializationMode()
        T, Xddot = ([vr[f"{n}[{i}]"] for i in (1, 2, 3)] for n in ("T", "Xddot"))
        core = ScaraPlant(ScaraParameters(), EnvironmentParameters(), (0.0, 2.017, 1.885))
        for tau in ([0.0, 0.0, 0.0], [40.0, 1.0, -0.5], [40.0, 1.0, -0.5], [-3.0, 0.0, 2.0]):
            s.setReal(T, tau)
            core.set_torque(tau)
            assert s.getReal(Xddot) == core.acceleration
        assert spy.calls == []
        s.doStep(0.0, 1.0 / 244.0)
        core.step(1.0 / 244.0)
        s.setReal(T, [10.0, 0.5, 0.5])
        core.set_torque([10.0, 0.5, 0.5])
        assert s.getReal(Xddot) == core.acceleration
        assert s.getReal([vr[f"X[{i}]"] for i in (1, 2, 3)]) == core.q
    finally:
        s.freeInstance()


BAD_SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from fmu_common import shared


class BadShare(Fmi2Slave):
    """Declares a value reference that is not a Real variable: the layer must refuse it."""

    y = shared.SharedAttribute()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.buf = shared.new_array(1)
        shared.bind(self, "y", shared.SharedVector.of(self.buf, 0, 1))
        self.register_variable(Real("y[1]", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    getter=lambda: self.buf[0]))

    def fmi_shared_reals(self):
        return shared.SharedReals([(99, self.buf, 0, shared.READ)])

    def do_step(self, t, h):
        self.buf[0] += 1.0
        return True
'''


def test_a_declaration_the_layer_cannot_use_is_reported_and_python_serves(tmp_path):
    from pythonfmu.builder import FmuBuilder
    import fmu_loader
    import fmu_common
    from pathlib import Path
    script = tmp_path / "BadShare.py"
    script.write_text(BAD_SLAVE)
    fmu = Path(FmuBuilder.build_FMU(script, dest=tmp_path, project_files=[Path(fmu_common.__file__).parent]))
    fmu_loader.embed_loader(fmu, requires=())
    code = textwrap.dedent(f"""
        from fmpy import simulate_fmu
        r = simulate_fmu({str(fmu)!r}, stop_time=0.03, output_interval=0.01, debug_logging=False,
                         logger=lambda *a: print(a[-1].decode() if isinstance(a[-1], bytes) else a[-1]))
        print("y", r["y[1]"].tolist())
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "declaration is not usable" in proc.stdout + proc.stderr
    assert "y [0.0, 1.0, 2.0, 3.0]" in proc.stdout


def test_without_the_native_layer_a_trial_is_the_in_process_trial(tmp_path):
    """FMUs built without the layer (pythonfmu's binary, as without a C compiler): the slaves'
    get_real/set_real on the same cells give the in-process run's trial, bit for bit."""
    code = textwrap.dedent("""
        import sys
        import numpy as np
        import fmu_loader
        fmu_loader.find_compiler = lambda: None          # lic build keeps pythonfmu's binary
        from lic.build import build_fmus
        from lic.master import CoSimulation
        from lic.reference_run import run_in_process
        from lic.scenario import default_scenario
        from lic.trial import SIGNALS
        paths = build_fmus(sys.argv[1])
        assert not fmu_loader.is_embedded(paths["plant"])
        s = default_scenario().with_overrides({"trial": {"samples": 600, "trials": 2}})
        ref = run_in_process(s, trials=2)
        with CoSimulation(paths["controller"], paths["plant"], controller_name="plain") as c:
            recs = [c.run_trial(s, k, s.contact_heights()[k]) for k in range(2)]
        for a, b in zip(ref, recs):
            for sig in SIGNALS:
                assert np.array_equal(getattr(a, sig), getattr(b, sig)), sig
        print("equal")
    """)
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "plain")],
                          capture_output=True, text=True, timeout=600)
    assert "equal" in proc.stdout, proc.stdout + proc.stderr
