"""Performance benchmarks of one trial and of a learning run, side by side.

Run from the project folder (FMUs are built into ``build/`` first if needed)::

    .venv/bin/python benchmarks/run.py                 # all of them, 5 repetitions
    .venv/bin/python benchmarks/run.py --reps 9 --json benchmarks/results.json
    .venv/bin/python benchmarks/run.py --only 1,2,3    # a subset
    .venv/bin/python benchmarks/run.py --only 1,2 --samples 100000   # longer trials
    .venv/bin/python benchmarks/run.py --from-json benchmarks/results.json --markdown

The benchmarks:

1. one trial of the default scenario through the two FMUs with the fmpy master
   (:class:`lic.master.CoSimulation`, recording on): the wall time of ``run_trial``,
   reset, parameters and initialisation included; beside it the *floor* of such a trial
   (``benchmarks/floor.py``): a bare FMU pair with the same step variables whose ``doStep``
   does nothing, stepped by the same loop with the same 7 FMI calls a sample --
   ``pythonfmu_floor`` built by pythonfmu alone (its C++ binary: pythonfmu's own call
   cost), ``native_floor`` with this project's native FMI layer, as ``lic build`` builds
   the real FMUs; ratio (1)/floor;
2. the same trial in-process on the same cores without FMI
   (:func:`lic.reference_run.run_trial_in_process`); ratio (1)/(2); and whether the records
   of (1) and (2) are bit-identical (``check``);
3. the same two FMUs stepped by ``ecospy`` (ecos, a C++ engine) with its own connections and
   no recording (reset, initialisation and ``N`` steps), and by ``libcosimpy`` (libcosim;
   no reset: a new execution, instantiation included, every trial);
4. a 30-trial ``lic run`` as a subprocess (FMUs already built), wall time and peak memory
   (maximum resident set size of the child, from ``os.wait4``);
5. a cProfile summary of one FMU trial: shares of plant arithmetic, controller arithmetic,
   FMI calls (ctypes + pythonfmu's C++ wrapper), the pythonfmu/adapter Python side, and the
   master loop; the cost of a bare pythonfmu call (an FMU that does nothing,
   ``benchmarks/bare_fmu``); and (5b) the same split without a profiler, which inflates
   small Python functions: the trial's process time against the plant and controller cores
   replaying the trial and the floor of the trial's FMI calls on the native layer.

Benchmarks 1-3 run interleaved (1, floors, 2, 3, 1, floors, 2, 3, ...) so that a noisy
shared machine slows them alike; each figure is the median of the repetitions, and the
ratios are of medians (wall time, and in brackets process time). Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))   # floor.py
BARE_FMU_SOURCE = ROOT / "benchmarks" / "bare_fmu" / "BareSlave.py"

GOALS = {
    "ratio_fmu_over_floor": 2.0,       # the FMU trial against pythonfmu's own call floor
    "in_process_trial_s": 0.03,
    "lic_run_30_wall_s": 3.0,
    "lic_run_30_peak_mb": 300.0,
}


def _median(values):
    return statistics.median(values) if values else float("nan")


# -- 1: the fmpy master ---------------------------------------------------------------------
class FmuTrial:
    """Benchmark 1: one trial through the FMUs with :class:`lic.master.CoSimulation`."""

    name = "fmu"

    def __init__(self, scenario, paths):
        from lic.master import CoSimulation
        self.scenario = scenario
        self.heights = scenario.contact_heights()
        self.cosim = CoSimulation(paths["controller"], paths["plant"],
                                  controller_name=f"bench-fmu-{os.getpid()}",
                                  algorithm=scenario.master)
        self.k = 0
        self.records = []   # trial k's record (compared with the in-process run's)

    def __call__(self) -> float:
        k = self.k % len(self.heights)
        start, cpu = time.perf_counter(), time.process_time()
        rec = self.cosim.run_trial(self.scenario, self.k, self.heights[k])
        elapsed = time.perf_counter() - start, time.process_time() - cpu
        self.records.append(rec)
        self.k += 1
        return elapsed

    def close(self):
        self.cosim.close()


# -- 2: the in-process reference run ---------------------------------------------------------
class InProcessTrial:
    """Benchmark 2: the same trial on the cores, no FMI (:mod:`lic.reference_run`)."""

    name = "in-process"

    def __init__(self, scenario):
        from lic_controller.memory import MemoryStore
        from lic.reference_run import make_controller
        self.scenario = scenario
        self.heights = scenario.contact_heights()
        self.controller = make_controller(scenario, store=MemoryStore(), key="bench-in-process")
        self.k = 0
        self.records = []

    def __call__(self) -> float:
        from lic.reference_run import run_trial_in_process
        k = self.k % len(self.heights)
        start, cpu = time.perf_counter(), time.process_time()
        if self.k:
            self.controller.next_trial()
        rec = run_trial_in_process(self.scenario, self.controller, self.k, self.heights[k])
        elapsed = time.perf_counter() - start, time.process_time() - cpu
        self.records.append(rec)
        self.k += 1
        return elapsed

    def close(self):
        pass


# -- 3: ecospy -----------------------------------------------------------------------------
class EcosTrial:
    """Benchmark 3: the two FMUs connected and stepped by ecos (``ecospy``), no recording."""

    name = "ecospy"

    def __init__(self, scenario, paths):
        from ecospy import EcosSimulation, EcosSimulationStructure
        from lic.master import controller_parameters, plant_parameters
        self.samples, h = scenario.grid.samples, scenario.grid.step_size
        structure = EcosSimulationStructure()
        structure.add_model("controller", paths["controller"])
        structure.add_model("plant", paths["plant"])
        for signal in ("X", "Xdot", "F"):
            for i in (1, 2, 3):
                structure.make_real_connection(f"plant::{signal}[{i}]", f"controller::{signal}[{i}]")
        for i in (1, 2, 3):
            structure.make_real_connection(f"controller::T[{i}]", f"plant::T[{i}]")
        parameters = {f"controller::{k}": v for k, v in controller_parameters(scenario, True).items()
                      if v != ""}
        parameters.update({f"plant::{k}": v for k, v in
                           plant_parameters(scenario, scenario.contact_heights()[0]).items()})
        structure.add_parameter_set("trial", parameters)
        self.structure = structure
        self.sim = EcosSimulation(structure=structure, step_size=h)
        self.fresh = True

    def __call__(self) -> float:
        sim = self.sim
        start, cpu = time.perf_counter(), time.process_time()
        if not self.fresh:
            sim.reset()
        self.fresh = False
        sim.init(parameter_set="trial")
        sim.step(self.samples)
        return time.perf_counter() - start, time.process_time() - cpu

    def close(self):
        try:
            self.sim.terminate()
        finally:
            self.sim.free()
            self.structure.free()


class LibcosimTrial:
    """Benchmark 3b: the two FMUs connected and stepped by libcosim (``libcosimpy``), no
    recording. libcosim has no reset: each trial is a new execution (the FMUs instantiated,
    connected, their parameters set, then ``N`` steps)."""

    name = "libcosim"

    def __init__(self, scenario, paths):
        from lic.master import controller_parameters, plant_parameters
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        log_output_level(CosimLogLevel.WARNING)
        self.paths, self.samples = paths, scenario.grid.samples
        self.step_ns = round(scenario.grid.step_size * 1e9)
        self.parameters = {"controller": controller_parameters(scenario, True),
                           "plant": plant_parameters(scenario, scenario.contact_heights()[0])}
        self.k = 0

    @staticmethod
    def _set(ex, index, refs, values):
        for name, value in values.items():
            if isinstance(value, bool):
                ok = ex.boolean_initial_value(index, refs[name], value)
            elif isinstance(value, int):
                ok = ex.integer_initial_value(index, refs[name], value)
            elif isinstance(value, str):
                ok = ex.string_initial_value(index, refs[name], value)
            else:
                ok = ex.real_initial_value(index, refs[name], float(value))
            if not ok:
                raise RuntimeError(f"libcosim refused the initial value of {name}")

    def __call__(self) -> float:
        import gc
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimSlave import CosimLocalSlave
        start, cpu = time.perf_counter(), time.process_time()
        ex = CosimExecution.from_step_size(self.step_ns)
        index = {role: ex.add_local_slave(CosimLocalSlave(
                     fmu_path=str(self.paths[role]), instance_name=f"bench-lc-{role}-{os.getpid()}-{self.k}"))
                 for role in ("controller", "plant")}
        refs = {role: {v.name.decode(): v.reference for v in ex.slave_variables(i)}
                for role, i in index.items()}
        c, p = index["controller"], index["plant"]
        for signal in ("X", "Xdot", "F"):
            for i in (1, 2, 3):
                ex.connect_real_variables(p, refs["plant"][f"{signal}[{i}]"],
                                          c, refs["controller"][f"{signal}[{i}]"])
        for i in (1, 2, 3):
            ex.connect_real_variables(c, refs["controller"][f"T[{i}]"], p, refs["plant"][f"T[{i}]"])
        for role in ("controller", "plant"):
            self._set(ex, index[role], refs[role],
                      {k: v for k, v in self.parameters[role].items() if v != ""})
        if not ex.step(self.samples):
            raise RuntimeError("libcosim: the execution failed")
        del ex
        gc.collect()   # frees the FMU instances
        self.k += 1
        return time.perf_counter() - start, time.process_time() - cpu

    def close(self):
        pass


def _max_difference(a, b) -> float:
    """The largest absolute difference between two trial records' signals (0.0: equal)."""
    import numpy as np
    from lic.trial import SIGNALS
    worst = 0.0
    for name in SIGNALS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if x.shape != y.shape:
            return float("inf")
        if x.size:
            d = np.abs(x - y)
            if np.isnan(d).any():
                return float("nan")
            worst = max(worst, float(d.max()))
    return worst


