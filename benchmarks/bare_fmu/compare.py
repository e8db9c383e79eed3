"""Per-call cost of an FMI call: pythonfmu's C++ library against the FMUs' native layer.

Builds ``BareSlave.py`` (an FMU that does nothing) twice -- as pythonfmu builds it, and with
the native layer embedded (``fmu_loader.embed_loader``, what ``lic build`` does) -- and
prices ``fmi2DoStep``, ``fmi2GetReal`` and ``fmi2SetReal`` through fmpy's ctypes functions
on each: the best thread-CPU time per call of ``--number`` calls, over ``--reps`` runs
(the way ``benchmarks/run.py`` prices the bare call). Also the cost of a ctypes call of a
C function that does nothing (libc's ``getpid`` is close enough), the part that is fmpy's.

    .venv/bin/python benchmarks/bare_fmu/compare.py [--reps 7] [--number 20000] [--json FILE]
"""
from __future__ import annotations

import argparse
import ctypes
from ctypes import c_double, c_uint
import json
import os
from pathlib import Path
import shutil
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent


def build(out: Path) -> dict:
    from pythonfmu.builder import FmuBuilder

    import fmu_loader

    plain = Path(FmuBuilder.build_FMU(HERE / "BareSlave.py", dest=out))
    native = out / "native" / plain.name
    native.parent.mkdir()
    shutil.copyfile(plain, native)
    fmu_loader.embed_loader(native, requires=())
    return {"pythonfmu": plain, "native": native}


def per_call(fn, number: int, reps: int) -> float:
    runs = []
    for _ in range(max(reps, 3)):
        start = time.thread_time()
        for _ in range(number):
            fn()
        runs.append((time.thread_time() - start) / number)
    return min(runs) * 1e6


def price(path: Path, number: int, reps: int) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"bare-{path.parent.name}")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    f, comp = slave._functions, slave.component
    get, set_, step = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    out = {"doStep_us": per_call(lambda: step(comp, 0.0, 0.01, 1), number, reps)}
    for n in (3, 9):
        outs = (c_uint * n)(*[vr[f"y{i}"] for i in range(n)])
        ins = (c_uint * n)(*[vr[f"u{i}"] for i in range(n)])
        values = (c_double * n)()
        out[f"getReal_{n}_us"] = per_call(lambda: get(comp, outs, n, values), number, reps)
        out[f"setReal_{n}_us"] = per_call(lambda: set_(comp, ins, n, values), number, reps)
    # the 7 calls of one master step: 2 doStep, getReal 9 twice, setReal 9, getReal 3, setReal 3
    out["step_of_7_calls_us"] = (2 * out["doStep_us"] + 2 * out["getReal_9_us"] + out["setReal_9_us"]
                                 + out["getReal_3_us"] + out["setReal_3_us"])
    slave.terminate()
    slave.freeInstance()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--number", type=int, default=20000)
    ap.add_argument("--json", help="write the numbers to this file")
    args = ap.parse_args(argv)
    libc = ctypes.CDLL(None)
    result = {"load_average": os.getloadavg(), "python": sys.version.split()[0],
              "ctypes_noop_us": per_call(libc.getpid, args.number, args.reps)}
    with tempfile.TemporaryDirectory(prefix="lic-bare-") as tmp:
        for kind, path in build(Path(tmp)).items():
            result[kind] = price(path, args.number, args.reps)
    print(f"load average {result['load_average'][0]:.2f}; ctypes call of a no-op C function "
          f"{result['ctypes_noop_us']:.2f} us")
    print(f"{'call (best thread-CPU time per call)':40s} {'pythonfmu':>10s} {'native':>10s}")
    for key in result["native"]:
        print(f"{key:40s} {result['pythonfmu'][key]:10.2f} {result['native'][key]:10.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
