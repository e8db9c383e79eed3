"""How the FMUs end in other tools' hosts: exit statuses, allocator messages, valgrind.

    .venv/bin/python benchmarks/host_exit_check.py [--runs 20] [--sweep-runs 5]
        [--build-dir /tmp/lic-exit-build] [--plain-venv /tmp/lic-plain-venv] [--work DIR]
        [--no-valgrind] [--only NAME,...]

A measurement, not a test: it counts and prints a table, it asserts nothing. Each check runs
a real host in a subprocess, as a user of another tool would:

``fmpy-simulate``
    ``fmpy simulate LearningImpedanceController.fmu`` with no options, from a plain venv
    (``python -m venv``; ``pip install fmpy numpy``; made if missing) whose ``bin`` is first
    on ``PATH``. The CSV must hold the whole trial at fmpy's default output interval (4 h:
    901 rows, 0 to 3600 h) and at those times exactly the samples of the controller's
    core run sample by sample with the same inputs (fmpy holds the inputs at their start
    values), bit for bit.
``fmpy-script``
    ``tests/c_host/load_and_free.py`` in that venv: loads, instantiates, steps 244 samples
    and frees both FMUs, three times; prints ``freed all`` after checking that nothing of
    the FMUs is still mapped.
``fmpy-script-live``
    the same, then both FMUs instantiated and stepped once more and the script ends with
    them live (neither terminated nor freed: a script that stops half-way).
``c-host``
    ``tests/c_host/fmi2_host.c`` (compiled here against fmpy's FMI headers): three 200-sample
    controller trials with fmi2Reset; the trial index must go 0, 1, 2.
``c-host-threads``
    ``tests/c_host/fmi2_parallel_host.c``: three rounds in which the controller and the plant
    are each loaded, instantiated, stepped 50 samples, freed and unloaded on a new thread,
    the two threads released together (the first round starts Python from both libraries
    at once); every round must end ok.
``odd-tmpdir``
    ``fmpy simulate`` as above with ``TMPDIR`` a folder named ``tmp_ü%41 #x`` (fmpy unpacks
    there: ``%``, non-ASCII, space, ``#`` in the resource URI); the CSV checked as above.
    Once, with ``c-host``: the C host with the FMU unpacked into such a folder.
``lic-sweep``
    ``lic sweep examples/sweep-beta.toml --workers 2 --keep-runs --analyze`` (2 Dask workers,
    6 runs of 10 trials; ``--sweep-runs`` times, slow): exit 0 and all 6 runs ok.
``closed-loop``
    once: ``fmpy simulate --input-file`` with ``lic run --engine in-process --trials 1``'s
    X, Ẋ, F and ``--output-interval h``: the controller's T at every row against lic's T of
    the sample before (fmpy applies the inputs at a step's start and records after it).
``valgrind-*``
    once each, ``PYTHONMALLOC=malloc valgrind --suppressions=tests/c_host/valgrind.supp``:
    ``fmpy simulate`` (no options), the fmpy script (live at exit), the C host and the
    parallel C host; counts "Invalid read/write/free" and
    "Mismatched free" reports.

A run is *abnormal* when it died of a signal or exited with status >= 128 (134 abort, 139
segfault); *allocator* counts runs whose stderr has an allocator or crash message
(``corrupted``, ``double free``, ``free():``, ``malloc():``, ``Segmentation``, ``Aborted``,
``core dumped``, ``Fatal Python error``); *wrong* counts runs that exited 0 but whose output
is not what is said above.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
C_HOST = ROOT / "tests" / "c_host" / "fmi2_host.c"
PARALLEL_HOST = ROOT / "tests" / "c_host" / "fmi2_parallel_host.c"
LOAD_AND_FREE = ROOT / "tests" / "c_host" / "load_and_free.py"
SUPPRESSIONS = ROOT / "tests" / "c_host" / "valgrind.supp"
SWEEP_SPEC = ROOT / "examples" / "sweep-beta.toml"
LIC = Path(sys.executable).parent / "lic"
ALLOCATOR = re.compile(r"corrupted|double free|free\(\): |malloc\(\): |Segmentation|Aborted|"
                       r"core dumped|Fatal Python error")
INVALID = re.compile(r"^==\d+== (Invalid (read|write|free)|Mismatched free)", re.M)
ODD_NAME = "tmp_ü%41 #x"
HOST_TRIALS, HOST_STEPS = 3, 200


def clean_env(**extra):
    """The environment of a user's shell: none of the FMU-related settings of ours."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "LIC_FMU_PYTHON_LIBRARY", "PYTHONHOME", "PYTHONPATH",
                        "VIRTUAL_ENV")}
    env.update(extra)
    return env


