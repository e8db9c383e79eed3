"""Property-based tests (hypothesis) of the controller core and of the controller FMU.

Core: for random gains, impedances, grids, leads and signals, identity (18) holds with the
core's own ``z`` (15) and compensator (16), the committed update is exactly (14) with the
lead, the torque limit holds, and controllers never share state (keys, stores, instances).
FMU (through fmpy's raw calls): random parameters, including invalid, non-finite and absurd
ones, and random inputs, including NaN and inf, never crash the host; every call answers an
FMI status, never fmi2Fatal. Example counts are small so that the file runs in well under
two minutes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from lic.master import _Logger, controller_parameters
from lic.scenario import default_scenario
from lic_controller.controller import LearningImpedanceController, SignalError
from lic_controller.law import compensator_derivative, compensator_gains, impedance_error
from lic_controller.learning import learning_update
from lic_controller.memory import MemoryStore
from lic_controller.parameters import (LearningGains, SafetyLimits, TargetImpedance, TrialGrid)

FATAL = 4
_SEEN: set = set()
positive = st.floats(min_value=0.05, max_value=500.0, allow_nan=False)
betas = st.floats(min_value=0.01, max_value=1.99)
signal = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)


@st.composite
def designs(draw, n=3):
    """A target impedance, gains and a grid within the paper's assumptions."""
    vec = lambda s: draw(st.lists(s, min_size=n, max_size=n))  # noqa: E731
    target = TargetImpedance(vec(positive), vec(positive), vec(positive))
    samples = draw(st.integers(min_value=2, max_value=40))
    gains = LearningGains(vec(positive), vec(st.floats(0.05, 20.0)), vec(st.floats(0.05, 20.0)),
                          vec(betas), draw(st.integers(min_value=0, max_value=samples - 1)))
    grid = TrialGrid(draw(st.floats(min_value=1e-4, max_value=0.05)), samples)
    return target, gains, grid


def signals(draw, samples, n=3):
    """``(N, 5, n)`` measured X, Ẋ, F and reference X_d, Ẋ_d."""
    values = draw(st.lists(signal, min_size=samples * 5 * n, max_size=samples * 5 * n))
    return np.array(values).reshape(samples, 5, n)


def make(design, store=None, key="fuzz", limits=None):
    target, gains, grid = design
    return LearningImpedanceController(target, gains, grid, reference=None, key=key,
                                       store=MemoryStore() if store is None else store,
                                       limits=limits)


