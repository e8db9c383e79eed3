"""The FMUs load and run in FMI hosts that are not Python processes (fmu_loader).

- ``ecos simulate`` (the C++ command-line engine of the ecospy wheel), a subprocess with no
  LD_PRELOAD, runs each FMU alone for one trial and the exported ``.ssp`` for one trial; the
  ``.ssp`` run's CSV equals our orchestrator (Jacobi) to the CSV's 6 printed decimals
  (ecos writes fixed-point ``%f``; |ecos - round(ours, 6)| <= 1e-9). A plain pythonfmu FMU
  crashes there (the problem the loader solves).
- A minimal C host (tests/c_host/fmi2_host.c, compiled against the standard's headers)
  runs three controller trials with fmi2Reset between them: the trial index advances and
  the learned feedforward changes, so the memory persists in a non-Python process.
- A missing Python, a wrong resources/python-library.txt, or a Python without numpy make
  fmi2Instantiate return NULL with a message that says what was tried and how to fix it;
  neither the C host nor ecos crashes.
- A virtualenv given by LIC_FMU_PYTHON_LIBRARY or resources/python-library.txt is used.
- Without a C compiler ``lic build`` still builds the plain pythonfmu FMUs and says they
  need a Python host.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import fmu_loader
from lic.master import CoSimulation
from lic.scenario import default_scenario
from lic_controller.memory import default_store

ROOT = Path(__file__).resolve().parents[1]
HOST_SOURCE = ROOT / "tests" / "c_host" / "fmi2_host.c"
TOL = 1e-9
SSP_SAMPLES = 1200          # 4.9 s: free motion, then contact from about 2.9 s on
SSP_STEP = 0.004098361      # 1/244 s rounded to a whole nanosecond (as the .ssp tests)
HOST_SAMPLES = 200


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "LIC_FMU_PYTHON_LIBRARY", "PYTHONHOME")}
    env.update(extra)
    return env


def _died_of_signal(proc) -> bool:
    return proc.returncode < 0 or proc.returncode >= 128


@pytest.fixture(scope="module")
def ecos(tmp_path_factory):
    """The ecos executable of the ecospy wheel (copied: the wheel ships it without +x)."""
    import ecospy
    src = Path(ecospy.__file__).parent / "binaries" / "ecos"
    dst = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copy2(src, dst)
    dst.chmod(0o755)
    return dst


def run_ecos(ecos, path, cwd, stop, step, *args, env=None):
    cmd = [str(ecos), "simulate", "--path", str(path), "--stopTime", repr(stop),
           "--stepSize", repr(step), *args]
    return subprocess.run(cmd, cwd=cwd, env=env or _clean_env(), capture_output=True, text=True,
                          timeout=300)


def read_ecos_csv(path):
    import pandas as pd
    return pd.read_csv(path, sep=r",\s+", engine="python")


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    """tests/c_host/fmi2_host.c compiled with the machine's C compiler and fmpy's copy of
    the FMI 2.0 standard headers."""
    import fmpy
    compiler = fmu_loader.find_compiler()
    assert compiler, "the loader tests need a C compiler"
    out = tmp_path_factory.mktemp("host") / "fmi2_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([compiler, "-O1", "-Wall", "-I", str(headers), "-o", str(out), str(HOST_SOURCE),
                    "-ldl"], check=True)
    return out


def _unpack(fmu, dest):
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return Path(dest)


@pytest.fixture(scope="module")
def controller_dir(fmus, tmp_path_factory):
    return _unpack(fmus["controller"], tmp_path_factory.mktemp("controller"))


@pytest.fixture(scope="module")
def controller_md(fmus):
    from fmpy import read_model_description
    md = read_model_description(str(fmus["controller"]))
    return md, {v.name: v.valueReference for v in md.modelVariables}


def run_host(c_host, fmu_dir, controller_md, trials=3, steps=HOST_SAMPLES, env=None):
    md, vr = controller_md
    cmd = [str(c_host), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, str(trials),
           str(steps), repr(float(md.defaultExperiment.stepSize)), str(vr["trial"]),
           ",".join(str(vr[f"m[{i}]"]) for i in (1, 2, 3)), str(vr["samples"])]
    return subprocess.run(cmd, env=env or _clean_env(), capture_output=True, text=True, timeout=120)


def host_trials(stdout):
    """``[(trial index, feedforward sum)]`` from the C host's output lines."""
    return [(int(m.group(1)), float(m.group(2)))
            for m in re.finditer(r"^trial=\d+ index=(-?\d+) feedforward=(\S+)$", stdout, re.M)]