def bench_trials(scenario, paths, reps: int, which: set, build_dir: Path | None = None) -> dict:
    """Benchmarks 1-3, interleaved, one warm-up run each."""
    runners = []
    if 1 in which:
        from floor import FloorTrial, build_bare_pair
        runners.append(FmuTrial(scenario, paths))
        bare = (build_dir or ROOT / "build") / "bare"
        runners.append(FloorTrial(scenario, build_bare_pair(bare, native=False), "pythonfmu_floor"))
        import fmu_loader
        if fmu_loader.find_compiler():   # the native layer is compiled at build
            runners.append(FloorTrial(scenario, build_bare_pair(bare, native=True), "native_floor"))
    if 2 in which:
        runners.append(InProcessTrial(scenario))
    if 3 in which:
        runners.append(EcosTrial(scenario, paths))
        runners.append(LibcosimTrial(scenario, paths))
    times = {r.name: [] for r in runners}
    cpus = {r.name: [] for r in runners}
    try:
        for r in runners:      # warm-up: imports, first instantiation, caches
            r()
        for _ in range(reps):
            for r in runners:
                wall, cpu = r()
                times[r.name].append(wall)
                cpus[r.name].append(cpu)
    finally:
        for r in runners:
            r.close()
    out = {name: {"median_s": _median(t), "min_s": min(t), "max_s": max(t), "runs_s": t,
                  "cpu_median_s": _median(cpus[name]), "cpu_runs_s": cpus[name]}
           for name, t in times.items()}
    for a, b, key in (("fmu", "pythonfmu_floor", "ratio_fmu_over_floor"),
                      ("fmu", "native_floor", "ratio_fmu_over_native_floor"),
                      ("fmu", "in-process", "ratio_fmu_over_in_process"),
                      ("fmu", "ecospy", "ratio_fmu_over_ecospy"),
                      ("fmu", "libcosim", "ratio_fmu_over_libcosim")):
        if a in out and b in out:
            out[key] = out[a]["median_s"] / out[b]["median_s"]
            out[key + "_cpu"] = out[a]["cpu_median_s"] / out[b]["cpu_median_s"]
    byname = {r.name: r for r in runners}
    if "fmu" in byname and "in-process" in byname:
        pairs = list(zip(byname["fmu"].records, byname["in-process"].records))
        worst = max((_max_difference(a, b) for a, b in pairs), default=float("nan"))
        out["check"] = {"trials_compared": len(pairs), "fmu_vs_in_process_max_abs_diff": worst,
                        "bit_identical": worst == 0.0}
    return out