def run_trial(ctrl, sig):
    out = []
    for j in range(ctrl.grid.samples):
        x, xd_, f, r, rd = sig[j]
        y_before = ctrl.y.copy()
        T, z, m = ctrl.step(x, xd_, f, r, rd)
        out.append((y_before, T.copy(), z.copy(), m.copy()))
    return out


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_identity_18_with_the_cores_z_and_compensator(data):
    target, gains, grid = design = data.draw(designs())
    sig = signals(data.draw, grid.samples)
    ctrl = make(design)
    lp, lv, lr = compensator_gains(target, gains)
    edd = np.array(data.draw(st.lists(signal, min_size=3, max_size=3)))
    for j, (y, T, z, m) in enumerate(run_trial(ctrl, sig)):
        x, xdot, f, r, rdot = sig[j]
        e, ed = r - x, rdot - xdot
        np.testing.assert_allclose(z, gains.a * e + ed + y, rtol=1e-12, atol=1e-12)     # (15)
        np.testing.assert_allclose(T, gains.k1 * z + m, rtol=1e-12, atol=1e-9)          # (13)
        ydot = compensator_derivative(gains.alpha, lp, lv, lr, y, e, ed, f)           # (16)
        zdot = gains.a * ed + edd + ydot                                              # (17)
        w = impedance_error(target, e, ed, edd, f)                                    # (9)
        scale = 1.0 + np.abs(target.inertia * zdot) + np.abs(target.inertia * gains.alpha * z)
        assert np.all(np.abs(w - target.inertia * (zdot + gains.alpha * z)) <= 1e-9 * scale)  # (18)


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_the_committed_update_is_exactly_14_with_the_lead(data):
    target, gains, grid = design = data.draw(designs())
    store = MemoryStore()
    ctrl = make(design, store)
    m = np.zeros((grid.samples, 3))
    for _ in range(2):
        zs = np.array([z for _, _, z, _ in run_trial(ctrl, signals(data.draw, grid.samples))])
        m_next = store.peek("fuzz").feedforward
        lead_idx = np.minimum(np.arange(grid.samples) + gains.lead, grid.samples - 1)
        np.testing.assert_array_equal(m_next, m + gains.beta * gains.k1 * zs[lead_idx])
        np.testing.assert_array_equal(m_next, learning_update(m, zs, gains.learning_gain, gains.lead))
        m = m_next.copy()
        ctrl.next_trial()
    assert store.peek("fuzz").trials == 2 and store.peek("fuzz").updates == 2


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_no_state_leaks_between_instances_keys_and_stores(data):
    design = data.draw(designs())
    samples = design[2].samples
    sig_a, sig_b = signals(data.draw, samples), signals(data.draw, samples)
    # alone, each in its own store
    alone = {}
    for key, sig in (("a", sig_a), ("b", sig_b)):
        c = make(design, key=key)
        run_trial(c, sig)
        alone[key] = c.store.peek(key).feedforward.copy()
    # together: one store, interleaved samples, a third instance re-created under key a
    shared = MemoryStore()
    a, b = make(design, shared, "a"), make(design, shared, "b")
    order = data.draw(st.lists(st.booleans(), min_size=2 * samples, max_size=2 * samples))
    ja = jb = 0
    for pick_a in order:
        if (pick_a and ja < samples) or jb >= samples:
            a.step(*sig_a[ja])
            ja += 1
        elif jb < samples:
            b.step(*sig_b[jb])
            jb += 1
    np.testing.assert_array_equal(shared.peek("a").feedforward, alone["a"])
    np.testing.assert_array_equal(shared.peek("b").feedforward, alone["b"])
    again = make(design, shared, "a")            # what fmi2Reset builds
    np.testing.assert_array_equal(again.profile.feedforward, alone["a"])
    assert again.sample == 0 and np.all(again.y == 0.0)


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_the_torque_limit_always_holds(data):
    design = data.draw(designs())
    limit = data.draw(st.lists(st.floats(0.0, 50.0), min_size=3, max_size=3))
    ctrl = make(design, limits=SafetyLimits(limit, [0.0] * 3))
    bound = np.where(np.array(limit) > 0, limit, np.inf)
    for _, T, _, _ in run_trial(ctrl, signals(data.draw, design[2].samples)):
        assert np.all(np.abs(T) <= bound)
    assert np.all(np.abs(ctrl.store.peek("fuzz").feedforward) <= bound)


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_a_bad_sample_anywhere_leaves_the_store_untouched(data):
    design = data.draw(designs())
    samples = design[2].samples
    store = MemoryStore()
    ctrl = make(design, store)
    sig = signals(data.draw, samples)
    j, k, i = (data.draw(st.integers(0, samples - 1)), data.draw(st.integers(0, 4)),
               data.draw(st.integers(0, 2)))
    sig[j, k, i] = data.draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    with pytest.raises(SignalError):
        run_trial(ctrl, sig)
    assert store.peek("fuzz") is None and not ctrl.completed


# -- the FMU through fmpy ------------------------------------------------------------------
@pytest.fixture(scope="module")
def fmu_slave(fmus, tmp_path_factory):
    path = str(fmus["controller"])
    md = read_model_description(path)
    logger = _Logger("fuzz-fmu")
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fuzz-fmu")
    slave.instantiate(callbacks=logger.callbacks, loggingOn=True)
    yield slave, md, logger, tmp_path_factory.mktemp("fuzz")
    slave.terminate()
    slave.freeInstance()