# -- the FMUs carry the native layer ----------------------------------------------------------
@pytest.mark.parametrize("role, requires", [("controller", ["numpy"]), ("plant", ["numpy"])])
def test_fmus_carry_the_native_layer_and_the_build_interpreter(fmus, role, requires):
    """The platform binary is our library (no pythonfmu C++ library in the FMU: it is never
    loaded where the layer is); the build record names the build interpreter and its venv."""
    with zipfile.ZipFile(fmus[role]) as z:
        names = z.namelist()
        linux = [n for n in names if n.startswith("binaries/linux64/")]
        ident = Path(linux[0]).stem
        binary = z.read(f"binaries/linux64/{ident}.so")
        config = z.read(f"resources/{fmu_loader.BUILD_FILE}").decode()
        requirements = z.read("resources/requirements.txt").decode()
    assert linux == [f"binaries/linux64/{ident}.so"]          # pythonfmu-export.so is gone
    import pythonfmu
    shipped = (Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64"
               / "libpythonfmu-export.so").read_bytes()
    assert binary != shipped and b"fmi2Instantiate" in binary and b"lic_fmi_bridge" in binary
    lines = [ln for ln in config.splitlines() if not ln.startswith("#")]
    assert f"executable={sys.executable}" in lines
    assert f"home={sys.base_prefix}" in lines
    assert f"venv={sys.prefix}" in lines                       # the tests run in a virtualenv
    assert f"library={fmu_loader.python_library()}" in lines
    assert [ln.split("=", 1)[1] for ln in lines if ln.startswith("require=")] == requires
    assert [ln for ln in requirements.splitlines() if ln and not ln.startswith("#")] == requires


# -- ecos simulate ------------------------------------------------------------------------------
def test_plain_pythonfmu_fmu_crashes_in_ecos(ecos, tmp_path):
    """The problem: pythonfmu's own binary leaves Python's symbols unresolved."""
    from pythonfmu.builder import FmuBuilder
    from lic.build import PLANT
    src = tmp_path / "src"
    src.mkdir()
    for package in PLANT.packages:   # packages and single modules (the variable mapping)
        if package.is_dir():
            shutil.copytree(package, src / package.name,
                            ignore=shutil.ignore_patterns("__pycache__", *PLANT.excluded))
        else:
            shutil.copyfile(package, src / package.name)
    plain = FmuBuilder.build_FMU(PLANT.script, dest=tmp_path,
                                 project_files=[src / p.name for p in PLANT.packages])
    assert not fmu_loader.is_embedded(plain)
    proc = run_ecos(ecos, plain, tmp_path, 0.1, SSP_STEP)
    assert _died_of_signal(proc), proc.stdout[-2000:] + proc.stderr[-2000:]


@pytest.mark.parametrize("role", ["controller", "plant"])
def test_ecos_simulate_runs_each_fmu_alone_for_one_trial(ecos, fmus, role, tmp_path):
    from fmpy import read_model_description
    exp = read_model_description(str(fmus[role])).defaultExperiment
    proc = run_ecos(ecos, fmus[role], tmp_path, float(exp.stopTime), float(exp.stepSize))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (csv,) = tmp_path.glob("*.csv")
    data = read_ecos_csv(csv)
    samples = round(float(exp.stopTime) / float(exp.stepSize))
    assert len(data) >= samples - 1
    reals = data[[c for c in data.columns if c.endswith("[REAL]")]].to_numpy()
    assert np.isfinite(reals).all()
    if role == "controller" and len(data) == samples + 1:   # the whole trial ran: committed
        assert data["instance::trial[INT]"].iloc[-1] == 1


