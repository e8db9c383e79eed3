"""The FMUs run the same in independent FMI engines: our orchestrator (Jacobi), ecos (ecospy)
from the exported .ssp, and libcosim (libcosimpy) from the two FMUs.

One trial with learning off, then five with learning on: the X and T trajectories agree
within 1e-9 and so does the learned profile after the fifth learning trial. ecos resets
between trials; libcosim cannot reset, so it re-instantiates the FMUs for every trial and the
controller finds its profile in the memory file. Also: the .ssp loads in fmpy.ssp (schema
validation) and the examples of docs/interoperability.md's "Examples: fmpy, ecos, libcosim" run as written.
"""
from __future__ import annotations

import gc
from pathlib import Path
import re
import zipfile

import numpy as np
import pytest

from lic.master import CoSimulation, controller_parameters, plant_parameters
from lic.scenario import default_scenario
from lic.ssp import CONTROLLER, PLANT, connections, export_ssp, trial_schedule
from lic_controller.memory import default_store, read_profile_file

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-9
SCHEDULE = (False, True, True, True, True, True)   # learning per trial
# 1200 samples (4.9 s: free motion, then contact from about 2.9 s on); the step is
# 1/244 s rounded to a whole nanosecond, so libcosim's integer-ns clock steps it exactly
SHORT = {"trial": {"samples": 1200, "step_size": 0.004098361, "trials": len(SCHEDULE)}}


def _vec(name):
    return [f"{name}[{i}]" for i in (1, 2, 3)]


@pytest.fixture(scope="module")
def scenario():
    return default_scenario().with_overrides(SHORT)


@pytest.fixture(scope="module")
def ssp_file(fmus, scenario, tmp_path_factory):
    return export_ssp(scenario, tmp_path_factory.mktemp("ssp") / "system.ssp", fmus=fmus)


# -- the three engines --------------------------------------------------------------------
def run_ours(fmus, scenario, memory_file, name="ours-jacobi"):
    """Our fmpy master in Jacobi mode: (X, T) per trial, each of shape (N, 3)."""
    default_store.forget(name)
    out = []
    heights = scenario.contact_heights()
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                      algorithm="jacobi", memory_file=str(memory_file)) as cs:
        for k, learning in enumerate(SCHEDULE):
            r = cs.run_trial(scenario, k, heights[k], learning=learning)
            out.append((r.X.copy(), r.T.copy()))
    return out


def ssp_parameter_sets(ssp_file):
    """``{component: {name: (type, value)}}`` of the parameter sets in the .ssp (fmpy.ssp)."""
    from fmpy.ssp.ssd import read_ssd

    out = {}
    for element in read_ssd(str(ssp_file)).system.elements:
        values = {}
        for binding in element.parameterBindings:
            for pset in binding.parameterValues:
                values.update({p.name: (p.type, p.value) for p in pset.parameters})
        out[element.name] = values
    return out


def _ecos_set(sim, identifier, kind, value):
    if kind == "Real":
        sim.set_real(identifier, float(value))
    elif kind == "Integer":
        sim.set_integer(identifier, int(value))
    elif kind == "Boolean":
        sim.set_bool(identifier, value in (True, "true", "1"))
    else:
        sim.set_string(identifier, str(value))


def run_ecos(ssp_file, scenario, memory_file):
    """ecos from the .ssp, reset between trials.

    ecos applies a parameter set selected in ``init(parameter_set=...)`` after (over) the values
    set before ``init``, so per-trial values (learning, contact height, memory file) cannot
    override it; the .ssp's parameter set is therefore applied value by value (as read by
    fmpy.ssp) and ``init()`` is called without a set name.
    """
    from ecospy import EcosSimulation

    default_store.forget(CONTROLLER)
    sets = ssp_parameter_sets(ssp_file)
    heights = trial_schedule(ssp_file)
    n = scenario.grid.samples
    out = []
    sim = EcosSimulation(ssp_path=str(ssp_file), step_size=scenario.grid.step_size)
    try:
        for k, learning in enumerate(SCHEDULE):
            if k:
                sim.reset()
            values = {CONTROLLER: dict(sets[CONTROLLER]), PLANT: dict(sets[PLANT])}
            values[CONTROLLER]["learning"] = ("Boolean", learning)
            values[CONTROLLER]["memory_file"] = ("String", str(memory_file))
            values[PLANT]["environment.contact_height"] = ("Real", heights[k])
            for component, table in values.items():
                for name, (kind, value) in table.items():
                    _ecos_set(sim, f"{component}::{name}", kind, value)
            sim.init()
            X, T = np.empty((n, 3)), np.empty((n, 3))
            for j in range(n):
                X[j] = [sim.get_real(f"{PLANT}::{v}") for v in _vec("X")]    # X at t_j
                sim.step()
                T[j] = [sim.get_real(f"{CONTROLLER}::{v}") for v in _vec("T")]  # T_j
            assert sim.get_integer(f"{CONTROLLER}::trial") == k + 1
            out.append((X, T))
        sim.terminate()
    finally:
        sim.free()
    return out


