"""The floor of a trial: a bare FMU pair making the trial's FMI calls, with no arithmetic.

``benchmarks/bare_fmu/BarePlant.py`` and ``BareController.py`` have the step variables of
the two FMUs (the names :data:`lic.master.ORDERINGS` exchanges) and ``do_step``s that
return at once. :func:`build_bare_pair` builds them the way ``lic build`` builds the real
FMUs -- pythonfmu, then the native FMI layer embedded (:func:`fmu_loader.embed_loader`) --
or, with ``native=False``, as pythonfmu alone builds them (its C++ library as the binary).
:class:`FloorTrial` runs one trial of the pair through :class:`lic.master.CoSimulation`'s
stepping loop, as :meth:`~lic.master.CoSimulation.run_trial` runs a real one (reset,
initialisation, ``N`` samples of the ordering's calls, the record copied out), so its time
is what the FMI calls of a trial cost before any model arithmetic.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "benchmarks" / "bare_fmu"
SLAVES = {"plant": HERE / "BarePlant.py", "controller": HERE / "BareController.py"}


def _sources_digest() -> str:
    import hashlib

    import fmu_loader
    digest = hashlib.sha256(fmu_loader.source_digest().encode())
    for f in sorted(HERE.glob("*.py")) + sorted((ROOT / "fmu_common").glob("*.py")):
        digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def build_bare_pair(out_dir: str | os.PathLike, native: bool = True) -> dict:
    """``{"controller": path, "plant": path}`` of the bare FMUs in ``out_dir`` (rebuilt when
    their sources or the native layer's change); ``native=False``: pythonfmu's binary."""
    from pythonfmu.builder import FmuBuilder

    import fmu_loader
    out = Path(out_dir) / ("native" if native else "pythonfmu")
    stamp = out / ".digest"
    digest = _sources_digest()
    paths = {role: out / f"{script.stem}.fmu" for role, script in SLAVES.items()}
    if stamp.exists() and stamp.read_text() == digest and all(p.exists() for p in paths.values()):
        return paths
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for role, script in SLAVES.items():
        built = Path(FmuBuilder.build_FMU(script, dest=out, project_files=[HERE / "bare_common.py", ROOT / "fmu_common"]))
        if native:
            fmu_loader.embed_loader(built, requires=())
        assert built == paths[role], (built, paths[role])
    stamp.write_text(digest)
    return paths


class FloorTrial:
    """One trial of the bare pair through the master's stepping loop (a benchmark runner).

    Parameters
    ----------
    scenario : lic.scenario.Scenario
        Gives the grid (``N``, ``h``) and the master algorithm.
    paths : dict
        :func:`build_bare_pair`'s FMUs.
    name : str
        The runner's name in the results.
    """

    def __init__(self, scenario, paths, name="pythonfmu_floor"):
        from lic.master import CoSimulation
        self.name = name
        self.scenario = scenario
        self.cosim = CoSimulation(paths["controller"], paths["plant"],
                                  controller_name=f"bench-{name}-{os.getpid()}",
                                  plant_name=f"bench-{name}-plant-{os.getpid()}",
                                  algorithm=scenario.master)

    def run(self):
        """The trial as :meth:`lic.master.CoSimulation.run_trial` steps it (no parameters)."""
        from lic.master import _COLUMNS
        from lic.trial import MEASURED_SIGNALS, TrialRecord
        cosim, grid = self.cosim, self.scenario.grid
        n, h = grid.samples, grid.step_size
        cosim.controller.start({}, grid.duration)
        cosim.plant.start({}, grid.duration)
        rec = TrialRecord.empty(0, n, h, 0.0)
        calls = cosim._calls(n, h, False)   # no sensor model: the controller gets X, Xdot, F
        buf, _ = cosim._buffer(n)
        cosim._step(n, h, calls)
        for signal, column in _COLUMNS.items():
            if signal in MEASURED_SIGNALS:   # the true signals themselves (no sensor model)
                continue
            getattr(rec, signal)[:] = buf[:, column:column + 3]
        return rec

    def __call__(self):
        start, cpu = time.perf_counter(), time.process_time()
        self.run()
        return time.perf_counter() - start, time.process_time() - cpu

    def close(self):
        self.cosim.close()


def main():
    import argparse
    import statistics
    from lic.scenario import default_scenario
    ap = argparse.ArgumentParser(description="the floor's trial time, native layer and pythonfmu")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--build-dir", default=str(Path(__file__).resolve().parents[1] / "build" / "bare"))
    args = ap.parse_args()
    scenario = default_scenario()
    runners = [FloorTrial(scenario, build_bare_pair(args.build_dir, native), name)
               for native, name in ((True, "native"), (False, "pythonfmu"))]
    times = {r.name: [] for r in runners}
    for r in runners:
        r()
    for _ in range(args.reps):
        for r in runners:
            times[r.name].append(r()[1])
    for r in runners:
        r.close()
    for name, t in times.items():
        print(f"{name:10s} floor trial: median {statistics.median(t):.4f} s, min {min(t):.4f} s "
              f"(process time, {len(t)} runs; {1e6 * min(t) / scenario.grid.samples:.2f} us/step)")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