@pytest.fixture(scope="module")
def ssp_run(ecos, fmus, tmp_path_factory):
    """One trial of the exported .ssp under ``ecos simulate`` and under our Jacobi master."""
    from lic.ssp import export_ssp
    scenario = default_scenario().with_overrides(
        {"trial": {"samples": SSP_SAMPLES, "step_size": SSP_STEP, "trials": 1}})
    d = tmp_path_factory.mktemp("ecos-ssp")
    ssp = export_ssp(scenario, d / "system.ssp", fmus=fmus)
    proc = run_ecos(ecos, ssp, d, SSP_SAMPLES * SSP_STEP, SSP_STEP, "--parameterSet", scenario.name)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    data = read_ecos_csv(d / "system.csv")
    name = "loader-ssp-ours"
    default_store.forget(name)
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                      algorithm="jacobi") as cs:
        ours = cs.run_trial(scenario, 0, float(scenario.contact_heights()[0]))
    default_store.forget(name)
    return data, ours


def _columns(data, prefix, name):
    return data[[f"{prefix}::{name}[{i}][REAL]" for i in (1, 2, 3)]].to_numpy()


def test_ecos_simulate_ssp_matches_ours_jacobi(ssp_run):
    """CSV row j holds the plant's X, Xdot, F at t_j and the controller's T of sample j-1."""
    data, ours = ssp_run
    n = len(data)
    assert SSP_SAMPLES - 1 <= n <= SSP_SAMPLES + 1
    n = min(n, SSP_SAMPLES)
    for name, theirs in (("X", ours.X), ("Xdot", ours.Xdot), ("F", ours.F)):
        ecos_values = _columns(data, "plant", name)[:n]
        assert np.abs(ecos_values - np.round(theirs[:n], 6)).max() <= TOL, name
    ecos_T = _columns(data, "controller", "T")[1:n]
    assert np.abs(ecos_T - np.round(ours.T[:n - 1], 6)).max() <= TOL
    assert np.abs(ours.F[:n, 0]).max() > 1.0   # the trial reaches the contact


def test_ecos_reports_a_missing_python_without_crashing(ecos, fmus, tmp_path):
    missing = tmp_path / "no-such-python"
    proc = run_ecos(ecos, fmus["controller"], tmp_path, 0.05, SSP_STEP,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=str(missing)))
    assert not _died_of_signal(proc)
    out = proc.stdout + proc.stderr
    assert f"LIC_FMU_PYTHON_LIBRARY={missing}" in out and "does not exist" in out
    assert "How to fix" in out


# -- the minimal C host -------------------------------------------------------------------------
def test_c_host_three_trials_with_reset_learn(c_host, controller_dir, controller_md):
    proc = run_host(c_host, controller_dir, controller_md)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    trials = host_trials(proc.stdout)
    assert [index for index, _ in trials] == [0, 1, 2]
    ff = [f for _, f in trials]
    assert ff[0] == 0.0 and ff[1] != 0.0 and ff[2] != ff[1]
    assert all(np.isfinite(ff))


def test_missing_python_gives_the_clear_message(c_host, controller_dir, controller_md, tmp_path):
    missing = tmp_path / "nowhere" / "libpython3.11.so.1.0"
    proc = run_host(c_host, controller_dir, controller_md,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=str(missing)))
    assert proc.returncode == 2, proc.stdout + proc.stderr   # fmi2Instantiate returned NULL
    assert "instantiate returned NULL" in proc.stdout
    log = proc.stdout
    assert re.search(r"^LOG 3 logStatusError: ", log, re.M)   # through the host's logger, fmi2Error
    assert f"LIC_FMU_PYTHON_LIBRARY={missing}" in log and "does not exist" in log
    assert "How to fix" in log and "requirements.txt" in log