def run_libcosim(fmus, scenario, memory_file, name="lc-controller"):
    """libcosim from the two FMUs; no reset: a new execution (new instances) per trial."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    default_store.forget(name)
    heights = scenario.contact_heights()
    n = scenario.grid.samples
    step_ns = round(scenario.grid.step_size * 1e9)
    out = []
    for k, learning in enumerate(SCHEDULE):
        # the learned profile must come from the memory file, as in a new process
        default_store.forget(name)
        ex = CosimExecution.from_step_size(step_ns)
        c = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["controller"]), instance_name=name))
        p = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["plant"]), instance_name="lc-plant"))
        cv = {v.name.decode(): v.reference for v in ex.slave_variables(c)}
        pv = {v.name.decode(): v.reference for v in ex.slave_variables(p)}
        ids = {PLANT: (p, pv), CONTROLLER: (c, cv)}
        for start, start_var, end, end_var in connections():
            (si, sv), (ei, ev) = ids[start], ids[end]
            assert ex.connect_real_variables(si, sv[start_var], ei, ev[end_var]) == 0  # 0: success
        _initial_values(ex, c, cv, controller_parameters(scenario, learning, str(memory_file)))
        _initial_values(ex, p, pv, plant_parameters(scenario, heights[k]))
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        xr, tr = [pv[v] for v in _vec("X")], [cv[v] for v in _vec("T")]
        X, T = np.empty((n + 1, 3)), np.empty((n, 3))
        X[0] = scenario.trajectory.initial_position()
        for j in range(n):
            assert ex.step()
            X[j + 1] = obs.last_real_values(p, xr)   # libcosim observes after the step
            T[j] = obs.last_real_values(c, tr)
        out.append((X[:n], T))
        del obs, ex
        gc.collect()                                  # frees the FMU instances
    return out


def _initial_values(ex, index, refs, values):
    for name, value in values.items():
        ref = refs[name]
        if isinstance(value, bool):
            ok = ex.boolean_initial_value(index, ref, value)
        elif isinstance(value, int):
            ok = ex.integer_initial_value(index, ref, value)
        elif isinstance(value, str):
            ok = ex.string_initial_value(index, ref, value)
        else:
            ok = ex.real_initial_value(index, ref, float(value))
        assert ok, name


# -- tests --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def engines(fmus, scenario, ssp_file, tmp_path_factory):
    d = tmp_path_factory.mktemp("memory")
    files = {e: d / f"{e}.json" for e in ("ours", "ecos", "libcosim")}
    runs = {"ours": run_ours(fmus, scenario, files["ours"]),
            "ecos": run_ecos(ssp_file, scenario, files["ecos"]),
            "libcosim": run_libcosim(fmus, scenario, files["libcosim"])}
    return runs, {e: read_profile_file(str(f)) for e, f in files.items()}


@pytest.mark.parametrize("engine", ["ecos", "libcosim"])
def test_engine_trajectories_equal_ours_jacobi(engines, engine):
    runs, _ = engines
    for k, ((x0, t0), (x1, t1)) in enumerate(zip(runs["ours"], runs[engine])):
        np.testing.assert_allclose(x1, x0, rtol=0, atol=TOL, err_msg=f"X of trial {k}, {engine}")
        np.testing.assert_allclose(t1, t0, rtol=0, atol=TOL, err_msg=f"T of trial {k}, {engine}")


def test_the_runs_contact_and_learn(engines, scenario):
    runs, profiles = engines
    heights = scenario.contact_heights()
    for k, (x, _) in enumerate(runs["ours"]):
        assert np.min(x[:, 0]) < heights[k]          # the tool is in contact in every trial
    assert np.abs(profiles["ours"].feedforward).max() > 1.0


@pytest.mark.parametrize("engine", ["ecos", "libcosim"])
def test_engine_learned_profile_equals_ours(engines, engine):
    _, profiles = engines
    ours, other = profiles["ours"], profiles[engine]
    assert (other.trials, other.updates) == (ours.trials, ours.updates) == (6, 5)
    np.testing.assert_allclose(other.feedforward, ours.feedforward, rtol=0, atol=TOL)
    assert other.gains == ours.gains


@pytest.mark.parametrize("algorithm, delay", [("gauss-seidel", 0), ("jacobi", 1)])
def test_jacobi_delays_the_torque_one_sample(fmus, algorithm, delay):
    """Replaying the recorded torques through the plant core: Gauss-Seidel applies T_j over
    [t_j, t_j+1), Jacobi applies T_j-1 (T_-1 = 0)."""
    from scara_plant.plant import ScaraPlant

    sc = default_scenario().with_overrides({"trial": {"samples": 400}})
    height = sc.contact_heights()[0]
    name = f"delay-{algorithm}"
    default_store.forget(name)
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                      algorithm=algorithm) as cs:
        rec = cs.run_trial(sc, 0, height, learning=False)
    default_store.forget(name)
    torques = np.vstack([np.zeros((delay, 3)), rec.T])[:sc.grid.samples]
    plant = ScaraPlant(sc.robot, sc.environment_for(height), sc.trajectory.initial_position())
    replay = [list(plant.q)]
    for tau in torques[:-1]:
        plant.step(sc.grid.step_size, tau.tolist())
        replay.append(list(plant.q))
    np.testing.assert_allclose(np.array(replay), rec.X, rtol=0, atol=1e-12)


def test_ssp_structure(ssp_file, scenario):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp_file), validate=True)   # SSP 1.0 schema validation
    names = {e.name: e for e in ssd.system.elements}
    assert set(names) == {CONTROLLER, PLANT}
    assert names[CONTROLLER].source == "resources/LearningImpedanceController.fmu"
    got = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
           for c in ssd.system.connections}
    assert got == set(connections()) and len(got) == 12
    sets = {e.name: e.parameterBindings[0].parameterValues[0] for e in ssd.system.elements}
    cpar = {p.name: p.value for p in sets[CONTROLLER].parameters}
    assert sets[CONTROLLER].name == sets[PLANT].name == scenario.name
    assert float(cpar["k1[1]"]) == 100.0 and cpar["lead"] == "1" and cpar["learning"] == "true"
    assert float(cpar["step_size"]) == scenario.grid.step_size
    ppar = {p.name: p.value for p in sets[PLANT].parameters}
    assert float(ppar["environment.contact_height"]) == scenario.contact_heights()[0]
    assert trial_schedule(ssp_file) == list(scenario.contact_heights())
    with zipfile.ZipFile(ssp_file) as zf:
        assert {"SystemStructure.ssd", "resources/ScaraPlant.fmu", "resources/controller.ssv",
                "resources/plant.ssv"} <= set(zf.namelist())


def test_ecos_applies_the_ssp_parameter_set_by_name(ssp_file, scenario):
    """ecos selects the .ssp's parameter set by its name (the scenario's) and runs a trial."""
    from ecospy import EcosSimulation

    default_store.forget(CONTROLLER)
    sim = EcosSimulation(ssp_path=str(ssp_file), step_size=scenario.grid.step_size)
    try:
        sim.init(parameter_set=scenario.name)
        assert sim.get_integer(f"{CONTROLLER}::samples") == scenario.grid.samples
        assert sim.get_real(f"{CONTROLLER}::step_size") == scenario.grid.step_size
        assert sim.get_real(f"{PLANT}::environment.contact_height") == scenario.contact_heights()[0]
        sim.step(scenario.grid.samples)
        assert sim.get_integer(f"{CONTROLLER}::trial") == 1   # the trial ran to its end
        sim.terminate()
    finally:
        sim.free()
        default_store.forget(CONTROLLER)


def test_export_ssp_command(tmp_path, fmus):
    from lic.cli import main

    out = tmp_path / "x.ssp"
    assert main(["export-ssp", "--out", str(out), "--build-dir", str(Path(fmus["plant"]).parent)]) == 0
    from fmpy.ssp.ssd import read_ssd
    assert {e.name for e in read_ssd(str(out)).system.elements} == {CONTROLLER, PLANT}


def test_export_ssp_command_reports_bad_config(tmp_path, capsys):
    from lic.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[trial]\nsamples = 0\n")
    assert main(["export-ssp", "--config", str(bad), "--out", str(tmp_path / "y.ssp")]) == 2
    assert "samples" in capsys.readouterr().err


def test_ssp_runs_in_fmpy_ssp(ssp_file, scenario):
    """fmpy.ssp builds the system from the .ssp and steps it (its own master)."""
    from fmpy.ssp.simulation import simulate_ssp

    default_store.forget(CONTROLLER)
    h = scenario.grid.step_size
    result = simulate_ssp(str(ssp_file), stop_time=20 * h, step_size=h)
    assert len(result) >= 20
    default_store.forget(CONTROLLER)


# -- the examples of the docs --------------------------------------------------------------
DOC_EXAMPLE_FILES = ("README.md", "docs/interoperability.md")


def _doc_examples():
    """``name -> code`` of the ``<!-- example: name -->`` blocks of the README and the docs."""
    out = {}
    for page in DOC_EXAMPLE_FILES:
        text = (ROOT / page).read_text(encoding="utf-8")
        out.update(re.findall(r"<!-- example: (\w+) -->\s*```python\n(.*?)```", text, re.S))
    return out


@pytest.mark.parametrize("name", ["fmpy", "ecospy", "libcosimpy"])
def test_doc_example_runs(name, fmus, tmp_path, monkeypatch):
    examples = _doc_examples()
    assert name in examples, f"none of {DOC_EXAMPLE_FILES} has an example {name!r}"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "LearningImpedanceController.fmu").symlink_to(fmus["controller"])
    (tmp_path / "ScaraPlant.fmu").symlink_to(fmus["plant"])
    export_ssp(default_scenario(), tmp_path / "LearningImpedanceControl.ssp", fmus=fmus)
    for key in ("controller", "doc-controller"):
        default_store.forget(key)
    namespace: dict = {}
    exec(compile(examples[name], f"doc example {name}", "exec"), namespace)
    assert namespace["trials_learned"] == 2, "the example runs two trials on one memory"
    for key in ("controller", "doc-controller"):
        default_store.forget(key)


if __name__ == "__main__":   # the largest differences between the engines (docs/interoperability.md)
    import tempfile

    from lic.build import build_fmus

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sc = default_scenario().with_overrides(SHORT)
        built = build_fmus(tmp / "fmus")
        ssp = export_ssp(sc, tmp / "system.ssp", fmus=built)
        runs = {"ours": run_ours(built, sc, tmp / "ours.json"),
                "ecos": run_ecos(ssp, sc, tmp / "ecos.json"),
                "libcosim": run_libcosim(built, sc, tmp / "libcosim.json")}
        ours_m = read_profile_file(str(tmp / "ours.json")).feedforward
        for engine in ("ecos", "libcosim"):
            dx = max(np.abs(a[0] - b[0]).max() for a, b in zip(runs["ours"], runs[engine]))
            dt = max(np.abs(a[1] - b[1]).max() for a, b in zip(runs["ours"], runs[engine]))
            dm = np.abs(read_profile_file(str(tmp / f"{engine}.json")).feedforward - ours_m).max()
            print(f"{engine:9s} vs ours (Jacobi): max|dX| {dx:.3g}  max|dT| {dt:.3g}  "
                  f"max|dm| {dm:.3g}  ({len(SCHEDULE)} trials of {sc.grid.samples} samples)")