def run(cmd, env=None, cwd=None, timeout=1800):
    return subprocess.run([str(c) for c in cmd], env=env or clean_env(), cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def abnormal(returncode: int) -> bool:
    return returncode < 0 or returncode >= 128


class Tally:
    """Counts of one check; every run's stdout and stderr are kept in ``folder``."""

    def __init__(self, name, command, folder: Path):
        self.name, self.command, self.folder = name, command, folder
        self.runs = self.abnormal = self.nonzero = self.allocator = self.wrong = 0
        self.statuses: list[int] = []
        self.notes: list[str] = []

    def add(self, proc, output_ok: bool, note: str = ""):
        self.runs += 1
        (self.folder / f"{self.name}-{self.runs}.stdout").write_text(proc.stdout)
        (self.folder / f"{self.name}-{self.runs}.stderr").write_text(proc.stderr)
        self.statuses.append(proc.returncode)
        self.abnormal += abnormal(proc.returncode)
        self.nonzero += proc.returncode != 0
        if ALLOCATOR.search(proc.stderr) or ALLOCATOR.search(proc.stdout):
            self.allocator += 1
        if proc.returncode == 0 and not output_ok:
            self.wrong += 1
        if (proc.returncode != 0 or not output_ok) and len(self.notes) < 3:
            self.notes.append(f"status {proc.returncode}: {note} {proc.stderr.strip()[-400:]}")

    def row(self):
        return {"check": self.name, "runs": self.runs, "abnormal": self.abnormal,
                "nonzero": self.nonzero, "allocator": self.allocator, "wrong": self.wrong,
                "statuses": sorted(set(self.statuses)), "notes": self.notes,
                "command": self.command}


# -- set-up -------------------------------------------------------------------------------------
def plain_venv(path: Path) -> Path:
    """A venv with only ``pip install fmpy numpy`` (made once)."""
    if not (path / "bin" / "fmpy").exists():
        base = Path(getattr(sys, "_base_executable", sys.executable))
        subprocess.run([str(base), "-m", "venv", str(path)], check=True)
        subprocess.run([str(path / "bin" / "pip"), "install", "-q", "fmpy", "numpy"], check=True)
    return path / "bin"


def build(build_dir: Path) -> dict:
    subprocess.run([str(LIC), "build", "--build-dir", str(build_dir)], check=True,
                   stdout=subprocess.DEVNULL)
    return {"controller": build_dir / "LearningImpedanceController.fmu",
            "plant": build_dir / "ScaraPlant.fmu"}


def compile_c_host(work: Path, source: Path = C_HOST) -> Path:
    import fmpy
    out = work / source.stem
    compiler = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([compiler, "-O1", "-Wall", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    "-o", str(out), str(source), "-ldl", "-lpthread"], check=True)
    return out


def unpacked(fmu: Path, dest: Path):
    """``FMU_DIR MODEL_ID GUID`` of ``fmu`` unpacked into ``dest``."""
    from fmpy import read_model_description
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    md = read_model_description(str(fmu))
    return [dest, md.coSimulation.modelIdentifier, md.guid]


def c_host_command(host: Path, fmu: Path, unpack: Path):
    from fmpy import read_model_description
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unpack)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return [host, unpack, md.coSimulation.modelIdentifier, md.guid, HOST_TRIALS, HOST_STEPS,
            repr(float(md.defaultExperiment.stepSize)), vr["trial"],
            ",".join(str(vr[f"m[{i}]"]) for i in (1, 2, 3)), vr["samples"]]


def c_host_ok(stdout: str) -> bool:
    found = [int(m.group(1)) for m in re.finditer(r"^trial=\d+ index=(-?\d+) ", stdout, re.M)]
    return found == list(range(HOST_TRIALS))