# -- 4: lic run end to end -------------------------------------------------------------------
def bench_lic_run(build_dir: Path, reps: int, trials: int = 30, plots: bool = True) -> dict:
    """Benchmark 4: ``lic run --trials 30`` in a fresh process each time (``plots=False``:
    with ``--no-plots``, the same run without drawing its six figures)."""
    lic = Path(sys.executable).with_name("lic")
    command = [str(lic)] if lic.exists() else [sys.executable, "-m", "lic.cli"]
    walls, cpus, peaks = [], [], []
    for _ in range(reps):
        with tempfile.TemporaryDirectory(prefix="lic-bench-run-") as out:
            args = command + ["run", "--trials", str(trials), "--no-progress"]
            args += [] if plots else ["--no-plots"]
            args += ["--build-dir", str(build_dir), "--out", str(Path(out) / "results")]
            start = time.perf_counter()
            proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    cwd=ROOT)
            _, status, usage = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - start
            proc.returncode = os.waitstatus_to_exitcode(status)
            err = proc.stderr.read().decode(errors="replace")
            proc.stderr.close()
            if proc.returncode != 0:
                raise RuntimeError(f"lic run failed ({proc.returncode}): {err[-2000:]}")
            walls.append(wall)
            cpus.append(usage.ru_utime + usage.ru_stime)
            peaks.append(usage.ru_maxrss / 1024.0)  # kB -> MB on Linux
    return {"command": " ".join(["lic"] + args[len(command):-2]), "trials": trials,
            "wall_median_s": _median(walls), "wall_runs_s": walls,
            "cpu_median_s": _median(cpus), "cpu_runs_s": cpus,
            "peak_mb_median": _median(peaks), "peak_mb_max": max(peaks), "peak_mb_runs": peaks}


