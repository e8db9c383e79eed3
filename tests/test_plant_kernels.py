"""The compiled kernels equal the Python kernels bit for bit; building and finding them.

``scara_plant.kernels`` translates the Python kernels into C; ``scara_plant.native``
compiles them with IEEE semantics. Both backends call the same libm, so every output of the
plant must be identical, for every method, with and without error control, on trials that
cross the plane.
"""
from __future__ import annotations

import ast
import math
import shutil

import pytest

from scara_plant import kernels, native
from scara_plant.integrators import METHODS
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant

pytestmark = pytest.mark.skipif(native.find_compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    directory = tmp_path_factory.mktemp("kernels")
    assert native.build_library(directory) is not None
    loaded = native.load_library(directory)
    assert loaded is not None and loaded.backend == "native"
    return loaded


def _torque(j):
    # down through the plane and back up, both arms moving and reversing
    return [-40.0 * math.sin(0.02 * j) + 39.24, 2.0 * math.cos(0.05 * j), -1.0 * math.sin(0.03 * j)]


SETTINGS = [(name, n, 0.0) for name in sorted(METHODS) for n in (1, 3)] + \
    [(name, 1, tol) for name, t in sorted(METHODS.items()) if t.error for tol in (1e-9, 1e-12)]
ENVIRONMENTS = {
    "plane": (ScaraParameters(), EnvironmentParameters()),
    "damped plane, no Coulomb friction on z": (
        ScaraParameters(coulomb_friction=(0.0, 0.4, 0.2)),
        EnvironmentParameters(contact_stiffness=8000.0, contact_height=-0.01, contact_damping=50.0)),
    "no plane": (ScaraParameters(coulomb_friction=0.0), EnvironmentParameters(contact_stiffness=0.0)),
}


@pytest.mark.parametrize("environment", sorted(ENVIRONMENTS))
@pytest.mark.parametrize("method, substeps, tolerance", SETTINGS)
def test_compiled_kernels_equal_the_python_kernels(compiled, environment, method, substeps,
                                                   tolerance):
    p, env = ENVIRONMENTS[environment]
    robot = ScaraParameters(**{**{f.name: getattr(p, f.name) for f in p.__dataclass_fields__.values()},
                               "integrator": method, "substeps": substeps, "tolerance": tolerance})
    plants = [ScaraPlant(robot, env, kernels=k) for k in (native.python_kernels(), compiled)]
    crossings, above = 0, True
    for j in range(500):
        outputs = []
        for plant in plants:
            plant.set_torque(_torque(j))
            qdd = plant.acceleration
            plant.step(1.0 / 244.0)
            outputs.append((qdd, plant.q, plant.qd, plant.force))
        assert outputs[0] == outputs[1], j
        crossings += above != (plants[0].q[0] >= env.contact_height)
        above = plants[0].q[0] >= env.contact_height
    assert crossings >= 2 or env.contact_stiffness == 0.0


def test_a_library_of_other_sources_is_not_used(compiled, tmp_path):
    """The library's name and its compiled-in digest belong to the kernels' sources: a file
    under the expected name built from other sources is ignored."""
    other = native.build_library(tmp_path / "other", methods=[METHODS["rk4"]])
    target = tmp_path / native.library_name()
    shutil.copyfile(other, target)
    assert native.load_library(tmp_path) is None
    assert native.load_library(tmp_path / "nowhere") is None


def test_the_environment_can_choose_the_python_kernels(monkeypatch):
    monkeypatch.setenv(native.BACKEND_SETTING, "python")
    assert native.default_kernels().backend == "python"
    assert ScaraPlant(ScaraParameters(), EnvironmentParameters()).kernels.backend == "python"


def test_without_a_compiler_nothing_is_built(monkeypatch, tmp_path):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert native.find_compiler() is None
    assert native.build_library(tmp_path / "lib") is None
    assert not (tmp_path / "lib").exists()


def test_a_failing_compiler_is_reported(tmp_path):
    false = shutil.which("false")
    with pytest.raises(native.NativeBuildError, match="failed"):
        native.build_library(tmp_path, compiler=false)
    assert not list(tmp_path.glob("*.so"))


def test_a_rebuild_replaces_other_versions_for_its_platform(tmp_path):
    platform = native.library_name().rsplit("-", 1)[1]
    old = tmp_path / f"libscara_kernels-0000000000000000-{platform}"
    other_platform = tmp_path / "libscara_kernels-0000000000000000-darwin_arm64.so"
    old.write_bytes(b"")
    other_platform.write_bytes(b"")
    built = native.build_library(tmp_path)
    assert built.exists() and not old.exists() and other_platform.exists()
    assert native.build_library(tmp_path) == built  # nothing to do the second time


@pytest.mark.parametrize("source", ["x = y ** 2", "x = [y]", "while y:\n    y = 0.0",
                                    "x = math.cos(y)", "x = 1e400"])
def test_the_translator_refuses_what_it_cannot_translate(source):
    fn = ast.parse(f"def f(buf):\n    y = buf[0]\n" + "\n".join("    " + line for line in
                                                              source.splitlines()))
    with pytest.raises(ValueError, match="no C for"):
        kernels._C(fn.body[0], set()).function("int f(double *buf)")


@pytest.mark.parametrize("method", sorted(METHODS))
def test_a_state_out_of_range_is_an_error_in_both_backends(compiled, method):
    """A torque far out of any physical range drives the state to inf: both backends raise
    PlantStateError at the same sample, never hand on NaN silently."""
    from scara_plant.plant import PlantStateError
    robot = ScaraParameters(integrator=method, tolerance=0.0)
    failed_at = []
    for k in (native.python_kernels(), compiled):
        plant = ScaraPlant(robot, EnvironmentParameters(), kernels=k)
        with pytest.raises(PlantStateError, match="not finite"):
            for j in range(100):
                plant.step(1.0 / 244.0, [1e300, -1e300, 1e300])
        failed_at.append(j)
    assert failed_at[0] == failed_at[1] < 99
