"""Which Python the FMUs run in, and what each host says when that Python lacks numpy.

- A virtualenv named by ``LIC_FMU_PYTHON_LIBRARY`` (or recorded by the build) is used as a
  venv: its site-packages first, the base interpreter's dropped unless the venv includes
  them (``include-system-site-packages``): numpy is imported from the venv, and a venv
  without numpy does not borrow the base's (C host, the layer's log line with logging on).
- In a Python host (ecospy, libcosimpy) whose Python lacks numpy, fmi2Instantiate refuses
  with a message naming that Python and how to install numpy into it; it does not suggest
  ``LIC_FMU_PYTHON_LIBRARY``, which a Python host never uses. ecospy goes on with the NULL
  instance (every call answers fmi2Error); libcosimpy 0.0.6 does not check it (docs/hosts.md).
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import subprocess
import sys
import sysconfig

import pytest

from test_loader import _clean_env, c_host, controller_dir, controller_md, host_trials, run_host  # noqa: F401

BASE_PYTHON = Path(sys.base_prefix) / "bin" / f"python{sys.version_info.major}.{sys.version_info.minor}"
VENV_SITE = Path(sysconfig.get_paths()["purelib"])
BASE_SITE = Path(sysconfig.get_paths(vars={"base": sys.base_prefix, "platbase": sys.base_prefix})["purelib"])


def make_venv(path, system_site=False):
    cmd = [str(BASE_PYTHON), "-m", "venv", "--without-pip", str(path)]
    if system_site:
        cmd.insert(3, "--system-site-packages")
    subprocess.run(cmd, check=True, timeout=120)
    return path


def layer_line(stdout):
    """The layer's "native FMI layer of fmu_loader, in Python ..." log line (logging on)."""
    line = next((ln for ln in stdout.splitlines() if "native FMI layer of fmu_loader, in Python" in ln), None)
    assert line, stdout[-3000:]
    path = re.search(r"sys\.path = (\[.*\])", line).group(1)
    return line, eval(path)   # noqa: S307 - a list of str literals written by the layer


@pytest.fixture(scope="module")
def base_has_numpy():
    proc = subprocess.run([str(BASE_PYTHON), "-c", "import numpy"], capture_output=True)
    if proc.returncode != 0:
        pytest.skip("the base interpreter has no numpy: nothing to borrow")