# -- the reference of fmpy simulate's CSV -------------------------------------------------------
def core_reference():
    """The controller's core over one trial of the default experiment with the FMU's start
    inputs (X = Ẋ = F = 0, built-in reference): per sample j, the outputs after it."""
    sys.path.insert(0, str(ROOT / "fmu_src"))
    from lic_controller.controller import LearningImpedanceController as Core
    from lic_controller.memory import MemoryStore
    from lic_controller.parameters import paper_gains, paper_grid, paper_target_impedance
    from lic_controller.reference import ReferenceTrajectory
    grid = paper_grid()
    core = Core(paper_target_impedance(), paper_gains(), grid, reference=ReferenceTrajectory(),
                key="host-exit-check", store=MemoryStore())
    zero = np.zeros(3)
    rows = []
    for _ in range(grid.samples):
        T, z, m = core.step(zero, zero, zero)
        rows.append(np.concatenate([T, z, m]))
    return grid, np.array(rows)


def read_csv(path: Path):
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        data = np.array([[float(x) for x in row] for row in reader])
    return header, data


def check_simulate_csv(path: Path, grid, reference) -> tuple[bool, str]:
    """Whole trial at 4 h, and the samples of the core at those times, bit for bit."""
    if not path.exists():
        return False, "no CSV"
    header, data = read_csv(path)
    columns = [f"{s}[{i}]" for s in ("T", "z", "m") for i in (1, 2, 3)]
    try:
        cols = [header.index(c) for c in columns]
    except ValueError:
        return False, f"columns {header}"
    every = 4                                        # fmpy's default: 4 h for 3600 samples
    expected_rows = grid.samples // every + 1
    if len(data) != expected_rows:
        return False, f"{len(data)} rows, not {expected_rows}"
    times = data[:, 0]
    if not np.allclose(times, np.arange(expected_rows) * every * grid.step_size, rtol=0, atol=1e-9):
        return False, "times are not the 4 h grid"
    # the row at t = k*4h holds the outputs of sample 4k-1 (the last of the step)
    ours = data[1:, cols]
    theirs = reference[every - 1::every]
    if not np.array_equal(ours, theirs):
        diff = np.max(np.abs(ours - theirs))
        return False, f"differs from the core by up to {diff:.3g}"
    if data[-1, header.index("trial")] != 1:
        return False, "trial not completed"
    return True, ""