WILD_REAL = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                      st.floats(-10.0, 10.0), st.sampled_from([0.0, -0.0, 1e308, -1e-300]))
WILD_INT = st.one_of(st.integers(-2**31, 2**31 - 1), st.integers(-3, 300))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_fmu_parameters_and_inputs_never_crash_the_host(fmu_slave, data):
    slave, md, logger, tmp = fmu_slave
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    params = controller_parameters(default_scenario().with_overrides({"trial": {"samples": 20}}), True)
    params["memory_file"] = ""
    names = sorted(n for n, v in ((v.name, v) for v in md.modelVariables) if v.causality == "parameter")
    for name in data.draw(st.lists(st.sampled_from(names), max_size=4, unique=True)):
        kind = types[name]
        if kind == "Real":
            params[name] = data.draw(WILD_REAL)
        elif kind == "Integer" and name == "samples":    # a valid 10^7 would only be slow
            params[name] = data.draw(st.one_of(st.integers(-3, 300),
                                               st.sampled_from([2**31 - 1, -2**31, 10_000_001])))
        elif kind == "Integer":
            params[name] = data.draw(WILD_INT)
        elif kind == "Boolean":
            params[name] = data.draw(st.booleans())
        else:
            params[name] = data.draw(st.sampled_from(
                ["", str(tmp / "m.json"), str(tmp), str(tmp / "no" / "dir" / "m.json"),
                 str(tmp / "bad.json"), str(tmp / "\u00e9\u4e2d.json"), str(tmp / "%s%n%d.json")]))
    (tmp / "%s%n%d.json").write_text("not json")
    (tmp / "bad.json").write_text('{"format": "lic-learned-profile", "version": 1, "sha256": "0"}')
    statuses = [slave._functions["fmi2Reset"](slave.component)]
    slave.setupExperiment(startTime=0.0)
    for name, value in params.items():
        kind = types[name]
        setter = {"Real": slave.setReal, "Integer": slave.setInteger, "Boolean": slave.setBoolean,
                  "String": slave.setString}[kind]
        setter([vr[name]], [value])
    statuses.append(slave._functions["fmi2EnterInitializationMode"](slave.component))
    statuses.append(slave._functions["fmi2ExitInitializationMode"](slave.component))
    inputs = [vr[f"{s}[{i}]"] for s in ("X", "Xdot", "F") for i in (1, 2, 3)]
    outputs = [vr[f"{s}[{i}]"] for s in ("T", "z", "m") for i in (1, 2, 3)]
    h = 1.0 / 244.0
    for j in range(data.draw(st.integers(0, 25))):
        slave.setReal(inputs, data.draw(st.lists(WILD_REAL, min_size=9, max_size=9)))
        status = slave._functions["fmi2DoStep"](slave.component, j * h,
                                                data.draw(st.sampled_from([h, h, h, 0.1, -h])), 1)
        statuses.append(status)
        if status == 0:
            values = slave.getReal(outputs)
            assert all(math.isfinite(v) for v in values), (values, logger.messages[-3:])
    _SEEN.update(statuses)
    assert FATAL not in statuses, logger.messages[-5:]
    assert set(statuses) <= {0, 1, 2, 3}
    if any(s >= 2 for s in statuses):
        assert any("Error" in m for m in logger.messages[-50:])
    del logger.messages[:]


def test_the_fmu_fuzzing_reached_good_and_bad_steps():
    """The examples above include steps answered fmi2OK and steps answered fmi2Discard."""
    if not _SEEN:
        pytest.skip("the FMU fuzz test did not run")
    assert {0, 2} <= _SEEN


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 4000), flips=st.lists(st.tuples(st.integers(0, 4000), st.integers(0, 255)),
                                                 max_size=3))
def test_a_mangled_memory_file_only_ever_raises_memory_file_error(tmp_path_factory, cut, flips):
    from lic_controller.memory import LearnedProfile, MemoryFileError, read_profile_file, write_profile_file
    path = tmp_path_factory.mktemp("mangle") / "m.json"
    write_profile_file(str(path), LearnedProfile(np.arange(60.0).reshape(20, 3), 0.01, 3, 2))
    data = bytearray(path.read_bytes())
    for i, b in flips:
        data[i % len(data)] = b
    data = data[: max(1, len(data) - cut)] if cut < len(data) else data[:1]
    path.write_bytes(bytes(data))
    try:
        p = read_profile_file(str(path))
    except MemoryFileError as exc:
        assert str(path) in str(exc)
    else:       # only an untouched document (or one whose edit kept it identical) is accepted
        np.testing.assert_array_equal(p.feedforward, np.arange(60.0).reshape(20, 3))


SCENARIO_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                            st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                            st.lists(st.floats(-1e3, 1e3), max_size=4), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_any_scenario_value_is_accepted_or_refused_with_a_named_error(data):
    from lic.scenario import DEFAULT_SCENARIO, PARAMETER_ERRORS, ScenarioError
    section = data.draw(st.sampled_from(sorted(k for k, v in DEFAULT_SCENARIO.items() if isinstance(v, dict))))
    key = data.draw(st.sampled_from(sorted(DEFAULT_SCENARIO[section])))
    value = data.draw(SCENARIO_VALUES)
    try:
        default_scenario().with_overrides({section: {key: value}})
    except PARAMETER_ERRORS as exc:
        assert key in exc.name or key in str(exc), (section, key, value, str(exc))
    except ScenarioError as exc:
        assert key in str(exc), (section, key, value, str(exc))