def test_the_named_venv_comes_first(c_host, controller_dir, controller_md, base_has_numpy):
    assert sys.prefix != sys.base_prefix, "the tests run in a virtualenv"
    proc = run_host(c_host, controller_dir, controller_md, trials=2, steps=20,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=sys.prefix, FMI2_HOST_LOGGING="1"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    line, path = layer_line(proc.stdout)
    assert f"numpy {__import__('numpy').__version__} from {VENV_SITE / 'numpy'}" in line, line
    assert str(VENV_SITE) in path and str(BASE_SITE) not in path, path
    assert f"prefix {os.path.realpath(sys.prefix)}" in line


def test_the_build_records_venv_is_used_as_a_venv(c_host, controller_dir, controller_md, base_has_numpy):
    proc = run_host(c_host, controller_dir, controller_md, trials=1, steps=20,
                    env=_clean_env(FMI2_HOST_LOGGING="1"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    line, path = layer_line(proc.stdout)
    assert f"from {VENV_SITE / 'numpy'}" in line and str(BASE_SITE) not in path, line


def test_a_venv_without_numpy_does_not_borrow_the_bases(c_host, controller_dir, controller_md,
                                                        base_has_numpy, tmp_path):
    venv = make_venv(tmp_path / "no-numpy")
    proc = run_host(c_host, controller_dir, controller_md, env=_clean_env(LIC_FMU_PYTHON_LIBRARY=str(venv)))
    assert proc.returncode == 2, proc.stdout + proc.stderr          # fmi2Instantiate: NULL
    assert "cannot import: numpy (ModuleNotFoundError" in proc.stdout
    assert f"LIC_FMU_PYTHON_LIBRARY={venv}" in proc.stdout and "How to fix" in proc.stdout


def test_a_virtualenv_activated_in_the_hosts_shell_lends_nothing(c_host, controller_dir,
                                                                 controller_md, base_has_numpy,
                                                                 tmp_path):
    """A C host started from a shell whose PATH begins with another venv's bin/ (one with
    numpy: this test's own): the named venv without numpy is still refused, and the layer's
    Python does not take that venv's site-packages or its python3 as sys.executable."""
    venv = make_venv(tmp_path / "no-numpy")
    path = f"{Path(sys.prefix) / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"
    proc = run_host(c_host, controller_dir, controller_md,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=str(venv), PATH=path,
                                   VIRTUAL_ENV=sys.prefix, FMI2_HOST_LOGGING="1"))
    assert proc.returncode == 2, proc.stdout + proc.stderr          # fmi2Instantiate: NULL
    assert "cannot import: numpy (ModuleNotFoundError" in proc.stdout
    assert str(VENV_SITE) not in proc.stdout and f"executable {sys.prefix}" not in proc.stdout


def test_a_venv_with_the_system_site_packages_puts_its_own_first(c_host, controller_dir, controller_md,
                                                                 base_has_numpy, tmp_path):
    venv = make_venv(tmp_path / "with-system", system_site=True)
    proc = run_host(c_host, controller_dir, controller_md, trials=1, steps=20,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=str(venv), FMI2_HOST_LOGGING="1"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    line, path = layer_line(proc.stdout)
    own = str(venv.resolve() / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages")
    assert own in path and str(BASE_SITE) in path and path.index(own) < path.index(str(BASE_SITE)), path
    assert f"from {BASE_SITE / 'numpy'}" in line                    # from the base, as allowed


# -- Python hosts without numpy -------------------------------------------------------------------
ECOSPY = """
import sys
from ecospy import EcosSimulation
from ecospy.EcosSimulationStructure import EcosSimulationStructure
structure = EcosSimulationStructure()
structure.add_model("controller", sys.argv[1])
sim = EcosSimulation(structure=structure, step_size=1 / 244)
sim.init()
sim.step(10)
sim.terminate()
sim.free()
print("ecospy went on")
"""
LIBCOSIMPY = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_step_size(4098361)
ex.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="controller"))
"""


@pytest.fixture(scope="module")
def venv_without_numpy(tmp_path_factory):
    """ecospy and libcosimpy (what ``pip install ecospy libcosimpy`` gives) and no numpy."""
    venv = make_venv(tmp_path_factory.mktemp("hosts") / "engines-only")
    site = venv / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    for package in ("ecospy", "libcosimpy"):
        (site / package).symlink_to(VENV_SITE / package)
    assert subprocess.run([str(venv / "bin" / "python"), "-c", "import numpy"], capture_output=True).returncode
    return venv


@pytest.mark.parametrize("host, script", [("ecospy", ECOSPY), ("libcosimpy", LIBCOSIMPY)])
def test_a_python_host_without_numpy_is_told_to_install_it_there(fmus, venv_without_numpy, host, script,
                                                                tmp_path):
    python = venv_without_numpy / "bin" / "python"
    proc = subprocess.run([str(python), "-c", script, str(fmus["controller"])], cwd=tmp_path,
                          env=_clean_env(), capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert f"0. the Python of this process: {python}" in out, out[-3000:]
    assert "cannot import: numpy (ModuleNotFoundError" in out
    assert f"How to fix: this host is a Python process" in out and f"{python} -m pip install numpy" in out
    assert "set the environment variable LIC_FMU_PYTHON_LIBRARY" not in out
    if host == "ecospy":
        assert proc.returncode == 0 and "ecospy went on" in out        # the NULL instance refuses calls