def closed_loop(fmus, bindir: Path, work: Path) -> dict:
    """fmpy simulate with lic run's X, Ẋ, F as input file, against lic run's T."""
    import h5py
    out = work / "lic-run"
    proc = run([LIC, "run", "--engine", "in-process", "--trials", "1", "--out", out, "--no-plots",
                "--no-progress", "--fresh"], env=clean_env(LD_LIBRARY_PATH=os.environ.get(
                    "LD_LIBRARY_PATH", "")))
    if proc.returncode != 0:
        return {"ok": False, "note": proc.stderr[-400:]}
    with h5py.File(out / "trials.h5") as f:
        t = f["trial_000/time"][:]
        signals = {n: f[f"trial_000/{n}"][:] for n in ("X", "Xdot", "F", "T")}
    inputs = work / "closed-loop-inputs.csv"
    names = [f"{n}[{i}]" for n in ("X", "Xdot", "F") for i in (1, 2, 3)]
    with open(inputs, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", *names])
        for j in range(len(t)):
            w.writerow([repr(float(t[j]))] + [repr(float(signals[n][j, i]))
                                              for n in ("X", "Xdot", "F") for i in range(3)])
    result = work / "closed-loop.csv"
    proc = run(["fmpy", "simulate", fmus["controller"], "--input-file", inputs,
                "--output-interval", repr(1 / 244), "--output-file", result],
               env=clean_env(PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}"), cwd=work)
    if proc.returncode != 0:
        return {"ok": False, "note": proc.stderr[-400:]}
    header, data = read_csv(result)
    T = data[1:, [header.index(f"T[{i}]") for i in (1, 2, 3)]]
    n = min(len(T), len(t))
    diff = float(np.max(np.abs(T[:n] - signals["T"][:n])))
    spot = [(j, data[j + 1, 0], T[j].tolist(), signals["T"][j].tolist()) for j in (0, 1000, 2000, n - 1)]
    return {"ok": n == len(t) and diff == 0.0, "rows": len(data), "samples": len(t),
            "max_abs_diff": diff, "spot": spot}


def valgrind_count(cmd, log: Path, env, cwd) -> dict:
    vg = shutil.which("valgrind")
    if not vg:
        return {"ok": None, "note": "valgrind not installed"}
    proc = run([vg, f"--suppressions={SUPPRESSIONS}", f"--log-file={log}", *cmd], env=env, cwd=cwd,
               timeout=3600)
    text = log.read_text(errors="replace")
    invalid = len(INVALID.findall(text))
    summary = re.findall(r"ERROR SUMMARY: (\d+) errors from (\d+) contexts", text)
    return {"status": proc.returncode, "invalid": invalid,
            "summary": summary[-1] if summary else None, "log": str(log)}


# -- main ---------------------------------------------------------------------------------------
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20, help="runs of each fast check (default 20)")
    parser.add_argument("--sweep-runs", type=int, default=5, help="runs of lic sweep (default 5)")
    parser.add_argument("--build-dir", type=Path, default=Path("/tmp/lic-exit-build"),
                        help="where lic build puts the FMUs (default /tmp/lic-exit-build)")
    parser.add_argument("--plain-venv", type=Path, default=Path("/tmp/lic-plain-venv"),
                        help="the fmpy + numpy venv, made if missing (default /tmp/lic-plain-venv)")
    parser.add_argument("--work", type=Path, default=None, help="scratch folder (default: a new one)")
    parser.add_argument("--no-valgrind", action="store_true", help="skip the valgrind runs")
    parser.add_argument("--only", default="", help="comma-separated check names")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args(argv)
    only = {s for s in args.only.split(",") if s}
    wanted = (lambda name: not only or name in only)

    work = args.work or Path(tempfile.mkdtemp(prefix="host-exit-"))
    work.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    bindir = plain_venv(args.plain_venv)
    fmus = build(args.build_dir)
    venv_env = clean_env(PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}")
    grid, reference = core_reference()
    tallies, extra = [], {}

    def simulate(name, env, cmd_text):
        tally = Tally(name, cmd_text, work)
        for k in range(args.runs):
            out = work / f"{name}-{k}.csv"
            proc = run(["fmpy", "simulate", fmus["controller"], "--output-file", out], env=env, cwd=work)
            ok, note = check_simulate_csv(out, grid, reference)
            tally.add(proc, ok, note)
        tallies.append(tally)

    if wanted("fmpy-simulate"):
        simulate("fmpy-simulate", venv_env, "fmpy simulate LearningImpedanceController.fmu")
    if wanted("odd-tmpdir"):
        odd = work / ODD_NAME
        odd.mkdir(exist_ok=True)
        simulate("odd-tmpdir", {**venv_env, "TMPDIR": str(odd)},
                 f"TMPDIR='{odd}' fmpy simulate LearningImpedanceController.fmu")
    if wanted("fmpy-script"):
        tally = Tally("fmpy-script", "python tests/c_host/load_and_free.py CONTROLLER.fmu PLANT.fmu 3 244", work)
        for _ in range(args.runs):
            proc = run([bindir / "python", LOAD_AND_FREE, fmus["controller"], fmus["plant"], 3, 244],
                       env=venv_env, cwd=work)
            tally.add(proc, "freed all" in proc.stdout)
        tallies.append(tally)
    if wanted("fmpy-script-live"):
        tally = Tally("fmpy-script-live",
                      "python tests/c_host/load_and_free.py CONTROLLER.fmu PLANT.fmu 3 244 1", work)
        for _ in range(args.runs):
            proc = run([bindir / "python", LOAD_AND_FREE, fmus["controller"], fmus["plant"], 3, 244, 1],
                       env=venv_env, cwd=work)
            tally.add(proc, "left live" in proc.stdout)
        tallies.append(tally)
    host = None
    if wanted("c-host") or wanted("valgrind-c-host"):
        host = compile_c_host(work)
    if wanted("c-host"):
        tally = Tally("c-host", f"tests/c_host/fmi2_host.c: {HOST_TRIALS} trials of {HOST_STEPS} samples with fmi2Reset", work)
        for name, unpack in (("c-host", work / "c-host-fmu"), ("c-host-odd", work / f"c-host {ODD_NAME}")):
            cmd = c_host_command(host, fmus["controller"], unpack)
            if name == "c-host":
                for _ in range(args.runs):
                    proc = run(cmd)
                    tally.add(proc, c_host_ok(proc.stdout))
            else:                         # the odd unpack folder, counted in odd-tmpdir's notes
                proc = run(cmd)
                extra["c-host-odd-folder"] = {"status": proc.returncode, "ok": c_host_ok(proc.stdout)}
        tallies.append(tally)
    parallel = args_ = None
    if wanted("c-host-threads") or wanted("valgrind-c-host-threads"):
        parallel = compile_c_host(work, PARALLEL_HOST)
        args_ = [*unpacked(fmus["controller"], work / "threads-controller"),
                 *unpacked(fmus["plant"], work / "threads-plant")]
    if wanted("c-host-threads"):
        tally = Tally("c-host-threads", "tests/c_host/fmi2_parallel_host.c 3 50 1/244 CONTROLLER PLANT", work)
        for _ in range(args.runs):
            proc = run([parallel, 3, 50, repr(1 / 244), *args_])
            tally.add(proc, proc.stdout.splitlines()[-3:] == [f"round {r} ok" for r in range(3)])
        tallies.append(tally)
    if wanted("lic-sweep"):
        tally = Tally("lic-sweep", "lic sweep examples/sweep-beta.toml --workers 2 --keep-runs --analyze --out DIR", work)
        for k in range(args.sweep_runs):
            out = work / f"sw-{k}"
            proc = run([LIC, "sweep", SWEEP_SPEC, "--workers", 2, "--keep-runs", "--analyze", "--out", out,
                        "--build-dir", args.build_dir, "--no-progress"],
                       env=clean_env(LD_LIBRARY_PATH=os.environ.get("LD_LIBRARY_PATH", "")), cwd=work)
            tally.add(proc, "6 run(s) executed" in proc.stdout and "0 of 6 not ok" in proc.stdout)
        tallies.append(tally)
    if wanted("closed-loop"):
        extra["closed-loop"] = closed_loop(fmus, bindir, work)
    if not args.no_valgrind:
        vg_env = {**venv_env, "PYTHONMALLOC": "malloc"}
        if wanted("valgrind-fmpy-simulate"):
            extra["valgrind-fmpy-simulate"] = valgrind_count(
                [bindir / "python", bindir / "fmpy", "simulate", fmus["controller"], "--output-file",
                 work / "vg-simulate.csv"], work / "vg-simulate.log", vg_env, work)
            ok, note = check_simulate_csv(work / "vg-simulate.csv", grid, reference)
            extra["valgrind-fmpy-simulate"]["csv_ok"] = ok or note
        if wanted("valgrind-fmpy-script"):
            extra["valgrind-fmpy-script"] = valgrind_count(
                [bindir / "python", LOAD_AND_FREE, fmus["controller"], fmus["plant"], 3, 244, 1],
                work / "vg-script.log", vg_env, work)
        if wanted("valgrind-c-host"):
            cmd = c_host_command(host, fmus["controller"], work / "vg-c-host-fmu")
            extra["valgrind-c-host"] = valgrind_count(cmd, work / "vg-c-host.log",
                                                      {**clean_env(), "PYTHONMALLOC": "malloc"}, work)
        if wanted("valgrind-c-host-threads"):
            extra["valgrind-c-host-threads"] = valgrind_count(
                [parallel, 3, 50, repr(1 / 244), *args_], work / "vg-c-host-threads.log",
                {**clean_env(), "PYTHONMALLOC": "malloc"}, work)

    load_after = os.getloadavg()
    import fmpy
    print(f"\nmachine: {platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"fmpy {fmpy.__version__}, numpy {np.__version__}; load average {load_before[0]:.1f} before, "
          f"{load_after[0]:.1f} after; work folder {work}\n")
    print("| check | runs | abnormal (signal, >= 128) | exit != 0 | allocator message | output wrong |")
    print("|---|---|---|---|---|---|")
    for t in tallies:
        print(f"| {t.name}: `{t.command}` | {t.runs} | {t.abnormal} | {t.nonzero} | {t.allocator} | {t.wrong} |")
    for t in tallies:
        for note in t.notes:
            print(f"  {t.name}: {note}")
    for name, value in extra.items():
        print(f"{name}: {json.dumps(value, default=str)}")
    if args.json:
        args.json.write_text(json.dumps({"load": [load_before, load_after],
                                         "tallies": [t.row() for t in tallies], "extra": extra},
                                        indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