# -- 5: profile summary ---------------------------------------------------------------------
CATEGORIES = ("plant arithmetic", "controller arithmetic", "FMI calls (ctypes + pythonfmu C++)",
              "pythonfmu + adapters (Python)", "master loop", "other")


def _category(filename: str, funcname: str) -> str | None:
    f = filename.replace("\\", "/")
    if "/scara_plant/" in f:
        return "plant arithmetic"
    if "/lic_controller/" in f:
        return "controller arithmetic"
    if funcname.startswith("fmi2") and f.endswith("benchmarks/run.py"):
        return "FMI calls (ctypes + pythonfmu C++)"
    if "/pythonfmu/" in f or "/fmu_common/" in f or f.endswith(("/LearningImpedanceController.py",
                                                                 "/ScaraPlant.py")):
        return "pythonfmu + adapters (Python)"
    if f.endswith(("lic/master.py", "lic/trial.py")):
        return "master loop"
    return None


def _profile_shares(stats: pstats.Stats) -> dict:
    """Each function's own time, attributed to a category; a function without one (a numpy
    or built-in function) is charged to its callers' categories in proportion to the calls."""
    raw = stats.stats
    memo: dict = {}

    def shares(func, depth=0):
        if func in memo:
            return memo[func]
        filename, _, funcname = func
        cat = _category(filename, funcname)
        if cat is not None:
            result = {cat: 1.0}
        elif depth > 20:
            result = {"other": 1.0}
        else:
            callers = raw[func][4]
            total = sum(v[2] for v in callers.values()) or sum(v[1] for v in callers.values())
            result = {}
            if not callers or total == 0:
                result = {"other": 1.0}
            else:
                for caller, v in callers.items():
                    weight = (v[2] if sum(x[2] for x in callers.values()) else v[1]) / total
                    for c, s in shares(caller, depth + 1).items():
                        result[c] = result.get(c, 0.0) + weight * s
        memo[func] = result
        return result

    seconds = {c: 0.0 for c in CATEGORIES}
    for func, (_, _, tottime, _, _) in raw.items():
        for c, s in shares(func).items():
            seconds[c] += tottime * s
    return seconds


