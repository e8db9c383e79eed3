"""The controller's per-sample kernel: compiled and Python forms equal bit for bit, equal to
the law's readable functions, and found only when built from the package's sources.

``lic_controller.step_kernel`` holds the kernel once, in the subset of Python that
``lic_controller.ctranslate`` turns into C; ``lic_controller.native`` compiles it. Every
output, the state and the faults of both backends must be identical, with and without the
built-in reference, with and without a torque limit and a divergence bound.
"""
from __future__ import annotations

import ast
import math
import shutil

import numpy as np
import pytest

from lic_controller import ctranslate, native, step_kernel
from lic_controller.controller import DivergenceError, LearningImpedanceController, SignalError
from lic_controller.law import compensator_discretization, compensator_gains, compensator_step
from lic_controller.memory import MemoryStore
from lic_controller.parameters import SafetyLimits, TrialGrid, paper_gains, paper_target_impedance
from lic_controller.reference import ReferenceTrajectory

pytestmark = pytest.mark.skipif(native.find_compiler() is None, reason="no C compiler")
GRID = TrialGrid(1.0 / 244.0, 300)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    directory = tmp_path_factory.mktemp("controller-kernel")
    assert native.build_library(directory) is not None
    loaded = native.load_library(directory)
    assert loaded is not None and loaded.backend == "native"
    return loaded


def _controller(kernel, builtin: bool, limits: SafetyLimits | None, key: str):
    reference = ReferenceTrajectory() if builtin else None
    return LearningImpedanceController(paper_target_impedance(), paper_gains(), GRID,
                                       reference=reference, key=key, store=MemoryStore(),
                                       limits=limits, kernel=kernel)


def _signals(seed: int, samples: int):
    """Measurements near the reference with jumps, and a reference of their own."""
    rng = np.random.default_rng(seed)
    xd, xd_dot, _ = ReferenceTrajectory().sample(GRID.times())
    x = xd[:samples] + rng.normal(scale=[5e-3, 2e-2, 2e-2], size=(samples, 3))
    v = xd_dot[:samples] + rng.normal(scale=[0.1, 0.3, 0.3], size=(samples, 3))
    f = np.abs(rng.normal(scale=20.0, size=(samples, 3))) * [1.0, 0.0, 0.0]
    return x, v, f, xd[:samples] + 1e-3, xd_dot[:samples]


LIMITS = {"none": None,
          "torque limit": SafetyLimits([40.0, 0.5, 0.0], [0.0, 0.0, 0.0]),
          "divergence bound": SafetyLimits([0.0, 0.0, 0.0], [0.02, 0.0, 0.05])}


@pytest.mark.parametrize("limits", sorted(LIMITS))
@pytest.mark.parametrize("builtin", [True, False], ids=["built-in reference", "reference inputs"])
def test_compiled_kernel_equals_the_python_kernel(compiled, limits, builtin):
    x, v, f, r, rd = _signals(3, GRID.samples)
    runs = []
    for kernel in (native.python_kernel(), compiled):
        c = _controller(kernel, builtin, LIMITS[limits], f"kernel-{kernel.backend}")
        out, fault = [], None
        for j in range(GRID.samples):
            try:
                T, z, m = c.step(x[j], v[j], f[j], r[j], rd[j])
            except SignalError as exc:
                fault = (j, type(exc), str(exc))
                break
            out.append((T.tolist(), z.tolist(), m.tolist(), c.y.tolist(), c.saturated,
                        c.saturated_samples))
        runs.append((out, fault, c.z_record.copy(), c.completed))
    (a, fault_a, za, done_a), (b, fault_b, zb, done_b) = runs
    assert a == b and fault_a == fault_b and done_a == done_b
    np.testing.assert_array_equal(za, zb)
    if limits == "torque limit":
        assert a[-1][5] > 0            # the limit was reached in some samples
    if limits == "divergence bound":
        assert fault_a is not None and fault_a[1] is DivergenceError