def test_virtualenv_in_the_environment_variable(c_host, controller_dir, controller_md):
    assert sys.prefix != sys.base_prefix, "the tests run in a virtualenv"
    proc = run_host(c_host, controller_dir, controller_md, trials=2, steps=50,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=sys.prefix))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [i for i, _ in host_trials(proc.stdout)] == [0, 1]


def test_python_library_txt_beside_the_resources(c_host, fmus, controller_md, tmp_path):
    fmu = tmp_path / "controller.fmu"
    shutil.copy(fmus["controller"], fmu)
    fmu_loader.set_python(fmu, tmp_path / "missing-venv")
    proc = run_host(c_host, _unpack(fmu, tmp_path / "bad"), controller_md)
    assert proc.returncode == 2
    assert "python-library.txt: " in proc.stdout and "missing-venv" in proc.stdout
    fmu_loader.set_python(fmu, sys.prefix)
    proc = run_host(c_host, _unpack(fmu, tmp_path / "good"), controller_md, trials=2, steps=50)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [i for i, _ in host_trials(proc.stdout)] == [0, 1]


def _python_without_numpy():
    """A Python prefix with a shared library and no numpy (Debian's /usr python), or None."""
    for prefix in ("/usr",):
        try:
            out = subprocess.run([f"{prefix}/bin/python3", "-c",
                                  "import importlib.util, sysconfig, os; "
                                  "print(importlib.util.find_spec('numpy') is None, "
                                  "os.path.join(sysconfig.get_config_var('LIBDIR'), "
                                  "sysconfig.get_config_var('INSTSONAME')))"],
                                 capture_output=True, text=True, timeout=30).stdout.split()
        except OSError:
            continue
        if len(out) == 2 and out[0] == "True" and Path(out[1]).is_file():
            return prefix
    return None


def test_python_without_numpy_gives_the_clear_message(c_host, controller_dir, controller_md):
    prefix = _python_without_numpy()
    if prefix is None:
        pytest.skip("no Python without numpy with a shared library on this machine")
    proc = run_host(c_host, controller_dir, controller_md,
                    env=_clean_env(LIC_FMU_PYTHON_LIBRARY=prefix))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "cannot import: numpy (ModuleNotFoundError" in proc.stdout
    assert "How to fix" in proc.stdout


# -- building without a compiler ----------------------------------------------------------------
def test_build_without_a_c_compiler_gives_plain_fmus(tmp_path):
    """No cc/gcc on PATH and no CC: the plain pythonfmu FMUs with the Python kernels (none
    of the libraries an earlier build left in the packages), and a message saying so."""
    import lic_controller.native
    import scara_plant.native
    for kernels in (lic_controller.native, scara_plant.native):
        if kernels.find_compiler():   # as after a build with a compiler
            assert kernels.build_library() is not None
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    env = _clean_env(PATH=str(empty))
    env.pop("CC", None)
    code = ("import sys, fmu_loader; assert fmu_loader.find_compiler() is None, fmu_loader.find_compiler(); "
            "from lic.build import build_fmus; print(build_fmus(sys.argv[1]))")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], env=env,
                          capture_output=True, text=True, timeout=300)
    if "AssertionError" in proc.stderr and "find_compiler" in proc.stderr:
        pytest.skip("sysconfig's CC is an absolute path to a compiler on this machine")
    assert proc.returncode == 0, proc.stderr
    assert "no C compiler found" in proc.stderr and "needs a Python FMI host" in proc.stderr
    assert proc.stderr.count("runs its kernels as Python") == 2
    for name in ("LearningImpedanceController", "ScaraPlant"):
        assert not fmu_loader.is_embedded(tmp_path / "out" / f"{name}.fmu")
        with zipfile.ZipFile(tmp_path / "out" / f"{name}.fmu") as z:
            assert not [n for n in z.namelist() if "/_native/" in n]