class _Timed:
    """A named Python wrapper around a ctypes FMI function, so that cProfile charges the time
    spent in ctypes and pythonfmu's C++ wrapper (minus the Python callbacks) to it."""

    @staticmethod
    def wrap(function, name: str):
        namespace = {"f": function}
        exec(compile(f"def {name}(*args):\n    return f(*args)\n", __file__, "exec"), namespace)
        return namespace[name]


def bench_profile(scenario, paths) -> dict:
    """Benchmark 5: one FMU trial under cProfile, summed by category."""
    from lic.master import CoSimulation
    cosim = CoSimulation(paths["controller"], paths["plant"],
                         controller_name=f"bench-profile-{os.getpid()}", algorithm=scenario.master)
    try:
        heights = scenario.contact_heights()
        cosim.run_trial(scenario, 0, heights[0])   # warm-up
        for fmu in (cosim.controller, cosim.plant):
            for attr, name in (("_get_real_p", "fmi2GetReal"), ("_set_real_p", "fmi2SetReal"),
                               ("_get_real", "fmi2GetReal"), ("_set_real", "fmi2SetReal"),
                               ("_do_step", "fmi2DoStep"), ("_do_step_p", "fmi2DoStep")):
                if hasattr(fmu, attr):
                    setattr(fmu, attr, _Timed.wrap(getattr(fmu, attr), name))
        profiler = cProfile.Profile()
        profiler.enable()
        cosim.run_trial(scenario, 1, heights[1 % len(heights)])
        profiler.disable()
    finally:
        cosim.close()
    stats = pstats.Stats(profiler)
    seconds = _profile_shares(stats)
    total = sum(seconds.values())
    top = sorted(((v[2], f"{Path(k[0]).name}:{k[1]}({k[2]})") for k, v in stats.stats.items()),
                 reverse=True)[:12]
    return {"profiled_trial_s": total,
            "seconds": seconds,
            "shares": {c: s / total for c, s in seconds.items()},
            "top_functions": [{"function": name, "tottime_s": t} for t, name in top]}