@pytest.mark.parametrize("bad", ["nan X", "inf F", "huge"])
def test_both_backends_refuse_a_sample_alike(compiled, bad):
    """A non-finite input, or inputs so large that the output overflows: the same fault and
    message, and nothing of the sample kept (y, the sample index, the record)."""
    x, v, f, _, _ = _signals(5, 3)
    x, f = x.copy(), f.copy()
    if bad == "nan X":
        x[1, 2] = math.nan
    elif bad == "inf F":
        f[1, 0] = math.inf
    else:
        v[1] = 5e307              # finite, and so is their sum; k1 z is not
    results = []
    for kernel in (native.python_kernel(), compiled):
        c = _controller(kernel, True, None, f"refuse-{kernel.backend}")
        c.step(x[0], v[0], f[0])
        y = c.y.copy()
        with pytest.raises(SignalError) as info:
            c.step(x[1], v[1], f[1])
        assert c.sample == 1 and np.array_equal(c.y, y) and not c.z_record[1].any()
        results.append(str(info.value))
    assert results[0] == results[1]
    assert ("non-finite input" if bad != "huge" else "non-finite output") in results[0]


def test_the_kernel_is_the_law_15_13_16():
    """One sample of the kernel against the readable functions of lic_controller.law (the
    compensator's Γ folded into its gains changes the rounding only)."""
    target, gains = paper_target_impedance(), paper_gains()
    c = _controller(native.python_kernel(), False, None, "law")
    rng = np.random.default_rng(11)
    lp, lv, lr = compensator_gains(target, gains)
    phi, gamma = compensator_discretization(gains.alpha, GRID.step_size)
    for _ in range(20):
        x, v, f, r, rd = (rng.normal(size=3) for _ in range(5))
        y = c.y
        T, z, m = c.step(x, v, f, r, rd)
        e, ed = r - x, rd - v
        np.testing.assert_allclose(z, gains.a * e + ed + y, rtol=1e-14)          # (15)
        np.testing.assert_allclose(T, gains.k1 * z + m, rtol=1e-14)              # (13), (22)
        np.testing.assert_allclose(c.y, compensator_step(phi, gamma, lp, lv, lr, y, e, ed, f),
                                   rtol=1e-12, atol=1e-15)                      # (16)


def test_a_library_of_other_sources_is_not_used(compiled, tmp_path, monkeypatch):
    """The library's name and its compiled-in digest belong to the kernel's sources."""
    built = native.build_library(tmp_path / "real")
    target = tmp_path / native.library_name()
    shutil.copyfile(built, target)
    monkeypatch.setattr(native, "_digest", lambda: "0" * 64)
    monkeypatch.setattr(native, "library_name", lambda: target.name)
    assert native.load_library(tmp_path) is None          # digest differs
    assert native.load_library(tmp_path / "nowhere") is None


def test_the_environment_can_choose_the_python_kernel(monkeypatch):
    monkeypatch.setenv(native.BACKEND_SETTING, "python")
    assert native.default_kernel().backend == "python"
    c = LearningImpedanceController(paper_target_impedance(), paper_gains(), GRID,
                                    reference=ReferenceTrajectory(), store=MemoryStore())
    assert c.kernel.backend == "python"


def test_without_a_compiler_nothing_is_built(monkeypatch, tmp_path):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert native.find_compiler() is None
    assert native.build_library(tmp_path / "lib") is None
    assert not (tmp_path / "lib").exists()


def test_a_failing_compiler_is_reported(tmp_path):
    with pytest.raises(native.NativeBuildError, match="failed"):
        native.build_library(tmp_path, compiler=shutil.which("false"))
    assert not list(tmp_path.glob("*.so"))


def test_a_buffer_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="array.array"):
        LearningImpedanceController(paper_target_impedance(), paper_gains(), GRID,
                                    store=MemoryStore(), buffer=step_kernel.new_buffer(2))


@pytest.mark.parametrize("source", ["x = y ** 2", "x = [y]", "while y:\n    y = 0.0",
                                    "x = math.cos(y)", "x = 1e400", "x = buf[0.5]",
                                    "x = buf[0:2]", "buf = 1.0"])
def test_the_translator_refuses_what_it_cannot_translate(source):
    text = "def f(buf):\n    y = buf[0]\n" + "\n".join("    " + line for line in
                                                    source.splitlines()) + "\n    return 0\n"
    with pytest.raises(ValueError, match="ctranslate"):
        ctranslate.translate(text)


def test_the_translator_types_locals_and_keeps_the_order_of_operations():
    source = ("def f(buf, out):\n    n = int(buf[0])\n    s = 0.0\n    for i in range(n):\n"
              "        s = s + buf[1 + i] * buf[2 + i] - buf[3]\n    out[n - 1] = s\n    return n\n")
    c = ctranslate.translate(source)["f"]
    assert "int i, n;" in c and "double s;" in c
    assert "s = ((s + (buf[(1 + i)] * buf[(2 + i)])) - buf[3]);" in c
    assert ast.parse(source)  # the same text runs as Python