def bench_split(scenario, paths, reps: int, build_dir: Path | None = None) -> dict:
    """Benchmark 5 without a profiler: the FMU trial's process time against its parts.

    The plant core replaying the trial's torques (``step``, as the plant FMU's ``doStep``
    calls it), the controller core replaying its measurements (``step_lists``: the kernel
    and the copies in and out that the FMU's shared buffer saves), and the floor of the
    trial's FMI calls and master loop: the bare pair on the project's native layer
    (``benchmarks/floor.py``); what is left is the slaves' ``do_step`` Python.
    """
    from floor import FloorTrial, build_bare_pair
    from lic_controller.memory import MemoryStore
    from lic.master import CoSimulation
    from lic.reference_run import make_controller
    from scara_plant.plant import ScaraPlant

    heights = scenario.contact_heights()
    h, n = scenario.grid.step_size, scenario.grid.samples
    cosim = CoSimulation(paths["controller"], paths["plant"],
                         controller_name=f"bench-split-{os.getpid()}", algorithm=scenario.master)
    floor = FloorTrial(scenario, build_bare_pair((build_dir or ROOT / "build") / "bare", native=True))
    fmu, plant, controller, calls = [], [], [], []
    try:
        rec = cosim.run_trial(scenario, 0, heights[0])   # warm-up, and the inputs to replay
        floor()
        torques = rec.T.tolist()
        x, xd, f = rec.X.tolist(), rec.Xdot.tolist(), rec.F.tolist()
        for k in range(1, reps + 1):
            cpu = time.process_time()
            cosim.run_trial(scenario, k, heights[0])
            fmu.append(time.process_time() - cpu)

            calls.append(floor()[1])

            core = ScaraPlant(scenario.robot, scenario.environment_for(heights[0]),
                              scenario.trajectory.initial_position())
            cpu = time.process_time()
            for j in range(n):
                core.set_torque(torques[j])
                core.step(h)
            plant.append(time.process_time() - cpu)

            ctrl = make_controller(scenario, store=MemoryStore(), key=f"bench-split-{k}")
            cpu = time.process_time()
            for j in range(n):
                ctrl.step_lists(x[j], xd[j], f[j])
            controller.append(time.process_time() - cpu)
    finally:
        cosim.close()
        floor.close()
    out = {"fmu_trial_cpu_s": _median(fmu), "plant_core_s": _median(plant),
           "controller_core_s": _median(controller), "native_floor_s": _median(calls)}
    out["slaves_python_s"] = (out["fmu_trial_cpu_s"] - out["plant_core_s"]
                              - out["controller_core_s"] - out["native_floor_s"])
    return out


def bench_bare_call(reps: int, build_root: Path) -> dict:
    """The cost of bare pythonfmu calls: an FMU whose ``doStep`` does nothing and whose
    variables are plain list entries (``benchmarks/bare_fmu/BareSlave.py``)."""
    from ctypes import c_double, c_uint
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from pythonfmu.builder import FmuBuilder

    out = build_root / "bare"
    out.mkdir(parents=True, exist_ok=True)
    fmu = out / "BareSlave.fmu"
    if not fmu.exists() or fmu.stat().st_mtime < BARE_FMU_SOURCE.stat().st_mtime:
        fmu = Path(FmuBuilder.build_FMU(BARE_FMU_SOURCE, dest=out))
    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bare")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    f, comp = slave._functions, slave.component
    get, set_, step = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    number = 20000

    def per_call(fn):
        # CPU time of this thread (not the time it waits for a core), best of the runs
        runs = []
        for _ in range(max(reps, 3)):
            start = time.thread_time()
            for _ in range(number):
                fn()
            runs.append((time.thread_time() - start) / number)
        return min(runs)

    result = {"doStep_us": per_call(lambda: step(comp, 0.0, 0.01, 1)) * 1e6}
    for n in (0, 1, 3, 9):
        outs = (c_uint * max(n, 1))(*[vr[f"y{i}"] for i in range(max(n, 1))])
        ins = (c_uint * max(n, 1))(*[vr[f"u{i}"] for i in range(max(n, 1))])
        values = (c_double * max(n, 1))()
        result[f"getReal_{n}_us"] = per_call(lambda: get(comp, outs, n, values)) * 1e6
        result[f"setReal_{n}_us"] = per_call(lambda: set_(comp, ins, n, values)) * 1e6
    slave.terminate()
    slave.freeInstance()
    return result


# -- report ------------------------------------------------------------------------------------
def _fmt(x, digits=3):
    return f"{x:.{digits}f}"


def table(results: dict, markdown: bool = False) -> str:
    rows = [("benchmark", "median wall (cpu)", "goal", "")]
    tr = results.get("trials", {})
    n = results.get("samples", 3600)

    def ok(value, goal, cpu=None):
        if value <= goal:
            return "ok"
        if cpu is not None and cpu <= goal:
            return "MISSED (wall); ok in process time"
        return "MISSED"

    def wall_cpu(name):
        return f"{_fmt(tr[name]['median_s'])} s ({_fmt(tr[name]['cpu_median_s'])})"

    def ratio(key):
        return f"{_fmt(tr[key], 2)} ({_fmt(tr[key + '_cpu'], 2)})"

    if "fmu" in tr:
        rows.append((f"1  FMU trial, fmpy master ({n} steps)", wall_cpu("fmu"), "", ""))
    if "pythonfmu_floor" in tr:
        rows.append(("   floor: bare pair, pythonfmu's binary", wall_cpu("pythonfmu_floor"), "", ""))
    if "native_floor" in tr:
        rows.append(("   floor: bare pair, the project's native layer", wall_cpu("native_floor"), "", ""))
    if "ratio_fmu_over_floor" in tr:
        v = tr["ratio_fmu_over_floor"]
        rows.append(("   ratio (1) / pythonfmu floor", ratio("ratio_fmu_over_floor"),
                     f"<= {GOALS['ratio_fmu_over_floor']}",
                     ok(v, GOALS["ratio_fmu_over_floor"], tr.get("ratio_fmu_over_floor_cpu"))))
    if "ratio_fmu_over_native_floor" in tr:
        rows.append(("   ratio (1) / native-layer floor", ratio("ratio_fmu_over_native_floor"), "", ""))
    if "in-process" in tr:
        v = tr["in-process"]["median_s"]
        goal = n == 3600   # the goal is for the paper's 3600-sample trial
        rows.append(("2  in-process trial, same cores", wall_cpu("in-process"),
                     f"<= {GOALS['in_process_trial_s']} s" if goal else "",
                     ok(v, GOALS["in_process_trial_s"], tr["in-process"].get("cpu_median_s"))
                     if goal else ""))
    if "ratio_fmu_over_in_process" in tr:
        rows.append(("   ratio (1)/(2)", ratio("ratio_fmu_over_in_process"), "", ""))
    check = tr.get("check")
    if check:
        same = check["bit_identical"]
        rows.append((f"   records of (1) and (2), {check['trials_compared']} trials",
                     "bit-identical" if same else
                     f"max |diff| {check['fmu_vs_in_process_max_abs_diff']:.3g}",
                     "bit-identical", "ok" if same else "MISSED"))
    for name, label, key in (("ecospy", "3  ecospy trial, same FMUs", "ratio_fmu_over_ecospy"),
                             ("libcosim", "3b libcosim trial, same FMUs (new execution)",
                              "ratio_fmu_over_libcosim")):
        if name in tr:
            rows.append((label, wall_cpu(name), "", ""))
        if key in tr:
            rows.append((f"   ratio (1)/({name})", ratio(key), "", ""))
    run = results.get("lic_run")
    if run:
        v, m = run["wall_median_s"], run["peak_mb_max"]
        rows.append((f"4  lic run, {run['trials']} trials", f"{_fmt(v, 2)} s ({_fmt(run['cpu_median_s'], 2)})",
                     f"< {GOALS['lic_run_30_wall_s']} s",
                     ok(v, GOALS["lic_run_30_wall_s"], run.get("cpu_median_s"))))
        rows.append(("   lic run, peak memory (max RSS)", f"{m:.0f} MB", f"< {GOALS['lic_run_30_peak_mb']:.0f} MB",
                     ok(m, GOALS["lic_run_30_peak_mb"])))
    run = results.get("lic_run_no_plots")
    if run:
        v = run["wall_median_s"]
        rows.append((f"   lic run, {run['trials']} trials, --no-plots",
                     f"{_fmt(v, 2)} s ({_fmt(run['cpu_median_s'], 2)})", f"< {GOALS['lic_run_30_wall_s']} s",
                     ok(v, GOALS["lic_run_30_wall_s"], run.get("cpu_median_s"))))
    prof = results.get("profile")
    if prof:
        rows.append((f"5  profile of one FMU trial (cProfile, {_fmt(prof['profiled_trial_s'], 2)} s)", "share", "", ""))
        for c in CATEGORIES:
            if prof["seconds"][c] > 0:
                rows.append((f"   {c}", f"{100 * prof['shares'][c]:.0f} %", "", ""))
    bare = results.get("bare_call")
    if bare:
        rows.append(("   bare pythonfmu call: doStep / getReal(9) / setReal(9)",
                     f"{bare['doStep_us']:.2f} / {bare['getReal_9_us']:.2f} / {bare['setReal_9_us']:.2f} us",
                     "", ""))
    split = results.get("split")
    if split:
        total = split["fmu_trial_cpu_s"]
        rows.append((f"5b the FMU trial without profiler (process time {_fmt(total)} s)", "s (share)", "", ""))
        for key, label in (("plant_core_s", "plant core (replayed torques)"),
                           ("controller_core_s", "controller core (replayed inputs, step_lists)"),
                           ("native_floor_s", "FMI calls + master loop (the native-layer floor)"),
                           ("slaves_python_s", "rest: the slaves' do_step Python")):
            if key in split:   # (a file of an earlier run.py has other parts)
                rows.append((f"   {label}", f"{_fmt(split[key])} ({100 * split[key] / total:.0f} %)", "", ""))
    load = results.get("load_average")
    if load:
        rows.append(("machine load average (1 min) before / after", f"{load[0]:.1f} / {load[1]:.1f}",
                     f"{results.get('machine', {}).get('cpus', '?')} cores", ""))
    if markdown:
        lines = ["| " + " | ".join(c.strip() for c in r) + " |" for r in rows]
        lines.insert(1, "|---|---|---|---|")
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(r[i].ljust(widths[i]) for i in range(4)).rstrip() for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=5, help="repetitions of benchmarks 1-3 (default 5)")
    parser.add_argument("--run-reps", type=int, default=3, help="repetitions of benchmark 4 (default 3)")
    parser.add_argument("--only", default="1,2,3,4,5", help="comma-separated benchmarks to run")
    parser.add_argument("--build-dir", default=str(ROOT / "build"), help="where the FMUs are (built if needed)")
    parser.add_argument("--samples", type=int, default=None,
                        help="samples per trial for benchmarks 1-3 and 5 (default: the scenario's 3600)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    parser.add_argument("--from-json", metavar="FILE",
                        help="print the table of a JSON file written before (runs nothing)")
    args = parser.parse_args(argv)
    which = {int(x) for x in args.only.split(",") if x.strip()}
    if args.from_json:
        print(table(json.loads(Path(args.from_json).read_text()), args.markdown))
        return 0

    from lic.build import build_fmus
    from lic.scenario import default_scenario

    scenario = default_scenario()
    if args.samples is not None:
        scenario = scenario.with_overrides({"trial": {"samples": args.samples}})
    build_dir = Path(args.build_dir)
    paths = build_fmus(build_dir)
    results = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                           "cpus": os.cpu_count()},
               "git": _git_commit(), "reps": args.reps, "samples": scenario.grid.samples,
               "goals": GOALS}
    load_before = os.getloadavg()[0]
    if which & {1, 2, 3}:
        results["trials"] = bench_trials(scenario, paths, args.reps, which, build_dir)
    if 4 in which:
        results["lic_run"] = bench_lic_run(build_dir, args.run_reps)
        results["lic_run_no_plots"] = bench_lic_run(build_dir, args.run_reps, plots=False)
    if 5 in which:
        results["profile"] = bench_profile(scenario, paths)
        with tempfile.TemporaryDirectory(prefix="lic-bench-bare-") as tmp:
            results["bare_call"] = bench_bare_call(args.reps, Path(tmp))
        results["split"] = bench_split(scenario, paths, args.reps, build_dir)
    results["load_average"] = [load_before, os.getloadavg()[0]]
    print(table(results, args.markdown))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
        print(f"written: {args.json}")
    return 0


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except Exception:
        return ""


if __name__ == "__main__":
    sys.exit(main())
